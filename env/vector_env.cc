#include "env/vector_env.h"

#include "common/check.h"

namespace locus::env {

VectorEnv::VectorEnv(std::shared_ptr<const Game> game, int num_envs, uint64_t seed,
                     uint64_t stream_id)
    : game_(std::move(game)) {
  LOCUS_CHECK(game_ != nullptr && num_envs > 0);
  envs_.reserve(num_envs);
  for (int e = 0; e < num_envs; ++e) {
    envs_.emplace_back(game_);
    seed_streams_.emplace_back(DeriveSeed(seed, {stream_id, static_cast<uint64_t>(e)}));
  }
  const size_t r = static_cast<size_t>(rows());
  actor_obs_.resize(r * game_->actor_obs_size());
  critic_obs_.resize(r * game_->critic_obs_size());
  final_critic_obs_.resize(r * game_->critic_obs_size());
  masks_.resize(r * kNumActions);
  layouts_.resize(static_cast<size_t>(num_envs) * game_->layout_size());
  final_layouts_.resize(layouts_.size());
  rewards_.resize(num_envs);
  terminals_.resize(num_envs);
  timeouts_.resize(num_envs);
  resets_.resize(num_envs);
  finished_.reserve(num_envs);
}

void VectorEnv::ResetEnv(int e) {
  envs_[e].Reset(seed_streams_[e].Next());
  const size_t hw = game_->layout_size();
  envs_[e].LayoutTensor(std::span<float>(layouts_).subspan(e * hw, hw));
}

void VectorEnv::WriteObservations(int e) {
  const State& s = envs_[e];
  const size_t actor = game_->actor_obs_size(), critic = game_->critic_obs_size();
  for (int a = 0; a < num_agents(); ++a) {
    const size_t row = static_cast<size_t>(e) * num_agents() + a;
    s.ObservationTensor(a, std::span<float>(actor_obs_).subspan(row * actor, actor));
    s.CriticObservationTensor(a, std::span<float>(critic_obs_).subspan(row * critic, critic));
    s.LegalActionMask(a, std::span<uint8_t>(masks_).subspan(row * kNumActions, kNumActions));
  }
}

void VectorEnv::Reset() {
  finished_.clear();
  for (int e = 0; e < num_envs(); ++e) {
    ResetEnv(e);
    WriteObservations(e);
    rewards_[e] = 0.0f;
    terminals_[e] = timeouts_[e] = 0;
    resets_[e] = 1;
  }
}

void VectorEnv::Step(std::span<const int> actions) {
  LOCUS_CHECK(actions.size() == static_cast<size_t>(rows()));
  finished_.clear();
  const size_t critic = game_->critic_obs_size(), hw = game_->layout_size();
  const int n = num_agents();
  for (int e = 0; e < num_envs(); ++e) {
    State& s = envs_[e];
    s.ApplyActions(actions.subspan(static_cast<size_t>(e) * n, n));
    rewards_[e] = static_cast<float>(s.reward());
    terminals_[e] = s.terminal() ? 1 : 0;
    timeouts_[e] = s.timeout() ? 1 : 0;
    resets_[e] = s.done() ? 1 : 0;
    if (s.done()) {
      for (int a = 0; a < n; ++a) {
        const size_t row = static_cast<size_t>(e) * n + a;
        s.CriticObservationTensor(a,
                                  std::span<float>(final_critic_obs_).subspan(row * critic, critic));
      }
      std::copy_n(layouts_.begin() + e * hw, hw, final_layouts_.begin() + e * hw);
      finished_.push_back(s.stats());
      ResetEnv(e);
    }
    WriteObservations(e);
  }
}

}  // namespace locus::env
