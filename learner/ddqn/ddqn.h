// Training of the centralized double-DQN baseline (`locus-learner train-ddqn`; the network,
// observation and policy are learner/eval/ddqn_policy.h). Standard DQN: epsilon-greedy joint
// actions (with probability epsilon every agent takes a uniformly random legal action), a FIFO
// replay buffer, one Adam step on a uniform minibatch every ddqn.train_every_env_steps env steps
// once ddqn.learning_starts_env_steps have been taken, the double-DQN target
//   y = r + gamma (1 - terminal) Q_target(s', argmax_a' Q_online(s', a')),
// the argmax over the legal joint actions of s', a Huber loss on Q_online(s, a) - y, and the
// target network copied from the online one every ddqn.target_update_env_steps. A time-out is not
// terminal (it bootstraps), as in PPO's GAE. Rewards are the team's times ddqn.reward_scale.
//
// The Q head starts with zero weights and the bias DdqnInitialQ (ddqn.q_init, else a
// pessimistic bound), so an untried joint action scores that constant whatever the state. With
// the usual random head, the first SPEC run's mean Q of the actions taken rose steadily from
// 0.05 to 1.9 in 600k env steps although no team reward is positive: the target's max over
// 14,641 outputs, most of them never trained, picked the largest of their random projections
// of the trunk's features, and the greedy team did worse than a random one.
//
// The run directory is a PPO run's (RunDirectory, learner/training/run_dir.h: the same lock,
// file names and CSV rules): config.textproto; eval.csv with PPO's columns (docs/TRAINING.md),
// every eval.interval_env_steps; train.csv (update, env steps, epsilon, mean loss and Q, the
// training episodes, the env steps per second since the row before), cut back to the
// checkpoint's update on resume; learner.log; run_id; policy.pb (network "ddqn" and the config;
// policy_version = env steps) and checkpoints/ckpt-UUUUUUUU.pb (the online and target networks,
// Adam, the RNG and the counters; the newest train.keep_checkpoints kept), both written at each
// evaluation. A resumed run continues from its newest valid checkpoint, but not bit for bit:
// the replay buffer (hundreds of MB) is not saved, so it refills (ddqn.learning_starts_env_steps
// of new experience, or the whole buffer if smaller, before the next update) and the
// environments start new episodes. A directory of the older DDQN layout (checkpoint.pb) is
// refused, by name.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <span>
#include <string>

#include "common/nn/models.h"
#include "common/proto/config.pb.h"
#include "common/status.h"

namespace locus::learner {

// The double-DQN targets of a batch of B transitions: out[b] = rewards[b] + gamma (1 -
// terminal[b]) q_target_next(b, a*) with a* the legal joint action of s'_b (next_masks: B x N x
// 11 bytes) of highest q_online_next[b, .] (B x 11^N). q_target_next is asked for one value per
// non-terminal transition, so the target network need not score every joint action.
void DoubleQTargets(std::span<const float> q_online_next,
                    const std::function<float(size_t b, int64_t action)>& q_target_next,
                    std::span<const uint8_t> next_masks, std::span<const float> rewards,
                    std::span<const uint8_t> terminal, double gamma, int agents,
                    std::span<float> out);

// The Q head (head "q" of a DdqnNetSpec network) read and differentiated one output at a time.
// An update needs Q(s, a) of one joint action a per sample (the taken one, or the target's at
// the online argmax), and its loss reaches only those outputs: scoring all 11^N of them (14,641
// at N = 4) in those passes, and back-propagating a dense matrix of zeros through them, was most
// of an update's work.
class QHeadRows {
 public:
  explicit QHeadRows(nn::PolicyNet<float>& net);  // Precondition: net has a head "q"
  // Q(s_b, a) from sample b's features of the net's last forward pass (ForwardTrunk suffices).
  float Value(int b, int64_t a) const;
  // Adds g dQ(s_b, a)/d(head) to the net's gradients and sets d_feature (feature_size()
  // floats) to g dQ(s_b, a)/d(features), for PolicyNet::BackwardTrunk.
  void Backward(int b, int64_t a, float g, float* d_feature);

 private:
  nn::PolicyNet<float>& net_;
  int width_;
  int64_t weight_ = -1, bias_ = -1;
};

// What an untried joint action scores: ddqn.q_init, else -(N + 1) * reward_scale * (1 -
// gamma^T) / (1 - gamma) with T = env.max_steps (every agent moving, and away, at every step).
double DdqnInitialQ(const config::LocusConfig& config);

struct DdqnOptions {
  std::string run_dir;
  bool resume = false;  // continue the run in run_dir from its newest checkpoint
  // Set by a signal handler: write policy.pb and a checkpoint, and stop.
  const std::atomic<bool>* stop = nullptr;
  bool log_to_stderr = true;
};

struct DdqnResult {
  int64_t env_steps = 0, updates = 0;
  bool interrupted = false;
  std::string policy_path;
};

// A new run needs `config`; a resumed one uses the checkpoint's, and `config` (if not null) may
// change only its `train` section and model.threads (as a PPO run's).
StatusOr<DdqnResult> TrainDdqn(const config::LocusConfig* config, const DdqnOptions& options);

}  // namespace locus::learner
