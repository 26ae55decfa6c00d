// Observation tensors: the local windows, the resampled global maps, the critic's privileged
// channels, and the normalisation of the five full maps.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/proto/config.pb.h"
#include "common/rng.h"
#include "env/ascii.h"
#include "env/game.h"
#include "env/grid.h"
#include "env/state.h"
#include "env/types.h"
#include "tests/env/env_test_util.h"

namespace locus::env {
namespace {

static_assert(kLocLocal == 0 && kLocGlobal == 1 && kTeamLocal == 2 && kTeamGlobal == 3 &&
              kVisitsLocal == 4 && kVisitsGlobal == 5 && kReadingsLocal == 6 &&
              kReadingsGlobal == 7 && kLayoutLocal == 8 && kSourceLocal == 9 &&
              kSourceGlobal == 10);
static_assert(kActorChannels == 9 && kCriticChannels == 11);

// FullMaps order.
enum FullMap { kMapLocation = 0, kMapTeam, kMapVisits, kMapReadings, kMapLayout };

config::EnvConfig SmallConfig(int window = 3, int num_agents = 2) {
  config::EnvConfig cfg;
  cfg.set_height(10);
  cfg.set_width(10);
  cfg.set_window(window);
  cfg.set_num_agents(num_agents);
  return cfg;
}

using test_util::MustBoard;
using test_util::MustGame;
using test_util::MustState;

std::vector<float> Actor(const State& state, int agent) {
  std::vector<float> out(state.game().actor_obs_size(), -7.0f);
  state.ObservationTensor(agent, out);
  return out;
}

std::vector<float> Critic(const State& state, int agent) {
  std::vector<float> out(state.game().critic_obs_size(), -7.0f);
  state.CriticObservationTensor(agent, out);
  return out;
}

std::vector<float> Full(const State& state, int agent) {
  std::vector<float> out(5 * state.game().num_cells(), -7.0f);
  state.FullMaps(agent, out);
  return out;
}

// Channel `c` of an n x n tensor stack.
std::vector<float> Plane(const std::vector<float>& obs, int c, int n) {
  return std::vector<float>(obs.begin() + c * n * n, obs.begin() + (c + 1) * n * n);
}

// out[i][j] = sum_{y,x} row(i, y) col(j, x) map[y][x], with the game's weights.
std::vector<double> Resample(const Game& game, const float* map) {
  const int n = game.window(), h = game.height(), w = game.width();
  std::vector<double> out(static_cast<size_t>(n) * n, 0.0);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
          out[i * n + j] +=
              static_cast<double>(game.row_weight(i, y)) * game.col_weight(j, x) * map[y * w + x];
  return out;
}

float Normalised(const Game& game, int64_t cpm) {
  return static_cast<float>(
      std::min(1.0, std::log1p(static_cast<double>(cpm)) / std::log1p(game.cpm_ref())));
}

// Element-wise comparison with a tolerance (readings go through log1p in float).
void ExpectNearVec(const std::vector<float>& actual, const std::vector<float>& expected,
                   const std::string& what) {
  ASSERT_EQ(actual.size(), expected.size()) << what;
  for (size_t i = 0; i < expected.size(); ++i)
    EXPECT_NEAR(actual[i], expected[i], 1e-6) << what << " [" << i << "]";
}

void ExpectWeights(const std::vector<float>& actual, const std::vector<double>& expected,
                   const std::string& what) {
  ASSERT_EQ(actual.size(), expected.size()) << what;
  for (size_t i = 0; i < expected.size(); ++i)
    EXPECT_NEAR(actual[i], expected[i], 1e-6) << what << " [" << i << "]";
}

TEST(ResampleWeightsTest, AntialiasFourToTwo) {
  // scale 2, support 2: output 0 is centred at 1; cell centres 0.5, 1.5, 2.5, 3.5 get
  // 1 - |c - 1| / 2 = 0.75, 0.75, 0.25, 0 -> / 1.75.
  ExpectWeights(ResampleWeights(4, 2, config::BILINEAR_ANTIALIAS),
                {3.0 / 7, 3.0 / 7, 1.0 / 7, 0.0,  //
                 0.0, 1.0 / 7, 3.0 / 7, 3.0 / 7},
                "antialias 4->2");
}

TEST(ResampleWeightsTest, PlainBilinearFourToTwo) {
  // support 1: output 0 centred at 1 reads cells 0 and 1 (centres 0.5, 1.5) with 0.5 each.
  ExpectWeights(ResampleWeights(4, 2, config::BILINEAR),
                {0.5, 0.5, 0.0, 0.0,  //
                 0.0, 0.0, 0.5, 0.5},
                "bilinear 4->2");
}

TEST(ResampleWeightsTest, PlainBilinearTenToThree) {
  // scale 10/3: centres 5/3, 5, 25/3, i.e. source positions 7/6, 4.5, 47/6 in cell units.
  std::vector<double> expected(30, 0.0);
  expected[0 * 10 + 1] = 5.0 / 6;
  expected[0 * 10 + 2] = 1.0 / 6;
  expected[1 * 10 + 4] = 0.5;
  expected[1 * 10 + 5] = 0.5;
  expected[2 * 10 + 7] = 1.0 / 6;
  expected[2 * 10 + 8] = 5.0 / 6;
  ExpectWeights(ResampleWeights(10, 3, config::BILINEAR), expected, "bilinear 10->3");
}

TEST(ResampleWeightsTest, AntialiasTenToFive) {
  std::vector<double> expected(50, 0.0);
  const double edge[] = {3.0 / 7, 3.0 / 7, 1.0 / 7};
  const double inner[] = {1.0 / 8, 3.0 / 8, 3.0 / 8, 1.0 / 8};
  for (int i = 0; i < 3; ++i) {
    expected[0 * 10 + i] = edge[i];
    expected[4 * 10 + 9 - i] = edge[i];
  }
  for (int o = 1; o <= 3; ++o)
    for (int i = 0; i < 4; ++i) expected[o * 10 + 2 * o - 1 + i] = inner[i];
  ExpectWeights(ResampleWeights(10, 5, config::BILINEAR_ANTIALIAS), expected, "antialias 10->5");
}

TEST(ResampleWeightsTest, AntialiasTenToThreeCentreRow) {
  // scale = support = 10/3, centre 5: cells 2..7 get 0.25 0.55 0.85 0.85 0.55 0.25, / 3.3.
  const std::vector<float> w = ResampleWeights(10, 3, config::BILINEAR_ANTIALIAS);
  const double raw[] = {0.0, 0.0, 0.25, 0.55, 0.85, 0.85, 0.55, 0.25, 0.0, 0.0};
  for (int i = 0; i < 10; ++i) EXPECT_NEAR(w[10 + i], raw[i] / 3.3, 1e-6) << i;
}

TEST(ResampleWeightsTest, EqualSizesGiveIdentity) {
  for (auto filter : {config::BILINEAR_ANTIALIAS, config::BILINEAR}) {
    for (int n : {3, 7, 11}) {
      const std::vector<float> w = ResampleWeights(n, n, filter);
      for (int o = 0; o < n; ++o)
        for (int i = 0; i < n; ++i) EXPECT_FLOAT_EQ(w[o * n + i], o == i ? 1.0f : 0.0f);
    }
  }
}

TEST(ResampleWeightsTest, RowsAreNormalisedNonNegativeAndMirrored) {
  for (auto filter : {config::BILINEAR_ANTIALIAS, config::BILINEAR}) {
    for (auto [in, out] : {std::pair{10, 3}, std::pair{10, 7}, std::pair{20, 7}, std::pair{14, 5},
                           std::pair{100, 7}, std::pair{37, 9}, std::pair{3, 5}, std::pair{4, 2}}) {
      const std::vector<float> w = ResampleWeights(in, out, filter);
      ASSERT_EQ(w.size(), static_cast<size_t>(in * out));
      for (int o = 0; o < out; ++o) {
        double sum = 0;
        for (int i = 0; i < in; ++i) {
          EXPECT_GE(w[o * in + i], 0.0f);
          sum += w[o * in + i];
          EXPECT_NEAR(w[o * in + i], w[(out - 1 - o) * in + (in - 1 - i)], 1e-6)
              << in << "->" << out << " mirror";
        }
        EXPECT_NEAR(sum, 1.0, 1e-6) << in << "->" << out << " row " << o;
      }
    }
  }
}

TEST(ResampleWeightsTest, AntialiasReachesEveryCellWhenDownsampling) {
  // Every input cell contributes to some output: nothing is lost between sample points.
  for (auto [in, out] : {std::pair{20, 7}, std::pair{100, 7}, std::pair{10, 3}, std::pair{37, 9}}) {
    const std::vector<float> w = ResampleWeights(in, out, config::BILINEAR_ANTIALIAS);
    for (int i = 0; i < in; ++i) {
      double column = 0;
      for (int o = 0; o < out; ++o) column += w[o * in + i];
      EXPECT_GT(column, 0.0) << in << "->" << out << " cell " << i;
    }
  }
  // Plain bilinear does skip cells: 100 -> 7 reads only 14 of them.
  const std::vector<float> w = ResampleWeights(100, 7, config::BILINEAR);
  int read = 0;
  for (int i = 0; i < 100; ++i) {
    bool any = false;
    for (int o = 0; o < 7; ++o) any |= w[o * 100 + i] > 0.0f;
    read += any ? 1 : 0;
  }
  EXPECT_EQ(read, 14);
}

TEST(ResampleWeightsTest, AntialiasEqualsBilinearWhenUpsampling) {
  EXPECT_EQ(ResampleWeights(3, 5, config::BILINEAR_ANTIALIAS),
            ResampleWeights(3, 5, config::BILINEAR));
}

TEST(GameWeightsTest, MatchResampleWeightsAndTaps) {
  for (auto filter : {config::BILINEAR_ANTIALIAS, config::BILINEAR}) {
    config::EnvConfig cfg;
    cfg.set_height(12);
    cfg.set_width(17);
    cfg.set_window(5);
    cfg.set_downsample(filter);
    auto game = MustGame(cfg);
    EXPECT_EQ(game->actor_obs_size(), 9 * 25);
    EXPECT_EQ(game->critic_obs_size(), 11 * 25);
    EXPECT_EQ(game->layout_size(), 12 * 17);
    const std::vector<float> rows = ResampleWeights(12, 5, filter);
    const std::vector<float> cols = ResampleWeights(17, 5, filter);
    for (int i = 0; i < 5; ++i) {
      const auto [r0, r1] = game->row_taps(i);
      for (int y = 0; y < 12; ++y) {
        EXPECT_EQ(game->row_weight(i, y), rows[i * 12 + y]);
        if (y < r0 || y >= r1) {
          EXPECT_EQ(rows[i * 12 + y], 0.0f) << "row tap " << i << " " << y;
        }
      }
      const auto [c0, c1] = game->col_taps(i);
      for (int x = 0; x < 17; ++x) {
        EXPECT_EQ(game->col_weight(i, x), cols[i * 17 + x]);
        if (x < c0 || x >= c1) {
          EXPECT_EQ(cols[i * 17 + x], 0.0f) << "col tap " << i << " " << x;
        }
      }
    }
  }
}

TEST(GameTest, ReadingReferenceCpm) {
  // Automatic: B + K max(S) / d_min^2.
  EXPECT_NEAR(MustGame(SmallConfig())->cpm_ref(), 50.0 + 0.015 * 1e9 / 100.0, 1e-6);
  config::EnvConfig cfg = SmallConfig();
  cfg.add_strength_values(1e8);
  EXPECT_NEAR(MustGame(cfg)->cpm_ref(), 15050.0, 1e-6);
  cfg.clear_strength_values();
  cfg.mutable_strength_range()->set_min(1e8);
  cfg.mutable_strength_range()->set_max(2e9);
  EXPECT_NEAR(MustGame(cfg)->cpm_ref(), 50.0 + 0.015 * 2e9 / 100.0, 1e-6);
  cfg.set_reading_ref_cpm(1234.0);
  EXPECT_DOUBLE_EQ(MustGame(cfg)->cpm_ref(), 1234.0);
}

//    x 0123456789
const char* const kCornerBoard = R"(
      0#........
      .1........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .........S
)";

TEST(LocalWindowTest, HandComputedWindowsAtTheCorner) {
  const config::EnvConfig cfg = SmallConfig(3, 2);
  auto state = MustState(cfg, MustBoard(kCornerBoard, Scenario::kReachable, 1e8));
  const Game& game = state->game();
  const float r0 = Normalised(game, state->last_reading(0));
  const float r1 = Normalised(game, state->last_reading(1));
  ASSERT_GT(r0, 0.0f);
  ASSERT_GT(r1, 0.0f);
  using V = std::vector<float>;

  // Agent 0 at (0, 0): the window covers x, y in -1..1.
  const V a0 = Actor(*state, 0);
  EXPECT_EQ(Plane(a0, kLocLocal, 3), (V{0, 0, 0, 0, 1, 0, 0, 0, 0}));
  EXPECT_EQ(Plane(a0, kLayoutLocal, 3), (V{1, 1, 1, 1, 0, 1, 1, 0, 0}));
  EXPECT_EQ(Plane(a0, kTeamLocal, 3), (V{0, 0, 0, 0, 0, 0, 0, 0, 1}));  // agent 1 at (1,1)
  EXPECT_EQ(Plane(a0, kVisitsLocal, 3), (V{0, 0, 0, 0, 1, 0, 0, 0, 1}));
  ExpectNearVec(Plane(a0, kReadingsLocal, 3), V{0, 0, 0, 0, r0, 0, 0, 0, r1}, "readings a0");

  // Agent 1 at (1, 1): the window covers x, y in 0..2, all on the grid.
  const V a1 = Actor(*state, 1);
  EXPECT_EQ(Plane(a1, kLocLocal, 3), (V{0, 0, 0, 0, 1, 0, 0, 0, 0}));
  EXPECT_EQ(Plane(a1, kLayoutLocal, 3), (V{0, 1, 0, 0, 0, 0, 0, 0, 0}));
  EXPECT_EQ(Plane(a1, kTeamLocal, 3), (V{1, 0, 0, 0, 0, 0, 0, 0, 0}));
  EXPECT_EQ(Plane(a1, kVisitsLocal, 3), (V{1, 0, 0, 0, 1, 0, 0, 0, 0}));
  ExpectNearVec(Plane(a1, kReadingsLocal, 3), V{r0, 0, 0, 0, r1, 0, 0, 0, 0}, "readings a1");

  // Agent 0 steps +y to (0, 1), agent 1 stays: visits (0,0) 1, (0,1) 1, (1,1) 2; max 2.
  state->ApplyActions(std::vector<int>{2, kActionIdle});
  ASSERT_EQ(state->agent_cell(0), (Cell{0, 1}));
  const float r0b = Normalised(game, state->last_reading(0));
  const float r1b = Normalised(game, state->last_reading(1));
  const V b0 = Actor(*state, 0);
  EXPECT_EQ(Plane(b0, kLocLocal, 3), (V{0, 0, 0, 0, 1, 0, 0, 0, 0}));
  EXPECT_EQ(Plane(b0, kLayoutLocal, 3), (V{1, 0, 1, 1, 0, 0, 1, 0, 0}));
  EXPECT_EQ(Plane(b0, kTeamLocal, 3), (V{0, 0, 0, 0, 0, 1, 0, 0, 0}));
  EXPECT_EQ(Plane(b0, kVisitsLocal, 3), (V{0, 0.5f, 0, 0, 0.5f, 1, 0, 0, 0}));
  // (0,0) keeps its latest (first) reading.
  ExpectNearVec(Plane(b0, kReadingsLocal, 3), V{0, r0, 0, 0, r0b, r1b, 0, 0, 0}, "readings b0");
}

TEST(LocalWindowTest, FarCornerWithWindowFive) {
  //    x 0123456789
  const std::string drawing = R"(
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ....S.....
      ........#.
      ......1...
      .......#.0
  )";
  const config::EnvConfig cfg = SmallConfig(5, 2);
  auto state = MustState(cfg, MustBoard(drawing, Scenario::kReachable, 1e8));
  using V = std::vector<float>;
  // Agent 0 at (9, 9): window x, y in 7..11.
  const V a0 = Actor(*state, 0);
  EXPECT_EQ(Plane(a0, kLayoutLocal, 5), (V{0, 1, 0, 1, 1,  //
                                           0, 0, 0, 1, 1,  //
                                           1, 0, 0, 1, 1,  //
                                           1, 1, 1, 1, 1,  //
                                           1, 1, 1, 1, 1}));
  V loc(25, 0.0f);
  loc[12] = 1.0f;
  EXPECT_EQ(Plane(a0, kLocLocal, 5), loc);
  // Agent 1 at (6, 8) is outside agent 0's window (x >= 7): the team window is empty.
  EXPECT_EQ(Plane(a0, kTeamLocal, 5), V(25, 0.0f));
  // Agent 1's window x 4..8, y 6..10 holds the source row, agent 0 is outside (x = 9).
  const V a1 = Actor(*state, 1);
  EXPECT_EQ(Plane(a1, kLayoutLocal, 5), (V{0, 0, 0, 0, 0,  //
                                           0, 0, 0, 0, 1,  //
                                           0, 0, 0, 0, 0,  //
                                           0, 0, 0, 1, 0,  //
                                           1, 1, 1, 1, 1}));
  EXPECT_EQ(Plane(a1, kTeamLocal, 5), V(25, 0.0f));
  // Critic: the source (4, 6) is at window row 0, column 0 of agent 1, outside agent 0's.
  const V c1 = Critic(*state, 1);
  V src(25, 0.0f);
  src[0] = 1.0f;
  EXPECT_EQ(Plane(c1, kSourceLocal, 5), src);
  EXPECT_EQ(Plane(Critic(*state, 0), kSourceLocal, 5), V(25, 0.0f));
}

TEST(TeamMapTest, OtherAgentsPerCellOverNMinusOne) {
  //    x 0123456789
  const std::string drawing = R"(
      ..........
      ..........
      ..........
      ..........
      ..........
      .....01...
      ..........
      ..........
      ..........
      .........S
  )";
  Board board = MustBoard(drawing, Scenario::kReachable, 1e8);
  board.agents.push_back({6, 5});  // agent 2 shares agent 1's cell
  const config::EnvConfig cfg = SmallConfig(3, 3);
  auto state = MustState(cfg, board);
  const int cells = 100;
  using V = std::vector<float>;
  // Agent 0 at (5,5) sees two others at (6,5): 2 / (N - 1) = 1.
  EXPECT_EQ(Plane(Actor(*state, 0), kTeamLocal, 3), (V{0, 0, 0, 0, 0, 1, 0, 0, 0}));
  // Agent 1 sees agent 2 in its own cell and agent 0 to its left: 1/2 each.
  EXPECT_EQ(Plane(Actor(*state, 1), kTeamLocal, 3), (V{0, 0, 0, 0.5f, 0.5f, 0, 0, 0, 0}));
  const V full1 = Full(*state, 1);
  for (int i = 0; i < cells; ++i) {
    const float expected = (i == 5 * 10 + 5 || i == 5 * 10 + 6) ? 0.5f : 0.0f;
    EXPECT_EQ(full1[kMapTeam * cells + i], expected) << i;
    EXPECT_EQ(full1[kMapLocation * cells + i], i == 5 * 10 + 6 ? 1.0f : 0.0f) << i;
  }
  const V full0 = Full(*state, 0);
  EXPECT_EQ(full0[kMapTeam * cells + 56], 1.0f);
  EXPECT_EQ(full0[kMapTeam * cells + 55], 0.0f);
  // Visits count the team: (6,5) was visited by two agents, the max; (5,5) by one.
  EXPECT_EQ(full0[kMapVisits * cells + 56], 1.0f);
  EXPECT_EQ(full0[kMapVisits * cells + 55], 0.5f);
}

TEST(VisitsMapTest, NormalisedByTheMaximum) {
  //    x 0123456789
  const std::string drawing = R"(
      0.........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      1........S
  )";
  auto state = MustState(SmallConfig(3, 2), MustBoard(drawing, Scenario::kReachable, 1e8));
  // Agent 0 idles three steps (4 readings at (0,0)); agent 1 walks +x along row 9.
  for (int t = 0; t < 3; ++t) state->ApplyActions(std::vector<int>{kActionIdle, 0});
  ASSERT_EQ(state->agent_cell(1), (Cell{3, 9}));
  EXPECT_EQ(state->visits({0, 0}), 4);
  const std::vector<float> full = Full(*state, 0);
  for (int y = 0; y < 10; ++y) {
    for (int x = 0; x < 10; ++x) {
      float expected = 0.0f;
      if (x == 0 && y == 0) expected = 1.0f;
      if (y == 9 && x <= 3) expected = 0.25f;
      EXPECT_FLOAT_EQ(full[kMapVisits * 100 + y * 10 + x], expected) << x << "," << y;
      EXPECT_FLOAT_EQ(full[kMapVisits * 100 + y * 10 + x],
                      static_cast<float>(state->visits({x, y})) / 4.0f);
    }
  }
}

TEST(VisitsMapTest, IdleAndFlagStepsAddNoVisitWhenCountIdleVisitsIsOff) {
  //    x 0123456789
  const std::string drawing = R"(
      0.........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      1........S
  )";
  config::EnvConfig cfg = SmallConfig(3, 2);
  cfg.set_count_idle_visits(false);
  auto state = MustState(cfg, MustBoard(drawing, Scenario::kReachable, 1e8));
  // Agent 0 idles, then raises a flag (no majority of 2 with one vote); agent 1 walks +x.
  state->ApplyActions(std::vector<int>{kActionIdle, 0});
  state->ApplyActions(std::vector<int>{kActionFlagUnreachable, 0});
  state->ApplyActions(std::vector<int>{kActionIdle, 0});
  ASSERT_FALSE(state->done());
  ASSERT_EQ(state->agent_cell(1), (Cell{3, 9}));
  EXPECT_EQ(state->visits({0, 0}), 1);  // the start cell's visit only
  // Readings are still taken where the agent stays.
  EXPECT_GE(state->last_reading(0), 0);
  const std::vector<float> full = Full(*state, 0);
  for (int y = 0; y < 10; ++y) {
    for (int x = 0; x < 10; ++x) {
      const bool visited = (x == 0 && y == 0) || (y == 9 && x <= 3);
      EXPECT_FLOAT_EQ(full[kMapVisits * 100 + y * 10 + x], visited ? 1.0f : 0.0f) << x << "," << y;
    }
  }
  // A move back onto a visited cell counts: agent 1 steps -x to (2, 9), its second visit.
  state->ApplyActions(std::vector<int>{kActionIdle, 4});
  ASSERT_EQ(state->agent_cell(1), (Cell{2, 9}));
  EXPECT_EQ(state->visits({2, 9}), 2);
  EXPECT_EQ(state->visits({0, 0}), 1);
}

TEST(ReadingsMapTest, AboveBackgroundMapsTheBackgroundToZero) {
  //    x 0123456789
  const std::string drawing = R"(
      0........S
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .........1
  )";
  config::EnvConfig cfg = SmallConfig(3, 2);
  cfg.set_readings_above_background(true);
  const Board board = MustBoard(drawing, Scenario::kReachable, 1e9);
  auto state = MustState(cfg, board, 7);
  const double ref = state->game().cpm_ref();
  const double log_b = std::log1p(50.0);
  for (int t = 0; t < 6; ++t) {
    const std::vector<float> full = Full(*state, 0);
    for (int a = 0; a < 2; ++a) {
      const Cell c = state->agent_cell(a);
      const double level = (std::log1p(static_cast<double>(state->last_reading(a))) - log_b) /
                           (std::log1p(ref) - log_b);
      ASSERT_NEAR(full[kMapReadings * 100 + c.y * 10 + c.x], std::clamp(level, 0.0, 1.0), 1e-6)
          << "t " << t << " agent " << a;
    }
    state->ApplyActions(std::vector<int>{0, 6});  // agent 0 along row 0, agent 1 up column 9
  }
  // Agent 1 stands at (9, 3), 150 m below the 1e9 source (mean 717 CPM): well above 0.
  const std::vector<float> full = Full(*state, 1);
  const Cell c1 = state->agent_cell(1);
  EXPECT_GT(full[kMapReadings * 100 + c1.y * 10 + c1.x], 0.1f);
  // With no source a reading is the background: at most a little above 0, often 0.
  std::string no_source = drawing;
  no_source[no_source.find('S')] = '.';
  auto bg = MustState(cfg, MustBoard(no_source, Scenario::kAbsent, 0.0), 8);
  int zeros = 0;
  for (int t = 0; t < 20; ++t) {
    const std::vector<float> f = Full(*bg, 0);
    for (int a = 0; a < 2; ++a) {
      const Cell c = bg->agent_cell(a);
      const float v = f[kMapReadings * 100 + c.y * 10 + c.x];
      EXPECT_LT(v, 0.07f) << "background reading " << bg->last_reading(a);
      zeros += v == 0.0f;
    }
    bg->ApplyActions(std::vector<int>{kActionIdle, kActionIdle});
  }
  EXPECT_GT(zeros, 10);  // Poisson(50) falls at or below 50 about half the time
}

TEST(ReadingsMapTest, LogNormalisedLatestReadingClampedToOne) {
  //    x 0123456789
  const std::string drawing = R"(
      0.........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .........1
  )";
  const Board board = MustBoard(drawing, Scenario::kAbsent, 0.0);
  {
    auto state = MustState(SmallConfig(3, 2), board, 5);
    const double ref = state->game().cpm_ref();
    ASSERT_NEAR(ref, 150050.0, 1e-6);
    std::vector<int64_t> latest(100, -1);
    for (int t = 0; t < 12; ++t) {
      for (int a = 0; a < 2; ++a) {
        const Cell c = state->agent_cell(a);
        latest[c.y * 10 + c.x] = state->last_reading(a);
      }
      const std::vector<float> full = Full(*state, 1);
      for (int i = 0; i < 100; ++i) {
        const float expected =
            latest[i] < 0
                ? 0.0f
                : static_cast<float>(std::log1p(static_cast<double>(latest[i])) / std::log1p(ref));
        ASSERT_NEAR(full[kMapReadings * 100 + i], expected, 1e-6) << "t " << t << " cell " << i;
      }
      // Agent 0 walks the diagonal, agent 1 walks up the right edge.
      state->ApplyActions(std::vector<int>{t < 8 ? 1 : kActionIdle, t < 8 ? 6 : kActionIdle});
    }
  }
  {
    // cpm_ref = 10 < the background of 50: every reading normalises to (clamped) 1.
    config::EnvConfig cfg = SmallConfig(3, 2);
    cfg.set_reading_ref_cpm(10.0);
    auto state = MustState(cfg, board, 6);
    ASSERT_GT(state->last_reading(0), 10);
    const std::vector<float> obs = Actor(*state, 0);
    EXPECT_EQ(obs[kReadingsLocal * 9 + 4], 1.0f);
    const std::vector<float> full = Full(*state, 0);
    EXPECT_EQ(full[kMapReadings * 100 + 0], 1.0f);
    EXPECT_EQ(full[kMapReadings * 100 + 99], 1.0f);
    EXPECT_EQ(full[kMapReadings * 100 + 50], 0.0f);  // never visited
  }
}

TEST(GlobalChannelTest, HandComputedLocationDownsample) {
  // 10 -> 5 antialias weights: edge row [3/7, 3/7, 1/7], inner rows [1/8, 3/8, 3/8, 1/8].
  //    x 0123456789
  const std::string drawing = R"(
      0.........
      ..........
      .1........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .........S
  )";
  auto state = MustState(SmallConfig(5, 2), MustBoard(drawing, Scenario::kReachable, 1e8));
  std::vector<float> expected0(25, 0.0f);
  expected0[0] = 9.0f / 49;  // (3/7)^2
  const std::vector<float> loc0 = Plane(Actor(*state, 0), kLocGlobal, 5);
  for (int k = 0; k < 25; ++k) EXPECT_NEAR(loc0[k], expected0[k], 1e-6) << k;
  // Agent 1 at (x 1, y 2): rows 1/7 (out 0), 3/8 (out 1); columns 3/7 (out 0), 1/8 (out 1).
  std::vector<float> expected1(25, 0.0f);
  expected1[0 * 5 + 0] = 3.0f / 49;
  expected1[0 * 5 + 1] = 1.0f / 56;
  expected1[1 * 5 + 0] = 9.0f / 56;
  expected1[1 * 5 + 1] = 3.0f / 64;
  const std::vector<float> loc1 = Plane(Actor(*state, 1), kLocGlobal, 5);
  for (int k = 0; k < 25; ++k) EXPECT_NEAR(loc1[k], expected1[k], 1e-6) << k;
  // Each agent's team map holds just the other one (N - 1 = 1).
  const std::vector<float> team0 = Plane(Actor(*state, 0), kTeamGlobal, 5);
  for (int k = 0; k < 25; ++k) EXPECT_NEAR(team0[k], expected1[k], 1e-6) << k;
}

TEST(GlobalChannelTest, WindowEqualToGridCopiesTheFullMaps) {
  config::EnvConfig cfg;
  cfg.set_height(11);
  cfg.set_width(11);
  cfg.set_window(11);
  cfg.set_num_agents(3);
  auto state = std::make_unique<State>(MustGame(cfg));
  Rng rng(3);
  std::vector<uint8_t> mask(kNumActions);
  std::vector<int> actions(3);
  for (uint64_t episode = 0; episode < 5; ++episode) {
    state->Reset(episode);
    for (int t = 0; t < 20 && !state->done(); ++t) {
      for (int a = 0; a < 3; ++a) {
        const std::vector<float> obs = Actor(*state, a);
        const std::vector<float> full = Full(*state, a);
        const int cells = 121;
        for (int i = 0; i < cells; ++i) {
          ASSERT_NEAR(obs[kLocGlobal * cells + i], full[kMapLocation * cells + i], 1e-6);
          ASSERT_NEAR(obs[kTeamGlobal * cells + i], full[kMapTeam * cells + i], 1e-6);
          ASSERT_NEAR(obs[kVisitsGlobal * cells + i], full[kMapVisits * cells + i], 1e-6);
          ASSERT_NEAR(obs[kReadingsGlobal * cells + i], full[kMapReadings * cells + i], 1e-6);
        }
      }
      for (int a = 0; a < 3; ++a) {
        state->LegalActionMask(a, mask);
        std::vector<double> weights(kNumActions, 0.0);
        for (int m = 0; m <= kActionIdle; ++m) weights[m] = mask[m];
        actions[a] = static_cast<int>(rng.Categorical(weights));
      }
      state->ApplyActions(actions);
    }
  }
}

// Every invariant of the observation tensors against the full maps of the same state.
void CheckObservations(const State& state) {
  const Game& game = state.game();
  const int n = game.window(), r = n / 2, nn = n * n;
  const int h = game.height(), w = game.width(), cells = h * w;
  const Board& board = state.board();
  std::vector<float> source_map(cells, 0.0f);
  if (board.has_source()) source_map[board.source.y * w + board.source.x] = 1.0f;
  const std::vector<double> source_global = Resample(game, source_map.data());
  std::vector<float> layout(cells, -1.0f);
  state.LayoutTensor(layout);
  for (int i = 0; i < cells; ++i) ASSERT_EQ(layout[i], board.obstacle[i] ? 1.0f : 0.0f);

  for (int agent = 0; agent < state.num_agents(); ++agent) {
    SCOPED_TRACE("agent " + std::to_string(agent));
    const std::vector<float> obs = Actor(state, agent);
    const std::vector<float> critic = Critic(state, agent);
    const std::vector<float> full = Full(state, agent);
    const Cell c = state.agent_cell(agent);
    for (float v : obs) {
      ASSERT_TRUE(std::isfinite(v));
      ASSERT_GE(v, 0.0f);
      ASSERT_LE(v, 1.0f);
    }
    for (float v : full) {
      ASSERT_GE(v, 0.0f);
      ASSERT_LE(v, 1.0f);
    }
    // Full maps: location one-hot, layout = obstacles.
    for (int i = 0; i < cells; ++i) {
      ASSERT_EQ(full[kMapLocation * cells + i], i == c.y * w + c.x ? 1.0f : 0.0f);
      ASSERT_EQ(full[kMapLayout * cells + i], layout[i]);
    }
    // Local windows.
    for (int a = 0; a < n; ++a) {
      for (int b = 0; b < n; ++b) {
        const int k = a * n + b;
        const int y = c.y - r + a, x = c.x - r + b;
        ASSERT_EQ(obs[kLocLocal * nn + k], (a == r && b == r) ? 1.0f : 0.0f);
        const bool outside = x < 0 || y < 0 || x >= w || y >= h;
        const int i = y * w + x;
        ASSERT_EQ(obs[kLayoutLocal * nn + k], outside ? 1.0f : full[kMapLayout * cells + i]);
        ASSERT_NEAR(obs[kTeamLocal * nn + k], outside ? 0.0f : full[kMapTeam * cells + i], 1e-6);
        ASSERT_NEAR(obs[kVisitsLocal * nn + k], outside ? 0.0f : full[kMapVisits * cells + i],
                    1e-6);
        ASSERT_NEAR(obs[kReadingsLocal * nn + k], outside ? 0.0f : full[kMapReadings * cells + i],
                    1e-6);
        const bool is_source = board.has_source() && !outside && board.source == Cell{x, y};
        ASSERT_EQ(critic[kSourceLocal * nn + k], is_source ? 1.0f : 0.0f);
      }
    }
    // Global channels: the resample of the full maps.
    const std::pair<int, int> globals[] = {{kLocGlobal, kMapLocation},
                                           {kTeamGlobal, kMapTeam},
                                           {kVisitsGlobal, kMapVisits},
                                           {kReadingsGlobal, kMapReadings}};
    for (auto [channel, map] : globals) {
      const std::vector<double> expected = Resample(game, full.data() + map * cells);
      for (int k = 0; k < nn; ++k)
        ASSERT_NEAR(obs[channel * nn + k], expected[k], 1e-5) << "channel " << channel;
    }
    // Critic = actor channels + the two source channels.
    for (int k = 0; k < kActorChannels * nn; ++k) ASSERT_EQ(critic[k], obs[k]) << k;
    for (int k = 0; k < nn; ++k)
      ASSERT_NEAR(critic[kSourceGlobal * nn + k], source_global[k], 1e-6);
    if (!board.has_source()) {
      for (int k = kActorChannels * nn; k < kCriticChannels * nn; ++k) ASSERT_EQ(critic[k], 0.0f);
    }
  }
}

struct RolloutCase {
  int height, width, window, agents;
  config::Downsample filter;
};

void PrintTo(const RolloutCase& c, std::ostream* os) {
  *os << c.height << "x" << c.width << " window " << c.window << " agents " << c.agents
      << (c.filter == config::BILINEAR ? " bilinear" : " antialias");
}

class ObservationRolloutTest : public ::testing::TestWithParam<RolloutCase> {};

TEST_P(ObservationRolloutTest, TensorsMatchFullMapsThroughEpisodes) {
  const RolloutCase& p = GetParam();
  config::EnvConfig cfg;
  cfg.set_height(p.height);
  cfg.set_width(p.width);
  cfg.set_window(p.window);
  cfg.set_num_agents(p.agents);
  cfg.set_downsample(p.filter);
  State state(MustGame(cfg));
  Rng rng(DeriveSeed(11, {static_cast<uint64_t>(p.height), static_cast<uint64_t>(p.window)}));
  std::vector<uint8_t> mask(kNumActions);
  std::vector<int> actions(p.agents);
  int checked = 0;
  bool saw_absent = false, saw_source = false;
  for (uint64_t episode = 0; episode < 12; ++episode) {
    state.Reset(DeriveSeed(99, {episode}));
    saw_absent |= !state.board().has_source();
    saw_source |= state.board().has_source();
    for (int t = 0; !state.done() && t < 40; ++t) {
      if (t % 4 == 0) {
        CheckObservations(state);
        if (::testing::Test::HasFatalFailure()) return;
        ++checked;
      }
      for (int a = 0; a < p.agents; ++a) {
        state.LegalActionMask(a, mask);
        std::vector<double> weights(kNumActions, 0.0);
        for (int m = 0; m < kNumActions; ++m) weights[m] = mask[m] * (m < kNumMoves ? 1.0 : 0.05);
        actions[a] = static_cast<int>(rng.Categorical(weights));
      }
      state.ApplyActions(actions);
    }
  }
  EXPECT_GT(checked, 20);
  EXPECT_TRUE(saw_absent);
  EXPECT_TRUE(saw_source);
}

INSTANTIATE_TEST_SUITE_P(Shapes, ObservationRolloutTest,
                         ::testing::Values(RolloutCase{20, 20, 7, 4, config::BILINEAR_ANTIALIAS},
                                           RolloutCase{20, 20, 7, 4, config::BILINEAR},
                                           RolloutCase{10, 10, 3, 2, config::BILINEAR_ANTIALIAS},
                                           RolloutCase{10, 10, 5, 2, config::BILINEAR},
                                           RolloutCase{12, 17, 5, 3, config::BILINEAR_ANTIALIAS},
                                           RolloutCase{30, 30, 9, 5, config::BILINEAR_ANTIALIAS}),
                         [](const ::testing::TestParamInfo<RolloutCase>& param_info) {
                           const RolloutCase& c = param_info.param;
                           return std::to_string(c.height) + "x" + std::to_string(c.width) + "_n" +
                                  std::to_string(c.window) + "_N" + std::to_string(c.agents) +
                                  (c.filter == config::BILINEAR ? "_bilinear" : "_antialias");
                         });

TEST(CriticTest, AbsentHasZeroSourceChannels) {
  //    x 0123456789
  const std::string drawing = R"(
      0.........
      .1........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
  )";
  auto state = MustState(SmallConfig(3, 2), MustBoard(drawing, Scenario::kAbsent, 0.0));
  for (int a = 0; a < 2; ++a) {
    const std::vector<float> critic = Critic(*state, a);
    const std::vector<float> actor = Actor(*state, a);
    ASSERT_EQ(critic.size(), 99u);
    EXPECT_TRUE(std::equal(actor.begin(), actor.end(), critic.begin()));
    for (int k = 81; k < 99; ++k) EXPECT_EQ(critic[k], 0.0f) << k;
  }
}

TEST(CriticTest, SourceChannelsWhenPresent) {
  //    x 0123456789
  const std::string drawing = R"(
      0.........
      .S........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .........1
  )";
  auto state = MustState(SmallConfig(5, 2), MustBoard(drawing, Scenario::kReachable, 1e8));
  const std::vector<float> critic = Critic(*state, 0);
  // Agent 0 at (0,0), source (1,1): window row 3, column 3.
  std::vector<float> local(25, 0.0f);
  local[3 * 5 + 3] = 1.0f;
  EXPECT_EQ(Plane(critic, kSourceLocal, 5), local);
  // Source global at (x 1, y 1): rows/cols 3/7 (out 0), 1/8 (out 1).
  std::vector<float> global(25, 0.0f);
  global[0] = 9.0f / 49;
  global[1] = 3.0f / 56;
  global[5] = 3.0f / 56;
  global[6] = 1.0f / 64;
  const std::vector<float> got = Plane(critic, kSourceGlobal, 5);
  for (int k = 0; k < 25; ++k) EXPECT_NEAR(got[k], global[k], 1e-6) << k;
  // Agent 1 at (9,9) has the source out of its window; the global channel is shared.
  const std::vector<float> critic1 = Critic(*state, 1);
  EXPECT_EQ(Plane(critic1, kSourceLocal, 5), std::vector<float>(25, 0.0f));
  EXPECT_EQ(Plane(critic1, kSourceGlobal, 5), got);
}

TEST(ActorTest, ChannelsWithoutReadingsDoNotDependOnTheSource) {
  // Two boards that differ only in where the source is: every actor channel that does not
  // hold readings is identical; only the critic's privileged channels tell them apart.
  //    x 0123456789
  const std::string drawing = R"(
      0.........
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .......S..
      ..........
      .........1
  )";
  const Board a = MustBoard(drawing, Scenario::kReachable, 1e8);
  Board b = a;
  b.source = {2, 0};
  auto sa = MustState(SmallConfig(5, 2), a);
  auto sb = MustState(SmallConfig(5, 2), b);
  for (int agent = 0; agent < 2; ++agent) {
    const std::vector<float> oa = Actor(*sa, agent), ob = Actor(*sb, agent);
    for (int ch : {kLocLocal, kLocGlobal, kTeamLocal, kTeamGlobal, kVisitsLocal, kVisitsGlobal,
                   kLayoutLocal})
      EXPECT_EQ(Plane(oa, ch, 5), Plane(ob, ch, 5)) << "channel " << ch;
    const std::vector<float> ca = Critic(*sa, agent), cb = Critic(*sb, agent);
    EXPECT_NE(Plane(ca, kSourceGlobal, 5), Plane(cb, kSourceGlobal, 5));
  }
  // Agent 0 at (0,0) has b's source (2,0) in its window, a's (7,7) not.
  std::vector<float> local(25, 0.0f);
  local[2 * 5 + 4] = 1.0f;
  EXPECT_EQ(Plane(Critic(*sb, 0), kSourceLocal, 5), local);
  EXPECT_EQ(Plane(Critic(*sa, 0), kSourceLocal, 5), std::vector<float>(25, 0.0f));
}

// A closed ring around the source at (3, 3), agent 0 at (0, 0) and agent 1 at (9, 9).
constexpr const char* kRingBoard = R"(
      0.........
      ..........
      ..###.....
      ..#S#.....
      ..###.....
      ..........
      ..........
      ..........
      ..........
      .........1
  )";

TEST(PocketChannelsTest, ShowWhatTheRingShutsInAndMoveTheSourceChannels) {
  const std::string drawing = kRingBoard;
  const Board board = MustBoard(drawing, Scenario::kUnreachable, 1e9);
  config::EnvConfig cfg = SmallConfig(7, 2);
  auto plain = MustState(cfg, board);
  cfg.set_observe_pockets(true);
  auto state = MustState(cfg, board);
  ASSERT_EQ(state->game().actor_channels(), 11);
  ASSERT_EQ(state->game().critic_channels(), 13);
  const int nn = 49;
  for (int a = 0; a < 2; ++a) {
    const std::vector<float> actor = Actor(*state, a), critic = Critic(*state, a);
    ASSERT_EQ(actor.size(), 11u * nn);
    ASSERT_EQ(critic.size(), 13u * nn);
    // The SPEC's nine channels are unchanged, and the critic sees all eleven.
    const std::vector<float> nine = Actor(*plain, a);
    EXPECT_TRUE(std::equal(nine.begin(), nine.end(), actor.begin()));
    EXPECT_TRUE(std::equal(actor.begin(), actor.end(), critic.begin()));
    // The only pocket is the source's cell (3, 3), so the pocket map resamples exactly as the
    // source does, and the source channels now come after the pockets.
    const std::vector<float> plain_critic = Critic(*plain, a);
    EXPECT_EQ(Plane(critic, 11, 7), Plane(plain_critic, kSourceLocal, 7));
    EXPECT_EQ(Plane(critic, 12, 7), Plane(plain_critic, kSourceGlobal, 7));
    EXPECT_EQ(Plane(actor, kPocketsGlobal, 7), Plane(plain_critic, kSourceGlobal, 7));
  }
  // Agent 0 at (0, 0): (3, 3) is window cell (6, 6); the cells off the grid are 0.
  std::vector<float> local(nn, 0.0f);
  local[6 * 7 + 6] = 1.0f;
  EXPECT_EQ(Plane(Actor(*state, 0), kPocketsLocal, 7), local);
  // Agent 1 at (9, 9) is too far to have it in its window.
  EXPECT_EQ(Plane(Actor(*state, 1), kPocketsLocal, 7), std::vector<float>(nn, 0.0f));

  // The same ring with a door shuts nothing in: both pocket channels are 0.
  Board door = board;
  door.obstacle[4 * 10 + 3] = 0;
  door.scenario = Scenario::kReachable;
  auto open = MustState(cfg, door);
  for (int a = 0; a < 2; ++a) {
    const std::vector<float> actor = Actor(*open, a);
    EXPECT_EQ(Plane(actor, kPocketsLocal, 7), std::vector<float>(nn, 0.0f));
    EXPECT_EQ(Plane(actor, kPocketsGlobal, 7), std::vector<float>(nn, 0.0f));
  }
}

TEST(CriticTest, StateChannelsGiveDistanceTimeAndScenario) {
  const std::string drawing = kRingBoard;
  config::EnvConfig cfg = SmallConfig(5, 2);
  cfg.set_max_steps(40);
  auto plain = MustState(cfg, MustBoard(drawing, Scenario::kUnreachable, 1e9));
  cfg.set_critic_state_channels(true);
  const int nn = 25;
  const auto constant = [&](const std::vector<float>& critic, int c) {
    const std::vector<float> plane = Plane(critic, c, 5);
    if (plane.empty()) return -1.0f;
    const float first = plane.front();
    for (float v : plane) EXPECT_EQ(v, first) << "channel " << c;
    return first;
  };
  {
    // Unreachable: the Euclidean distance in cells from the nearer agent, (0, 0) to (3, 3).
    auto state = MustState(cfg, MustBoard(drawing, Scenario::kUnreachable, 1e9));
    ASSERT_EQ(state->game().critic_channels(), kCriticChannels + kCriticStateChannels);
    ASSERT_EQ(state->game().actor_channels(), kActorChannels);
    for (int t = 0; t < 3; ++t) {
      const std::vector<float> critic = Critic(*state, 1), before = Critic(*plain, 1);
      ASSERT_EQ(critic.size(), 15u * nn);
      // The first eleven channels are the SPEC's.
      EXPECT_TRUE(std::equal(before.begin(), before.end(), critic.begin()));
      const Cell a0 = state->agent_cell(0), a1 = state->agent_cell(1);
      const double d = std::min(std::hypot(a0.x - 3, a0.y - 3), std::hypot(a1.x - 3, a1.y - 3));
      EXPECT_FLOAT_EQ(constant(critic, 11), static_cast<float>(d / 20.0));
      EXPECT_FLOAT_EQ(constant(critic, 12), static_cast<float>(t) / 40.0f);
      EXPECT_EQ(constant(critic, 13), 0.0f);
      EXPECT_EQ(constant(critic, 14), 1.0f);
      state->ApplyActions(std::vector<int>{0, kActionIdle});  // agent 0 steps along row 0
      plain->ApplyActions(std::vector<int>{0, kActionIdle});
    }
  }
  {
    // Reachable (a door in the ring): the BFS distance in cells.
    Board board = MustBoard(drawing, Scenario::kUnreachable, 1e9);
    board.obstacle[4 * 10 + 3] = 0;
    board.scenario = Scenario::kReachable;
    auto state = MustState(cfg, board);
    const std::vector<float> critic = Critic(*state, 0);
    // The path must go round the ring to its door, so it is longer than the straight line.
    EXPECT_FLOAT_EQ(constant(critic, 11), static_cast<float>(state->min_distance() / 20.0));
    EXPECT_GT(state->min_distance(), std::hypot(3.0, 3.0));
    EXPECT_EQ(constant(critic, 13), 1.0f);
    EXPECT_EQ(constant(critic, 14), 0.0f);
    // The actor never sees them.
    EXPECT_EQ(Actor(*state, 0).size(), static_cast<size_t>(kActorChannels * nn));
  }
  {
    std::string no_source = drawing;
    no_source[no_source.find('S')] = '.';
    auto state = MustState(cfg, MustBoard(no_source, Scenario::kAbsent, 0.0));
    const std::vector<float> critic = Critic(*state, 0);
    EXPECT_EQ(constant(critic, 11), 0.0f);
    EXPECT_EQ(constant(critic, 13), 0.0f);
    EXPECT_EQ(constant(critic, 14), 0.0f);
  }
}

TEST(TeamFlagChannelsTest, ShowTheTeammatesLastFlagsAndTheClockAfterThePockets) {
  std::string drawing = kRingBoard;
  drawing[drawing.find('S')] = '.';
  config::EnvConfig cfg = SmallConfig(5, 4);
  cfg.set_max_steps(20);
  cfg.set_observe_pockets(true);
  Board board = MustBoard(drawing, Scenario::kAbsent, 0.0);
  board.agents = {{0, 0}, {9, 9}, {9, 0}, {0, 9}};
  auto plain = MustState(cfg, board);
  cfg.set_observe_team_flags(true);
  cfg.set_observe_time(true);
  cfg.set_critic_state_channels(true);
  auto state = MustState(cfg, board);
  ASSERT_EQ(state->game().actor_channels(), 14);
  ASSERT_EQ(state->game().critic_channels(), 20);
  const std::vector<std::string> names = Game::ActorChannelNames(cfg);
  ASSERT_EQ(names.size(), 14u);
  EXPECT_EQ(names[11], "flags_no_target");
  EXPECT_EQ(names[12], "flags_unreachable");
  EXPECT_EQ(names[13], "time");
  EXPECT_EQ(Game::CriticChannelNames(cfg)[14], "source_local");
  // Each new plane is one value everywhere: (flags 9, flags 10, time) of `agent`.
  const auto planes = [&](int agent) {
    const std::vector<float> actor = Actor(*state, agent), eleven = Actor(*plain, agent);
    EXPECT_TRUE(std::equal(eleven.begin(), eleven.end(), actor.begin()));
    const std::vector<float> critic = Critic(*state, agent);
    EXPECT_TRUE(std::equal(actor.begin(), actor.end(), critic.begin()));
    std::array<float, 3> v{};
    for (int c = 0; c < 3; ++c) {
      const std::vector<float> plane = Plane(actor, 11 + c, 5);
      v[c] = plane.front();
      for (float x : plane) EXPECT_EQ(x, v[c]) << "channel " << 11 + c;
    }
    return v;
  };
  for (int a = 0; a < 4; ++a) EXPECT_EQ(planes(a), (std::array<float, 3>{0, 0, 0}));
  // Agents 0 and 1 flag "no target", agent 2 "unreachable": no majority of 3 either way.
  const std::vector<int> flags = {kActionFlagNoTarget, kActionFlagNoTarget, kActionFlagUnreachable,
                                  kActionIdle};
  state->ApplyActions(flags);
  plain->ApplyActions(flags);
  ASSERT_FALSE(state->done());
  // An agent's own flag is not counted: agent 0 sees one of three teammates on "no target".
  EXPECT_EQ(planes(0), (std::array<float, 3>{1.0f / 3, 1.0f / 3, 1.0f / 20}));
  EXPECT_EQ(planes(2), (std::array<float, 3>{2.0f / 3, 0, 1.0f / 20}));
  EXPECT_EQ(planes(3), (std::array<float, 3>{2.0f / 3, 1.0f / 3, 1.0f / 20}));
  // Only the last step counts: after a step of idling every flag plane is 0 again.
  const std::vector<int> idle(4, kActionIdle);
  state->ApplyActions(idle);
  plain->ApplyActions(idle);
  for (int a = 0; a < 4; ++a) EXPECT_EQ(planes(a), (std::array<float, 3>{0, 0, 2.0f / 20}));
  // A new episode starts with no flags and the clock at 0.
  state->ApplyActions(flags);
  ASSERT_TRUE(state->ResetFromBoard(board, 7).ok());
  ASSERT_TRUE(plain->ResetFromBoard(board, 7).ok());
  for (int a = 0; a < 4; ++a) EXPECT_EQ(planes(a), (std::array<float, 3>{0, 0, 0}));
}

// env.observe_team_reading: one constant plane after the clock, the strongest latest reading
// level among the agent's teammates (its own does not count).
TEST(TeamReadingChannelTest, IsTheStrongestTeammateReadingWithoutTheAgentsOwn) {
  config::EnvConfig cfg = SmallConfig(5, 3);
  cfg.set_observe_team_flags(true);
  cfg.set_observe_time(true);
  cfg.set_observe_team_reading(true);
  Board board = MustBoard(kCornerBoard, Scenario::kReachable, 1e9);
  board.agents = {{0, 0}, {8, 8}, {7, 9}};  // two of them near the source, one far
  auto state = MustState(cfg, board, 3);
  ASSERT_EQ(state->game().actor_channels(), 13);
  const std::vector<std::string> names = Game::ActorChannelNames(cfg);
  EXPECT_EQ(names.back(), "team_best_reading");
  EXPECT_EQ(Game::CriticChannelNames(cfg)[13], "source_local");
  const auto plane = [&](int agent) {
    const std::vector<float> p = Plane(Actor(*state, agent), 12, 5);
    for (float x : p) EXPECT_EQ(x, p.front());
    return p.front();
  };
  const auto level = [&](int agent) {  // the readings map at the agent's own cell
    const Cell c = state->agent_cell(agent);
    return Full(*state, agent)[kMapReadings * 100 + c.y * 10 + c.x];
  };
  for (int step = 0; step < 3; ++step) {
    for (int a = 0; a < 3; ++a) {
      float best = 0.0f;
      for (int b = 0; b < 3; ++b)
        if (b != a) best = std::max(best, level(b));
      EXPECT_EQ(plane(a), best) << "agent " << a << " step " << step;
    }
    state->ApplyActions(std::vector<int>{kActionIdle, kActionIdle, kActionIdle});
  }
  // The far agent sees the strong reading of a teammate by the source, stronger than its own.
  EXPECT_GT(plane(0), level(0));
  EXPECT_GT(plane(0), 0.0f);
}

// env.observe_source_belief: four channels after the others, the team's posterior of the source
// from every reading of the episode. The ring of kRingBoard with an agent in each corner.
constexpr const char* kRingFourBoard = R"(
      0........1
      ..........
      ..###.....
      ..#S#.....
      ..###.....
      ..........
      ..........
      ..........
      ..........
      2........3
  )";

struct BeliefPlanes {
  std::vector<float> local, global;
  float absent = -1.0f, unreachable = -1.0f;
};

BeliefPlanes Belief(const State& state, int agent) {
  const int n = state.game().window(), first = state.game().actor_channels() - kBeliefChannels;
  const std::vector<float> obs = Actor(state, agent);
  BeliefPlanes out{Plane(obs, first, n), Plane(obs, first + 1, n)};
  const std::vector<float> absent = Plane(obs, first + 2, n), pocket = Plane(obs, first + 3, n);
  for (float x : absent) EXPECT_EQ(x, absent.front());
  for (float x : pocket) EXPECT_EQ(x, pocket.front());
  out.absent = absent.front();
  out.unreachable = pocket.front();
  return out;
}

void Idle(State& state, int steps) {
  for (int t = 0; t < steps; ++t)
    state.ApplyActions(std::vector<int>(state.num_agents(), kActionIdle));
}

config::EnvConfig BeliefConfig() {
  config::EnvConfig cfg = SmallConfig(7, 4);
  cfg.set_observe_time(true);
  cfg.set_observe_source_belief(true);
  return cfg;
}

TEST(BeliefChannelsTest, ComeLastWithTheirNamesAndLeaveTheOtherChannelsAlone) {
  config::EnvConfig cfg = BeliefConfig();
  const Board board = MustBoard(kRingFourBoard, Scenario::kUnreachable, 1e9);
  auto state = MustState(cfg, board, 5);
  ASSERT_EQ(state->game().actor_channels(), 14);
  const std::vector<std::string> names = Game::ActorChannelNames(cfg);
  EXPECT_EQ(std::vector<std::string>(names.end() - 4, names.end()),
            (std::vector<std::string>{"belief_local", "belief_global", "belief_absent",
                                      "belief_unreachable"}));
  EXPECT_EQ(Game::CriticChannelNames(cfg)[14], "source_local");
  cfg.set_observe_source_belief(false);
  auto plain = MustState(cfg, board, 5);
  for (int t = 0; t < 3; ++t) {
    for (int a = 0; a < 4; ++a) {
      const std::vector<float> with = Actor(*state, a), without = Actor(*plain, a);
      EXPECT_TRUE(std::equal(without.begin(), without.end(), with.begin())) << "agent " << a;
      const std::vector<float> critic = Critic(*state, a), plain_critic = Critic(*plain, a);
      // The critic's own channels follow the actor's, the belief included.
      EXPECT_TRUE(std::equal(with.begin(), with.end(), critic.begin()));
      EXPECT_TRUE(std::equal(plain_critic.begin() + without.size(), plain_critic.end(),
                             critic.begin() + with.size()));
    }
    Idle(*state, 1);
    Idle(*plain, 1);
  }
}

TEST(BeliefChannelsTest, ASourceShutInTheRingIsBelievedUnreachableAtItsCell) {
  const Board board = MustBoard(kRingFourBoard, Scenario::kUnreachable, 1e9);
  auto state = MustState(BeliefConfig(), board, 5);
  Idle(*state, 5);
  const BeliefPlanes b = Belief(*state, 0);
  EXPECT_GT(b.unreachable, 0.99f);
  EXPECT_LT(b.absent, 1e-3f);
  // Agent 0 at (0, 0): the source's cell (3, 3) is window cell (6, 6), and it is the peak.
  EXPECT_EQ(b.local[6 * 7 + 6], 1.0f);
  for (int k = 0; k < 48; ++k) EXPECT_LT(b.local[k], 1.0f) << "window cell " << k;
  // Off the grid the local window is 0, and obstacles hold no source.
  EXPECT_EQ(b.local[0], 0.0f);
  EXPECT_EQ(b.local[5 * 7 + 5], 0.0f);  // (2, 2), the ring
  // The same source with 8 strengths of a range instead of the set: the same verdict.
  config::EnvConfig range = BeliefConfig();
  range.mutable_strength_range()->set_min(1e8);
  range.mutable_strength_range()->set_max(1e9);
  auto ranged = MustState(range, board, 5);
  Idle(*ranged, 5);
  EXPECT_GT(Belief(*ranged, 0).unreachable, 0.99f);
}

TEST(BeliefChannelsTest, AnOpenRingHasNoPocketAndTheVisitedCellsHoldNoReachableSource) {
  Board board = MustBoard(kRingFourBoard, Scenario::kUnreachable, 1e9);
  board.obstacle[4 * 10 + 3] = 0;  // a door below the source
  board.scenario = Scenario::kReachable;
  auto state = MustState(BeliefConfig(), board, 5);
  Idle(*state, 3);
  BeliefPlanes b = Belief(*state, 0);
  EXPECT_EQ(b.unreachable, 0.0f);  // no pocket: no unreachable source can be believed
  EXPECT_LT(b.absent, 1e-3f);
  EXPECT_EQ(b.local[6 * 7 + 6], 1.0f);
  EXPECT_EQ(b.local[3 * 7 + 3], 0.0f);  // the agent's own cell: it stands there, no source
  // Agent 0 walks right along row 0: every cell it has stood on drops out of the belief.
  for (int t = 0; t < 3; ++t)
    state->ApplyActions(std::vector<int>{0, kActionIdle, kActionIdle, kActionIdle});
  b = Belief(*state, 0);  // now at (3, 0): window x 0..6, the path is window row 3, x 0..3
  for (int x = 0; x <= 3; ++x) EXPECT_EQ(b.local[3 * 7 + x], 0.0f) << "x " << x;
  EXPECT_EQ(b.local[6 * 7 + 3], 1.0f);  // the source (3, 3), still the peak
}

TEST(BeliefChannelsTest, BackgroundReadingsMakeNoSourceLikelyAndTheWeightsAreThePrior) {
  std::string drawing = kRingFourBoard;
  drawing[drawing.find('S')] = '.';
  const Board board = MustBoard(drawing, Scenario::kAbsent, 0.0);
  config::EnvConfig cfg = BeliefConfig();
  auto state = MustState(cfg, board, 5);
  // At the start one background reading each: a strong source near an agent is ruled out, a
  // weak one far off not yet; the first planes follow the prior of 1:1:1.
  const float first = Belief(*state, 0).absent;
  EXPECT_GT(first, 0.05f);
  Idle(*state, 30);
  const BeliefPlanes b = Belief(*state, 0);
  EXPECT_GT(b.absent, 0.95f);
  EXPECT_GT(b.absent, first);
  EXPECT_LT(b.unreachable, 0.05f);
  // No weight on "absent": the same readings cannot make it likely.
  cfg.mutable_scenario_weights()->set_absent(0.0);
  auto no_absent = MustState(cfg, board, 5);
  Idle(*no_absent, 30);
  EXPECT_EQ(Belief(*no_absent, 0).absent, 0.0f);
}

// The belief after a long walk equals the posterior computed here from the walk's readings, by
// the SPEC's reading model written out afresh: the agents idle at times and come back (readings
// at a cell read at before) and read at more cells than the state keeps gain rows for (64).
TEST(BeliefChannelsTest, ALongWalkGivesThePosteriorOfItsReadings) {
  constexpr const char* kDrawing = R"(
      0........1
      ..........
      ..##......
      ..........
      .....#....
      .....#....
      ..........
      .......##.
      ..........
      2........3
  )";
  const Board board = MustBoard(kDrawing, Scenario::kAbsent, 0.0);
  config::EnvConfig cfg = BeliefConfig();
  cfg.set_max_steps(200);
  // Weak sources, so that the background readings leave many cells in doubt.
  cfg.clear_strength_values();
  cfg.add_strength_values(1e6);
  cfg.add_strength_values(4e6);
  // An episode on another layout first: what the state keeps of it must not leak into this one.
  std::string ring = kRingFourBoard;
  ring[ring.find('S')] = '.';
  auto state = MustState(cfg, MustBoard(ring, Scenario::kAbsent, 0.0), 11);
  for (int step = 0; step < 6; ++step)
    state->ApplyActions(
        std::vector<int>{2, 2, 6, 6});  // +y from the top corners, -y from the bottom
  ASSERT_TRUE(state->ResetFromBoard(board, 11).ok());
  const Game& game = state->game();
  const int w = game.width(), cells = game.num_cells();
  struct Reading {
    Cell at;
    double cpm;
  };
  std::vector<Reading> readings;
  std::vector<bool> stood(cells, false);
  std::vector<int> read_at(cells, 0);
  const auto record = [&] {
    for (int a = 0; a < state->num_agents(); ++a) {
      const Cell c = state->agent_cell(a);
      readings.push_back({c, static_cast<double>(state->last_reading(a))});
      stood[c.y * w + c.x] = true;
      ++read_at[c.y * w + c.x];
    }
  };
  record();
  Rng rng(3);
  std::vector<uint8_t> legal(kNumActions);
  for (int step = 0; step < 120; ++step) {
    std::vector<int> actions;
    for (int a = 0; a < state->num_agents(); ++a) {
      state->LegalActionMask(a, legal);
      int action = kActionIdle;
      if (rng.Uniform() > 0.3) {
        do action = static_cast<int>(rng.Uniform() * 8.0);
        while (legal[action] == 0);
      }
      actions.push_back(action);
    }
    state->ApplyActions(actions);
    ASSERT_FALSE(state->done()) << "step " << step;
    record();
  }
  const auto distinct = std::count_if(read_at.begin(), read_at.end(), [](int n) { return n > 0; });
  const auto again = std::count_if(read_at.begin(), read_at.end(), [](int n) { return n > 1; });
  ASSERT_GT(distinct, 64);
  ASSERT_GT(again, 20);
  ASSERT_LT(distinct, 90);  // cells are left to hold the source

  // Log-likelihood of no source and of a source of each strength at each cell, then the prior:
  // the weights 1:1:1, a reachable source uniform over the free cells nobody stood on (no
  // pocket on this board), each strength alike.
  const GridView grid(game.height(), w, board.obstacle);
  const std::vector<double>& strengths = game.strengths();
  const double bg = cfg.background_cpm();
  double log_absent = std::log(1.0);
  for (const Reading& r : readings) log_absent += r.cpm * std::log(bg) - bg;
  const double kNone = -std::numeric_limits<double>::infinity();
  std::vector<double> value(cells, kNone);
  int open = 0;
  for (int i = 0; i < cells; ++i) open += board.obstacle[i] == 0 && !stood[i] ? 1 : 0;
  double best_cell = kNone;
  for (int i = 0; i < cells; ++i) {
    if (board.obstacle[i] != 0 || stood[i]) continue;
    const Cell c{i % w, i / w};
    std::vector<double> loglik(strengths.size(), 0.0);
    for (const Reading& r : readings) {
      const double d = cfg.cell_size_m() * std::hypot(r.at.x - c.x, r.at.y - c.y);
      const double r_m = std::max(d, cfg.min_distance_m());
      const double g = cfg.detector_k() *
                       std::exp(-cfg.attenuation_mu() * ObstaclesOnSegment(grid, r.at, c)) /
                       (r_m * r_m);
      for (size_t j = 0; j < strengths.size(); ++j) {
        const double lambda = bg + strengths[j] * g;
        loglik[j] += r.cpm * std::log(lambda) - lambda;
      }
    }
    double top = kNone;
    for (double l : loglik) top = std::max(top, l);
    double sum = 0.0;
    for (double l : loglik) sum += std::exp(l - top);
    value[i] = std::log(1.0 / (open * static_cast<double>(strengths.size()))) + top + std::log(sum);
    best_cell = std::max(best_cell, value[i]);
  }
  const double best = std::max(best_cell, log_absent);
  double total = std::exp(log_absent - best);
  for (double v : value) total += v == kNone ? 0.0 : std::exp(v - best);
  // So many background readings make "no source" all but certain; the map's shape is the test.
  const double p_absent = std::exp(log_absent - best) / total;

  const int n = game.window(), half = n / 2;
  int compared = 0, lit = 0;
  for (int a = 0; a < state->num_agents(); ++a) {
    const BeliefPlanes b = Belief(*state, a);
    EXPECT_NEAR(b.absent, p_absent, 1e-5) << "agent " << a;
    const Cell at = state->agent_cell(a);
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        const int gx = at.x - half + x, gy = at.y - half + y;
        if (gx < 0 || gy < 0 || gx >= w || gy >= game.height()) continue;
        const double v = value[gy * w + gx];
        const double expected = v == kNone ? 0.0 : std::exp(v - best_cell);
        // Relative: the map's values span many orders of magnitude below its peak of 1.
        EXPECT_NEAR(b.local[y * n + x], expected, 1e-5 * expected + 1e-37)
            << "agent " << a << " cell (" << gx << ", " << gy << ")";
        ++compared;
        lit += expected > 1e-30 && expected < 0.999 ? 1 : 0;
      }
  }
  EXPECT_GT(compared, 100);
  EXPECT_GT(lit, 3);
}

// model.flag_belief_threshold: the policy masks the flags its belief rules out, and only those.
TEST(BeliefChannelsTest, TheFlagRuleMasksTheFlagsTheBeliefRulesOut) {
  const config::EnvConfig cfg = BeliefConfig();
  const Board shut = MustBoard(kRingFourBoard, Scenario::kUnreachable, 1e9);
  Board open = shut;
  open.obstacle[4 * 10 + 3] = 0;
  open.scenario = Scenario::kReachable;
  const auto mask_of = [&](const State& state, double threshold, const config::EnvConfig& c) {
    std::array<uint8_t, kNumActions> mask;
    state.LegalActionMask(0, mask);
    const std::vector<float> obs = Actor(state, 0);
    Game::MaskFlagsByBelief(c, obs.data(), mask.data(), threshold);
    return mask;
  };
  auto in_ring = MustState(cfg, shut, 5);
  auto by_door = MustState(cfg, open, 5);
  Idle(*in_ring, 5);
  Idle(*by_door, 5);
  // Shut in: "unreachable" stays, "no target" goes; in the open both go; the moves stay.
  std::array<uint8_t, kNumActions> m = mask_of(*in_ring, 0.01, cfg);
  EXPECT_EQ(m[kActionFlagUnreachable], 1);
  EXPECT_EQ(m[kActionFlagNoTarget], 0);
  EXPECT_EQ(m[kActionIdle], 1);
  m = mask_of(*by_door, 0.01, cfg);
  EXPECT_EQ(m[kActionFlagUnreachable], 0);
  EXPECT_EQ(m[kActionFlagNoTarget], 0);
  // A threshold of 0 masks nothing.
  m = mask_of(*by_door, 0.0, cfg);
  EXPECT_EQ(m[kActionFlagUnreachable], 1);
  EXPECT_EQ(m[kActionFlagNoTarget], 1);
  // No source on the board: after enough background readings "no target" stays.
  std::string drawing = kRingFourBoard;
  drawing[drawing.find('S')] = '.';
  auto empty = MustState(cfg, MustBoard(drawing, Scenario::kAbsent, 0.0), 5);
  Idle(*empty, 30);
  m = mask_of(*empty, 0.01, cfg);
  EXPECT_EQ(m[kActionFlagNoTarget], 1);
  EXPECT_EQ(m[kActionFlagUnreachable], 0);
}

TEST(ObservedAsTest, APolicysObservationSettingsChangeTheEncodingNotTheEpisodes) {
  config::EnvConfig problem;  // the SPEC problem, SPEC observations
  config::EnvConfig policy = problem;
  policy.add_strength_values(2e9);  // another problem: only its cpm_ref may cross over
  policy.set_max_obstacles(1);
  policy.set_readings_above_background(true);
  policy.set_count_idle_visits(false);
  policy.set_observe_pockets(true);
  policy.set_observe_team_flags(true);
  policy.set_observe_time(true);
  policy.set_observe_source_belief(true);
  policy.set_critic_state_channels(true);
  policy.set_downsample(config::BILINEAR);
  auto observed = ObservedAs(problem, policy);
  ASSERT_TRUE(observed.ok()) << observed.status().ToString();
  // The observation fields are the policy's, the readings scaled by its Game's cpm_ref ...
  EXPECT_TRUE(observed->readings_above_background());
  EXPECT_FALSE(observed->count_idle_visits());
  EXPECT_TRUE(observed->observe_pockets() && observed->observe_team_flags() &&
              observed->observe_time() && observed->observe_source_belief() &&
              observed->critic_state_channels());
  EXPECT_EQ(observed->downsample(), config::BILINEAR);
  auto policy_game = Game::Create(policy);
  ASSERT_TRUE(policy_game.ok());
  EXPECT_EQ(observed->reading_ref_cpm(), (*policy_game)->cpm_ref());
  // ... and everything else the problem's.
  EXPECT_EQ(observed->max_obstacles(), problem.max_obstacles());
  EXPECT_EQ(observed->strength_values_size(), 0);

  auto a = Game::Create(problem);
  auto b = Game::Create(*observed);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NE((*a)->actor_obs_size(), (*b)->actor_obs_size());
  Rng rng(9);
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    State sa(*a), sb(*b);
    sa.Reset(seed);
    sb.Reset(seed);
    ASSERT_EQ(sa.ToAscii(), sb.ToAscii()) << "seed " << seed;
    ASSERT_EQ(sa.scenario(), sb.scenario());
    ASSERT_EQ(sa.board().strength, sb.board().strength);
    std::vector<int> actions(sa.num_agents());
    while (!sa.done()) {
      ASSERT_FALSE(sb.done());
      for (int i = 0; i < sa.num_agents(); ++i) {
        do {
          actions[i] = static_cast<int>(rng.UniformInt(kNumActions));
        } while (!sa.IsLegal(i, actions[i]) || actions[i] >= kActionFlagNoTarget);
        ASSERT_TRUE(sb.IsLegal(i, actions[i]));
      }
      sa.ApplyActions(actions);
      sb.ApplyActions(actions);
      ASSERT_EQ(sa.reward(), sb.reward()) << "seed " << seed << " step " << sa.step();
      for (int i = 0; i < sa.num_agents(); ++i)
        ASSERT_EQ(sa.last_reading(i), sb.last_reading(i)) << "seed " << seed;
    }
    ASSERT_TRUE(sb.done());
  }
  policy.set_height(5);  // a policy config that does not validate is named as such
  EXPECT_FALSE(ObservedAs(problem, policy).ok());
}

}  // namespace
}  // namespace locus::env
