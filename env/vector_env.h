// VectorEnv: a batch of E environments stepped together, the unit an actor runs.
//
// Results are written in place into batch buffers owned by the VectorEnv (EnvPool style), laid
// out env-major then agent: row r = e * N + a. An environment whose episode ends is reset at once
// with the next seed of its own stream, DeriveSeed(seed, {stream_id, e}); the buffers then hold
// the new episode's first observation, and the final critic observation and layout of the episode
// that ended are kept in final_critic_obs() / final_layouts() so a time-out can be bootstrapped.
// Step allocates nothing.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "common/rng.h"
#include "common/status.h"
#include "env/game.h"
#include "env/state.h"

namespace locus::env {

// One environment mid-episode, enough to rebuild it exactly: the stream its episode seeds come
// from, the current episode's seed, and the actions taken so far (step-major, N per step). States
// are deterministic in (episode seed, actions), so replaying the actions restores the episode.
struct EnvSnapshot {
  std::array<uint64_t, 4> seed_stream{};
  uint64_t episode_seed = 0;
  std::vector<int> actions;
};

class VectorEnv {
 public:
  // `stream_id` separates the streams of different actors sharing one run seed.
  // `first_env`: env e here draws the episodes of env first_env + e of (seed, stream_id), so that
  // learner ranks that split num_envs envs between them play the envs of one process.
  VectorEnv(std::shared_ptr<const Game> game, int num_envs, uint64_t seed, uint64_t stream_id,
            int first_env = 0);
  VectorEnv(const VectorEnv&) = delete;
  VectorEnv& operator=(const VectorEnv&) = delete;

  int num_envs() const { return static_cast<int>(envs_.size()); }
  int num_agents() const { return game_->num_agents(); }
  int rows() const { return num_envs() * num_agents(); }
  const Game& game() const { return *game_; }
  const std::shared_ptr<const Game>& shared_game() const { return game_; }
  const State& env(int e) const { return envs_[e]; }

  // Resets every environment and writes the first observations.
  void Reset();
  // Plays the next episodes on `game` (a training curriculum's stage), which must have this
  // game's shapes: grid, agents, window, channels and max_steps (checked). Episodes under way
  // are dropped: call Reset (a fresh episode in every env, from the same seed streams) or
  // Restore (episodes played on `game`) next.
  void SetGame(std::shared_ptr<const Game> game);
  // Runs body(begin, end) over ranges that cover [0, count) once, possibly on other threads
  // concurrently, and returns when all have run.
  using ParallelFor = std::function<void(int count, const std::function<void(int, int)>& body)>;
  // Applies actions[e * N + a] (legal under mask()) to every environment, then writes rewards,
  // flags and observations; finished episodes are reported in finished() and reset. With
  // `parallel_for` the envs are stepped over its ranges: each env touches only its own state and
  // rows, so the outcome is the same bits however they are split.
  void Step(std::span<const int> actions, const ParallelFor& parallel_for = nullptr);
  // Step's preconditions as a Status, for actions that come from outside (the Python module):
  // InvalidArgument naming the count, or the env, agent and action that is not legal under
  // mask() ("env 3: agent 1: action 4 is not legal here (legal: 0 1 2 8 9 10)").
  Status CheckActions(std::span<const int> actions) const;
  // The seed of the episode env e plays now (State::Reset replays it).
  uint64_t episode_seed(int e) const { return episode_seeds_[e]; }

  std::span<const float> actor_obs() const { return actor_obs_; }    // rows x 9 n n
  std::span<const float> critic_obs() const { return critic_obs_; }  // rows x 11 n n
  std::span<const uint8_t> masks() const { return masks_; }          // rows x 11
  std::span<const float> layouts() const { return layouts_; }        // E x h w
  // Per env, for the last Step: team reward, terminal, timed out, and whether the env was reset
  // (its layout changed, so a layout embedding must be recomputed).
  std::span<const float> rewards() const { return rewards_; }
  std::span<const uint8_t> terminals() const { return terminals_; }
  std::span<const uint8_t> timeouts() const { return timeouts_; }
  std::span<const uint8_t> resets() const { return resets_; }
  // For envs that finished in the last Step: the critic observation and layout of their final
  // state (rows x 11 n n and E x h w; other rows are stale).
  std::span<const float> final_critic_obs() const { return final_critic_obs_; }
  std::span<const float> final_layouts() const { return final_layouts_; }
  // Episodes that finished in the last Step, one per env with resets() set, in env order
  // (capacity reserved: no allocation).
  std::span<const EpisodeStats> finished() const { return finished_; }

  // The state of every environment, for checkpoints (valid after Reset).
  std::vector<EnvSnapshot> Snapshot() const;
  // Rebuilds every environment from `snapshots` (one per env) and writes their observations, as
  // if they had been stepped there; resets() is all 1 (layouts are new to the caller). A snapshot
  // that does not fit (wrong count, zero seed stream, an illegal action, an episode that would
  // already have ended) is rejected with a message naming the env and step, and nothing changes.
  Status Restore(std::span<const EnvSnapshot> snapshots);

 private:
  void ResetEnv(int e);
  void WriteObservations(int e);

  std::shared_ptr<const Game> game_;
  std::vector<State> envs_;
  std::vector<Rng> seed_streams_;
  std::vector<uint64_t> episode_seeds_;
  std::vector<std::vector<int>> episode_actions_;  // capacity max_steps * N: no allocation
  std::vector<float> actor_obs_, critic_obs_, layouts_, final_critic_obs_, final_layouts_;
  std::vector<uint8_t> masks_, terminals_, timeouts_, resets_;
  std::vector<float> rewards_;
  std::vector<EpisodeStats> finished_;
  std::vector<EpisodeStats> finished_by_env_;  // Step's per-env slots, gathered into finished_
};

}  // namespace locus::env
