// UniformSweep: the paper's "Uniform" baseline, a fixed lawnmower sweep that never flags.
//
// The grid's columns are split into N strips, one per agent (agent i takes columns
// [i w / N, (i + 1) w / N)). Each agent visits the free cells of its strip in boustrophedon order
// (row 0 left to right, row 1 right to left, ...), walking to the next waypoint along a shortest
// legal path on the known layout. Waypoints the team has already visited, or that the agent cannot
// reach, are skipped; with no waypoint left the agent stays idle. It reads no sensor values, so it
// can succeed only in `reachable` episodes, by stepping on the source.
#pragma once

#include <span>
#include <vector>

#include "env/state.h"

namespace locus::env {

class UniformSweep {
 public:
  UniformSweep() = default;
  // Plans the sweep for the episode `state` has just started.
  void Reset(const State& state);
  // Writes one action per agent for the current step of `state` (never 9 or 10).
  void Act(const State& state, std::span<int> actions);

 private:
  struct Agent {
    std::vector<int> waypoints;  // cell indices in sweep order
    size_t next = 0;
    int target = -1;        // waypoint whose distance field is in `dist`
    std::vector<int> dist;  // BFS steps to `target`
  };
  std::vector<Agent> agents_;
  std::vector<int> queue_;
};

}  // namespace locus::env
