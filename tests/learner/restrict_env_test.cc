// RestrictEnv (locus-eval --scenario / --strength, the report's cells) restricts the world only:
// the agents' belief keeps the problem's scenario weights and strengths, so a team or searcher
// playing one cell sees what it would see on that board in the mixed problem.
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/rng.h"
#include "env/bayes_search.h"
#include "env/game.h"
#include "env/state.h"
#include "learner/eval/evaluate.h"

namespace locus::learner {
namespace {

config::EnvConfig Problem() {
  config::EnvConfig env;
  env.set_height(12);
  env.set_width(12);
  env.set_num_agents(3);
  env.set_window(5);
  env.set_max_steps(40);
  env.set_observe_source_belief(true);
  for (double s : {1e8, 5e8, 1e9}) env.add_strength_values(s);
  return env;
}

TEST(RestrictEnvTest, TheBeliefOfOneCellIsTheMixedProblemsOnTheSameBoard) {
  const config::EnvConfig mixed = Problem();
  for (env::Scenario sc :
       {env::Scenario::kReachable, env::Scenario::kUnreachable, env::Scenario::kAbsent}) {
    auto restricted = RestrictEnv(mixed, sc, 5e8);
    ASSERT_TRUE(restricted.ok()) << restricted.status().ToString();
    EXPECT_EQ(restricted->strength_values_size(), 1);
    EXPECT_EQ(restricted->assumed().strength_values_size(), 3);
    EXPECT_DOUBLE_EQ(restricted->assumed().scenario_weights().reachable(), 1.0);
    auto cell_game = env::Game::Create(*restricted);
    auto mixed_game = env::Game::Create(mixed);
    ASSERT_TRUE(cell_game.ok() && mixed_game.ok());
    env::State cell(*cell_game), in_mixed(*mixed_game);
    const env::Game& g = **cell_game;
    std::vector<float> a(g.actor_obs_size()), b(a.size());
    std::vector<uint8_t> mask(env::kNumActions);
    Rng rng(3);
    int steps = 0;
    for (uint64_t seed = 1; seed <= 8; ++seed) {
      cell.Reset(seed);
      EXPECT_EQ(cell.scenario(), sc);
      const env::Board board = cell.board();
      ASSERT_TRUE(cell.ResetFromBoard(board, 77 + seed).ok());
      ASSERT_TRUE(in_mixed.ResetFromBoard(board, 77 + seed).ok());
      while (!cell.done()) {
        for (int agent = 0; agent < cell.num_agents(); ++agent) {
          cell.ObservationTensor(agent, a);
          in_mixed.ObservationTensor(agent, b);
          ASSERT_EQ(a, b) << "scenario " << static_cast<int>(sc) << " episode " << seed;
        }
        std::vector<int> actions(cell.num_agents());
        for (int agent = 0; agent < cell.num_agents(); ++agent) {
          cell.LegalActionMask(agent, mask);
          do actions[agent] = static_cast<int>(rng.UniformInt(env::kNumActions));
          while (!mask[actions[agent]] || actions[agent] >= env::kActionFlagNoTarget);
        }
        cell.ApplyActions(actions);
        in_mixed.ApplyActions(actions);
        ++steps;
      }
    }
    EXPECT_GT(steps, 50);
  }
}

// On an absent board the searcher is not told the scenario: its posterior is the mixed
// problem's on the same board, short of the certainty that a prior of "absent" alone gives.
TEST(RestrictEnvTest, TheSearcherOfOneCellIsNotToldItsScenario) {
  const config::EnvConfig mixed = Problem();
  auto restricted = RestrictEnv(mixed, env::Scenario::kAbsent, std::nullopt);
  ASSERT_TRUE(restricted.ok());
  config::EnvConfig told = *restricted;
  *told.mutable_assumed()->mutable_scenario_weights() = restricted->scenario_weights();
  const auto p_absent = [](const config::EnvConfig& cfg, const env::Board& board) {
    env::State state(env::Game::Create(cfg).value());
    EXPECT_TRUE(state.ResetFromBoard(board, 11).ok());
    env::BayesSearch search;
    search.Reset(state);
    std::vector<int> actions(state.num_agents());
    search.Act(state, actions);
    return search.belief().p_absent();
  };
  env::State cell(env::Game::Create(*restricted).value());
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    cell.Reset(seed);
    const env::Board board = cell.board();
    const double p = p_absent(*restricted, board);
    EXPECT_EQ(p, p_absent(mixed, board)) << "episode " << seed;
    EXPECT_LT(p, 1.0);
    EXPECT_EQ(p_absent(told, board), 1.0) << "a prior of 'absent' alone is certain at once";
  }
}

}  // namespace
}  // namespace locus::learner
