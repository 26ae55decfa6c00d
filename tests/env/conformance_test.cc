// Conformance suite: random legal play on many configurations, checked step by step against the
// rules of SPEC section 1 (an independent oracle for moves, outcomes and rewards), the generated
// boards against the scenario definitions, and replay determinism (same seed, copies).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <ostream>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>

#include "common/proto/config.pb.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/grid.h"
#include "env/state.h"
#include "env/types.h"

namespace locus::env {
namespace {

struct ConformanceCase {
  std::string name;
  int height = 20;
  int width = 20;
  int num_agents = 4;
  int window = 7;
  double reachable = 1.0, unreachable = 1.0, absent = 1.0;  // scenario weights
  bool flag_actions = true;
  int max_obstacles = 6;
  int max_steps = 60;
  int max_enclosure_interior = 3;
  int playable_size = 0;  // 0: the whole grid
  int episodes = 20;
  uint64_t seed = 1;
};

void PrintTo(const ConformanceCase& c, std::ostream* os) { *os << c.name; }

config::EnvConfig ToConfig(const ConformanceCase& c) {
  config::EnvConfig cfg;
  cfg.set_height(c.height);
  cfg.set_width(c.width);
  cfg.set_num_agents(c.num_agents);
  cfg.set_window(c.window);
  cfg.mutable_scenario_weights()->set_reachable(c.reachable);
  cfg.mutable_scenario_weights()->set_unreachable(c.unreachable);
  cfg.mutable_scenario_weights()->set_absent(c.absent);
  cfg.set_flag_actions(c.flag_actions);
  cfg.set_max_obstacles(c.max_obstacles);
  cfg.set_max_steps(c.max_steps);
  cfg.set_max_enclosure_interior(c.max_enclosure_interior);
  cfg.set_playable_size(c.playable_size);
  return cfg;
}

std::vector<ConformanceCase> Cases() {
  std::vector<ConformanceCase> cases;
  auto add = [&](ConformanceCase c) {
    c.seed = 1000 + cases.size();
    cases.push_back(std::move(c));
  };
  {
    ConformanceCase c;
    c.name = "Grid10N2W3";
    c.height = c.width = 10;
    c.num_agents = 2;
    c.window = 3;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "Grid20N4W7Defaults";
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "Grid50N5W5";
    c.height = c.width = 50;
    c.num_agents = 5;
    c.window = 5;
    c.max_obstacles = 12;
    c.max_steps = 100;
    c.max_enclosure_interior = 8;
    c.episodes = 8;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "Grid12x30N3W5";
    c.height = 12;
    c.width = 30;
    c.num_agents = 3;
    c.window = 5;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "Grid30x12N2W3";
    c.height = 30;
    c.width = 12;
    c.num_agents = 2;
    c.window = 3;
    add(c);
  }
  {
    // A curriculum stage: a 10 x 10 playable square in the SPEC grid, the rest obstacles.
    ConformanceCase c;
    c.name = "Grid20Playable10N4W7";
    c.playable_size = 10;
    c.max_obstacles = 2;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "Grid20Playable7N3W5";
    c.num_agents = 3;
    c.window = 5;
    c.playable_size = 7;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "Grid20N8W7";
    c.num_agents = 8;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "ReachableOnlyN3W5";
    c.num_agents = 3;
    c.window = 5;
    c.reachable = 1.0;
    c.unreachable = c.absent = 0.0;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "UnreachableOnlyN4W7";
    c.reachable = c.absent = 0.0;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "AbsentOnly15N2W3";
    c.height = c.width = 15;
    c.num_agents = 2;
    c.window = 3;
    c.reachable = c.unreachable = 0.0;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "NoFlagActionsN4W7";
    c.flag_actions = false;
    c.max_steps = 40;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "NoObstaclesN3W5";
    c.num_agents = 3;
    c.window = 5;
    c.max_obstacles = 0;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "NoObstaclesUnreachable10N2W3";
    c.height = c.width = 10;
    c.num_agents = 2;
    c.window = 3;
    c.reachable = c.absent = 0.0;
    c.max_obstacles = 0;
    c.max_enclosure_interior = 5;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "BigEnclosure10N5W3";
    c.height = c.width = 10;
    c.num_agents = 5;
    c.window = 3;
    c.reachable = 0.2;
    c.unreachable = 1.0;
    c.absent = 0.2;
    c.max_enclosure_interior = 6;
    add(c);
  }
  {
    ConformanceCase c;
    c.name = "Crowded20N4W5";
    c.window = 5;
    c.max_obstacles = 30;
    add(c);
  }
  return cases;
}

// ---------------------------------------------------------------------------------------------
// Independent checks.

bool FreeCell(const Board& b, int x, int y) {
  return x >= 0 && y >= 0 && x < b.width && y < b.height && !b.is_obstacle(x, y);
}

// The SPEC's move rule, written out: on the grid, not into an obstacle, no corner cut.
bool MoveLegal(const Board& b, Cell c, int move) {
  const int nx = c.x + kMoveDx[move], ny = c.y + kMoveDy[move];
  if (!FreeCell(b, nx, ny)) return false;
  if (kMoveDx[move] != 0 && kMoveDy[move] != 0 && b.is_obstacle(nx, c.y) && b.is_obstacle(c.x, ny))
    return false;
  return true;
}

std::vector<int> Bfs(const Board& b, Cell from) {
  std::vector<int> dist, queue;
  BfsDistances(GridView(b.height, b.width, b.obstacle), from, dist, queue);
  return dist;
}

int Idx(const Board& b, Cell c) { return c.y * b.width + c.x; }

// Checks a generated board against the scenario definitions.
void CheckBoard(const Game& game, const Board& b) {
  const auto& cfg = game.config();
  const int h = cfg.height(), w = cfg.width(), n = cfg.num_agents();
  ASSERT_EQ(b.height, h);
  ASSERT_EQ(b.width, w);
  ASSERT_EQ(b.obstacle.size(), static_cast<size_t>(h * w));
  for (uint8_t o : b.obstacle) ASSERT_LE(o, 1);
  ASSERT_EQ(static_cast<int>(b.agents.size()), n);
  EXPECT_TRUE(game.ValidateBoard(b).ok()) << game.ValidateBoard(b).ToString();

  const double weights[3] = {cfg.scenario_weights().reachable(),
                             cfg.scenario_weights().unreachable(), cfg.scenario_weights().absent()};
  EXPECT_GT(weights[static_cast<int>(b.scenario)], 0.0)
      << "drew " << ScenarioName(b.scenario) << " with weight 0";

  // Agents: free, distinct start cells, all in one region that is the largest playable one.
  std::set<std::pair<int, int>> starts;
  for (const Cell& c : b.agents) {
    ASSERT_TRUE(FreeCell(b, c.x, c.y)) << "agent at (" << c.x << "," << c.y << ")";
    starts.insert({c.x, c.y});
  }
  EXPECT_EQ(static_cast<int>(starts.size()), n) << "agents share start cells";
  const std::vector<int> from_agent0 = Bfs(b, b.agents[0]);
  for (const Cell& c : b.agents) EXPECT_NE(from_agent0[Idx(b, c)], kUnreachable);
  const int region = static_cast<int>(
      std::count_if(from_agent0.begin(), from_agent0.end(), [](int d) { return d >= 0; }));
  // The playable area: the whole grid, or a centred square with obstacles all around it in
  // which the agents, the source and every free cell lie.
  const Game::Area area = game.PlayableArea();
  const int side = cfg.playable_size();
  if (side == 0) {
    EXPECT_EQ(area.width, w);
    EXPECT_EQ(area.height, h);
  } else {
    EXPECT_EQ(area.width, side);
    EXPECT_EQ(area.height, side);
    EXPECT_EQ(area.x0, (w - side) / 2);
    EXPECT_EQ(area.y0, (h - side) / 2);
  }
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      if (!area.contains(x, y)) {
        ASSERT_FALSE(FreeCell(b, x, y)) << "(" << x << "," << y << ")";
      }
    }
  }
  EXPECT_GE(region, std::max(area.width * area.height / 4, 2));

  if (b.scenario == Scenario::kAbsent) {
    EXPECT_FALSE(b.has_source());
    EXPECT_EQ(b.strength, 0.0);
  } else {
    ASSERT_TRUE(b.has_source());
    ASSERT_TRUE(FreeCell(b, b.source.x, b.source.y));
    const auto& strengths = game.strengths();
    EXPECT_NE(std::find(strengths.begin(), strengths.end(), b.strength), strengths.end())
        << b.strength;
  }

  std::vector<int> label, sizes, stack;
  ConnectedComponents(GridView(h, w, b.obstacle), label, sizes, stack);
  const int agent_label = label[Idx(b, b.agents[0])];
  int enclosure_label = -2;

  if (b.scenario == Scenario::kReachable) {
    const std::vector<int> d = Bfs(b, b.source);
    for (const Cell& c : b.agents) {
      EXPECT_NE(d[Idx(b, c)], kUnreachable) << "reachable source not reachable";
      EXPECT_FALSE(c == b.source) << "agent starts on the source";
    }
  }
  int ring_cells = 0;
  if (b.scenario == Scenario::kUnreachable) {
    const std::vector<int> d = Bfs(b, b.source);
    for (const Cell& c : b.agents) EXPECT_EQ(d[Idx(b, c)], kUnreachable) << "agent reaches it";
    // The reachable set from the source is exactly a full rectangle (the interior) ...
    int x0 = w, y0 = h, x1 = -1, y1 = -1, reached = 0;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        if (d[y * w + x] != kUnreachable) {
          ++reached;
          x0 = std::min(x0, x), y0 = std::min(y0, y), x1 = std::max(x1, x), y1 = std::max(y1, y);
        }
    const int iw = x1 - x0 + 1, ih = y1 - y0 + 1;
    EXPECT_EQ(reached, iw * ih) << "enclosure interior is not a full rectangle";
    EXPECT_GE(iw, 1);
    EXPECT_GE(ih, 1);
    EXPECT_LE(iw, cfg.max_enclosure_interior());
    EXPECT_LE(ih, cfg.max_enclosure_interior());
    // ... surrounded by a closed ring of obstacle cells on the grid.
    ASSERT_GE(x0 - 1, 0);
    ASSERT_GE(y0 - 1, 0);
    ASSERT_LE(x1 + 1, w - 1);
    ASSERT_LE(y1 + 1, h - 1);
    for (int y = y0 - 1; y <= y1 + 1; ++y)
      for (int x = x0 - 1; x <= x1 + 1; ++x) {
        const bool ring = x == x0 - 1 || x == x1 + 1 || y == y0 - 1 || y == y1 + 1;
        if (ring) {
          EXPECT_TRUE(b.is_obstacle(x, y)) << "ring open at (" << x << "," << y << ")";
          ++ring_cells;
        } else {
          EXPECT_FALSE(b.is_obstacle(x, y));
        }
      }
    enclosure_label = label[Idx(b, b.source)];
    EXPECT_NE(enclosure_label, agent_label);
  }
  // The agents' region is the largest one (the enclosure interior excepted).
  for (int c = 0; c < static_cast<int>(sizes.size()); ++c) {
    if (c == enclosure_label) continue;
    EXPECT_LE(sizes[c], sizes[agent_label]) << "agents are not in the largest region";
  }
  EXPECT_EQ(sizes[agent_label], region);

  if (cfg.max_obstacles() == 0) {
    const int obstacles = static_cast<int>(std::count(b.obstacle.begin(), b.obstacle.end(), 1));
    EXPECT_EQ(obstacles, ring_cells) << "max_obstacles = 0 but the board has other obstacles";
  }
}

double MinDistance(const Board& b, const std::vector<int>& source_dist,
                   const std::vector<Cell>& agents) {
  if (b.scenario == Scenario::kAbsent) return 0.0;
  double best = 1e300;
  for (const Cell& c : agents) {
    const double d = b.scenario == Scenario::kReachable
                         ? static_cast<double>(source_dist[Idx(b, c)])
                         : std::hypot(c.x - b.source.x, c.y - b.source.y);
    best = std::min(best, d);
  }
  return best;
}

void CheckFiniteUnit(const std::vector<float>& v, const char* what) {
  for (size_t i = 0; i < v.size(); ++i) {
    ASSERT_TRUE(std::isfinite(v[i])) << what << "[" << i << "]";
    ASSERT_GE(v[i], 0.0f) << what << "[" << i << "]";
    ASSERT_LE(v[i], 1.0f) << what << "[" << i << "]";
  }
}

// Observation shapes and ranges, the mask against the board, agents on free cells.
void CheckObservationsAndMasks(const State& s) {
  const Game& game = s.game();
  const int n = game.window(), nn = n * n;
  const Board& b = s.board();
  ASSERT_EQ(game.actor_obs_size(), 9 * nn);
  ASSERT_EQ(game.critic_obs_size(), 11 * nn);
  ASSERT_EQ(game.layout_size(), game.height() * game.width());
  std::vector<float> actor(9 * nn), critic(11 * nn), layout(game.height() * game.width());
  s.LayoutTensor(layout);
  CheckFiniteUnit(layout, "layout");
  for (size_t i = 0; i < layout.size(); ++i) ASSERT_EQ(layout[i], b.obstacle[i] ? 1.0f : 0.0f);
  for (int a = 0; a < s.num_agents(); ++a) {
    const Cell c = s.agent_cell(a);
    ASSERT_TRUE(FreeCell(b, c.x, c.y)) << "agent " << a << " at (" << c.x << "," << c.y << ")";
    s.ObservationTensor(a, actor);
    s.CriticObservationTensor(a, critic);
    CheckFiniteUnit(actor, "actor");
    CheckFiniteUnit(critic, "critic");
    ASSERT_TRUE(std::equal(actor.begin(), actor.end(), critic.begin()))
        << "critic channels 0..8 differ from the actor's";
    ASSERT_EQ(actor[kLocLocal * nn + (n / 2) * n + n / 2], 1.0f);
    std::array<uint8_t, kNumActions> mask{};
    s.LegalActionMask(a, mask);
    for (int m = 0; m < kNumMoves; ++m)
      ASSERT_EQ(mask[m], MoveLegal(b, c, m) ? 1 : 0)
          << "agent " << a << " at (" << c.x << "," << c.y << ") move " << m;
    ASSERT_EQ(mask[kActionIdle], 1);
    const uint8_t flags = game.config().flag_actions() ? 1 : 0;
    ASSERT_EQ(mask[kActionFlagNoTarget], flags);
    ASSERT_EQ(mask[kActionFlagUnreachable], flags);
    for (int action = 0; action < kNumActions; ++action)
      ASSERT_EQ(s.IsLegal(a, action), mask[action] != 0);
  }
}

// Uniform over the legal actions of each agent.
std::vector<int> RandomLegalActions(const State& s, Rng& rng) {
  std::vector<int> actions(s.num_agents());
  std::array<uint8_t, kNumActions> mask{};
  for (int a = 0; a < s.num_agents(); ++a) {
    s.LegalActionMask(a, mask);
    std::vector<int> legal;
    for (int i = 0; i < kNumActions; ++i)
      if (mask[i] && s.IsLegal(a, i))
        legal.push_back(i);  // disagreements: see CheckObservationsAndMasks
    actions[a] = legal[rng.UniformInt(legal.size())];
  }
  return actions;
}

// Everything an outside observer can see of a State after a step, for bitwise comparison.
struct Snapshot {
  std::vector<float> obs;  // actor + critic tensors of every agent, then the layout
  std::vector<int64_t> readings;
  std::vector<int> cells;
  double reward;
  bool terminal, timeout, success;
  int step;
  std::string ascii;
};

Snapshot Snap(const State& s) {
  const Game& g = s.game();
  Snapshot out;
  std::vector<float> actor(g.actor_obs_size()), critic(g.critic_obs_size()),
      layout(g.layout_size());
  for (int a = 0; a < s.num_agents(); ++a) {
    s.ObservationTensor(a, actor);
    s.CriticObservationTensor(a, critic);
    out.obs.insert(out.obs.end(), actor.begin(), actor.end());
    out.obs.insert(out.obs.end(), critic.begin(), critic.end());
    out.readings.push_back(s.last_reading(a));
    out.cells.push_back(s.agent_cell(a).x);
    out.cells.push_back(s.agent_cell(a).y);
  }
  s.LayoutTensor(layout);
  out.obs.insert(out.obs.end(), layout.begin(), layout.end());
  out.reward = s.reward();
  out.terminal = s.terminal();
  out.timeout = s.timeout();
  out.success = s.success();
  out.step = s.step();
  out.ascii = s.ToAscii();
  return out;
}

void ExpectIdentical(const Snapshot& x, const Snapshot& y, int step) {
  ASSERT_EQ(x.obs.size(), y.obs.size());
  EXPECT_EQ(std::memcmp(x.obs.data(), y.obs.data(), x.obs.size() * sizeof(float)), 0)
      << "observations differ at step " << step;
  EXPECT_EQ(x.readings, y.readings) << "readings differ at step " << step;
  EXPECT_EQ(x.cells, y.cells) << "step " << step;
  EXPECT_EQ(std::memcmp(&x.reward, &y.reward, sizeof(double)), 0) << "step " << step;
  EXPECT_EQ(x.terminal, y.terminal);
  EXPECT_EQ(x.timeout, y.timeout);
  EXPECT_EQ(x.success, y.success);
  EXPECT_EQ(x.step, y.step);
  EXPECT_EQ(x.ascii, y.ascii);
}

// ---------------------------------------------------------------------------------------------

class ConformanceTest : public ::testing::TestWithParam<ConformanceCase> {
 protected:
  void SetUp() override {
    auto game = Game::Create(ToConfig(GetParam()));
    ASSERT_TRUE(game.ok()) << game.status().ToString();
    game_ = game.value();
  }
  std::shared_ptr<const Game> game_;
};

TEST_P(ConformanceTest, RandomLegalPlayFollowsTheRules) {
  const ConformanceCase& c = GetParam();
  const double q = game_->config().wrong_flag_penalty();
  const int n_agents = c.num_agents;
  Rng action_rng(DeriveSeed(c.seed, {1}));
  State s(game_);
  int timeouts = 0, terminals = 0;
  for (int episode = 0; episode < c.episodes; ++episode) {
    const uint64_t episode_seed = DeriveSeed(c.seed, {2, static_cast<uint64_t>(episode)});
    s.Reset(episode_seed);
    const Board& b = s.board();
    ASSERT_NO_FATAL_FAILURE(CheckBoard(*game_, b));
    for (int a = 0; a < n_agents; ++a) ASSERT_EQ(s.agent_cell(a), b.agents[a]);
    EXPECT_EQ(s.step(), 0);
    EXPECT_FALSE(s.done());
    const std::vector<int> source_dist =
        b.scenario == Scenario::kReachable ? Bfs(b, b.source) : std::vector<int>{};
    std::vector<Cell> cells = b.agents;
    double prev_min = MinDistance(b, source_dist, cells);
    double ret = 0.0;
    int64_t cost = 0;
    for (int step = 1; step <= c.max_steps; ++step) {
      ASSERT_NO_FATAL_FAILURE(CheckObservationsAndMasks(s));
      const std::vector<int> actions = RandomLegalActions(s, action_rng);
      // The oracle.
      int moved = 0, votes_absent = 0, votes_unreachable = 0;
      for (int a = 0; a < n_agents; ++a) {
        if (actions[a] < kNumMoves) {
          cells[a].x += kMoveDx[actions[a]];
          cells[a].y += kMoveDy[actions[a]];
          ++moved;
        } else if (actions[a] == kActionFlagNoTarget) {
          ++votes_absent;
        } else if (actions[a] == kActionFlagUnreachable) {
          ++votes_unreachable;
        }
      }
      bool wrong = false, success = false;
      if (2 * votes_absent > n_agents) {
        (b.scenario == Scenario::kAbsent ? success : wrong) = true;
      } else if (2 * votes_unreachable > n_agents) {
        (b.scenario == Scenario::kUnreachable ? success : wrong) = true;
      }
      if (!wrong && b.scenario == Scenario::kReachable)
        for (const Cell& cell : cells) success = success || cell == b.source;
      const double new_min = MinDistance(b, source_dist, cells);
      const bool closer = b.scenario != Scenario::kAbsent && new_min < prev_min;
      const double expected_reward = wrong ? -q : -moved + (closer ? 1.0 : -1.0);
      prev_min = new_min;

      s.ApplyActions(actions);
      cost += moved;
      ret += expected_reward;

      ASSERT_EQ(s.step(), step);
      for (int a = 0; a < n_agents; ++a) ASSERT_EQ(s.agent_cell(a), cells[a]) << "agent " << a;
      // Rewards are one of {-Q} and {-v +- 1}, and exactly the oracle's.
      const double r = s.reward();
      EXPECT_TRUE(r == -q || r == -moved + 1.0 || r == -moved - 1.0) << r;
      ASSERT_EQ(r, expected_reward) << "episode " << episode << " step " << step << " moved "
                                    << moved << " scenario " << ScenarioName(b.scenario);
      ASSERT_EQ(s.terminal(), wrong || success) << "step " << step;
      ASSERT_EQ(s.success(), success) << "step " << step;
      ASSERT_EQ(s.timeout(), !(wrong || success) && step == c.max_steps) << "step " << step;
      ASSERT_EQ(s.done(), s.terminal() || s.timeout());
      if (!c.flag_actions) {
        ASSERT_EQ(votes_absent + votes_unreachable, 0);
      }
      if (s.done()) break;
    }
    ASSERT_TRUE(s.done()) << "episode did not end by max_steps";
    ASSERT_LE(s.step(), c.max_steps);
    ASSERT_NO_FATAL_FAILURE(CheckObservationsAndMasks(s));  // the final observation too
    const EpisodeStats st = s.stats();
    EXPECT_EQ(st.length, s.step());
    EXPECT_EQ(st.cost, cost);
    EXPECT_DOUBLE_EQ(st.episode_return, ret);
    EXPECT_EQ(st.success, s.success());
    EXPECT_EQ(st.timed_out, s.timeout());
    EXPECT_EQ(st.scenario, b.scenario);
    EXPECT_EQ(st.strength, b.strength);
    EXPECT_EQ(st.seed, episode_seed);
    if (st.timed_out) {
      EXPECT_EQ(st.length, c.max_steps);
      ++timeouts;
    } else {
      ++terminals;
    }
  }
  EXPECT_EQ(timeouts + terminals, c.episodes);
}

TEST_P(ConformanceTest, GeneratedBoardsFitTheirScenario) {
  const ConformanceCase& c = GetParam();
  State s(game_);
  int counts[kNumScenarios] = {0, 0, 0};
  for (uint64_t i = 0; i < 40; ++i) {
    s.Reset(DeriveSeed(c.seed, {3, i}));
    ASSERT_NO_FATAL_FAILURE(CheckBoard(*game_, s.board())) << "seed index " << i;
    ++counts[static_cast<int>(s.scenario())];
  }
  // A scenario with weight 0 never appears (checked in CheckBoard); with all three allowed, 40
  // draws see each at least once.
  const double w[3] = {c.reachable, c.unreachable, c.absent};
  for (int k = 0; k < kNumScenarios; ++k) {
    if (w[k] == 0.0) {
      EXPECT_EQ(counts[k], 0);
    }
    if (w[k] >= 1.0) {
      EXPECT_GT(counts[k], 0) << ScenarioName(static_cast<Scenario>(k));
    }
  }
}

TEST_P(ConformanceTest, SameSeedAndActionsReplayBitForBit) {
  const ConformanceCase& c = GetParam();
  State x(game_), y(game_);
  // y first plays an unrelated episode: Reset must clear everything.
  y.Reset(DeriveSeed(c.seed, {4, 999}));
  {
    Rng rng(5);
    while (!y.done()) y.ApplyActions(RandomLegalActions(y, rng));
  }
  for (uint64_t episode = 0; episode < 2; ++episode) {
    const uint64_t seed = DeriveSeed(c.seed, {4, episode});
    x.Reset(seed);
    y.Reset(seed);
    ExpectIdentical(Snap(x), Snap(y), 0);
    ASSERT_EQ(x.board().obstacle, y.board().obstacle);
    Rng rng_x(DeriveSeed(c.seed, {5, episode})), rng_y(DeriveSeed(c.seed, {5, episode}));
    int step = 0;
    while (!x.done()) {
      ASSERT_FALSE(y.done());
      const std::vector<int> ax = RandomLegalActions(x, rng_x);
      const std::vector<int> ay = RandomLegalActions(y, rng_y);
      ASSERT_EQ(ax, ay) << "masks differ at step " << step;
      x.ApplyActions(ax);
      y.ApplyActions(ay);
      ++step;
      ASSERT_NO_FATAL_FAILURE(ExpectIdentical(Snap(x), Snap(y), step));
      if (::testing::Test::HasFailure()) return;
    }
    EXPECT_TRUE(y.done());
  }
}

TEST_P(ConformanceTest, CopiedStateEvolvesIdentically) {
  const ConformanceCase& c = GetParam();
  State s(game_);
  s.Reset(DeriveSeed(c.seed, {6}));
  Rng rng(DeriveSeed(c.seed, {7}));
  for (int i = 0; i < 3 && !s.done(); ++i) s.ApplyActions(RandomLegalActions(s, rng));
  if (s.done()) s.Reset(DeriveSeed(c.seed, {8}));
  State copy(s);
  State assigned(game_);
  assigned = s;
  ExpectIdentical(Snap(s), Snap(copy), s.step());
  ExpectIdentical(Snap(s), Snap(assigned), s.step());
  int steps = 0;
  while (!s.done()) {
    const std::vector<int> actions = RandomLegalActions(s, rng);
    s.ApplyActions(actions);
    copy.ApplyActions(actions);
    assigned.ApplyActions(actions);
    ++steps;
    const Snapshot snap = Snap(s);
    ASSERT_NO_FATAL_FAILURE(ExpectIdentical(snap, Snap(copy), s.step()));
    ASSERT_NO_FATAL_FAILURE(ExpectIdentical(snap, Snap(assigned), s.step()));
    if (::testing::Test::HasFailure()) return;
  }
  EXPECT_GT(steps, 0);
  EXPECT_TRUE(copy.done());
  EXPECT_EQ(copy.stats().episode_return, s.stats().episode_return);
}

TEST_P(ConformanceTest, DifferentSeedsGiveDifferentBoards) {
  const ConformanceCase& c = GetParam();
  State s(game_);
  std::set<std::tuple<std::vector<uint8_t>, std::vector<int>, int, int>> boards;
  for (uint64_t i = 0; i < 20; ++i) {
    s.Reset(DeriveSeed(c.seed, {9, i}));
    const Board& b = s.board();
    std::vector<int> agents;
    for (const Cell& a : b.agents) {
      agents.push_back(a.x);
      agents.push_back(a.y);
    }
    boards.insert(
        {b.obstacle, agents, b.has_source() ? Idx(b, b.source) : -1, static_cast<int>(b.scenario)});
  }
  EXPECT_GE(boards.size(), 19u);
}

INSTANTIATE_TEST_SUITE_P(Configs, ConformanceTest, ::testing::ValuesIn(Cases()),
                         [](const ::testing::TestParamInfo<ConformanceCase>& p) {
                           return p.param.name;
                         });

// ---------------------------------------------------------------------------------------------
// Scenario frequencies.

std::array<int, kNumScenarios> CountScenarios(const config::EnvConfig& cfg, int boards,
                                              uint64_t seed) {
  auto game = Game::Create(cfg).value();
  Rng rng(seed);
  Board board;
  Game::Scratch scratch;
  std::array<int, kNumScenarios> counts{};
  for (int i = 0; i < boards; ++i) {
    game->GenerateBoard(rng, &board, &scratch);
    ++counts[static_cast<int>(board.scenario)];
  }
  return counts;
}

TEST(ScenarioFrequencyTest, EqualWeightsGiveAThirdEach) {
  const int boards = 3000;
  const auto counts = CountScenarios(config::EnvConfig(), boards, 77);
  for (int k = 0; k < kNumScenarios; ++k) {
    const double f = static_cast<double>(counts[k]) / boards;
    EXPECT_GT(f, 0.28) << ScenarioName(static_cast<Scenario>(k));
    EXPECT_LT(f, 0.39) << ScenarioName(static_cast<Scenario>(k));
  }
}

TEST(ScenarioFrequencyTest, WeightsAreRelativeProbabilities) {
  config::EnvConfig cfg;
  cfg.mutable_scenario_weights()->set_reachable(2.0);
  cfg.mutable_scenario_weights()->set_unreachable(1.0);
  cfg.mutable_scenario_weights()->set_absent(0.0);
  const int boards = 1500;
  const auto counts = CountScenarios(cfg, boards, 78);
  EXPECT_EQ(counts[static_cast<int>(Scenario::kAbsent)], 0);
  const double f = static_cast<double>(counts[static_cast<int>(Scenario::kReachable)]) / boards;
  EXPECT_GT(f, 0.60);
  EXPECT_LT(f, 0.73);
}

TEST(ScenarioFrequencyTest, EpisodeSeedsThroughStateResetAreBalancedToo) {
  // State::Reset draws the scenario from Rng(episode_seed): consecutive seeds must not all
  // give the same scenario.
  auto game = Game::Create(config::EnvConfig()).value();
  State s(game);
  std::array<int, kNumScenarios> counts{};
  const int episodes = 600;
  for (int i = 0; i < episodes; ++i) {
    s.Reset(static_cast<uint64_t>(i));
    ++counts[static_cast<int>(s.scenario())];
  }
  for (int k = 0; k < kNumScenarios; ++k) {
    EXPECT_GT(counts[k], episodes / 4) << ScenarioName(static_cast<Scenario>(k));
    EXPECT_LT(counts[k], episodes * 5 / 12) << ScenarioName(static_cast<Scenario>(k));
  }
}

}  // namespace
}  // namespace locus::env
