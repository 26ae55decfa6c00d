// The PPO update of SPEC section 3 on one rollout: GAE (time-outs bootstrapped), optional value
// normalisation, then `epochs` passes of shuffled minibatches, each one Adam step per network
// (clipped surrogate + value loss + entropy bonus, gradients clipped by global norm). The
// actor and the critic are separate networks with their own Adam; with 2 threads they run
// concurrently. Used unchanged by the serial and the distributed learner.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <span>
#include <vector>

#include "actor/rollout.h"
#include "common/nn/losses.h"
#include "common/nn/model_bundle.h"
#include "common/nn/optim.h"
#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/rng.h"
#include "common/running_stats.h"
#include "common/status.h"
#include "env/types.h"
#include "learner/training/collective.h"

namespace locus::learner {

// The update's signal in one scenario (samples of the rollout whose episode had it), before any
// normalisation.
struct ScenarioSignal {
  int64_t samples = 0;
  double advantage_mean = 0, advantage_std = 0, return_mean = 0;
};

struct PpoUpdateStats {
  double policy_loss = 0, value_loss = 0, entropy = 0, approx_kl = 0, clip_fraction = 0;
  double explained_variance = 0;  // 1 - Var(returns - values) / Var(returns), before the update
  double actor_grad_norm = 0, critic_grad_norm = 0;  // mean, before clipping
  double learning_rate = 0;
  // train.imitation (means over the update's Adam steps; 0 without labels): the coefficient,
  // -log pi(expert), and the fractions of samples labelled and of those whose greedy action is
  // the label.
  double imitation_coef = 0, imitation_loss = 0, labelled = 0, expert_agreement = 0;
  double mean_advantage = 0, mean_return = 0, mean_value = 0;
  int epochs = 0;       // run (fewer than configured when target_kl stopped them)
  int minibatches = 0;  // Adam steps taken
  int skipped = 0;      // minibatches skipped for a non-finite loss or gradient
  int64_t samples = 0;
  int64_t sample_passes = 0;  // samples through forward and backward, over all epochs
  // Per env::Scenario (all zero where the rollout does not say: chunks from actors).
  std::array<ScenarioSignal, env::kNumScenarios> scenarios{};
  // Mean approx-KL and clip fraction of each epoch run, in order.
  std::vector<double> epoch_kl, epoch_clip;
  double gae_s = 0;        // GAE, returns and the value normaliser
  double epochs_s = 0;     // the epochs of minibatch steps
  bool cancelled = false;  // the stop flag was raised: the networks are part-updated
};

class PpoUpdater {
 public:
  PpoUpdater(const config::PpoConfig& config, nn::ModelBundle* model);

  // The scale of the critic's output: the value normaliser's, or identity.
  actor::ValueScale value_scale() const;
  // One PPO update on `rollout` at learning rate `lr`; minibatch order from `shuffle`.
  PpoUpdateStats Update(const actor::RolloutBuffer& rollout, double lr, Rng& shuffle);

  nn::Adam<float>& actor_optimizer() { return actor_opt_; }
  nn::Adam<float>& critic_optimizer() { return critic_opt_; }
  RunningMeanStd& value_norm() { return value_norm_; }
  const RunningMeanStd& value_norm() const { return value_norm_; }
  // A flag checked between minibatches (may be null).
  void set_stop(const std::atomic<bool>* stop) { stop_ = stop; }
  // Data-parallel learner ranks (null or one rank: this process alone). Each rank's rollout is
  // its share of the streams of one rollout (rank order: rank 0 has the first streams), all of
  // the same steps. An update over R ranks then takes the steps that one rank would take on
  // the whole rollout: the same minibatches, each rank computing the gradients of its share and
  // the ranks summing them, then the same clipped Adam step everywhere; the advantage, return
  // and value-normaliser statistics are the whole rollout's. `shuffle` must be in the same state
  // on every rank.
  void set_collective(Collective* collective) { collective_ = collective; }
  // train.imitation's coefficient for the next updates: the actor's loss adds coef x
  // -log pi(expert) over the rollout's labelled samples (RolloutBuffer::expert).
  void set_imitation_coef(double coef) { imitation_coef_ = coef; }

 private:
  config::PpoConfig config_;
  nn::ModelBundle* model_;
  nn::Adam<float> actor_opt_, critic_opt_;
  RunningMeanStd value_norm_;
  // Fills st->scenarios from the rollout's scenario tags (after GAE), over every rank.
  void ScenarioStatistics(const actor::RolloutBuffer& ro, PpoUpdateStats* st) const;

  // Where this rank's rollout sits among the ranks': it holds streams [first_stream,
  // first_stream + streams) of all_streams; global sample g = t * all_streams + s, as in one
  // rank's time-major rollout.
  struct Layout {
    int64_t first_stream = 0, all_streams = 0, streams = 0, total = 0;  // total: every rank's
    // The local index of global sample g, or -1 when another rank holds it.
    int64_t local(int64_t g) const {
      const int64_t t = g / all_streams, s = g % all_streams - first_stream;
      return s >= 0 && s < streams ? t * streams + s : -1;
    }
  };
  enum class StepResult { kStepped, kSkipped, kStopped };
  static Layout LayoutOf(const actor::RolloutBuffer& ro, Collective& ranks);
  // GAE, the update's statistics (explained variance, means, per scenario), the advantage
  // normalisation by scenario and the value targets, each over every rank.
  void PrepareTargets(const actor::RolloutBuffer& ro, const Layout& at, Collective& ranks,
                      PpoUpdateStats* st);
  nn::PpoLossOptions LossOptions() const;
  void ResizeBuffers(const actor::RolloutBuffer& ro, int64_t mb_local, int64_t total);
  // The advantage mean and squared deviations of every minibatch of this epoch's order.
  void MinibatchAdvantageStats(const Layout& at, int64_t mb_max, Collective& ranks);
  // Copies this rank's share of minibatch [start, start + b) of the order; returns its size.
  int Gather(const actor::RolloutBuffer& ro, const Layout& at, int64_t start, int b);
  // One minibatch step on the gathered share: forward, loss, backward, the gradients and loss
  // terms summed over the ranks, the clip and both Adam steps.
  StepResult Step(int bl, int actions, nn::PpoLossOptions& loss_opts, Collective& ranks,
                  nn::PpoLossStats* ls, double* gn_a, double* gn_c);

  const std::atomic<bool>* stop_ = nullptr;
  Collective* collective_ = nullptr;
  double imitation_coef_ = 0.0;
  std::vector<float> advantages_, returns_, targets_, old_values_;
  std::vector<float> grad_pack_;        // both networks' gradients, summed over ranks at once
  std::vector<double> mb_sum_, mb_sq_;  // per-minibatch advantage means and squared deviations
  std::vector<int64_t> order_;
  // Minibatch gather buffers.
  std::vector<float> mb_actor_, mb_critic_, mb_emb_, mb_logp_, mb_adv_, mb_ret_, mb_oldv_;
  std::vector<uint8_t> mb_masks_;
  std::vector<int32_t> mb_taken_, mb_expert_;
  std::vector<float> scratch_, d_logits_, d_values_;
};

// ppo.normalize_advantages_by_scenario: standardises the advantages of each scenario (mean 0,
// unbiased standard deviation 1); samples of an unknown scenario (or beyond `scenario`) form one
// group. With `ranks`, the statistics are those of every rank's advantages together.
void NormalizeAdvantagesByScenario(std::span<const uint8_t> scenario, std::span<float> advantages,
                                   Collective* ranks = nullptr);

// Streams [first, first + count) of `ro` (every step): one rank's share of a rollout.
actor::RolloutBuffer SliceStreams(const actor::RolloutBuffer& ro, int first, int count);

// Fraction of the variance of `targets` that `predictions` explain (nan when targets are constant).
double ExplainedVariance(const float* predictions, const float* targets, int64_t n);

}  // namespace locus::learner
