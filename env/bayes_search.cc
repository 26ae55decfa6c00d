#include "env/bayes_search.h"

#include <algorithm>
#include <numeric>

#include "common/check.h"
#include "env/grid.h"

namespace locus::env {
namespace {

// The first legal move of `agent` that brings it one BFS step closer to where `dist` leads
// (idle if none does).
int StepAlong(const State& state, int agent, const std::vector<int>& dist) {
  const Cell c = state.agent_cell(agent);
  const int w = state.game().width();
  const int here = dist[c.y * w + c.x];
  for (int m = 0; m < kNumMoves; ++m) {
    if (!state.IsLegal(agent, m)) continue;
    const int next = dist[(c.y + kMoveDy[m]) * w + c.x + kMoveDx[m]];
    if (next != kUnreachable && next == here - 1) return m;
  }
  return kActionIdle;
}

// The `k` agents nearest to where `dist` leads (ties by agent index), those that can get there.
std::vector<int> Nearest(const State& state, const std::vector<int>& dist, int k) {
  const int w = state.game().width();
  std::vector<int> order;
  for (int a = 0; a < state.num_agents(); ++a) {
    const Cell c = state.agent_cell(a);
    if (dist[c.y * w + c.x] > 0) order.push_back(a);
  }
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    const Cell ca = state.agent_cell(a), cb = state.agent_cell(b);
    return dist[ca.y * w + ca.x] < dist[cb.y * w + cb.x];
  });
  if (static_cast<int>(order.size()) > k) order.resize(k);
  return order;
}

}  // namespace

void BayesSearch::Reset(const State& state) {
  const Game& game = state.game();
  // The agents' model: the options', else the game's (env.assumed over the world).
  const config::EnvConfig model = AssumedModel(options_.model ? *options_.model : game.config());
  std::vector<double> strengths(model.strength_values().begin(), model.strength_values().end());
  if (strengths.empty() || !options_.model) strengths = game.strengths();
  belief_.emplace(model, BeliefStrengths(model, strengths));
  // The team's map (env.assumed.map_* errors included): its posterior and its paths read it.
  const Board& board = state.board();
  plan_.assign(state.agents_map().begin(), state.agents_map().end());
  const GridView grid(board.height, board.width, plan_);
  pockets_.assign(plan_.size(), 0.0f);
  PocketMap(grid, pockets_, label_, sizes_, stack_);
  belief_->Reset(plan_, pockets_);
  visited_.assign(plan_.size(), 0);
  observed_step_ = -1;
}

bool BayesSearch::LearnBlocked(const State& state, int agent) {
  const Cell c = state.agent_cell(agent);
  const int h = state.game().height(), w = state.game().width();
  const auto free_on_plan = [&](int x, int y) {
    return x >= 0 && y >= 0 && x < w && y < h && !plan_[y * w + x];
  };
  bool learned = false;
  // Orthogonal moves first: an illegal one onto a cell the map shows free means an obstacle.
  for (int pass = 0; pass < 2; ++pass) {
    for (int m = 0; m < kNumMoves; ++m) {
      const bool diagonal = kMoveDx[m] != 0 && kMoveDy[m] != 0;
      if (diagonal != (pass == 1) || state.IsLegal(agent, m)) continue;
      const int x = c.x + kMoveDx[m], y = c.y + kMoveDy[m];
      if (!free_on_plan(x, y)) continue;
      // A diagonal is also refused when both orthogonal cells beside it are blocked.
      if (diagonal && !free_on_plan(x, c.y) && !free_on_plan(c.x, y)) continue;
      plan_[y * w + x] = 1;
      learned = true;
    }
  }
  return learned;
}

void BayesSearch::Observe(const State& state) {
  if (state.step() == observed_step_) return;
  const int w = state.game().width();
  for (int a = 0; a < state.num_agents(); ++a) {
    const Cell c = state.agent_cell(a);
    visited_[c.y * w + c.x] = 1;
    belief_->AddReading(c, state.last_reading(a));
  }
  belief_->Update(visited_);
  observed_step_ = state.step();
}

void BayesSearch::Act(const State& state, std::span<int> actions) {
  LOCUS_CHECK(belief_.has_value() && actions.size() == static_cast<size_t>(state.num_agents()));
  Observe(state);
  const SourceBelief& b = *belief_;
  const Board& board = state.board();
  // A path the map shows but the legal moves refuse: what the moves say is learned, the
  // posterior's regions follow it (a region it closes is a pocket), and the step is decided
  // again (each pass learns a cell, so this ends).
  for (;;) {
    if (state.game().config().flag_actions() && b.any()) {
      if (b.p_absent() >= options_.flag_threshold) {
        std::fill(actions.begin(), actions.end(), kActionFlagNoTarget);
        return;
      }
      if (b.p_unreachable() >= options_.flag_threshold) {
        std::fill(actions.begin(), actions.end(), kActionFlagUnreachable);
        return;
      }
    }
    std::fill(actions.begin(), actions.end(), kActionIdle);
    const Cell target = b.MostLikelyReachable(plan_);
    if (target.x < 0) return;
    BfsDistances(GridView(board.height, board.width, plan_), target, dist_, queue_);
    bool learned = false;
    for (int a : Nearest(state, dist_, options_.walkers)) {
      actions[a] = StepAlong(state, a, dist_);
      if (actions[a] == kActionIdle && LearnBlocked(state, a)) learned = true;
    }
    if (!learned) return;
    PocketMap(GridView(board.height, board.width, plan_), pockets_, label_, sizes_, stack_);
    belief_->Relabel(plan_, pockets_);
    belief_->Update(visited_);
  }
}

void OracleSearch::Reset(const State& state) {
  const Board& board = state.board();
  if (board.scenario == Scenario::kReachable)
    BfsDistances(GridView(board.height, board.width, board.obstacle), board.source, dist_, queue_);
}

void OracleSearch::Act(const State& state, std::span<int> actions) {
  const Board& board = state.board();
  const bool flags = state.game().config().flag_actions();
  if (board.scenario != Scenario::kReachable) {
    const int flag =
        board.scenario == Scenario::kAbsent ? kActionFlagNoTarget : kActionFlagUnreachable;
    std::fill(actions.begin(), actions.end(), flags ? flag : kActionIdle);
    return;
  }
  std::fill(actions.begin(), actions.end(), kActionIdle);
  for (int a : Nearest(state, dist_, 1)) actions[a] = StepAlong(state, a, dist_);
}

}  // namespace locus::env
