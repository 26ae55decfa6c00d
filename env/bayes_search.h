// Scripted searchers that read the same inputs a team has, and the bound no policy can beat.
//
// BayesSearch: a plain Bayesian searcher, no learning. It keeps the exact posterior of the source
// (SourceBelief, the same as env.observe_source_belief's) from every reading of the team, with
// the physics and priors of `model` (by default the game's own config). Each step:
//   - P(no source) >= flag_threshold: every agent flags "no target" (9);
//   - else P(source in a pocket) >= flag_threshold: every agent flags "unreachable" (10);
//   - else the `walkers` agents nearest (BFS on the layout) to the free cell of the largest region
//     with the most posterior mass walk one step along a shortest legal path to it; the others
//     stay idle (8), so that an uninformative move costs nothing.
// The layout is the team's map (State::agents_map: env.assumed.map_missing / map_added make it
// differ from the world's): where a planned step is not a legal move, the searcher marks the
// cells its legal moves show blocked and plans again.
// Flags are skipped where the game masks them (env.flag_actions false). Deterministic: the
// same episode gives the same actions.
//
// OracleSearch: a team that knows the board from step 0: in `reachable` the agent nearest to the
// source walks a shortest legal path to it and the others stay idle; "unreachable" and "no
// target" are flagged at the first step. Its length and cost are the lowest any policy can
// reach on the same boards.
#pragma once

#include <optional>
#include <span>
#include <vector>

#include "common/proto/config.pb.h"
#include "env/belief.h"
#include "env/state.h"

namespace locus::env {

// What a searcher reads of one step: what the team has, not the board. Live agents
// (locus-agent --policy bayes) fill it from their controller's TeamObservation; State's
// overloads below fill it from the state.
struct TeamView {
  int height = 0, width = 0;
  int step = 0;  // decisions made this episode: the readings of a step are added once
  std::span<const Cell> cells;        // every agent's cell
  std::span<const int64_t> readings;  // every agent's latest count (CPM)
  std::span<const uint8_t> masks;     // num_agents() x kNumActions, 1 = legal
  std::span<const uint8_t> map;       // the team's map of the obstacles, h w, 1 = obstacle
  int num_agents() const { return static_cast<int>(cells.size()); }
  bool IsLegal(int agent, int action) const { return masks[agent * kNumActions + action] != 0; }
};

class BayesSearch {
 public:
  struct Options {
    // P(no source) or P(in a pocket) at which the team flags: 0.999 was the best of 0.95, 0.99
    // and 0.999 (and of 1 or 2 walkers) on the validation seed (docs/TRAINING.md, "Baselines").
    double flag_threshold = 0.999;
    int walkers = 1;  // agents that walk toward the most likely cell
    // The physics and priors the posterior assumes; unset: the game's config, with its
    // env.assumed fields in place of the world's (AssumedModel).
    std::optional<config::EnvConfig> model;
  };
  BayesSearch() : BayesSearch(Options{}) {}
  explicit BayesSearch(Options options) : options_(std::move(options)) {}

  // Starts the episode `state` has just started: its layout, and the first readings.
  void Reset(const State& state);
  // Writes one legal action per agent for the current step of `state`.
  void Act(const State& state, std::span<int> actions);
  // The same from a view of the team: an episode of `game` that starts at `view` (the
  // readings of view.step are added at the next Act), and a step of it. The view's spans are
  // read during the call only; view.map is read by Reset only.
  void Reset(const Game& game, const TeamView& view);
  void Act(const TeamView& view, std::span<int> actions);
  // The posterior after the readings of the current step (valid after Act).
  const SourceBelief& belief() const { return *belief_; }
  const Options& options() const { return options_; }

 private:
  // Adds the readings the team took at the current step, once.
  void Observe(const TeamView& view);
  // Marks on the planning map the cells around `agent` that its legal moves show blocked and
  // the map showed free; true if it marked one.
  bool LearnBlocked(const TeamView& view, int agent);
  // view_ over the state's cells, readings and masks.
  const TeamView& ViewOf(const State& state);

  Options options_;
  std::optional<SourceBelief> belief_;
  std::vector<int> visited_;  // cells agents have stood on this episode
  // The team's map (State::agents_map) and the obstacles its moves have shown since.
  std::vector<uint8_t> plan_;
  std::vector<float> pockets_;
  std::vector<int> dist_, queue_, label_, sizes_, stack_;
  int observed_step_ = -1;
  bool flag_actions_ = true;
  TeamView view_;  // ViewOf's, over the buffers below
  std::vector<Cell> cells_;
  std::vector<int64_t> readings_;
  std::vector<uint8_t> masks_;
};

class OracleSearch {
 public:
  void Reset(const State& state);
  void Act(const State& state, std::span<int> actions);

 private:
  std::vector<int> dist_, queue_;  // BFS steps to the source (reachable)
};

}  // namespace locus::env
