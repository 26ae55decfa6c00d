// The PPO learner's training loop, for both modes: serial (`locus-learner --serial`: rollouts
// in this process, no DDS; under mpirun, R data-parallel ranks) and distributed (the same loop,
// with its experience from an ExperienceSource: learner/dist's DDS actors). It owns a run
// directory (RunDirectory, run_dir.h; the DDQN baseline's runs use the same one):
//   config.textproto     the run's full config (every field, defaults written out)
//   encoder.pb           the layout encoder, when the run pre-trained it
//   checkpoints/ckpt-UUUUUUUU.pb   training checkpoints (the newest train.keep_checkpoints)
//   train.csv, eval.csv  one row per update / per evaluation (docs/TRAINING.md)
//   versions.csv         every policy version published, with its weights hash
//   learner.log          the log the terminal shows
//   lock, run_id         the one-learner lock (pid and host) and the run's id
//   actors/actor-K.log   the spawned actors' logs (--spawn-actors)
//   policy.pb            the final policy (actor, critic, encoder; the model file format)
// A resumed run continues from the newest valid checkpoint and, in serial mode at the same
// threads, produces the same bits as an uninterrupted run of the same seed. Its --config may
// change only train.* (not the curriculum, which stays the run's own), dist.* and
// model.threads (CheckResumeConfig names any other difference).
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

#include "actor/rollout.h"
#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/status.h"
#include "learner/eval/evaluate.h"
#include "learner/training/collective.h"

namespace spdlog {
class logger;
}

namespace locus::learner {

// Where a distributed update's experience came from (zeros in serial mode).
struct CollectStats {
  int64_t env_steps = 0;
  int actors = 0;         // live actors when the update started
  int chunks = 0;         // chunks used
  int64_t stale = 0;      // chunks dropped since the last update: too old for the mode
  int64_t rejected = 0;   // chunks rejected since the last update: failed validation
  double lag_mean = 0.0;  // policy lag of the chunks used (versions behind the learner)
  int lag_max = 0;
};

// The learner's progress after an update (for the learner status topic).
struct LearnerProgress {
  int64_t update = 0, policy_version = 0, env_steps = 0, total_env_steps = 0;
  double env_steps_per_s = 0, policy_loss = 0, value_loss = 0, entropy = 0, approx_kl = 0;
  double clip_fraction = 0;
  double eta_s = -1, wall_s = 0;  // time left at the recent rate (-1: not known), training time
  // The training episodes that ended in the update's rollout (-1 success: none).
  double train_return = 0, train_length = 0, train_success = -1;
  // The latest evaluation (-1: none yet), overall and per scenario (-1: no episode of it).
  double eval_success = -1, eval_return = 0;
  int64_t eval_env_steps = -1;
  std::array<double, env::kNumScenarios> eval_success_by_scenario{-1, -1, -1};
  std::array<double, env::kNumScenarios> eval_length_by_scenario{-1, -1, -1};
  std::array<double, env::kNumScenarios> eval_return_by_scenario{-1, -1, -1};
  // "training" while updates come; "finished" (the run's env steps done) or "stopped" (by a
  // signal or --stop-after-updates) in the last report.
  std::string state = "training";
};

// The experience of the distributed mode (learner/distributed.h); serial mode has none and
// collects in the learner's own environments.
class ExperienceSource {
 public:
  virtual ~ExperienceSource() = default;
  // Called once before the first Collect with the run's log, id and config (for a resumed run,
  // the checkpoint's with the given train/dist changes).
  virtual Status Attach(spdlog::logger* log, const std::string& run_id,
                        const config::LocusConfig& config) = 0;
  // Publishes `weights` (the current policy: networks, config, value normaliser; version
  // weights.policy_version()) if it has not yet, and fills `out` with the next update's
  // experience for it. Returns false when stopped.
  virtual StatusOr<bool> Collect(const model::ModelFile& weights, actor::RolloutBuffer& out,
                                 ScenarioSummary& episodes, CollectStats& stats) = 0;
  // Publishes a new policy version as soon as it exists (Collect would otherwise do it).
  virtual Status Publish(const model::ModelFile& weights) = 0;
  virtual void Report(const LearnerProgress& progress) = 0;
  // A line for the end of the run (chunks used per actor, rejects by reason).
  virtual std::string Summary() const = 0;
};

struct TrainerOptions {
  std::string run_dir;
  bool resume = false;             // continue the run in run_dir from its newest valid checkpoint
  int64_t stop_after_updates = 0;  // > 0: stop (with a checkpoint) after this many updates in total
  const std::atomic<bool>* stop = nullptr;  // set by a signal handler: checkpoint and stop
  bool log_to_stderr = true;
  ExperienceSource* source = nullptr;  // null: serial mode
  // Data-parallel learner ranks (serial mode; null or one rank: this process alone). Each rank
  // runs its share of ppo.num_envs, and the ranks average every minibatch's gradients
  // (PpoUpdater::set_collective). Rank 0 writes the run directory, evaluates and checkpoints;
  // the others write nothing. Every `rank_check_every` updates the ranks compare a hash of
  // their weights and the run ends with an error if they differ.
  Collective* ranks = nullptr;
  int rank_check_every = 10;
};

// Where this process's training loop spent its wall time (a resumed run's earlier time is not
// in it), for `locus-bench train` and the end of the log.
struct TimeSplit {
  double collect_s = 0;     // rollouts (serial), or waiting for the actors' chunks
  double gae_s = 0;         // GAE, returns and the value normaliser
  double epochs_s = 0;      // the PPO epochs
  double publish_s = 0;     // publishing weights (distributed)
  double eval_s = 0;        // in-training evaluations
  double wall_s = 0;        // the whole loop: the above, checkpoints, CSV rows and logs
  double update_flops = 0;  // floating-point operations of the epochs (forward + backward)
  int64_t env_steps = 0, updates = 0;

  // The loop's time outside the named parts (checkpoints, CSV rows, logs), >= 0.
  double other_s() const {
    return std::max(0.0, wall_s - collect_s - gae_s - epochs_s - publish_s - eval_s);
  }
  double update_gflops() const { return epochs_s > 0 ? update_flops / epochs_s / 1e9 : 0.0; }
};

struct TrainResult {
  int64_t updates = 0;
  int64_t env_steps = 0;
  bool interrupted = false;  // stopped by `stop`
  std::string policy_path;
  TimeSplit time;
};

// Runs (or resumes) a serial training run. For a new run `config` is the run's config; for a
// resumed one it may be null (the checkpoint's config is used) or a config that differs from
// the checkpoint's only in its `train` section (to extend a run) and model.threads.
// With options.source it is the distributed learner: the same loop, checkpoints and metrics,
// with experience from actors (train.csv adds the chunk and lag columns).
StatusOr<TrainResult> TrainSerial(const config::LocusConfig* config, const TrainerOptions& options);

// The newest checkpoint in run_dir that reads and validates, with the paths of newer ones that
// did not (and why) in `skipped`.
struct FoundCheckpoint {
  std::string path;
  model::ModelFile file;
  std::vector<std::string> skipped;
};
StatusOr<FoundCheckpoint> FindLatestCheckpoint(const std::string& run_dir);

}  // namespace locus::learner
