// State: one running episode of the radiation localization environment (SPEC section 1).
//
// Simultaneous moves: every step all N agents act at once (ApplyActions), then every agent takes
// a Poisson reading at its cell, the team reward is computed, and the shared maps are updated.
// Observations are written into caller-owned buffers; after Reset no call allocates.
//
// Episode outcome rules (documented in docs/ENVIRONMENT.md):
//   - a strict majority (2 * votes > N) raising "no target" (9) or "unreachable" (10) ends the
//     episode: success if the flag matches the scenario, else failure with reward -Q;
//   - in `reachable`, an agent standing on the source cell after the moves ends it in success
//     (a wrong majority flag in the same step takes precedence: failure);
//   - otherwise reward = -v + 1 if min(D_t) < min(D_{t-1}) else -v - 1 (v = agents that moved;
//     D = BFS path lengths in `reachable`, Euclidean distances in `unreachable`; in `absent`
//     the proximity term is always -1);
//   - after max_steps steps the episode times out: done but not terminal (bootstrap in GAE).
#pragma once

#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "common/rng.h"
#include "common/status.h"
#include "env/belief.h"
#include "env/game.h"
#include "env/types.h"

namespace locus::env {

class State {
 public:
  explicit State(std::shared_ptr<const Game> game);
  // Copyable (Clone): the copy continues with the same random stream, so both evolve alike.
  State(const State&) = default;
  State& operator=(const State&) = default;

  // Starts a new episode on a board drawn from the game's generator with Rng(episode_seed);
  // readings continue that stream. The same seed gives the same episode, bit for bit.
  void Reset(uint64_t episode_seed);
  // Starts an episode on `board` (tests, replays); readings use Rng(reading_seed). Returns
  // InvalidArgument, leaving the state unchanged, if the board does not fit the game.
  Status ResetFromBoard(const Board& board, uint64_t reading_seed);

  // Writes the 11 action-mask bytes of `agent` (1 = legal) into out[0..10].
  void LegalActionMask(int agent, std::span<uint8_t> out) const;
  bool IsLegal(int agent, int action) const;

  // Applies one joint action. Preconditions (checked, abort on violation): !done(),
  // actions.size() == N, every action legal for its agent.
  void ApplyActions(std::span<const int> actions);
  // The preconditions of ApplyActions as a Status, for callers whose actions come from outside
  // (the Python module): InvalidArgument naming the agent, its action and the legal ones
  // ("agent 2: action 4 is not legal here (legal: 0 1 2 8 9 10)"), or that the episode is over.
  Status CheckActions(std::span<const int> actions) const;

  // The actor's reduced channels of `agent`, n x n each: the 9 of Channel order, then those
  // the env.observe_* options add (pockets, team flags, time, team reading, source belief):
  // out.size() == Game::ActorChannels(config) n n.
  void ObservationTensor(int agent, std::span<float> out) const;
  // The actor's channels followed by source_local, source_global (and, with
  // env.critic_state_channels, the critic's state channels): out.size() ==
  // Game::CriticChannels(config) n n.
  void CriticObservationTensor(int agent, std::span<float> out) const;
  // The full h x w layout map (1 = obstacle), the input of the layout autoencoder.
  void LayoutTensor(std::span<float> out) const;
  // The five full h x w maps of `agent` (location, team, visits, readings, layout), 5 h w
  // floats; for inspection and tests (the policy sees the reduced channels).
  void FullMaps(int agent, std::span<float> out) const;

  const Game& game() const { return *game_; }
  const Board& board() const { return board_; }
  // The agents' map of the obstacles this episode (h w, 1 = obstacle): the board's, or with
  // env.assumed.map_missing / map_added the board's with those errors (DrawAgentsMap).
  std::span<const uint8_t> agents_map() const { return agents_map_; }
  Scenario scenario() const { return board_.scenario; }
  int num_agents() const { return game_->num_agents(); }
  Cell agent_cell(int agent) const { return agents_[agent]; }
  // CPM count of `agent`'s latest reading.
  int64_t last_reading(int agent) const { return last_reading_[agent]; }
  // Mean reading (lambda, CPM) at `cell`.
  double MeanReading(Cell cell) const;
  int visits(Cell cell) const { return visits_[Index(cell)]; }

  int step() const { return step_; }
  // min(D) over the team, as the reward uses it (0 in absent).
  double min_distance() const { return min_dist_; }
  double reward() const { return reward_; }  // team reward of the last step
  bool terminal() const { return terminal_; }
  bool timeout() const { return timeout_; }
  bool done() const { return terminal_ || timeout_; }
  bool success() const { return success_; }
  // The last step's strict majority raised the wrong flag; flagged() is the scenario it claimed.
  bool wrong_flag() const { return wrong_flag_; }
  Scenario flagged() const { return flagged_; }
  EpisodeStats stats() const;

  // The board with agents: '#' obstacle, '.' free, 'S' source, '0'..'9' agents ('*' for an agent
  // on the source, '+' for several agents, 'a'.. for agents 10..35).
  std::string ToAscii() const;

 private:
  int Index(Cell c) const { return c.y * game_->width() + c.x; }
  void StartEpisode();
  double MinDistance() const;
  // `moved[a]` false: agent a stayed; with env.count_idle_visits off its cell gets no visit.
  // nullptr: every agent counts (the start of an episode).
  void TakeReadings(const uint8_t* moved = nullptr);
  void UpdateGlobalMaps();
  // out (n x n) = resample of map (h x w), scaled by `scale`.
  void Downsample(std::span<const float> map, float scale, float* out);
  void WriteActorChannels(int agent, float* out) const;
  // The n x n window of the h x w `map` around `c` into out[0 .. n n), 0 off the grid.
  void WriteWindow(Cell c, std::span<const float> map, float* out) const;
  // pockets_local, pockets_global of an agent at `c` into out[0 .. 2 n n).
  void WritePocketChannels(Cell c, float* out) const;
  // env.observe_source_belief: the belief channels from source_belief_'s posterior
  // (belief_, belief_global_, belief_absent_, belief_unreachable_).
  void UpdateBelief();
  // belief_local, belief_global of an agent at `c` and the two constant planes into out.
  void WriteBeliefChannels(Cell c, float* out) const;

  std::shared_ptr<const Game> game_;
  Board board_;
  Rng rng_;
  uint64_t seed_ = 0;
  std::vector<Cell> agents_;
  std::vector<int> agent_count_;  // agents per cell
  std::vector<int> visits_;       // team visits per cell
  std::vector<float> visits_f_;   // visits_ as floats, for resampling
  int max_visits_ = 0;
  std::vector<float> readings_;  // normalised latest reading per cell, 0 if never visited
  std::vector<int64_t> last_reading_;
  std::vector<uint8_t> agents_map_;  // the agents' map of the obstacles (agents_map())
  std::vector<float> layout_;        // agents_map_ as floats
  std::vector<int> source_dist_;     // BFS steps from the source (reachable scenario)
  std::vector<int> bfs_queue_;
  Game::Scratch generator_scratch_;
  mutable std::vector<double> lambda_cache_;  // mean reading per cell; < 0: not computed yet
  std::vector<float> agents_global_;          // resample of the agent-count map
  std::vector<float> visits_global_;          // resample of visits / max
  std::vector<float> readings_global_;
  std::vector<float> source_global_;
  // env.observe_pockets only: the layout's pocket map (h w) and its resampled n x n map.
  std::vector<float> pockets_, pockets_global_;
  // env.observe_source_belief only: the posterior of the source from the episode's readings
  // (env/belief.h), and the channels made from it: per cell scaled to a peak of 1, resampled,
  // P(no source), P(in a pocket).
  std::optional<SourceBelief> source_belief_;
  std::vector<float> belief_, belief_global_;
  float belief_absent_ = 0.0f, belief_unreachable_ = 0.0f;
  std::vector<float> scratch_;  // n x w, resampling intermediate
  double inv_log_ref_ = 0.0;
  double log_background_ = 0.0;   // log(1+B) with env.readings_above_background, else 0
  std::vector<uint8_t> moved_;    // per agent, this step
  std::vector<int> last_action_;  // per agent, the last step's action (-1 before the first)
  int votes_absent_ = 0, votes_unreachable_ = 0;  // the last step's flags 9 and 10

  int step_ = 0;
  int64_t cost_ = 0;
  double return_ = 0.0;
  double reward_ = 0.0;
  double min_dist_ = 0.0;
  bool terminal_ = false;
  bool timeout_ = false;
  bool success_ = false;
  bool wrong_flag_ = false;
  Scenario flagged_ = Scenario::kAbsent;
};

}  // namespace locus::env
