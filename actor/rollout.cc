#include "actor/rollout.h"

#include <algorithm>

#include "common/check.h"
#include "common/nn/losses.h"
#include "common/nn/threads.h"
#include "env/types.h"

namespace locus::actor {

ValueScale ValueScaleOf(const config::PpoConfig& config, const RunningMeanStd& norm) {
  if (!config.normalize_values() || norm.count() == 0.0) return {};
  return {norm.mean(), norm.stddev()};
}

void RolloutBuffer::Resize(int steps_in, int streams_in, int actor_size, int critic_size, int dim,
                           int num_actions) {
  steps = steps_in;
  streams = streams_in;
  actor_obs_size = actor_size;
  critic_obs_size = critic_size;
  embedding_dim = dim;
  actions = num_actions;
  const size_t s = static_cast<size_t>(size());
  actor_obs.resize(s * actor_size);
  critic_obs.resize(s * critic_size);
  embedding.resize(s * dim);
  masks.resize(s * num_actions);
  taken.resize(s);
  log_probs.resize(s);
  values.resize(s);
  rewards.resize(s);
  next_values.resize(s);
  terminal.resize(s);
  scenario.assign(s, kUnknownScenario);
  expert.assign(s, -1);
  episode_end.resize(s);
}

RolloutWorker::RolloutWorker(nn::ModelBundle* model, env::VectorEnv* env)
    : model_(model), env_(env) {
  LOCUS_CHECK(model_->actor && model_->critic && model_->encoder);
  n_ = env_->num_agents();
  rows_ = env_->rows();
  dim_ = model_->encoder->out_size();
  LOCUS_CHECK(model_->actor->spec().embedding_dim == dim_);
  LOCUS_CHECK(model_->actor->obs_size() == env_->game().actor_obs_size());
  LOCUS_CHECK(model_->critic->obs_size() == env_->game().critic_obs_size());
  env_embedding_.resize(static_cast<size_t>(env_->num_envs()) * dim_);
  stale_.assign(env_->num_envs(), 1);
  row_embedding_.resize(static_cast<size_t>(rows_) * dim_);
  log_probs_.resize(static_cast<size_t>(rows_) * env::kNumActions);
  actions_.resize(rows_);
  bootstrap_obs_.resize(static_cast<size_t>(rows_) * env_->game().critic_obs_size());
}

void RolloutWorker::InvalidateEmbeddings() {
  std::fill(stale_.begin(), stale_.end(), 1);
  experts_synced_ = false;
}

void RolloutWorker::set_expert(const env::BayesSearch::Options& options) {
  experts_.assign(env_->num_envs(), env::BayesSearch(options));
  expert_actions_.resize(rows_);
  experts_synced_ = false;
}

void RolloutWorker::SyncExperts() {
  const std::vector<env::EnvSnapshot> snaps = env_->Snapshot();
  std::vector<int> scratch(n_);
  for (int e = 0; e < env_->num_envs(); ++e) {
    env::State replay(env_->shared_game());
    replay.Reset(snaps[e].episode_seed);
    experts_[e].Reset(replay);
    const size_t steps = snaps[e].actions.size() / n_;
    for (size_t t = 0; t < steps; ++t) {
      experts_[e].Act(replay, scratch);  // what it learned at each step (readings, walls)
      replay.ApplyActions(std::span<const int>(snaps[e].actions).subspan(t * n_, n_));
    }
  }
  expert_fresh_.assign(env_->num_envs(), 0);
  experts_synced_ = true;
}

void RolloutWorker::LabelStep(const uint8_t* masks, int32_t* labels) {
  if (experts_.empty()) return;
  if (!experts_synced_) SyncExperts();
  const int A = env::kNumActions;
  nn::RunHalves(env_->num_envs(), [&](int begin, int end) {
    for (int e = begin; e < end; ++e) {
      const env::State& state = env_->env(e);
      if (expert_fresh_[e]) {
        experts_[e].Reset(state);
        expert_fresh_[e] = 0;
      }
      const std::span<int> acts(expert_actions_.data() + static_cast<size_t>(e) * n_, n_);
      experts_[e].Act(state, acts);
      for (int a = 0; a < n_; ++a) {
        const int r = e * n_ + a;
        labels[r] = masks[static_cast<size_t>(r) * A + acts[a]] ? acts[a] : -1;
      }
    }
  });
}

// One layout at a time: an embedding then never depends on which other envs were reset in the
// same step, so a resumed run (which embeds every env afresh) computes the same bits.
void RolloutWorker::RefreshEmbeddings() {
  const size_t hw = env_->game().layout_size();
  const auto layouts = env_->layouts();
  for (int e = 0; e < env_->num_envs(); ++e) {
    if (!stale_[e]) continue;
    const float* emb = model_->encoder->Forward(layouts.data() + e * hw, 1);
    std::copy_n(emb, dim_, env_embedding_.begin() + static_cast<size_t>(e) * dim_);
    stale_[e] = 0;
  }
}

bool RolloutWorker::Collect(int steps, Rng& rng, ValueScale scale, RolloutBuffer& out,
                            const std::function<void(const env::EpisodeStats&)>& on_episode) {
  const env::Game& game = env_->game();
  const int actor_size = game.actor_obs_size(), critic_size = game.critic_obs_size();
  const int A = env::kNumActions;
  out.Resize(steps, rows_, actor_size, critic_size, dim_, A);
  nn::PolicyNet<float>& actor = *model_->actor;
  nn::PolicyNet<float>& critic = *model_->critic;
  const int action_head = actor.head_index("action");
  const int value_head = critic.head_index("value");

  preempted_ = false;
  for (int t = 0; t < steps; ++t) {
    if (stop_ && stop_->load(std::memory_order_relaxed)) return false;
    if (preempt_ && preempt_()) {
      preempted_ = true;
      return false;
    }
    RefreshEmbeddings();
    const size_t base = static_cast<size_t>(t) * rows_;
    float* emb = out.embedding.data() + base * dim_;
    for (int r = 0; r < rows_; ++r)
      std::copy_n(env_embedding_.begin() + (r / n_) * dim_, dim_,
                  emb + static_cast<size_t>(r) * dim_);
    float* aobs = out.actor_obs.data() + base * actor_size;
    float* cobs = out.critic_obs.data() + base * critic_size;
    uint8_t* masks = out.masks.data() + base * A;
    std::copy(env_->actor_obs().begin(), env_->actor_obs().end(), aobs);
    std::copy(env_->critic_obs().begin(), env_->critic_obs().end(), cobs);
    std::copy(env_->masks().begin(), env_->masks().end(), masks);
    if (flag_belief_threshold_ > 0.0)
      for (int r = 0; r < rows_; ++r)
        env::Game::MaskFlagsByBelief(game.config(), aobs + static_cast<size_t>(r) * actor_size,
                                     masks + r * A, flag_belief_threshold_);
    LabelStep(masks, out.expert.data() + base);
    nn::RunConcurrently([&] { actor.Forward(aobs, emb, rows_); },
                        [&] { critic.Forward(cobs, emb, rows_); });
    const float* logits = actor.head_output(action_head);
    const float* raw_values = critic.head_output(value_head);
    nn::MaskedLogSoftmax(logits, masks, rows_, A, log_probs_.data());
    for (int r = 0; r < rows_; ++r) {
      const float* lp = log_probs_.data() + static_cast<size_t>(r) * A;
      const int a = nn::SampleCategorical(lp, A, rng);
      actions_[r] = a;
      out.taken[base + r] = a;
      out.log_probs[base + r] = lp[a];
      out.values[base + r] = scale(raw_values[r]);
      // V(s_{t+1}) of the previous step, unless its episode ended there (then it holds the
      // time-out bootstrap, or 0 for a terminal state).
      if (t > 0 && !out.episode_end[base - rows_ + r])
        out.next_values[base - rows_ + r] = out.values[base + r];
    }
    for (int e = 0; e < env_->num_envs(); ++e)
      std::fill_n(out.scenario.begin() + base + static_cast<size_t>(e) * n_, n_,
                  static_cast<uint8_t>(env_->env(e).scenario()));
    // The envs in two halves on the two threads (with one, serially): the same bits either way.
    env_->Step(actions_, nn::RunHalves);

    bootstrap_rows_.clear();
    for (int e = 0; e < env_->num_envs(); ++e) {
      const uint8_t terminal = env_->terminals()[e];
      const uint8_t ended = env_->resets()[e];
      for (int a = 0; a < n_; ++a) {
        const size_t i = base + static_cast<size_t>(e) * n_ + a;
        out.rewards[i] = env_->rewards()[e];
        out.terminal[i] = terminal;
        out.episode_end[i] = ended;
        out.next_values[i] = 0.0f;
        if (ended && !terminal) bootstrap_rows_.push_back(e * n_ + a);
      }
      if (ended) {
        stale_[e] = 1;
        if (!experts_.empty()) expert_fresh_[e] = 1;
      }
    }
    // Time-outs: bootstrap from the critic's value of the final state (with the embedding of
    // the layout that episode had, still in env_embedding_ until the next refresh).
    if (!bootstrap_rows_.empty()) {
      const int b = static_cast<int>(bootstrap_rows_.size());
      std::vector<float>& bemb = bootstrap_emb_;
      bemb.resize(static_cast<size_t>(b) * dim_);
      for (int i = 0; i < b; ++i) {
        const int r = bootstrap_rows_[i];
        std::copy_n(env_->final_critic_obs().begin() + static_cast<size_t>(r) * critic_size,
                    critic_size, bootstrap_obs_.begin() + static_cast<size_t>(i) * critic_size);
        std::copy_n(env_embedding_.begin() + (r / n_) * dim_, dim_, bemb.begin() + i * dim_);
      }
      critic.Forward(bootstrap_obs_.data(), bemb.data(), b);
      const float* v = critic.head_output(value_head);
      for (int i = 0; i < b; ++i) out.next_values[base + bootstrap_rows_[i]] = scale(v[i]);
    }
    if (on_episode)
      for (const env::EpisodeStats& stats : env_->finished()) on_episode(stats);
  }
  // Bootstrap of the last step: the value of the state the envs are in now.
  RefreshEmbeddings();
  for (int r = 0; r < rows_; ++r)
    std::copy_n(env_embedding_.begin() + (r / n_) * dim_, dim_,
                row_embedding_.begin() + static_cast<size_t>(r) * dim_);
  critic.Forward(env_->critic_obs().data(), row_embedding_.data(), rows_);
  const float* v = critic.head_output(value_head);
  const size_t last = static_cast<size_t>(steps - 1) * rows_;
  for (int r = 0; r < rows_; ++r)
    if (!out.episode_end[last + r]) out.next_values[last + r] = scale(v[r]);
  return true;
}

}  // namespace locus::actor
