// The scripted searchers (env/bayes_search.h): the Bayesian searcher flags "no target" once its
// posterior passes the threshold, never takes an illegal action, plays the same episode from
// the same seed, and keeps the same posterior as the actor's belief channels; the oracle walks
// the shortest path. Also SourceBelief alone on a drawn board.
#include "env/bayes_search.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "common/rng.h"
#include "env/grid.h"
#include "tests/env/env_test_util.h"

namespace locus::env {
namespace {

using test_util::MustBoard;
using test_util::MustGame;
using test_util::MustState;

config::EnvConfig Small() {
  config::EnvConfig cfg;
  cfg.set_height(12);
  cfg.set_width(12);
  cfg.set_num_agents(3);
  cfg.set_window(5);
  cfg.set_max_steps(60);
  cfg.set_max_obstacles(3);
  return cfg;
}

// Plays one episode of `seed` with `act`; returns every joint action taken. Each must be legal.
template <typename Act>
std::vector<int> Play(State& state, uint64_t seed, Act act) {
  state.Reset(seed);
  std::vector<int> all, actions(state.num_agents());
  act(state, actions, true);
  while (!state.done()) {
    act(state, actions, false);
    for (int a = 0; a < state.num_agents(); ++a) {
      EXPECT_TRUE(state.IsLegal(a, actions[a])) << "episode " << seed << " step " << state.step()
                                                << " agent " << a << " action " << actions[a];
      if (!state.IsLegal(a, actions[a])) return all;
    }
    all.insert(all.end(), actions.begin(), actions.end());
    state.ApplyActions(actions);
  }
  return all;
}

TEST(BayesSearchTest, FlagsNoTargetOnceThePosteriorPassesTheThreshold) {
  const Board board = MustBoard(R"(
      ..........
      .0........
      ..........
      ....###...
      ....#.#...
      ....###...
      ..........
      ........1.
      ..........
      ..........
)",
                                Scenario::kAbsent, 0);
  config::EnvConfig cfg;
  cfg.set_height(10);
  cfg.set_width(10);
  cfg.set_num_agents(2);
  cfg.set_window(5);
  cfg.add_strength_values(1e8);  // a weak source: the first readings do not settle it
  auto state = MustState(cfg, board, 5);
  BayesSearch::Options options;
  options.flag_threshold = 0.99;
  BayesSearch search(options);
  search.Reset(*state);
  std::vector<int> actions(2);
  int flagged_at = -1;
  while (!state->done()) {
    search.Act(*state, actions);
    const double p = search.belief().p_absent();
    if (actions[0] == kActionFlagNoTarget) {
      EXPECT_GE(p, 0.99);
      EXPECT_EQ(actions[1], kActionFlagNoTarget);
      flagged_at = state->step();
    } else {
      EXPECT_LT(p, 0.99) << "step " << state->step();
      EXPECT_NE(actions[0], kActionFlagUnreachable);
    }
    state->ApplyActions(actions);
  }
  EXPECT_GE(flagged_at, 0);
  EXPECT_TRUE(state->success());
}

TEST(BayesSearchTest, LegalDeterministicAndAlwaysFlagsOrFindsOnTheSpecProblem) {
  const auto game = MustGame(Small());
  State state(game), again(game);
  BayesSearch search, other;
  int successes = 0;
  for (uint64_t seed = 1; seed <= 60; ++seed) {
    auto run = [](BayesSearch& s) {
      return [&s](const State& st, std::vector<int>& actions, bool begin) {
        if (begin)
          s.Reset(st);
        else
          s.Act(st, actions);
      };
    };
    const std::vector<int> first = Play(state, DeriveSeed(3, {seed}), run(search));
    successes += state.success() ? 1 : 0;
    EXPECT_EQ(Play(again, DeriveSeed(3, {seed}), run(other)), first) << "episode " << seed;
  }
  // Strong default sources on a 12 x 12 grid: the searcher succeeds on nearly every board.
  EXPECT_GE(successes, 57);
}

TEST(BayesSearchTest, ItsPosteriorIsTheActorsBeliefChannels) {
  config::EnvConfig cfg = Small();
  cfg.set_observe_source_belief(true);
  const auto game = MustGame(cfg);
  State state(game);
  BayesSearch search;
  std::vector<float> obs(game->actor_obs_size());
  const int nn = cfg.window() * cfg.window();
  const int absent_plane = game->actor_channels() - 2, pocket_plane = game->actor_channels() - 1;
  int steps = 0;
  for (uint64_t seed = 1; seed <= 40; ++seed) {
    state.Reset(DeriveSeed(9, {seed}));
    search.Reset(state);
    std::vector<int> actions(cfg.num_agents());
    while (!state.done()) {
      search.Act(state, actions);
      state.ObservationTensor(0, obs);
      EXPECT_EQ(obs[absent_plane * nn], static_cast<float>(search.belief().p_absent()));
      EXPECT_EQ(obs[pocket_plane * nn], static_cast<float>(search.belief().p_unreachable()));
      state.ApplyActions(actions);
      ++steps;
    }
  }
  EXPECT_GT(steps, 60);
}

// The world/model split (env.assumed): a model with the world's own constants gives today's
// observations bit for bit; another model changes the belief channels only.
TEST(AssumedModelTest, TheWorldsOwnConstantsGiveTodaysBitsAndOthersMoveOnlyTheBelief) {
  config::EnvConfig world = Small();
  world.set_observe_source_belief(true);
  config::EnvConfig same = world;
  same.mutable_assumed()->set_attenuation_mu(world.attenuation_mu());
  same.mutable_assumed()->set_detector_k(world.detector_k());
  same.mutable_assumed()->set_background_cpm(world.background_cpm());
  for (double s : {1e8, 5e8, 1e9}) same.mutable_assumed()->add_strength_values(s);
  config::EnvConfig other = world;
  other.mutable_assumed()->set_background_cpm(1.5 * world.background_cpm());
  State a(MustGame(world)), b(MustGame(same)), c(MustGame(other));
  const Game& g = a.game();
  const int nn = g.window() * g.window(), belief0 = (g.actor_channels() - 4) * nn;
  std::vector<float> oa(g.actor_obs_size()), ob(oa.size()), oc(oa.size());
  Rng rng(4);
  int differ = 0, steps = 0;
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    a.Reset(seed);
    b.Reset(seed);
    c.Reset(seed);
    while (!a.done()) {
      for (int agent = 0; agent < a.num_agents(); ++agent) {
        a.ObservationTensor(agent, oa);
        b.ObservationTensor(agent, ob);
        c.ObservationTensor(agent, oc);
        ASSERT_EQ(oa, ob) << "episode " << seed << " step " << a.step();
        // The other model: every channel before the belief's the same, the belief not.
        ASSERT_TRUE(std::equal(oa.begin(), oa.begin() + belief0, oc.begin()));
        differ += std::equal(oa.begin() + belief0, oa.end(), oc.begin() + belief0) ? 0 : 1;
      }
      std::vector<int> actions(a.num_agents());
      std::vector<uint8_t> mask(kNumActions);
      for (int agent = 0; agent < a.num_agents(); ++agent) {
        a.LegalActionMask(agent, mask);
        do actions[agent] = static_cast<int>(rng.UniformInt(kNumActions));
        while (!mask[actions[agent]] || actions[agent] >= kActionFlagNoTarget);
      }
      a.ApplyActions(actions);
      b.ApplyActions(actions);
      c.ApplyActions(actions);
      ++steps;
    }
  }
  EXPECT_GT(steps, 100);
  EXPECT_GT(differ, steps);  // the assumed background moves the belief at almost every step
}

// env.assumed.map_missing / map_added: the agents' map loses and gains the drawn counts of
// obstacle cells (never where an agent starts), the same for the same episode; the layout and
// pocket inputs and the belief read it, the legal moves the world's; a zero error is the
// board's own map, bit for bit.
TEST(AgentsMapTest, MissingAndAddedObstaclesChangeOnlyTheTeamsMapAndTheMovesStayTheWorlds) {
  config::EnvConfig world = Small();
  world.set_max_obstacles(6);
  world.set_observe_source_belief(true);
  world.set_observe_pockets(true);
  config::EnvConfig zero = world;
  zero.mutable_assumed()->set_map_missing(0.0);
  zero.mutable_assumed()->set_map_added(0.0);
  config::EnvConfig wrong = world;
  wrong.mutable_assumed()->set_map_missing(0.25);
  wrong.mutable_assumed()->set_map_added(0.25);
  State a(MustGame(world)), z(MustGame(zero)), w(MustGame(wrong));
  const Game& g = a.game();
  std::vector<float> oa(g.actor_obs_size()), oz(oa.size()), la(g.num_cells()), lw(la.size());
  std::vector<uint8_t> ma(kNumActions), mw(kNumActions);
  int changed_boards = 0;
  for (uint64_t seed = 1; seed <= 30; ++seed) {
    a.Reset(seed);
    z.Reset(seed);
    w.Reset(seed);
    const Board& board = a.board();
    ASSERT_EQ(w.board().obstacle, board.obstacle) << "the world's board is the same";
    const auto map = w.agents_map();
    int obstacles = 0, missing = 0, added = 0;
    for (int i = 0; i < g.num_cells(); ++i) {
      obstacles += board.obstacle[i];
      missing += board.obstacle[i] && !map[i];
      added += !board.obstacle[i] && map[i];
    }
    EXPECT_EQ(missing, std::lround(0.25 * obstacles)) << "episode " << seed;
    EXPECT_EQ(added, std::lround(0.25 * obstacles)) << "episode " << seed;
    for (const Cell& c : board.agents) EXPECT_EQ(map[c.y * g.width() + c.x], 0);
    changed_boards += missing + added > 0;
    EXPECT_TRUE(std::equal(a.agents_map().begin(), a.agents_map().end(), board.obstacle.begin()));
    // The layout input is the team's map; the legal moves are the world's.
    a.LayoutTensor(la);
    w.LayoutTensor(lw);
    for (int i = 0; i < g.num_cells(); ++i) ASSERT_EQ(lw[i], map[i] ? 1.0f : 0.0f);
    for (int agent = 0; agent < a.num_agents(); ++agent) {
      a.LegalActionMask(agent, ma);
      w.LegalActionMask(agent, mw);
      EXPECT_EQ(ma, mw);
      a.ObservationTensor(agent, oa);
      z.ObservationTensor(agent, oz);
      ASSERT_EQ(oa, oz) << "a zero map error changes no bit";
    }
    // The same episode, the same map.
    State again(MustGame(wrong));
    again.Reset(seed);
    EXPECT_TRUE(std::equal(map.begin(), map.end(), again.agents_map().begin()));
  }
  EXPECT_GE(changed_boards, 20);  // (a board of one or no obstacle cell keeps its map)
}

// On a wrong map the searcher still takes only legal actions (it learns the obstacles its
// moves refuse) and still finds most sources.
TEST(AgentsMapTest, TheSearcherOnAWrongMapStaysLegalAndStillFindsMostSources) {
  config::EnvConfig cfg = Small();
  cfg.set_max_obstacles(6);
  cfg.mutable_assumed()->set_map_missing(0.2);
  cfg.mutable_assumed()->set_map_added(0.1);
  const auto game = MustGame(cfg);
  State state(game);
  BayesSearch search;
  int successes = 0, reachable = 0, found = 0;
  for (uint64_t seed = 1; seed <= 60; ++seed) {
    Play(state, DeriveSeed(5, {seed}), [&](const State& st, std::vector<int>& actions, bool begin) {
      if (begin)
        search.Reset(st);
      else
        search.Act(st, actions);
    });
    successes += state.success() ? 1 : 0;
    if (state.scenario() == Scenario::kReachable) {
      ++reachable;
      found += state.success() ? 1 : 0;
    }
  }
  EXPECT_GT(reachable, 10);
  EXPECT_GE(found, reachable * 8 / 10);
  EXPECT_GE(successes, 45);
}

TEST(OracleSearchTest, WalksTheShortestPathAndFlagsAtOnce) {
  const auto game = MustGame(Small());
  State state(game);
  OracleSearch oracle;
  std::vector<int> dist, queue;
  int reachable = 0;
  for (uint64_t seed = 1; seed <= 40; ++seed) {
    Play(state, DeriveSeed(4, {seed}), [&](const State& st, std::vector<int>& a, bool begin) {
      if (begin)
        oracle.Reset(st);
      else
        oracle.Act(st, a);
    });
    ASSERT_TRUE(state.success()) << "episode " << seed;
    const EpisodeStats stats = state.stats();
    if (stats.scenario != Scenario::kReachable) {
      EXPECT_EQ(stats.length, 1);
      EXPECT_EQ(stats.cost, 0);
      continue;
    }
    ++reachable;
    const Board& board = state.board();
    BfsDistances(GridView(board.height, board.width, board.obstacle), board.source, dist, queue);
    int nearest = 1 << 30;
    for (const Cell& c : board.agents) nearest = std::min(nearest, dist[c.y * board.width + c.x]);
    EXPECT_EQ(stats.length, nearest);
    EXPECT_EQ(stats.cost, nearest);  // one agent walks, the others stay idle
  }
  EXPECT_GT(reachable, 5);
}

}  // namespace
}  // namespace locus::env
