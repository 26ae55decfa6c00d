// Scripted episodes on ASCII-drawn boards: rewards, outcomes, statistics, the action mask, board
// validation and the ASCII round trip (SPEC section 1; the outcome rules in env/state.h).
#include "env/state.h"

#include <array>
#include <cmath>
#include <string>
#include <string_view>
#include <vector>

#include <gtest/gtest.h>

#include "common/proto/config.pb.h"
#include "env/ascii.h"
#include "env/game.h"
#include "env/grid.h"
#include "env/types.h"

namespace locus::env {
namespace {

constexpr double kQ = 500.0;  // the default wrong_flag_penalty
constexpr int E = 0, SE = 1, S = 2, SW = 3, W = 4, NW = 5, N = 6, NE = 7;  // moves
constexpr int kIdle = kActionIdle, kNoTarget = kActionFlagNoTarget,
              kUnreach = kActionFlagUnreachable;

config::EnvConfig MakeConfig(int height, int width, int num_agents, int max_steps = 100,
                             bool flag_actions = true) {
  config::EnvConfig cfg;
  cfg.set_height(height);
  cfg.set_width(width);
  cfg.set_num_agents(num_agents);
  cfg.set_window(3);
  cfg.set_max_steps(max_steps);
  cfg.set_flag_actions(flag_actions);
  return cfg;
}

// The drawing as ToAscii prints it: rows without indentation, each ending in '\n'.
std::string Canonical(std::string_view drawing) {
  std::string out;
  size_t pos = 0;
  while (pos < drawing.size()) {
    size_t end = drawing.find('\n', pos);
    if (end == std::string_view::npos) end = drawing.size();
    std::string_view line = drawing.substr(pos, end - pos);
    while (!line.empty() && line.front() == ' ') line.remove_prefix(1);
    if (!line.empty()) {
      out.append(line);
      out.push_back('\n');
    }
    pos = end + 1;
  }
  return out;
}

Board Parse(std::string_view drawing, Scenario scenario, double strength = 5e8) {
  auto board = BoardFromAscii(drawing, scenario, strength);
  EXPECT_TRUE(board.ok()) << board.status().ToString();
  return board.value();
}

// A State of a game sized to the drawing, started on it.
State Start(std::string_view drawing, Scenario scenario, int max_steps = 100,
            bool flag_actions = true, uint64_t reading_seed = 7) {
  const Board board = Parse(drawing, scenario);
  const auto cfg = MakeConfig(board.height, board.width, static_cast<int>(board.agents.size()),
                              max_steps, flag_actions);
  auto game = Game::Create(cfg).value();
  State state(game);
  const Status status = state.ResetFromBoard(board, reading_seed);
  EXPECT_TRUE(status.ok()) << status.ToString();
  return state;
}

// Applies one joint action; a step the State would reject (finished episode, masked action) is
// reported as a test failure instead of aborting the whole binary.
void Step(State& state, std::vector<int> actions) {
  if (state.done()) {
    ADD_FAILURE() << "step on a finished episode (step " << state.step() << ")";
    return;
  }
  for (size_t a = 0; a < actions.size(); ++a) {
    if (!state.IsLegal(static_cast<int>(a), actions[a])) {
      ADD_FAILURE() << "agent " << a << ": action " << actions[a] << " is masked";
      return;
    }
  }
  state.ApplyActions(actions);
}

std::array<uint8_t, kNumActions> Mask(const State& state, int agent) {
  std::array<uint8_t, kNumActions> mask{};
  state.LegalActionMask(agent, mask);
  return mask;
}

using MaskArray = std::array<uint8_t, kNumActions>;

// ---------------------------------------------------------------------------------------------
// Boards.

// Open board: source (2,2), agent 0 at (6,6), agent 1 at (1,8).
constexpr std::string_view kOpenReachable = R"(
  ..........
  ..........
  ..S.......
  ..........
  ..........
  ..........
  ......0...
  ..........
  .1........
  ..........
)";

// A wall x = 4, rows 2..6, between agent 0 at (1,4) and the source at (5,4).
constexpr std::string_view kWallReachable = R"(
  ..........
  ..........
  ....#.....
  ....#.....
  .0..#S....
  ....#.....
  ....#.....
  ..........
  ..........
  ..........
)";

// The source (2,2) inside a closed 3 x 3 ring; agent 0 at (6,6), agent 1 at (1,8).
constexpr std::string_view kRingUnreachable = R"(
  ..........
  .###......
  .#S#......
  .###......
  ..........
  ..........
  ......0...
  ..........
  .1........
  ..........
)";

// Three agents, no source.
constexpr std::string_view kAbsent3 = R"(
  ..........
  ..........
  ..........
  ...0......
  ..........
  .....1....
  ..........
  ..........
  ..........
  .........2
)";

// Four agents, no source.
constexpr std::string_view kAbsent4 = R"(
  0.........
  ..........
  ..........
  ...1......
  ..........
  .....2....
  ..........
  ..........
  ..........
  .........3
)";

// Three agents; agent 0 at (4,5) is next to the source (5,5).
constexpr std::string_view kNextToSource3 = R"(
  ..........
  ..........
  ..........
  ..........
  ..........
  ....0S....
  ..........
  ..1.......
  ..........
  .......2..
)";

// ---------------------------------------------------------------------------------------------
// Reset.

TEST(StateResetTest, ResetFromBoardStartsTheDrawnEpisode) {
  State s = Start(kOpenReachable, Scenario::kReachable, 100, true, /*reading_seed=*/1234);
  EXPECT_EQ(s.step(), 0);
  EXPECT_EQ(s.reward(), 0.0);
  EXPECT_FALSE(s.done());
  EXPECT_FALSE(s.terminal());
  EXPECT_FALSE(s.timeout());
  EXPECT_FALSE(s.success());
  EXPECT_EQ(s.scenario(), Scenario::kReachable);
  EXPECT_EQ(s.num_agents(), 2);
  EXPECT_EQ(s.agent_cell(0), (Cell{6, 6}));
  EXPECT_EQ(s.agent_cell(1), (Cell{1, 8}));
  EXPECT_EQ(s.board().source, (Cell{2, 2}));
  EXPECT_EQ(s.board().strength, 5e8);
  // The first reading is taken at the start cells.
  EXPECT_EQ(s.visits({6, 6}), 1);
  EXPECT_EQ(s.visits({1, 8}), 1);
  EXPECT_EQ(s.visits({2, 2}), 0);
  const EpisodeStats st = s.stats();
  EXPECT_EQ(st.length, 0);
  EXPECT_EQ(st.cost, 0);
  EXPECT_EQ(st.episode_return, 0.0);
  EXPECT_FALSE(st.success);
  EXPECT_FALSE(st.timed_out);
  EXPECT_EQ(st.scenario, Scenario::kReachable);
  EXPECT_EQ(st.strength, 5e8);
  EXPECT_EQ(st.seed, 1234u);
}

TEST(StateResetTest, ResetFromBoardRestartsAfterAnEpisode) {
  State s = Start(kAbsent3, Scenario::kAbsent);
  Step(s, {E, E, kIdle});
  Step(s, {kNoTarget, kNoTarget, kIdle});
  ASSERT_TRUE(s.done());
  ASSERT_TRUE(s.ResetFromBoard(Parse(kAbsent3, Scenario::kAbsent), 3).ok());
  EXPECT_FALSE(s.done());
  EXPECT_EQ(s.step(), 0);
  EXPECT_EQ(s.stats().cost, 0);
  EXPECT_EQ(s.stats().episode_return, 0.0);
  EXPECT_EQ(s.visits({4, 3}), 0);  // visits are cleared
  EXPECT_EQ(s.ToAscii(), Canonical(kAbsent3));
}

// ---------------------------------------------------------------------------------------------
// Rewards.

TEST(StateRewardTest, ReachableUsesTheMinimumBfsDistance) {
  State s = Start(kOpenReachable, Scenario::kReachable);
  // Open board: BFS distance = Chebyshev distance. Start: a0 4, a1 6; min 4.
  struct Expect {
    std::vector<int> actions;
    double reward;
    Cell a0, a1;
  };
  const std::vector<Expect> script = {
      // a1 gets closer (6 -> 5) but the minimum (a0's 4) does not decrease: -v - 1.
      {{kIdle, N}, -2.0, {6, 6}, {1, 7}},
      // a0 moves diagonally closer: 4 -> 3, v = 1.
      {{NW, kIdle}, 0.0, {5, 5}, {1, 7}},
      // a0 moves west: Euclidean distance drops (4.24 -> 3.61) but BFS stays 3.
      {{W, kIdle}, -2.0, {4, 5}, {1, 7}},
      // Both move, minimum stays 3 (a0 back at (5,5); a1 5 -> 4 at (1,6)).
      {{E, N}, -3.0, {5, 5}, {1, 6}},
      // No move, one flag of two is not a majority: -0 - 1.
      {{kIdle, kNoTarget}, -1.0, {5, 5}, {1, 6}},
      // One flag "unreachable" of two: still nothing.
      {{kUnreach, kIdle}, -1.0, {5, 5}, {1, 6}},
      // Both move away: a0 4, a1 (1,5) 3 -> min 3, not a decrease.
      {{SE, N}, -3.0, {6, 6}, {1, 5}},
      // a1 NE to (2,4): 2 < 3.
      {{kIdle, NE}, 0.0, {6, 6}, {2, 4}},
  };
  double ret = 0.0;
  int64_t cost = 0;
  int step = 0;
  for (const Expect& e : script) {
    Step(s, e.actions);
    ++step;
    for (int a : e.actions) cost += a < kNumMoves ? 1 : 0;
    ret += e.reward;
    EXPECT_EQ(s.reward(), e.reward) << "step " << step;
    EXPECT_EQ(s.agent_cell(0), e.a0) << "step " << step;
    EXPECT_EQ(s.agent_cell(1), e.a1) << "step " << step;
    EXPECT_FALSE(s.done()) << "step " << step;
    EXPECT_EQ(s.step(), step);
  }
  const EpisodeStats st = s.stats();
  EXPECT_EQ(st.length, 8);
  EXPECT_EQ(cost, 8);
  EXPECT_EQ(st.cost, 8);
  EXPECT_DOUBLE_EQ(st.episode_return, ret);
  EXPECT_DOUBLE_EQ(st.episode_return, -12.0);
  EXPECT_FALSE(st.success);
  // Every agent reads at its cell after every step (and once at the start).
  EXPECT_EQ(s.visits({6, 6}), 4);  // start, steps 1, 7, 8
  EXPECT_EQ(s.visits({5, 5}), 4);  // steps 2, 4, 5, 6
  EXPECT_EQ(s.visits({4, 5}), 1);  // step 3
  EXPECT_EQ(s.visits({1, 8}), 1);  // start
  EXPECT_EQ(s.visits({1, 7}), 3);  // steps 1, 2, 3
  EXPECT_EQ(s.visits({1, 6}), 3);  // steps 4, 5, 6
  EXPECT_EQ(s.visits({2, 4}), 1);  // step 8
  EXPECT_EQ(s.visits({2, 2}), 0);
  EXPECT_EQ(s.ToAscii(), Canonical(R"(
    ..........
    ..........
    ..S.......
    ..........
    ..1.......
    ..........
    ......0...
    ..........
    ..........
    ..........
  )"));
}

TEST(StateRewardTest, ReachableBfsGoesAroundWalls) {
  State s = Start(kWallReachable, Scenario::kReachable);
  // Sanity of the board: BFS from the source is 6 at (1,4), 6 at (2,4), 5 at (3,5).
  std::vector<int> dist, queue;
  BfsDistances(GridView(10, 10, s.board().obstacle), s.board().source, dist, queue);
  ASSERT_EQ(dist[4 * 10 + 1], 6);
  ASSERT_EQ(dist[4 * 10 + 2], 6);
  ASSERT_EQ(dist[5 * 10 + 3], 5);
  // East is straight at the source (Euclidean 4 -> 3) but not shorter around the wall.
  Step(s, {E});
  EXPECT_EQ(s.reward(), -2.0);
  // South-east shortens the path around the wall's bottom end.
  Step(s, {SE});
  EXPECT_EQ(s.reward(), 0.0);
  // Idle: no decrease, no move.
  Step(s, {kIdle});
  EXPECT_EQ(s.reward(), -1.0);
  EXPECT_FALSE(s.done());
}

TEST(StateRewardTest, UnreachableUsesTheEuclideanDistance) {
  State s = Start(kRingUnreachable, Scenario::kUnreachable);
  // Start: a0 at (6,6): sqrt(32) = 5.66; a1 at (1,8): sqrt(37) = 6.08.
  // West: Euclidean 5.66 -> 5 (the Chebyshev/BFS-like distance would stay 4).
  Step(s, {W, kIdle});
  EXPECT_EQ(s.reward(), 0.0);
  // Back east: 5 -> 5.66; a1 still 6.08: no decrease.
  Step(s, {E, kIdle});
  EXPECT_EQ(s.reward(), -2.0);
  Step(s, {kIdle, kIdle});
  EXPECT_EQ(s.reward(), -1.0);
  // North: (6,5) is at 5.
  Step(s, {N, kIdle});
  EXPECT_EQ(s.reward(), 0.0);
  // One "unreachable" flag of two: not a majority.
  Step(s, {kUnreach, kIdle});
  EXPECT_EQ(s.reward(), -1.0);
  EXPECT_FALSE(s.done());
  // Both flag "unreachable": success, rewarded by the -v +- 1 rule (v = 0, no decrease).
  Step(s, {kUnreach, kUnreach});
  EXPECT_EQ(s.reward(), -1.0);
  EXPECT_TRUE(s.done());
  EXPECT_TRUE(s.terminal());
  EXPECT_FALSE(s.timeout());
  EXPECT_TRUE(s.success());
  const EpisodeStats st = s.stats();
  EXPECT_EQ(st.length, 6);
  EXPECT_EQ(st.cost, 3);
  EXPECT_DOUBLE_EQ(st.episode_return, -5.0);
  EXPECT_TRUE(st.success);
  EXPECT_FALSE(st.timed_out);
  EXPECT_EQ(st.scenario, Scenario::kUnreachable);
}

TEST(StateRewardTest, AbsentProximityTermIsAlwaysMinusOne) {
  State s = Start(kAbsent3, Scenario::kAbsent);
  Step(s, {E, W, kIdle});  // a0 and a1 walk toward each other: nothing gets closer
  EXPECT_EQ(s.reward(), -3.0);
  Step(s, {SE, NW, N});
  EXPECT_EQ(s.reward(), -4.0);
  Step(s, {kIdle, kIdle, kIdle});
  EXPECT_EQ(s.reward(), -1.0);
  Step(s, {kNoTarget, kIdle, kIdle});  // 1 of 3: not a majority
  EXPECT_EQ(s.reward(), -1.0);
  EXPECT_FALSE(s.done());
  // 2 of 3 "no target" while agent 0 moves: success, reward -v - 1 = -2.
  Step(s, {E, kNoTarget, kNoTarget});
  EXPECT_EQ(s.reward(), -2.0);
  EXPECT_TRUE(s.terminal());
  EXPECT_TRUE(s.success());
  EXPECT_FALSE(s.timeout());
  const EpisodeStats st = s.stats();
  EXPECT_EQ(st.length, 5);
  EXPECT_EQ(st.cost, 2 + 3 + 0 + 0 + 1);
  EXPECT_DOUBLE_EQ(st.episode_return, -3.0 - 4.0 - 1.0 - 1.0 - 2.0);
  EXPECT_TRUE(st.success);
  EXPECT_EQ(st.strength, 0.0);
}

// ---------------------------------------------------------------------------------------------
// Outcomes.

TEST(StateOutcomeTest, ReachingTheSourceEndsInSuccess) {
  State s = Start(kNextToSource3, Scenario::kReachable);
  Step(s, {kIdle, E, kIdle});
  EXPECT_FALSE(s.done());
  EXPECT_EQ(s.reward(), -2.0);  // a1 gets closer, but a0 (1 away) is the minimum
  Step(s, {E, kIdle, N});       // a0 onto the source: BFS min 1 -> 0, v = 2
  EXPECT_EQ(s.agent_cell(0), (Cell{5, 5}));
  EXPECT_EQ(s.reward(), -1.0);
  EXPECT_TRUE(s.done());
  EXPECT_TRUE(s.terminal());
  EXPECT_FALSE(s.timeout());
  EXPECT_TRUE(s.success());
  const EpisodeStats st = s.stats();
  EXPECT_EQ(st.length, 2);
  EXPECT_EQ(st.cost, 3);
  EXPECT_DOUBLE_EQ(st.episode_return, -3.0);
  EXPECT_TRUE(st.success);
  EXPECT_FALSE(st.timed_out);
  EXPECT_EQ(st.scenario, Scenario::kReachable);
  // An agent on the source is drawn '*'.
  EXPECT_EQ(s.ToAscii(), Canonical(R"(
    ..........
    ..........
    ..........
    ..........
    ..........
    .....*....
    ..........
    ...1......
    .......2..
    ..........
  )"));
}

TEST(StateOutcomeTest, ReachingTheSourceDiagonallyByAnyAgent) {
  State s = Start(kNextToSource3, Scenario::kReachable);
  // Walk agent 2 from (7,9) to the source (5,5) while agents 0 and 1 stay idle.
  const std::vector<int> path = {NW, NW, N, N};  // (6,8) (5,7) (5,6) (5,5)
  for (size_t i = 0; i < path.size(); ++i) {
    ASSERT_FALSE(s.done());
    Step(s, {kIdle, kIdle, path[i]});
  }
  EXPECT_EQ(s.agent_cell(2), (Cell{5, 5}));
  EXPECT_TRUE(s.terminal());
  EXPECT_TRUE(s.success());
  EXPECT_EQ(s.stats().length, 4);
  EXPECT_EQ(s.stats().cost, 4);
}

TEST(StateOutcomeTest, WrongMajorityFlagWinsOverReachingTheSource) {
  State s = Start(kNextToSource3, Scenario::kReachable);
  Step(s, {E, kNoTarget, kNoTarget});  // a0 reaches the source, 2 of 3 say "no target"
  EXPECT_EQ(s.agent_cell(0), (Cell{5, 5}));
  EXPECT_TRUE(s.done());
  EXPECT_TRUE(s.terminal());
  EXPECT_FALSE(s.timeout());
  EXPECT_FALSE(s.success());
  EXPECT_EQ(s.reward(), -kQ);
  EXPECT_FALSE(s.stats().success);
  EXPECT_DOUBLE_EQ(s.stats().episode_return, -kQ);
}

TEST(StateOutcomeTest, SplitFlagsDoNotStopReachingTheSource) {
  State s = Start(kNextToSource3, Scenario::kReachable);
  Step(s, {E, kNoTarget, kUnreach});  // one vote each: no majority
  EXPECT_TRUE(s.terminal());
  EXPECT_TRUE(s.success());
  EXPECT_EQ(s.reward(), 0.0);  // v = 1, BFS min 1 -> 0
}

TEST(StateOutcomeTest, MajorityFlagInReachableFails) {
  for (int flag : {kNoTarget, kUnreach}) {
    State s = Start(kNextToSource3, Scenario::kReachable);
    Step(s, {flag, kIdle, flag});
    EXPECT_TRUE(s.terminal()) << flag;
    EXPECT_FALSE(s.success()) << flag;
    EXPECT_EQ(s.reward(), -kQ) << flag;
  }
}

TEST(StateOutcomeTest, WrongFlagInUnreachableFails) {
  State s = Start(kRingUnreachable, Scenario::kUnreachable);
  Step(s, {kNoTarget, kNoTarget});
  EXPECT_TRUE(s.terminal());
  EXPECT_FALSE(s.timeout());
  EXPECT_FALSE(s.success());
  EXPECT_EQ(s.reward(), -kQ);
  EXPECT_EQ(s.stats().length, 1);
  EXPECT_DOUBLE_EQ(s.stats().episode_return, -kQ);
}

TEST(StateOutcomeTest, WrongFlagInAbsentFails) {
  State s = Start(kAbsent3, Scenario::kAbsent);
  Step(s, {kUnreach, kUnreach, W});
  EXPECT_TRUE(s.terminal());
  EXPECT_FALSE(s.success());
  EXPECT_EQ(s.reward(), -kQ);
  EXPECT_EQ(s.stats().cost, 1);
}

TEST(StateOutcomeTest, HalfOfFourIsNotAMajority) {
  State s = Start(kAbsent4, Scenario::kAbsent);
  Step(s, {kNoTarget, kNoTarget, kIdle, kIdle});  // 2 of 4, correct flag: nothing
  EXPECT_FALSE(s.done());
  EXPECT_EQ(s.reward(), -1.0);
  Step(s, {kUnreach, kUnreach, E, kIdle});  // 2 of 4, wrong flag: nothing either
  EXPECT_FALSE(s.done());
  EXPECT_EQ(s.reward(), -2.0);
  Step(s, {kNoTarget, kNoTarget, kUnreach, kUnreach});  // 2 + 2
  EXPECT_FALSE(s.done());
  EXPECT_EQ(s.reward(), -1.0);
  Step(s, {kNoTarget, kNoTarget, kNoTarget, kUnreach});  // 3 of 4: success
  EXPECT_TRUE(s.terminal());
  EXPECT_TRUE(s.success());
  EXPECT_EQ(s.reward(), -1.0);
  EXPECT_EQ(s.stats().length, 4);
  EXPECT_DOUBLE_EQ(s.stats().episode_return, -5.0);
}

TEST(StateOutcomeTest, ThreeOfFourWrongFlagsFail) {
  State s = Start(kAbsent4, Scenario::kAbsent);
  Step(s, {kUnreach, kIdle, kUnreach, kUnreach});
  EXPECT_TRUE(s.terminal());
  EXPECT_FALSE(s.success());
  EXPECT_EQ(s.reward(), -kQ);
}

TEST(StateOutcomeTest, TimeOutIsDoneButNotTerminal) {
  State s = Start(kRingUnreachable, Scenario::kUnreachable, /*max_steps=*/3);
  Step(s, {kIdle, kIdle});
  Step(s, {W, kIdle});
  EXPECT_FALSE(s.done());
  Step(s, {kIdle, E});
  EXPECT_TRUE(s.done());
  EXPECT_TRUE(s.timeout());
  EXPECT_FALSE(s.terminal());
  EXPECT_FALSE(s.success());
  const EpisodeStats st = s.stats();
  EXPECT_EQ(st.length, 3);
  EXPECT_EQ(st.cost, 2);
  EXPECT_TRUE(st.timed_out);
  EXPECT_FALSE(st.success);
  EXPECT_DOUBLE_EQ(st.episode_return, -1.0 + 0.0 - 2.0);
}

TEST(StateOutcomeTest, OutcomeOnTheLastStepIsTerminalNotTimeOut) {
  {
    State s = Start(kNextToSource3, Scenario::kReachable, /*max_steps=*/2);
    Step(s, {kIdle, kIdle, kIdle});
    Step(s, {E, kIdle, kIdle});
    EXPECT_TRUE(s.terminal());
    EXPECT_TRUE(s.success());
    EXPECT_FALSE(s.timeout());
    EXPECT_FALSE(s.stats().timed_out);
  }
  {
    State s = Start(kAbsent3, Scenario::kAbsent, /*max_steps=*/1);
    Step(s, {kUnreach, kUnreach, kIdle});
    EXPECT_TRUE(s.terminal());
    EXPECT_FALSE(s.success());
    EXPECT_FALSE(s.timeout());
    EXPECT_EQ(s.reward(), -kQ);
  }
}

TEST(StateOutcomeDeathTest, ApplyingAfterDoneOrAMaskedActionAborts) {
  State s = Start(kAbsent3, Scenario::kAbsent, /*max_steps=*/1);
  // Agent 2 is in the bottom-right corner: east leaves the grid.
  ASSERT_FALSE(s.IsLegal(2, E));
  const std::vector<int> off_grid = {kIdle, kIdle, E}, idle = {kIdle, kIdle, kIdle};
  EXPECT_DEATH(s.ApplyActions(off_grid), "illegal");
  Step(s, idle);
  ASSERT_TRUE(s.done());
  EXPECT_DEATH(s.ApplyActions(idle), "done");
}

// ---------------------------------------------------------------------------------------------
// The action mask.

// Agent 0 in a corner next to an obstacle; agent 1 with obstacles north and west (the north-west
// diagonal between them is a corner cut); agent 2 with an obstacle on its north-east diagonal;
// agent 3 in the opposite corner with an obstacle on its north-west diagonal.
constexpr std::string_view kMaskBoard = R"(
  0#........
  ..........
  ....#.....
  ...#1.....
  ..........
  .......#..
  ......2...
  ..........
  ........#.
  .........3
)";

TEST(StateMaskTest, MovesOffGridIntoObstaclesAndCornerCutsAreMasked) {
  State s = Start(kMaskBoard, Scenario::kAbsent);
  //                     E  SE S  SW W  NW N  NE idle 9  10
  const MaskArray a0 = {0, 1, 1, 0, 0, 0, 0, 0, 1, 1, 1};
  const MaskArray a1 = {1, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1};
  const MaskArray a2 = {1, 1, 1, 1, 1, 1, 1, 0, 1, 1, 1};
  const MaskArray a3 = {0, 0, 0, 0, 1, 0, 1, 0, 1, 1, 1};
  const std::array<MaskArray, 4> expected = {a0, a1, a2, a3};
  for (int a = 0; a < 4; ++a) {
    EXPECT_EQ(Mask(s, a), expected[a]) << "agent " << a;
    for (int action = 0; action < kNumActions; ++action)
      EXPECT_EQ(s.IsLegal(a, action), expected[a][action] != 0) << a << " " << action;
    EXPECT_FALSE(s.IsLegal(a, -1));
    EXPECT_FALSE(s.IsLegal(a, kNumActions));
  }
}

TEST(StateMaskTest, MaskFollowsTheAgent) {
  State s = Start(kMaskBoard, Scenario::kAbsent);
  Step(s, {S, E, kIdle, W});  // a0 (0,1), a1 (5,3), a3 (8,9)
  //                             E  SE S  SW W  NW N  NE idle 9  10
  EXPECT_EQ(Mask(s, 0), (MaskArray{1, 1, 1, 0, 0, 0, 1, 0, 1, 1, 1}));  // NE (1,0) is an obstacle
  EXPECT_EQ(Mask(s, 1), (MaskArray{1, 1, 1, 1, 1, 0, 1, 1, 1, 1, 1}));  // NW (4,2) is an obstacle
  // N (8,8) is an obstacle; NW (7,8) and NE (9,8) pass a single obstacle: legal.
  EXPECT_EQ(Mask(s, 3), (MaskArray{1, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1}));
}

TEST(StateMaskTest, FlagActionsFalseMasksNineAndTen) {
  State s = Start(kMaskBoard, Scenario::kAbsent, 100, /*flag_actions=*/false);
  const MaskArray a0 = {0, 1, 1, 0, 0, 0, 0, 0, 1, 0, 0};
  const MaskArray a2 = {1, 1, 1, 1, 1, 1, 1, 0, 1, 0, 0};
  EXPECT_EQ(Mask(s, 0), a0);
  EXPECT_EQ(Mask(s, 2), a2);
  for (int a = 0; a < 4; ++a) {
    EXPECT_TRUE(s.IsLegal(a, kIdle));
    EXPECT_FALSE(s.IsLegal(a, kNoTarget));
    EXPECT_FALSE(s.IsLegal(a, kUnreach));
  }
}

TEST(StateMaskTest, ClosedDiagonalCornersMaskEveryMove) {
  // Agent 0 at (1,1) boxed in by orthogonal obstacles only: every diagonal is a corner cut.
  State s = Start(R"(
    .#........
    #0#.......
    .#........
    ..........
    ..........
    ..........
    ..........
    ..........
    ..........
    .........1
  )",
                  Scenario::kAbsent);
  EXPECT_EQ(Mask(s, 0), (MaskArray{0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1}));
}

// ---------------------------------------------------------------------------------------------
// Board validation.

class StateBoardTest : public ::testing::Test {
 protected:
  std::shared_ptr<const Game> game_ = Game::Create(MakeConfig(10, 10, 2)).value();
};

// The source (2,2) boxed by orthogonal obstacles only: closed because diagonals cannot cut in.
constexpr std::string_view kDiamond = R"(
  ..........
  ..#.......
  .#S#......
  ..#.......
  ..........
  ....0.....
  ..........
  ..........
  ..........
  .........1
)";

// A ring with a gap at (2,1).
constexpr std::string_view kOpenRing = R"(
  ..........
  .#.#......
  .#S#......
  .###......
  ..........
  ....0.....
  ..........
  ..........
  ..........
  .........1
)";

// Agent 1 at (8,8) is shut in its own room; the source is outside.
constexpr std::string_view kAgentShutIn = R"(
  ..........
  ..........
  ..S.......
  ..........
  ..........
  ....0.....
  ..........
  .......###
  .......#1#
  .......###
)";

TEST_F(StateBoardTest, AcceptsValidBoardsOfEveryScenario) {
  State s(game_);
  EXPECT_TRUE(s.ResetFromBoard(Parse(kOpenReachable, Scenario::kReachable), 1).ok());
  EXPECT_TRUE(s.ResetFromBoard(Parse(kRingUnreachable, Scenario::kUnreachable), 1).ok());
  EXPECT_TRUE(s.ResetFromBoard(Parse(kDiamond, Scenario::kUnreachable), 1).ok());
  EXPECT_TRUE(s.ResetFromBoard(Parse(kOpenRing, Scenario::kReachable), 1).ok());
}

TEST_F(StateBoardTest, RejectsBadBoardsAndKeepsTheState) {
  State s(game_);
  ASSERT_TRUE(s.ResetFromBoard(Parse(kOpenReachable, Scenario::kReachable), 1).ok());
  Step(s, {N, E});
  const std::string before = s.ToAscii();

  auto expect_rejected = [&](const Board& board, const char* what) {
    const Status status = s.ResetFromBoard(board, 2);
    EXPECT_FALSE(status.ok()) << what;
    EXPECT_EQ(status.code(), StatusCode::kInvalidArgument) << what << ": " << status.ToString();
    EXPECT_FALSE(status.message().empty()) << what;
    // Unchanged.
    EXPECT_EQ(s.ToAscii(), before) << what;
    EXPECT_EQ(s.step(), 1) << what;
    EXPECT_EQ(s.agent_cell(0), (Cell{6, 5})) << what;
  };

  // Reachable boards where an agent cannot reach the source.
  expect_rejected(Parse(kRingUnreachable, Scenario::kReachable), "source in a closed ring");
  expect_rejected(Parse(kDiamond, Scenario::kReachable), "source behind diagonal corners");
  expect_rejected(Parse(kAgentShutIn, Scenario::kReachable), "one agent shut in");
  // Unreachable boards where an agent can reach the source.
  expect_rejected(Parse(kOpenRing, Scenario::kUnreachable), "ring with a gap");
  expect_rejected(Parse(kOpenReachable, Scenario::kUnreachable), "no ring at all");
  // Agent on an obstacle / off the grid.
  {
    Board b = Parse(kRingUnreachable, Scenario::kUnreachable);
    ASSERT_TRUE(b.is_obstacle(1, 1));
    b.agents[0] = {1, 1};
    expect_rejected(b, "agent on an obstacle");
    b.agents[0] = {10, 3};
    expect_rejected(b, "agent off the grid");
    b.agents[0] = {-1, 3};
    expect_rejected(b, "agent off the grid (negative)");
  }
  // Source on an obstacle / off the grid.
  {
    Board b = Parse(kRingUnreachable, Scenario::kUnreachable);
    b.source = {1, 1};
    expect_rejected(b, "source on an obstacle");
    b.source = {2, 10};
    expect_rejected(b, "source off the grid");
  }
  // Wrong agent counts.
  expect_rejected(Parse(kAbsent3, Scenario::kAbsent), "three agents for two");
  expect_rejected(Parse(kWallReachable, Scenario::kReachable), "one agent for two");
  // Wrong size.
  expect_rejected(Parse(R"(
    ...........
    .0.........
    .........1.
    ...........
    ...........
    ...........
    ...........
    ...........
    ...........
    ...........
  )",
                        Scenario::kAbsent),
                  "10 x 11 board");
  // Non-positive strength.
  expect_rejected(Parse(kOpenReachable, Scenario::kReachable, 0.0), "zero strength");
}

TEST_F(StateBoardTest, ResetFromBoardRoundTripsTheDrawing) {
  State s(game_);
  for (auto [drawing, scenario] :
       {std::pair{kOpenReachable, Scenario::kReachable},
        std::pair{kRingUnreachable, Scenario::kUnreachable},
        std::pair{kDiamond, Scenario::kUnreachable}, std::pair{kOpenRing, Scenario::kReachable}}) {
    ASSERT_TRUE(s.ResetFromBoard(Parse(drawing, scenario), 1).ok());
    EXPECT_EQ(s.ToAscii(), Canonical(drawing));
    // And back: the printed board parses to the same board.
    const Board again = Parse(s.ToAscii(), scenario);
    EXPECT_EQ(again.obstacle, s.board().obstacle);
    EXPECT_EQ(again.agents, s.board().agents);
    EXPECT_EQ(again.source, s.board().source);
  }
  State m = Start(kMaskBoard, Scenario::kAbsent);
  EXPECT_EQ(m.ToAscii(), Canonical(kMaskBoard));
}

TEST_F(StateBoardTest, AsciiShowsSharedCells) {
  State s = Start(R"(
    0.1.......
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
                  Scenario::kAbsent);
  Step(s, {E, W});
  EXPECT_EQ(s.agent_cell(0), s.agent_cell(1));
  EXPECT_EQ(s.ToAscii().substr(0, 11), ".+........\n");
  Step(s, {W, kIdle});
  EXPECT_EQ(s.ToAscii().substr(0, 11), "01........\n");
}

}  // namespace
}  // namespace locus::env
