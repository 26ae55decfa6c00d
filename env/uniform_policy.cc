#include "env/uniform_policy.h"

#include "common/check.h"
#include "env/grid.h"

namespace locus::env {

void UniformSweep::Reset(const State& state) {
  const Game& game = state.game();
  const int h = game.height(), w = game.width(), n = game.num_agents();
  const Board& board = state.board();
  agents_.assign(n, Agent{});
  for (int i = 0; i < n; ++i) {
    const int x0 = i * w / n, x1 = (i + 1) * w / n;
    Agent& agent = agents_[i];
    for (int y = 0; y < h; ++y) {
      for (int k = 0; k < x1 - x0; ++k) {
        const int x = (y % 2 == 0) ? x0 + k : x1 - 1 - k;
        if (!board.is_obstacle(x, y)) agent.waypoints.push_back(y * w + x);
      }
    }
  }
}

void UniformSweep::Act(const State& state, std::span<int> actions) {
  const Game& game = state.game();
  const int w = game.width();
  LOCUS_CHECK(actions.size() == agents_.size());
  const GridView grid(game.height(), w, state.board().obstacle);
  for (size_t i = 0; i < agents_.size(); ++i) {
    Agent& agent = agents_[i];
    const Cell here = state.agent_cell(static_cast<int>(i));
    const int here_index = here.y * w + here.x;
    actions[i] = kActionIdle;
    while (agent.next < agent.waypoints.size()) {
      const int target = agent.waypoints[agent.next];
      if (target == here_index || state.visits({target % w, target / w}) > 0) {
        ++agent.next;
        continue;
      }
      if (agent.target != target) {
        BfsDistances(grid, {target % w, target / w}, agent.dist, queue_);
        agent.target = target;
      }
      if (agent.dist[here_index] == kUnreachable) {
        ++agent.next;
        continue;
      }
      for (int m = 0; m < kNumMoves; ++m) {
        if (!grid.CanMove(here.x, here.y, m)) continue;
        const int next = (here.y + kMoveDy[m]) * w + here.x + kMoveDx[m];
        if (agent.dist[next] == agent.dist[here_index] - 1) {
          actions[i] = m;
          break;
        }
      }
      LOCUS_CHECK(actions[i] != kActionIdle);  // a reachable target always has a next step
      break;
    }
  }
}

}  // namespace locus::env
