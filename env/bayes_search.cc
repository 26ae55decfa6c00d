#include "env/bayes_search.h"

#include <algorithm>
#include <numeric>

#include "common/check.h"
#include "env/grid.h"

namespace locus::env {
namespace {

// The first legal move of `agent` that brings it one BFS step closer to where `dist` leads
// (idle if none does).
template <typename Team>
int StepAlong(const Team& team, int agent, int w, const std::vector<int>& dist) {
  const Cell c = team.agent_cell(agent);
  const int here = dist[c.y * w + c.x];
  for (int m = 0; m < kNumMoves; ++m) {
    if (!team.IsLegal(agent, m)) continue;
    const int next = dist[(c.y + kMoveDy[m]) * w + c.x + kMoveDx[m]];
    if (next != kUnreachable && next == here - 1) return m;
  }
  return kActionIdle;
}

// The `k` agents nearest to where `dist` leads (ties by agent index), those that can get there.
template <typename Team>
std::vector<int> Nearest(const Team& team, int w, const std::vector<int>& dist, int k) {
  std::vector<int> order;
  for (int a = 0; a < team.num_agents(); ++a) {
    const Cell c = team.agent_cell(a);
    if (dist[c.y * w + c.x] > 0) order.push_back(a);
  }
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    const Cell ca = team.agent_cell(a), cb = team.agent_cell(b);
    return dist[ca.y * w + ca.x] < dist[cb.y * w + cb.x];
  });
  if (static_cast<int>(order.size()) > k) order.resize(k);
  return order;
}

// TeamView with State's accessors, for the helpers above.
struct Team {
  const TeamView& view;
  int num_agents() const { return view.num_agents(); }
  Cell agent_cell(int agent) const { return view.cells[agent]; }
  bool IsLegal(int agent, int action) const { return view.IsLegal(agent, action); }
};

}  // namespace

const TeamView& BayesSearch::ViewOf(const State& state) {
  const int n = state.num_agents();
  cells_.resize(n);
  readings_.resize(n);
  masks_.resize(static_cast<size_t>(n) * kNumActions);
  for (int a = 0; a < n; ++a) {
    cells_[a] = state.agent_cell(a);
    readings_[a] = state.last_reading(a);
    state.LegalActionMask(a, std::span<uint8_t>(masks_).subspan(a * kNumActions, kNumActions));
  }
  view_ = TeamView{.height = state.game().height(),
                   .width = state.game().width(),
                   .step = state.step(),
                   .cells = cells_,
                   .readings = readings_,
                   .masks = masks_,
                   .map = state.agents_map()};
  return view_;
}

void BayesSearch::Reset(const State& state) { Reset(state.game(), ViewOf(state)); }

void BayesSearch::Act(const State& state, std::span<int> actions) { Act(ViewOf(state), actions); }

void BayesSearch::Reset(const Game& game, const TeamView& view) {
  LOCUS_CHECK(view.map.size() == static_cast<size_t>(game.height()) * game.width());
  flag_actions_ = game.config().flag_actions();
  // The agents' model: the options', else the game's (env.assumed over the world).
  const config::EnvConfig model = AssumedModel(options_.model ? *options_.model : game.config());
  std::vector<double> strengths(model.strength_values().begin(), model.strength_values().end());
  if (strengths.empty() || !options_.model) strengths = game.strengths();
  belief_.emplace(model, BeliefStrengths(model, strengths));
  // The team's map (env.assumed.map_* errors included): its posterior and its paths read it.
  plan_.assign(view.map.begin(), view.map.end());
  const GridView grid(view.height, view.width, plan_);
  pockets_.assign(plan_.size(), 0.0f);
  PocketMap(grid, pockets_, label_, sizes_, stack_);
  belief_->Reset(plan_, pockets_);
  visited_.assign(plan_.size(), 0);
  observed_step_ = -1;
}

bool BayesSearch::LearnBlocked(const TeamView& view, int agent) {
  const Cell c = view.cells[agent];
  const int h = view.height, w = view.width;
  const auto free_on_plan = [&](int x, int y) {
    return x >= 0 && y >= 0 && x < w && y < h && !plan_[y * w + x];
  };
  bool learned = false;
  // Orthogonal moves first: an illegal one onto a cell the map shows free means an obstacle.
  for (int pass = 0; pass < 2; ++pass) {
    for (int m = 0; m < kNumMoves; ++m) {
      const bool diagonal = kMoveDx[m] != 0 && kMoveDy[m] != 0;
      if (diagonal != (pass == 1) || view.IsLegal(agent, m)) continue;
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

void BayesSearch::Observe(const TeamView& view) {
  if (view.step == observed_step_) return;
  for (int a = 0; a < view.num_agents(); ++a) {
    const Cell c = view.cells[a];
    visited_[c.y * view.width + c.x] = 1;
    belief_->AddReading(c, view.readings[a]);
  }
  belief_->Update(visited_);
  observed_step_ = view.step;
}

void BayesSearch::Act(const TeamView& view, std::span<int> actions) {
  LOCUS_CHECK(belief_.has_value() && actions.size() == static_cast<size_t>(view.num_agents()));
  Observe(view);
  const SourceBelief& b = *belief_;
  const Team team{view};
  // A path the map shows but the legal moves refuse: what the moves say is learned, the
  // posterior's regions follow it (a region it closes is a pocket), and the step is decided
  // again (each pass learns a cell, so this ends).
  for (;;) {
    if (flag_actions_ && b.any()) {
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
    BfsDistances(GridView(view.height, view.width, plan_), target, dist_, queue_);
    bool learned = false;
    for (int a : Nearest(team, view.width, dist_, options_.walkers)) {
      actions[a] = StepAlong(team, a, view.width, dist_);
      if (actions[a] == kActionIdle && LearnBlocked(view, a)) learned = true;
    }
    if (!learned) return;
    PocketMap(GridView(view.height, view.width, plan_), pockets_, label_, sizes_, stack_);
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
  const int w = state.game().width();
  for (int a : Nearest(state, w, dist_, 1)) actions[a] = StepAlong(state, a, w, dist_);
}

}  // namespace locus::env
