// Readings: the mean reading lambda = B + K S exp(-mu k) / max(d, d_min)^2 on hand-drawn boards,
// and the sampled readings' Poisson statistics.
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/proto/config.pb.h"
#include "env/ascii.h"
#include "env/game.h"
#include "env/grid.h"
#include "env/state.h"
#include "env/types.h"
#include "tests/env/env_test_util.h"

namespace locus::env {
namespace {

config::EnvConfig ReadingConfig(int num_agents = 2) {
  config::EnvConfig cfg;
  cfg.set_height(10);
  cfg.set_width(10);
  cfg.set_window(3);
  cfg.set_num_agents(num_agents);
  return cfg;
}

using test_util::MustBoard;
using test_util::MustState;

// The SPEC formula, with the obstacle count k given by hand.
double Lambda(const config::EnvConfig& cfg, double strength, Cell source, Cell p, int k) {
  const double d = cfg.cell_size_m() * std::hypot(p.x - source.x, p.y - source.y);
  const double r = std::max(d, cfg.min_distance_m());
  return cfg.background_cpm() +
         cfg.detector_k() * strength * std::exp(-cfg.attenuation_mu() * k) / (r * r);
}

//    x 0123456789
const char* const kBoard = R"(
      ..........
      ..........
      ..S.#.#...
      .#..#.....
      ...#......
      ..........
      ..#.......
      ..........
      ..........
      0........1
)";

struct LineCase {
  Cell cell;
  int k;  // obstacles on the segment to the source (2, 2), counted by hand
  const char* what;
};

const LineCase kLineCases[] = {
    {{2, 2}, 0, "on the source: d = 0 < d_min"},
    {{1, 2}, 0, "orthogonal neighbour"},
    {{3, 2}, 0, "orthogonal neighbour, towards the wall"},
    {{1, 1}, 0, "diagonal neighbour"},
    {{5, 2}, 1, "behind (4,2)"},
    {{7, 2}, 2, "behind (4,2) and (6,2)"},
    {{2, 8}, 1, "below, behind (2,6)"},
    {{0, 4}, 1, "diagonal through (1,3)"},
    {{5, 5}, 0, "diagonal between side cells (4,3) and (3,4), crossing neither"},
    {{6, 4}, 1, "2:1 slope crossing (4,3)"},
    {{9, 9}, 0, "far corner"},
    {{0, 9}, 0, "other corner"},
};

TEST(MeanReadingTest, MatchesFormulaOnHandDrawnBoard) {
  const config::EnvConfig cfg = ReadingConfig();
  const Board board = MustBoard(kBoard, Scenario::kReachable, 1e8);
  ASSERT_EQ(board.source, (Cell{2, 2}));
  auto state = MustState(cfg, board);
  for (const LineCase& c : kLineCases) {
    const double expected = Lambda(cfg, 1e8, {2, 2}, c.cell, c.k);
    EXPECT_NEAR(state->MeanReading(c.cell), expected, 1e-9 * expected) << c.what;
  }
}

TEST(MeanReadingTest, HandComputedNumbers) {
  // Defaults: B = 50, K = 0.015, mu = 0.1, d_min = 10 m, 50 m cells; S = 1e8, K S = 1.5e6.
  const Board board = MustBoard(kBoard, Scenario::kReachable, 1e8);
  auto state = MustState(ReadingConfig(), board);
  EXPECT_NEAR(state->MeanReading({2, 2}), 50.0 + 1.5e6 / 100.0, 1e-6);   // 15050
  EXPECT_NEAR(state->MeanReading({1, 2}), 50.0 + 1.5e6 / 2500.0, 1e-6);  // 650
  EXPECT_NEAR(state->MeanReading({1, 1}), 50.0 + 1.5e6 / 5000.0, 1e-6);  // 350
  EXPECT_NEAR(state->MeanReading({5, 2}), 50.0 + 1.5e6 * std::exp(-0.1) / 22500.0, 1e-6);
  EXPECT_NEAR(state->MeanReading({7, 2}), 50.0 + 1.5e6 * std::exp(-0.2) / 62500.0, 1e-6);
}

TEST(MeanReadingTest, UsesEveryConfigParameter) {
  config::EnvConfig cfg = ReadingConfig();
  cfg.set_cell_size_m(30.0);
  cfg.set_attenuation_mu(0.5);
  cfg.set_detector_k(0.02);
  cfg.set_background_cpm(10.0);
  cfg.set_min_distance_m(20.0);
  const Board board = MustBoard(kBoard, Scenario::kReachable, 3e8);
  auto state = MustState(cfg, board);
  for (const LineCase& c : kLineCases) {
    const double expected = Lambda(cfg, 3e8, {2, 2}, c.cell, c.k);
    EXPECT_NEAR(state->MeanReading(c.cell), expected, 1e-9 * expected) << c.what;
  }
  EXPECT_NEAR(state->MeanReading({2, 2}), 10.0 + 0.02 * 3e8 / 400.0, 1e-6);
  EXPECT_NEAR(state->MeanReading({7, 2}), 10.0 + 6e6 * std::exp(-1.0) / (150.0 * 150.0), 1e-6);
}

TEST(MeanReadingTest, DistanceBelowMinimumIsClamped) {
  // 5 m cells: the neighbours (5 m and 7.07 m) are closer than d_min = 10 m and read as the
  // source cell does; (0, 2) at 10 m is exactly d_min; (0, 0) at 14.1 m is not clamped.
  config::EnvConfig cfg = ReadingConfig();
  cfg.set_cell_size_m(5.0);
  const Board board = MustBoard(kBoard, Scenario::kReachable, 1e8);
  auto state = MustState(cfg, board);
  const double at_dmin = 50.0 + 1.5e6 / 100.0;
  EXPECT_NEAR(state->MeanReading({2, 2}), at_dmin, 1e-6);
  EXPECT_NEAR(state->MeanReading({1, 2}), at_dmin, 1e-6);
  EXPECT_NEAR(state->MeanReading({3, 2}), at_dmin, 1e-6);
  EXPECT_NEAR(state->MeanReading({1, 1}), at_dmin, 1e-6);
  EXPECT_NEAR(state->MeanReading({0, 2}), at_dmin, 1e-6);
  EXPECT_NEAR(state->MeanReading({0, 0}), 50.0 + 1.5e6 / 200.0, 1e-6);
  EXPECT_LT(state->MeanReading({0, 0}), at_dmin);
}

TEST(MeanReadingTest, AbsentIsBackgroundOnly) {
  const std::string drawing = R"(
      ..........
      ..........
      ....#.#...
      .#..#.....
      ...#......
      ..........
      ..#.......
      ..........
      ..........
      0........1
  )";
  const Board board = MustBoard(drawing, Scenario::kAbsent, 0.0);
  auto state = MustState(ReadingConfig(), board);
  for (int y = 0; y < 10; ++y)
    for (int x = 0; x < 10; ++x)
      if (!board.is_obstacle(x, y)) {
        EXPECT_DOUBLE_EQ(state->MeanReading({x, y}), 50.0);
      }
  config::EnvConfig cfg = ReadingConfig();
  cfg.set_background_cpm(7.5);
  auto other = MustState(cfg, board);
  EXPECT_DOUBLE_EQ(other->MeanReading({5, 5}), 7.5);
}

TEST(MeanReadingTest, EnclosedSourceIsAttenuatedByItsRing) {
  const std::string drawing = R"(
      ###.......
      #S#.......
      ###.......
      ..........
      ..........
      .0........
      ..........
      ..........
      ..........
      .........1
  )";
  const config::EnvConfig cfg = ReadingConfig();
  const Board board = MustBoard(drawing, Scenario::kUnreachable, 1e9);
  auto state = MustState(cfg, board);
  const Cell s{1, 1};
  struct Case {
    Cell cell;
    int k;
  };
  // Straight out through one ring cell; the diagonal through the ring corner (2,2) skips the
  // side cells (2,1) and (1,2); the 1:2 slope to (3,2) crosses (2,1) and (2,2).
  for (const Case& c :
       {Case{{1, 5}, 1}, Case{{5, 1}, 1}, Case{{4, 4}, 1}, Case{{3, 2}, 2}, Case{{9, 9}, 1}}) {
    const double expected = Lambda(cfg, 1e9, s, c.cell, c.k);
    EXPECT_NEAR(state->MeanReading(c.cell), expected, 1e-9 * expected)
        << c.cell.x << "," << c.cell.y;
  }
}

TEST(MeanReadingTest, NewBoardReplacesCachedValues) {
  const config::EnvConfig cfg = ReadingConfig();
  auto state = MustState(cfg, MustBoard(kBoard, Scenario::kReachable, 1e8));
  EXPECT_NEAR(state->MeanReading({1, 2}), 650.0, 1e-6);
  ASSERT_TRUE(state->ResetFromBoard(MustBoard(kBoard, Scenario::kReachable, 1e9), 2).ok());
  EXPECT_NEAR(state->MeanReading({1, 2}), 50.0 + 1.5e7 / 2500.0, 1e-6);
  // A generated board: lambda follows the formula with the geometric obstacle count.
  for (uint64_t seed = 0; seed < 20; ++seed) {
    state->Reset(seed);
    const Board& b = state->board();
    const GridView grid(b.height, b.width, b.obstacle);
    for (int y = 0; y < 10; ++y) {
      for (int x = 0; x < 10; ++x) {
        const double expected = b.has_source() ? Lambda(cfg, b.strength, b.source, {x, y},
                                                        ObstaclesOnSegment(grid, {x, y}, b.source))
                                               : cfg.background_cpm();
        ASSERT_NEAR(state->MeanReading({x, y}), expected, 1e-9 * expected)
            << "seed " << seed << " cell " << x << "," << y;
      }
    }
  }
}

// Sampled readings of agents that stay idle: mean and variance must match Poisson(lambda).
struct Samples {
  std::vector<std::vector<double>> per_agent;
  std::vector<double> lag_products;  // per agent: sum of (x_t - lambda)(x_{t-1} - lambda)
  std::vector<int64_t> lag_count;
};

Samples CollectIdle(State& state, const Board& board, int min_samples, uint64_t seed0) {
  const int n = state.num_agents();
  Samples s;
  s.per_agent.resize(n);
  s.lag_products.assign(n, 0.0);
  s.lag_count.assign(n, 0);
  std::vector<double> lambda(n);
  const std::vector<int> idle(n, kActionIdle);
  for (uint64_t episode = 0; static_cast<int>(s.per_agent[0].size()) < min_samples; ++episode) {
    EXPECT_TRUE(state.ResetFromBoard(board, seed0 + episode).ok());
    for (int a = 0; a < n; ++a) lambda[a] = state.MeanReading(state.agent_cell(a));
    std::vector<double> previous(n);
    for (int a = 0; a < n; ++a) {
      previous[a] = static_cast<double>(state.last_reading(a));
      s.per_agent[a].push_back(previous[a]);
    }
    while (!state.done()) {
      state.ApplyActions(idle);
      for (int a = 0; a < n; ++a) {
        EXPECT_EQ(state.agent_cell(a), board.agents[a]);  // idling does not move
        const double x = static_cast<double>(state.last_reading(a));
        s.per_agent[a].push_back(x);
        s.lag_products[a] += (x - lambda[a]) * (previous[a] - lambda[a]);
        ++s.lag_count[a];
        previous[a] = x;
      }
    }
  }
  return s;
}

void ExpectPoisson(const std::vector<double>& x, double lambda, const std::string& what) {
  const double n = static_cast<double>(x.size());
  double sum = 0, sum2 = 0;
  for (double v : x) {
    ASSERT_GE(v, 0.0);
    ASSERT_EQ(v, std::floor(v));
    sum += v - lambda;
    sum2 += (v - lambda) * (v - lambda);
  }
  const double mean = lambda + sum / n;
  const double var = (sum2 - sum * sum / n) / (n - 1);
  EXPECT_NEAR(mean, lambda, 6.0 * std::sqrt(lambda / n)) << what << " (n = " << n << ")";
  EXPECT_NEAR(var, lambda, 6.0 * std::sqrt((lambda + 2.0 * lambda * lambda) / n))
      << what << " (n = " << n << ")";
}

TEST(SampledReadingTest, IdleAgentsReadPoissonOfTheMean) {
  //    x 0123456789
  const std::string drawing = R"(
      ..........
      ..........
      ..S.#.....
      ..........
      0.........
      ..........
      ..........
      ..........
      ..........
      .........1
  )";
  const config::EnvConfig cfg = ReadingConfig();
  const Board board = MustBoard(drawing, Scenario::kReachable, 1e8);
  auto state = MustState(cfg, board);
  // Agent 0 at (0,4): d = 50 sqrt(8) m, lambda = 50 + 1.5e6 / 20000 = 125.
  EXPECT_NEAR(state->MeanReading({0, 4}), 125.0, 1e-9);
  const Samples s = CollectIdle(*state, board, 20000, 1000);
  const double lambda0 = 125.0;
  const double lambda1 = Lambda(cfg, 1e8, {2, 2}, {9, 9}, 0);
  ExpectPoisson(s.per_agent[0], lambda0, "agent 0");
  ExpectPoisson(s.per_agent[1], lambda1, "agent 1");
  // Successive readings are independent draws, not a repeated value.
  for (int a = 0; a < 2; ++a) {
    const double lam = a == 0 ? lambda0 : lambda1;
    const double corr = s.lag_products[a] / (lam * static_cast<double>(s.lag_count[a]));
    EXPECT_NEAR(corr, 0.0, 6.0 / std::sqrt(static_cast<double>(s.lag_count[a]))) << "agent " << a;
  }
}

TEST(SampledReadingTest, BehindObstaclesAndAbsent) {
  const std::string reachable = R"(
      ..........
      ..........
      ..S.#.#0..
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .........1
  )";
  const config::EnvConfig cfg = ReadingConfig();
  const Board board = MustBoard(reachable, Scenario::kReachable, 1e9);
  auto state = MustState(cfg, board);
  const Samples s = CollectIdle(*state, board, 20000, 5000);
  ExpectPoisson(s.per_agent[0], Lambda(cfg, 1e9, {2, 2}, {7, 2}, 2), "behind two obstacles");
  ExpectPoisson(s.per_agent[1], Lambda(cfg, 1e9, {2, 2}, {9, 9}, 0), "far corner");

  const std::string absent = R"(
      ..........
      ..........
      ....#.#0..
      ..........
      ..........
      ..........
      ..........
      ..........
      ..........
      .........1
  )";
  const Board empty = MustBoard(absent, Scenario::kAbsent, 0.0);
  const Samples b = CollectIdle(*state, empty, 20000, 9000);
  ExpectPoisson(b.per_agent[0], 50.0, "absent, agent 0");
  ExpectPoisson(b.per_agent[1], 50.0, "absent, agent 1");
}

TEST(SampledReadingTest, AgentOnTheSourceReadsTheClampedPeak) {
  // The agent standing on the source ends the episode after one step, so the samples come
  // from many short episodes: lambda = 50 + 1.5e7 / 100 = 150050 for S = 1e9.
  const std::string drawing = R"(
      ..........
      ..........
      ..........
      ..........
      ....S.....
      ..........
      ..........
      ..........
      ..........
      .........0
  )";
  Board board = MustBoard(drawing, Scenario::kReachable, 1e9);
  ASSERT_EQ(board.agents.size(), 1u);
  board.agents = {board.source, Cell{9, 9}};  // agent 0 on the source, agent 1 in the corner
  const config::EnvConfig cfg = ReadingConfig();
  auto state = MustState(cfg, board);
  EXPECT_NEAR(state->MeanReading(board.source), 150050.0, 1e-6);
  const Samples s = CollectIdle(*state, board, 20000, 20000);
  ExpectPoisson(s.per_agent[0], 150050.0, "on the source");
  ExpectPoisson(s.per_agent[1], Lambda(cfg, 1e9, {4, 4}, {9, 9}, 0), "corner");
}

TEST(SampledReadingTest, SameSeedSameReadings) {
  const config::EnvConfig cfg = ReadingConfig();
  const Board board = MustBoard(kBoard, Scenario::kReachable, 5e8);
  auto a = MustState(cfg, board, 77);
  auto b = MustState(cfg, board, 77);
  auto c = MustState(cfg, board, 78);
  const std::vector<int> idle = {kActionIdle, kActionIdle};
  int differ = 0;
  for (int t = 0; t < 50; ++t) {
    a->ApplyActions(idle);
    b->ApplyActions(idle);
    c->ApplyActions(idle);
    ASSERT_EQ(a->last_reading(0), b->last_reading(0));
    ASSERT_EQ(a->last_reading(1), b->last_reading(1));
    differ += a->last_reading(0) != c->last_reading(0) ? 1 : 0;
  }
  EXPECT_GT(differ, 0);
}

// SPEC: "with the defaults a 1e8 source stands out of the background only within about
// 100-150 m and a 1e9 source from about 400-500 m".
TEST(SpecClaimTest, DetectionRangesOfWeakAndStrongSources) {
  config::EnvConfig cfg;  // defaults: 20 x 20 cells of 50 m
  cfg.set_num_agents(2);
  std::string drawing = "S...................\n";
  for (int y = 1; y < 19; ++y) drawing += "....................\n";
  drawing += "..................01\n";
  const double B = cfg.background_cpm();
  auto signal = [&](double strength, int cells) {
    auto state = MustState(cfg, MustBoard(drawing, Scenario::kReachable, strength));
    return state->MeanReading({cells, 0}) - B;  // source at (0, 0); cells * 50 m away
  };
  // 1e8: about 3 B at 100 m, 1.3 B at 150 m; a third of B at 300 m.
  EXPECT_NEAR(signal(1e8, 2), 1.5e6 / 1e4, 1e-6);
  EXPECT_NEAR(signal(1e8, 3), 1.5e6 / 22500.0, 1e-6);
  for (int cells : {2, 3}) {
    EXPECT_GT(signal(1e8, cells), B / 4) << cells * 50 << " m";
    EXPECT_LT(signal(1e8, cells), 4 * B) << cells * 50 << " m";
  }
  EXPECT_GT(signal(1e8, 1), 4 * B);  // 50 m: clearly above
  EXPECT_LT(signal(1e8, 6), B / 2);  // 300 m: lost in the background
  // 1e9: about 1.5 B at 450 m and 1.2 B at 500 m; a third of B at 900 m.
  for (int cells : {8, 9, 10}) {
    EXPECT_GT(signal(1e9, cells), B / 4) << cells * 50 << " m";
    EXPECT_LT(signal(1e9, cells), 4 * B) << cells * 50 << " m";
  }
  EXPECT_GT(signal(1e9, 4), 4 * B);   // 200 m
  EXPECT_LT(signal(1e9, 18), B / 2);  // 900 m
}

}  // namespace
}  // namespace locus::env
