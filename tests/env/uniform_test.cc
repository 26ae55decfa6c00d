// UniformSweep, the paper's "Uniform" baseline: legal, never flags, sweeps the agents' strips,
// finds reachable sources and cannot succeed otherwise.
#include <set>
#include <string_view>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "common/proto/config.pb.h"
#include "common/rng.h"
#include "env/ascii.h"
#include "env/game.h"
#include "env/grid.h"
#include "env/state.h"
#include "env/types.h"
#include "env/uniform_policy.h"

namespace locus::env {
namespace {

config::EnvConfig UniformConfig(int height, int width, int num_agents, int max_steps) {
  config::EnvConfig cfg;
  cfg.set_height(height);
  cfg.set_width(width);
  cfg.set_num_agents(num_agents);
  cfg.set_window(3);
  cfg.set_max_steps(max_steps);
  return cfg;
}

State StartDrawn(std::string_view drawing, Scenario scenario, int max_steps) {
  auto board = BoardFromAscii(drawing, scenario, 1e9);
  EXPECT_TRUE(board.ok()) << board.status().ToString();
  auto game = Game::Create(UniformConfig(board->height, board->width,
                                         static_cast<int>(board->agents.size()), max_steps))
                  .value();
  State s(game);
  const Status status = s.ResetFromBoard(board.value(), 1);
  EXPECT_TRUE(status.ok()) << status.ToString();
  return s;
}

// Plays `policy` until the episode ends, checking every action; returns the actions per step.
std::vector<std::vector<int>> Play(State& s, UniformSweep& policy) {
  std::vector<std::vector<int>> history;
  std::vector<int> actions(s.num_agents());
  policy.Reset(s);
  while (!s.done()) {
    policy.Act(s, actions);
    for (int a = 0; a < s.num_agents(); ++a) {
      EXPECT_GE(actions[a], 0);
      EXPECT_LE(actions[a], kActionIdle) << "uniform raised a flag";
      EXPECT_TRUE(s.IsLegal(a, actions[a])) << "agent " << a << " action " << actions[a];
    }
    if (::testing::Test::HasFailure()) return history;
    s.ApplyActions(actions);
    history.push_back(actions);
  }
  return history;
}

int UnvisitedFreeCells(const State& s) {
  int unvisited = 0;
  for (int y = 0; y < s.board().height; ++y)
    for (int x = 0; x < s.board().width; ++x)
      if (!s.board().is_obstacle(x, y) && s.visits({x, y}) == 0) ++unvisited;
  return unvisited;
}

constexpr std::string_view kEmptyAbsent = R"(
  ..........
  ..........
  ..........
  ..0.......
  ..........
  ..........
  ..........
  ..........
  .......1..
  ..........
)";

TEST(UniformSweepTest, CoversEveryFreeCellOfAnEmptyBoard) {
  State s = StartDrawn(kEmptyAbsent, Scenario::kAbsent, /*max_steps=*/150);
  UniformSweep policy;
  const auto history = Play(s, policy);
  ASSERT_FALSE(HasFailure());
  EXPECT_TRUE(s.timeout());
  EXPECT_FALSE(s.success());
  EXPECT_EQ(UnvisitedFreeCells(s), 0);
  // With nothing left to visit, the team idles.
  ASSERT_FALSE(history.empty());
  EXPECT_EQ(history.back(), (std::vector<int>{kActionIdle, kActionIdle}));
}

TEST(UniformSweepTest, EachAgentSweepsItsOwnStripInBoustrophedonOrder) {
  // Agents start at the first waypoint of their strips: columns [0, 5) and [5, 10).
  State s = StartDrawn(R"(
    0....1....
    ..........
    ..........
    ..........
    ..........
    ..........
    ..........
    ..........
    ..........
    ..........
  )",
                       Scenario::kAbsent, /*max_steps=*/60);
  UniformSweep policy;
  policy.Reset(s);
  std::vector<std::set<std::pair<int, int>>> visited(2);
  for (int a = 0; a < 2; ++a) visited[a].insert({s.agent_cell(a).x, s.agent_cell(a).y});
  std::vector<int> actions(2);
  for (int t = 0; t < 49; ++t) {
    policy.Act(s, actions);
    s.ApplyActions(actions);
    for (int a = 0; a < 2; ++a) visited[a].insert({s.agent_cell(a).x, s.agent_cell(a).y});
    if (t == 3) {
      // Row 0 left to right first.
      EXPECT_EQ(s.agent_cell(0), (Cell{4, 0}));
      EXPECT_EQ(s.agent_cell(1), (Cell{9, 0}));
    }
    if (t == 8) {
      // Then row 1 right to left.
      EXPECT_EQ(s.agent_cell(0), (Cell{0, 1}));
      EXPECT_EQ(s.agent_cell(1), (Cell{5, 1}));
    }
  }
  // 50 cells per strip, adjacent waypoints: 49 moves each cover the strip exactly.
  for (int a = 0; a < 2; ++a) {
    std::set<std::pair<int, int>> strip;
    for (int y = 0; y < 10; ++y)
      for (int x = 5 * a; x < 5 * a + 5; ++x) strip.insert({x, y});
    EXPECT_EQ(visited[a], strip) << "agent " << a;
  }
  EXPECT_EQ(UnvisitedFreeCells(s), 0);
  EXPECT_EQ(s.stats().cost, 2 * 49);
  policy.Act(s, actions);
  EXPECT_EQ(actions, (std::vector<int>{kActionIdle, kActionIdle}));
}

TEST(UniformSweepTest, CoversAConnectedBoardWithWalls) {
  State s = StartDrawn(R"(
    ..........
    .####.....
    ....#..#..
    .0..#..#..
    ....#..#..
    ######.#..
    .......#..
    ..###..#..
    ....#....1
    ....#.....
  )",
                       Scenario::kAbsent, /*max_steps=*/400);
  UniformSweep policy;
  Play(s, policy);
  ASSERT_FALSE(HasFailure());
  EXPECT_EQ(UnvisitedFreeCells(s), 0);
}

TEST(UniformSweepTest, FindsTheSourceOnAnEmptyReachableBoard) {
  State s = StartDrawn(R"(
    ..........
    ..........
    ..........
    ..0.......
    ..........
    ..........
    ..........
    ........S.
    .......1..
    ..........
  )",
                       Scenario::kReachable, /*max_steps=*/200);
  UniformSweep policy;
  Play(s, policy);
  ASSERT_FALSE(HasFailure());
  EXPECT_TRUE(s.terminal());
  EXPECT_TRUE(s.success());
  EXPECT_FALSE(s.timeout());
  EXPECT_LE(s.step(), 100);
}

TEST(UniformSweepTest, FindsEveryReachableSourceGivenEnoughSteps) {
  config::EnvConfig cfg = UniformConfig(20, 20, 4, /*max_steps=*/5000);
  cfg.mutable_scenario_weights()->set_unreachable(0.0);
  cfg.mutable_scenario_weights()->set_absent(0.0);
  cfg.set_max_obstacles(10);
  auto game = Game::Create(cfg).value();
  State s(game);
  UniformSweep policy;
  for (uint64_t i = 0; i < 15; ++i) {
    s.Reset(DeriveSeed(31, {i}));
    ASSERT_EQ(s.scenario(), Scenario::kReachable);
    Play(s, policy);
    ASSERT_FALSE(HasFailure());
    EXPECT_TRUE(s.success()) << "episode " << i << "\n" << s.ToAscii();
    EXPECT_FALSE(s.timeout());
  }
}

TEST(UniformSweepTest, LegalAndFlagFreeOnRandomBoards) {
  struct Shape {
    int h, w, n, max_obstacles;
  };
  for (const Shape& shape :
       {Shape{20, 20, 4, 6}, Shape{12, 30, 3, 8}, Shape{10, 10, 2, 20}, Shape{30, 15, 5, 10}}) {
    config::EnvConfig cfg = UniformConfig(shape.h, shape.w, shape.n, /*max_steps=*/120);
    cfg.set_max_obstacles(shape.max_obstacles);
    auto game = Game::Create(cfg).value();
    State s(game);
    UniformSweep policy;
    for (uint64_t i = 0; i < 10; ++i) {
      s.Reset(DeriveSeed(41, {static_cast<uint64_t>(shape.h), static_cast<uint64_t>(shape.w), i}));
      Play(s, policy);
      ASSERT_FALSE(HasFailure()) << shape.h << "x" << shape.w << " episode " << i;
      // It never flags, so it never ends an episode with a wrong flag.
      EXPECT_NE(s.reward(), -cfg.wrong_flag_penalty());
      if (s.scenario() != Scenario::kReachable) {
        EXPECT_TRUE(s.timeout());
      }
    }
  }
}

TEST(UniformSweepTest, NeverSucceedsOnAbsentOrUnreachable) {
  for (Scenario scenario : {Scenario::kAbsent, Scenario::kUnreachable}) {
    config::EnvConfig cfg = UniformConfig(15, 15, 3, /*max_steps=*/300);
    cfg.mutable_scenario_weights()->set_reachable(0.0);
    cfg.mutable_scenario_weights()->set_unreachable(scenario == Scenario::kUnreachable ? 1.0 : 0.0);
    cfg.mutable_scenario_weights()->set_absent(scenario == Scenario::kAbsent ? 1.0 : 0.0);
    auto game = Game::Create(cfg).value();
    State s(game);
    UniformSweep policy;
    for (uint64_t i = 0; i < 10; ++i) {
      s.Reset(DeriveSeed(51, {static_cast<uint64_t>(scenario), i}));
      ASSERT_EQ(s.scenario(), scenario);
      Play(s, policy);
      ASSERT_FALSE(HasFailure());
      EXPECT_FALSE(s.success()) << ScenarioName(scenario) << " episode " << i;
      EXPECT_FALSE(s.terminal());
      EXPECT_TRUE(s.timeout());
      EXPECT_EQ(s.stats().length, 300);
      // 300 steps are plenty to sweep a 15 x 15 board: the whole agents' region is visited,
      // the enclosure interior never.
      std::vector<int> dist, queue;
      BfsDistances(GridView(15, 15, s.board().obstacle), s.board().agents[0], dist, queue);
      int unvisited = 0;
      for (int c = 0; c < 15 * 15; ++c)
        if (dist[c] != kUnreachable && s.visits({c % 15, c / 15}) == 0) ++unvisited;
      EXPECT_EQ(unvisited, 0) << ScenarioName(scenario) << " episode " << i << "\n" << s.ToAscii();
      if (scenario == Scenario::kUnreachable) {
        EXPECT_EQ(s.visits(s.board().source), 0);
      }
    }
  }
}

}  // namespace
}  // namespace locus::env
