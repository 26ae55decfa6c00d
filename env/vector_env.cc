#include "env/vector_env.h"

#include <fmt/format.h>

#include "common/check.h"

namespace locus::env {

VectorEnv::VectorEnv(std::shared_ptr<const Game> game, int num_envs, uint64_t seed,
                     uint64_t stream_id, int first_env)
    : game_(std::move(game)) {
  LOCUS_CHECK(game_ != nullptr && num_envs > 0);
  envs_.reserve(num_envs);
  for (int e = 0; e < num_envs; ++e) {
    envs_.emplace_back(game_);
    seed_streams_.emplace_back(DeriveSeed(seed, {stream_id, static_cast<uint64_t>(first_env + e)}));
    episode_actions_.emplace_back();
    episode_actions_.back().reserve(static_cast<size_t>(game_->config().max_steps()) *
                                    game_->num_agents());
  }
  episode_seeds_.assign(num_envs, 0);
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
  episode_seeds_[e] = seed_streams_[e].Next();
  episode_actions_[e].clear();
  envs_[e].Reset(episode_seeds_[e]);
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

void VectorEnv::SetGame(std::shared_ptr<const Game> game) {
  LOCUS_CHECK(game != nullptr);
  LOCUS_CHECK_MSG(game->height() == game_->height() && game->width() == game_->width() &&
                      game->num_agents() == game_->num_agents() &&
                      game->actor_obs_size() == game_->actor_obs_size() &&
                      game->critic_obs_size() == game_->critic_obs_size() &&
                      game->max_steps() == game_->max_steps(),
                  "VectorEnv::SetGame: the new game's shapes differ");
  game_ = std::move(game);
  for (State& s : envs_) s = State(game_);
}

void VectorEnv::Step(std::span<const int> actions, const ParallelFor& parallel_for) {
  LOCUS_CHECK(actions.size() == static_cast<size_t>(rows()));
  finished_.clear();
  finished_by_env_.resize(envs_.size());
  const size_t critic = game_->critic_obs_size(), hw = game_->layout_size();
  const int n = num_agents();
  const auto step_range = [&](int begin, int end) {
    for (int e = begin; e < end; ++e) {
      State& s = envs_[e];
      const auto team = actions.subspan(static_cast<size_t>(e) * n, n);
      s.ApplyActions(team);
      episode_actions_[e].insert(episode_actions_[e].end(), team.begin(), team.end());
      rewards_[e] = static_cast<float>(s.reward());
      terminals_[e] = s.terminal() ? 1 : 0;
      timeouts_[e] = s.timeout() ? 1 : 0;
      resets_[e] = s.done() ? 1 : 0;
      if (s.done()) {
        for (int a = 0; a < n; ++a) {
          const size_t row = static_cast<size_t>(e) * n + a;
          s.CriticObservationTensor(
              a, std::span<float>(final_critic_obs_).subspan(row * critic, critic));
        }
        std::copy_n(layouts_.begin() + e * hw, hw, final_layouts_.begin() + e * hw);
        finished_by_env_[e] = s.stats();
        ResetEnv(e);
      }
      WriteObservations(e);
    }
  };
  if (parallel_for) {
    parallel_for(num_envs(), step_range);
  } else {
    step_range(0, num_envs());
  }
  for (int e = 0; e < num_envs(); ++e)
    if (resets_[e]) finished_.push_back(finished_by_env_[e]);
}

Status VectorEnv::CheckActions(std::span<const int> actions) const {
  if (actions.size() != static_cast<size_t>(rows()))
    return InvalidArgument(fmt::format("{} actions given, {} expected ({} envs x {} agents)",
                                       actions.size(), rows(), num_envs(), num_agents()));
  const size_t n = static_cast<size_t>(num_agents());
  for (int e = 0; e < num_envs(); ++e) {
    Status s = envs_[e].CheckActions(actions.subspan(e * n, n));
    if (!s.ok()) return InvalidArgument(fmt::format("env {}: {}", e, s.message()));
  }
  return Status::Ok();
}

std::vector<EnvSnapshot> VectorEnv::Snapshot() const {
  std::vector<EnvSnapshot> out(num_envs());
  for (int e = 0; e < num_envs(); ++e) {
    out[e].seed_stream = seed_streams_[e].state();
    out[e].episode_seed = episode_seeds_[e];
    out[e].actions = episode_actions_[e];
  }
  return out;
}

Status VectorEnv::Restore(std::span<const EnvSnapshot> snapshots) {
  if (snapshots.size() != static_cast<size_t>(num_envs()))
    return InvalidArgument(
        fmt::format("env snapshot: {} environments, expected {}", snapshots.size(), num_envs()));
  const int n = num_agents();
  // Rebuild into scratch states first so that a bad snapshot changes nothing.
  std::vector<State> rebuilt;
  rebuilt.reserve(num_envs());
  std::vector<uint8_t> mask(kNumActions);
  for (int e = 0; e < num_envs(); ++e) {
    const EnvSnapshot& snap = snapshots[e];
    Rng probe;
    if (!probe.set_state(snap.seed_stream))
      return InvalidArgument(fmt::format("env snapshot {}: the seed stream state is all zero", e));
    if (snap.actions.size() % n != 0)
      return InvalidArgument(fmt::format(
          "env snapshot {}: {} actions is not a multiple of {} agents", e, snap.actions.size(), n));
    rebuilt.emplace_back(game_);
    State& s = rebuilt.back();
    s.Reset(snap.episode_seed);
    const size_t steps = snap.actions.size() / n;
    for (size_t t = 0; t < steps; ++t) {
      if (s.done())
        return InvalidArgument(
            fmt::format("env snapshot {}: the episode ended at step {} of {}", e, t, steps));
      for (int a = 0; a < n; ++a) {
        const int action = snap.actions[t * n + a];
        s.LegalActionMask(a, mask);
        if (action < 0 || action >= kNumActions || mask[action] == 0)
          return InvalidArgument(fmt::format(
              "env snapshot {}: action {} of agent {} at step {} is not legal", e, action, a, t));
      }
      s.ApplyActions(std::span<const int>(snap.actions).subspan(t * n, n));
    }
    if (s.done())
      return InvalidArgument(fmt::format("env snapshot {}: the episode has already ended", e));
  }
  finished_.clear();
  const size_t hw = game_->layout_size();
  for (int e = 0; e < num_envs(); ++e) {
    seed_streams_[e].set_state(snapshots[e].seed_stream);
    episode_seeds_[e] = snapshots[e].episode_seed;
    episode_actions_[e].assign(snapshots[e].actions.begin(), snapshots[e].actions.end());
    envs_[e] = std::move(rebuilt[e]);
    envs_[e].LayoutTensor(std::span<float>(layouts_).subspan(e * hw, hw));
    WriteObservations(e);
    rewards_[e] = 0.0f;
    terminals_[e] = timeouts_[e] = 0;
    resets_[e] = 1;
  }
  return Status::Ok();
}

}  // namespace locus::env
