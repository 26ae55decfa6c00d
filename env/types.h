// Plain types shared by the environment's public headers: cells, actions, scenarios, boards.
#pragma once

#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

namespace locus::env {

// A grid cell. x is the column (0..width-1), y the row (0..height-1); maps are stored row-major
// at index y * width + x. ASCII drawings print row 0 first.
struct Cell {
  int x = 0;
  int y = 0;
  friend bool operator==(const Cell&, const Cell&) = default;
};

// Actions 0..7 move one cell in direction theta = 2*pi*d/8: d=0 is +x, d=2 is +y, d=4 is -x,
// d=6 is -y, odd d are the diagonals between them.
inline constexpr int kNumMoves = 8;
inline constexpr int kActionIdle = 8;
inline constexpr int kActionFlagNoTarget = 9;
inline constexpr int kActionFlagUnreachable = 10;
inline constexpr int kNumActions = 11;
inline constexpr std::array<int, kNumMoves> kMoveDx = {1, 1, 0, -1, -1, -1, 0, 1};
inline constexpr std::array<int, kNumMoves> kMoveDy = {0, 1, 1, 1, 0, -1, -1, -1};

// The nine reduced n x n observation channels of an actor, in this order, then the two
// privileged channels that only the centralized critic sees.
enum Channel : int {
  kLocLocal = 0,
  kLocGlobal,
  kTeamLocal,
  kTeamGlobal,
  kVisitsLocal,
  kVisitsGlobal,
  kReadingsLocal,
  kReadingsGlobal,
  kLayoutLocal,
  kSourceLocal,   // critic only
  kSourceGlobal,  // critic only
};
inline constexpr int kActorChannels = 9;
inline constexpr int kCriticChannels = 11;
// With env.observe_pockets the actor has two more channels, after the nine above, and the
// critic's source channels follow them (Game::actor_channels(), Game::critic_channels()).
inline constexpr int kPocketsLocal = 9;
inline constexpr int kPocketsGlobal = 10;
inline constexpr int kPocketChannels = 2;
// With env.critic_state_channels the critic has four constant planes after its source channels,
// in this order: the team's distance to the source, min(D) / (h + w) (BFS cells in reachable,
// Euclidean cells in unreachable, 0 in absent: what the reward's proximity term follows); the
// time, step / max_steps; and the scenario, 1 in the plane of reachable or of unreachable (both 0
// in absent).
inline constexpr int kCriticStateChannels = 4;
// With env.observe_team_flags the actor has two constant planes after the nine (and the pocket
// channels): the share of teammates whose last action was flag 9, then flag 10. With
// env.observe_time one more after those: step / max_steps. The critic's channels follow.
inline constexpr int kTeamFlagChannels = 2;
inline constexpr int kTimeChannels = 1;
inline constexpr int kTeamReadingChannels = 1;
// With env.observe_source_belief four more after those: belief_local, belief_global,
// belief_absent, belief_unreachable (State::UpdateBelief).
inline constexpr int kBeliefChannels = 4;

enum class Scenario : uint8_t { kReachable = 0, kUnreachable = 1, kAbsent = 2 };
inline constexpr int kNumScenarios = 3;
std::string_view ScenarioName(Scenario scenario);  // "reachable", "unreachable", "absent"
// Parses a scenario name; returns false (and leaves *out unchanged) for an unknown name.
bool ParseScenario(std::string_view name, Scenario* out);

// Everything that fixes an episode's start: the layout, the scenario, the source, the agents.
struct Board {
  int height = 0;
  int width = 0;
  std::vector<uint8_t> obstacle;  // height * width, 1 = obstacle
  Scenario scenario = Scenario::kAbsent;
  Cell source;               // meaningful unless scenario == kAbsent
  double strength = 0.0;     // S; 0 when absent
  std::vector<Cell> agents;  // start cells, one per agent

  bool is_obstacle(int x, int y) const { return obstacle[y * width + x] != 0; }
  bool has_source() const { return scenario != Scenario::kAbsent; }
};

// The metrics of one finished (terminal or timed-out) episode.
struct EpisodeStats {
  Scenario scenario = Scenario::kAbsent;
  double strength = 0.0;
  int length = 0;               // steps taken
  int64_t cost = 0;             // total moves by all agents
  double episode_return = 0.0;  // sum of team rewards
  bool success = false;
  bool timed_out = false;
  // A strict majority raised the wrong flag; `flagged` is the scenario it claimed (kAbsent for
  // "no target", kUnreachable for "target unreachable").
  bool wrong_flag = false;
  Scenario flagged = Scenario::kAbsent;
  uint64_t seed = 0;  // the episode seed: State::Reset(seed) replays it
};

}  // namespace locus::env
