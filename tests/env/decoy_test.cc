// env.decoy_enclosures: closed rings on boards of every scenario, so that the number and size of
// the enclosed regions have one distribution whatever the scenario (a chi-square test over
// thousands of boards), while every board stays valid and an unreachable source sits in one of
// them. Without the option (the SPEC's generator) the same test tells the scenarios apart.
#include <algorithm>
#include <array>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/config.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/grid.h"
#include "tests/env/env_test_util.h"

namespace locus::env {
namespace {

using test_util::MustGame;

config::EnvConfig Spec() { return config::EnvConfig(); }

// DecoyTest.WithoutTheOptionTheBoardsAreTheSpecGeneratorsBitForBit's fingerprint. Taken with the
// generator that has the option; that it draws the boards it drew before the option existed was
// checked once against the earlier binary: `locus-eval --policy uniform --episodes 300 --seed 5
// --episode-log` on default.textproto and paper.textproto, byte-identical logs.
constexpr uint64_t kSpecBoardsFingerprint = 14749000963013337540ull;

config::EnvConfig Decoys() {
  config::EnvConfig cfg;
  cfg.mutable_decoy_enclosures()->set_min(1);
  cfg.mutable_decoy_enclosures()->set_max(2);
  return cfg;
}

struct Pockets {
  int regions = 0;  // enclosed free regions (components outside the largest one)
  int cells = 0;
};

Pockets CountPockets(const Board& board, std::vector<int>& label, std::vector<int>& sizes,
                     std::vector<int>& stack) {
  const GridView grid(board.height, board.width, board.obstacle);
  ConnectedComponents(grid, label, sizes, stack);
  const int largest =
      static_cast<int>(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());
  Pockets p;
  for (int c = 0; c < static_cast<int>(sizes.size()); ++c)
    if (c != largest) {
      ++p.regions;
      p.cells += sizes[c];
    }
  return p;
}

// Pearson's chi-square of the scenarios x categories table (categories: 0, 1, 2, 3+ regions).
struct Table {
  std::array<std::array<double, 4>, kNumScenarios> n{};
  double Chi2() const {
    double total = 0, chi2 = 0;
    std::array<double, kNumScenarios> row{};
    std::array<double, 4> col{};
    for (int s = 0; s < kNumScenarios; ++s)
      for (int k = 0; k < 4; ++k) {
        row[s] += n[s][k];
        col[k] += n[s][k];
        total += n[s][k];
      }
    for (int s = 0; s < kNumScenarios; ++s)
      for (int k = 0; k < 4; ++k) {
        const double expected = row[s] * col[k] / total;
        if (expected > 0) chi2 += (n[s][k] - expected) * (n[s][k] - expected) / expected;
      }
    return chi2;
  }
};

// Draws `boards` boards of each scenario; checks each; returns the table and the mean pocket
// cells per scenario.
Table Draw(const config::EnvConfig& base, int boards, std::array<double, 3>* mean_cells) {
  Table t;
  std::vector<int> label, sizes, stack;
  for (int s = 0; s < kNumScenarios; ++s) {
    config::EnvConfig cfg = base;
    cfg.mutable_scenario_weights()->set_reachable(s == 0 ? 1 : 0);
    cfg.mutable_scenario_weights()->set_unreachable(s == 1 ? 1 : 0);
    cfg.mutable_scenario_weights()->set_absent(s == 2 ? 1 : 0);
    const auto game = MustGame(cfg);
    Rng rng(DeriveSeed(17, {static_cast<uint64_t>(s)}));
    double cells = 0;
    for (int i = 0; i < boards; ++i) {
      const Board board = game->GenerateBoard(rng);
      EXPECT_TRUE(game->ValidateBoard(board).ok()) << game->ValidateBoard(board).ToString();
      const Pockets p = CountPockets(board, label, sizes, stack);
      if (board.scenario == Scenario::kUnreachable) {
        // The source is enclosed: not in the largest region.
        const int largest =
            static_cast<int>(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());
        EXPECT_NE(label[board.source.y * board.width + board.source.x], largest);
      }
      t.n[s][std::min(p.regions, 3)] += 1;
      cells += p.cells;
    }
    (*mean_cells)[s] = cells / boards;
  }
  return t;
}

TEST(DecoyTest, EnclosuresHaveOneDistributionWhateverTheScenario) {
  std::array<double, 3> cells{};
  const Table decoys = Draw(Decoys(), 3000, &cells);
  // df = (3 - 1) x (4 - 1) = 6; p = 0.001 at 22.46.
  EXPECT_LT(decoys.Chi2(), 22.46) << "regions per board differ by scenario";
  // Every board has at least one enclosure (min = 1): "a pocket means unreachable" no longer
  // holds for any scenario.
  for (int s = 0; s < kNumScenarios; ++s) EXPECT_EQ(decoys.n[s][0], 0) << s;
  // And the enclosed cells are alike: within 10% of each other.
  const auto [lo, hi] = std::minmax_element(cells.begin(), cells.end());
  EXPECT_LT(*hi, 1.1 * *lo) << cells[0] << " " << cells[1] << " " << cells[2];
  // The SPEC's generator: a ring on unreachable boards only, which the same test sees at once.
  const Table spec = Draw(Spec(), 3000, &cells);
  EXPECT_GT(spec.Chi2(), 1000.0);
}

TEST(DecoyTest, TheOptionIsValidatedByName) {
  config::LocusConfig config;
  config.mutable_env()->mutable_decoy_enclosures()->set_min(3);
  config.mutable_env()->mutable_decoy_enclosures()->set_max(2);
  EXPECT_THAT(ValidateConfig(config).message(),
              ::testing::HasSubstr("env.decoy_enclosures: min = 3 > max = 2"));
  config.mutable_env()->mutable_decoy_enclosures()->set_min(0);
  EXPECT_THAT(ValidateConfig(config).message(),
              ::testing::HasSubstr("env.decoy_enclosures.min = 0"));
  config.mutable_env()->mutable_decoy_enclosures()->set_min(1);
  config.mutable_env()->mutable_decoy_enclosures()->set_max(9);
  EXPECT_THAT(ValidateConfig(config).message(),
              ::testing::HasSubstr("env.decoy_enclosures.max = 9"));
}

// Without the option the boards are the SPEC generator's as they were before it existed: a
// fingerprint of the first 300 boards of a seed, taken with the generator before decoys
// (every figure of the SPEC problem depends on these boards).
TEST(DecoyTest, WithoutTheOptionTheBoardsAreTheSpecGeneratorsBitForBit) {
  const auto game = MustGame(Spec());
  Rng rng(5);
  uint64_t h = 1469598103934665603ull;
  const auto mix = [&](uint64_t v) { h = (h ^ v) * 1099511628211ull; };
  for (int i = 0; i < 300; ++i) {
    const Board b = game->GenerateBoard(rng);
    for (uint8_t o : b.obstacle) mix(o);
    mix(static_cast<uint64_t>(b.scenario));
    mix(static_cast<uint64_t>(b.source.x * 1000 + b.source.y));
    for (const Cell& c : b.agents) mix(static_cast<uint64_t>(c.x * 1000 + c.y));
    mix(static_cast<uint64_t>(b.strength));
  }
  EXPECT_EQ(h, kSpecBoardsFingerprint);
}

}  // namespace
}  // namespace locus::env
