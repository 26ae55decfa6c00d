// Rollout collection: a VectorEnv driven by the current actor, with the centralized critic's
// values, into a time-major sample buffer (SPEC section 3). Each agent-step is one sample: its
// own observation, the layout embedding, mask, action, behaviour log-prob, the critic's value of
// its privileged input, and the team reward. The serial learner and every actor process use
// this same worker (the acting side's rollout library, locus_rollout).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "common/nn/model_bundle.h"
#include "common/proto/config.pb.h"
#include "common/rng.h"
#include "common/running_stats.h"
#include "env/bayes_search.h"
#include "env/vector_env.h"

namespace locus::actor {

// Samples of `steps` steps of `streams` parallel streams (stream = one agent of one env);
// entry t * streams + s. next_values / terminal / episode_end feed the learner's GAE.
struct RolloutBuffer {
  int steps = 0, streams = 0;
  int actor_obs_size = 0, critic_obs_size = 0, embedding_dim = 0, actions = 0;
  std::vector<float> actor_obs, critic_obs, embedding;
  std::vector<uint8_t> masks;
  std::vector<int32_t> taken;
  std::vector<float> log_probs, values, rewards, next_values;
  std::vector<uint8_t> terminal, episode_end;
  // The scenario of each sample's episode (env::Scenario), or kUnknownScenario where the
  // buffer was not collected here (chunks do not carry it). For the update's statistics and
  // ppo.normalize_advantages_by_scenario; never an input of the networks.
  static constexpr uint8_t kUnknownScenario = 255;
  std::vector<uint8_t> scenario;
  // train.imitation: the action the expert would take at each sample (legal under its mask),
  // -1 where there is none (no expert, or the label is masked). Never sent in chunks.
  std::vector<int32_t> expert;

  int64_t size() const { return int64_t{steps} * streams; }
  void Resize(int steps, int streams, int actor_obs_size, int critic_obs_size, int embedding_dim,
              int actions);
};

// Maps the critic's raw output to a value (identity, or de-normalisation).
struct ValueScale {
  double mean = 0.0, stddev = 1.0;
  float operator()(float raw) const { return static_cast<float>(mean + stddev * raw); }
};

// The critic's output scale under `config`: the normaliser's, or identity (also what an actor
// uses with the normaliser state that comes with the weights).
ValueScale ValueScaleOf(const config::PpoConfig& config, const RunningMeanStd& norm);

class RolloutWorker {
 public:
  // `model` needs actor, critic and encoder; `env` must be Reset (or Restored) before Collect.
  RolloutWorker(nn::ModelBundle* model, env::VectorEnv* env);

  // Steps every env `steps` times with actions sampled from the actor under the mask, and
  // writes the samples; `on_episode` (may be empty) sees every finished episode. Returns false
  // (the buffer incomplete) when the stop flag was raised or the preemption test held
  // (preempted() then says which).
  bool Collect(int steps, Rng& rng, ValueScale scale, RolloutBuffer& out,
               const std::function<void(const env::EpisodeStats&)>& on_episode);

  // Marks every env's embedding stale (after env->Restore).
  void InvalidateEmbeddings();
  // A flag checked between steps (may be null).
  void set_stop(const std::atomic<bool>* stop) { stop_ = stop; }
  // A test made between steps (may be empty): true abandons the rollout, as when newer weights
  // have made it stale (a sync-mode actor, docs/DISTRIBUTED.md "Stragglers").
  void set_preempt(std::function<bool()> preempt) { preempt_ = std::move(preempt); }
  // Whether the last Collect stopped on the preemption test.
  bool preempted() const { return preempted_; }
  // model.flag_belief_threshold: the flags the observation's belief rules out are masked out
  // of the sampled actions and of the stored masks (so the update sees the same choice).
  void set_flag_belief_threshold(double threshold) { flag_belief_threshold_ = threshold; }
  // train.imitation: every sample is labelled (RolloutBuffer::expert) with the action a
  // BayesSearch of these options, following each env's episode from its start, would take
  // (after env->Restore, InvalidateEmbeddings makes the searchers replay the episodes so far,
  // so a resumed run labels the same). Without it the labels are -1.
  void set_expert(const env::BayesSearch::Options& options);
  void clear_expert() { experts_.clear(); }  // no more labels (-1)

 private:
  void RefreshEmbeddings();
  // Rebuilds every env's searcher from its episode so far (the env's snapshot).
  void SyncExperts();
  // Writes the experts' labels of the current step into `labels` (rows_), -1 where masked.
  void LabelStep(const uint8_t* masks, int32_t* labels);

  nn::ModelBundle* model_;
  env::VectorEnv* env_;
  const std::atomic<bool>* stop_ = nullptr;
  std::function<bool()> preempt_;
  bool preempted_ = false;
  double flag_belief_threshold_ = 0.0;
  int n_, rows_, dim_;
  std::vector<float> env_embedding_;  // E x D, embedding of each env's current layout
  std::vector<uint8_t> stale_;        // per env: layout changed since the last embedding
  std::vector<float> bootstrap_emb_, row_embedding_, bootstrap_obs_, log_probs_;
  std::vector<int> actions_, bootstrap_rows_;
  std::vector<env::BayesSearch> experts_;  // one per env (train.imitation), else empty
  std::vector<uint8_t> expert_fresh_;      // per env: a new episode, not yet Reset in its searcher
  std::vector<int> expert_actions_;
  bool experts_synced_ = false;
};

}  // namespace locus::actor
