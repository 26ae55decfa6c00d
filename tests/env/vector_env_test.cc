// VectorEnv: buffer sizes and layout, agreement with single States stepped alongside ("shadow"
// States fed the same episode seeds and actions), episode hand-over at the end of an episode,
// and seeding by (seed, stream id).
#include "env/vector_env.h"

#include <array>
#include <cstring>
#include <functional>
#include <memory>
#include <set>
#include <thread>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/proto/config.pb.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/state.h"
#include "env/types.h"

namespace locus::env {
namespace {

config::EnvConfig VectorConfig() {
  config::EnvConfig cfg;
  cfg.set_height(12);
  cfg.set_width(14);  // non-square: catches h/w mix-ups in the buffer strides
  cfg.set_num_agents(3);
  cfg.set_window(5);
  cfg.set_max_steps(12);  // short, so that time-outs happen often
  return cfg;
}

template <typename T>
bool BitEqual(std::span<const T> a, std::span<const T> b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

// Uniform over the legal actions in `masks` (rows x 11).
std::vector<int> RandomActions(std::span<const uint8_t> masks, int rows, Rng& rng) {
  std::vector<int> actions(rows);
  for (int r = 0; r < rows; ++r) {
    std::vector<int> legal;
    for (int i = 0; i < kNumActions; ++i)
      if (masks[static_cast<size_t>(r) * kNumActions + i]) legal.push_back(i);
    actions[r] = legal[rng.UniformInt(legal.size())];
  }
  return actions;
}

// Checks that the rows of env e in the batch buffers are what `s` writes itself.
void ExpectRowsMatch(const VectorEnv& venv, int e, const State& s) {
  const Game& g = venv.game();
  const int n = venv.num_agents();
  const size_t actor = g.actor_obs_size(), critic = g.critic_obs_size(), hw = g.layout_size();
  std::vector<float> a_buf(actor), c_buf(critic), l_buf(hw);
  std::array<uint8_t, kNumActions> m_buf{};
  for (int a = 0; a < n; ++a) {
    const size_t row = static_cast<size_t>(e) * n + a;
    s.ObservationTensor(a, a_buf);
    s.CriticObservationTensor(a, c_buf);
    s.LegalActionMask(a, m_buf);
    EXPECT_TRUE(BitEqual<float>(venv.actor_obs().subspan(row * actor, actor), a_buf))
        << "actor row " << row;
    EXPECT_TRUE(BitEqual<float>(venv.critic_obs().subspan(row * critic, critic), c_buf))
        << "critic row " << row;
    EXPECT_TRUE(BitEqual<uint8_t>(venv.masks().subspan(row * kNumActions, kNumActions), m_buf))
        << "mask row " << row;
  }
  s.LayoutTensor(l_buf);
  EXPECT_TRUE(BitEqual<float>(venv.layouts().subspan(e * hw, hw), l_buf)) << "layout env " << e;
}

void ExpectStatsEqual(const EpisodeStats& a, const EpisodeStats& b) {
  EXPECT_EQ(a.scenario, b.scenario);
  EXPECT_EQ(a.strength, b.strength);
  EXPECT_EQ(a.length, b.length);
  EXPECT_EQ(a.cost, b.cost);
  EXPECT_EQ(a.episode_return, b.episode_return);
  EXPECT_EQ(a.success, b.success);
  EXPECT_EQ(a.timed_out, b.timed_out);
  EXPECT_EQ(a.seed, b.seed);
}

TEST(VectorEnvTest, BuffersHaveTheDocumentedSizes) {
  auto game = Game::Create(VectorConfig()).value();
  const int kEnvs = 5;
  VectorEnv venv(game, kEnvs, 1, 0);
  EXPECT_EQ(venv.num_envs(), kEnvs);
  EXPECT_EQ(venv.num_agents(), 3);
  EXPECT_EQ(venv.rows(), kEnvs * 3);
  const size_t rows = kEnvs * 3, nn = 5 * 5, hw = 12 * 14;
  venv.Reset();
  EXPECT_EQ(venv.actor_obs().size(), rows * 9 * nn);
  EXPECT_EQ(venv.critic_obs().size(), rows * 11 * nn);
  EXPECT_EQ(venv.masks().size(), rows * kNumActions);
  EXPECT_EQ(venv.layouts().size(), kEnvs * hw);
  EXPECT_EQ(venv.rewards().size(), static_cast<size_t>(kEnvs));
  EXPECT_EQ(venv.terminals().size(), static_cast<size_t>(kEnvs));
  EXPECT_EQ(venv.timeouts().size(), static_cast<size_t>(kEnvs));
  EXPECT_EQ(venv.resets().size(), static_cast<size_t>(kEnvs));
  EXPECT_EQ(venv.final_critic_obs().size(), rows * 11 * nn);
  EXPECT_EQ(venv.final_layouts().size(), kEnvs * hw);
  EXPECT_TRUE(venv.finished().empty());
}

TEST(VectorEnvTest, ResetWritesEveryEnvsFirstObservation) {
  auto game = Game::Create(VectorConfig()).value();
  const uint64_t seed = 11, stream = 4;
  VectorEnv venv(game, 4, seed, stream);
  venv.Reset();
  for (int e = 0; e < venv.num_envs(); ++e) {
    EXPECT_EQ(venv.env(e).step(), 0);
    EXPECT_FALSE(venv.env(e).done());
    EXPECT_EQ(venv.resets()[e], 1) << e;
    EXPECT_EQ(venv.terminals()[e], 0);
    EXPECT_EQ(venv.timeouts()[e], 0);
    EXPECT_EQ(venv.rewards()[e], 0.0f);
    // The episode seed is the first of the env's own stream.
    const uint64_t episode_seed = Rng(DeriveSeed(seed, {stream, static_cast<uint64_t>(e)})).Next();
    EXPECT_EQ(venv.env(e).stats().seed, episode_seed) << e;
    State shadow(game);
    shadow.Reset(episode_seed);
    EXPECT_EQ(shadow.ToAscii(), venv.env(e).ToAscii());
    ExpectRowsMatch(venv, e, venv.env(e));
    ExpectRowsMatch(venv, e, shadow);
  }
}

TEST(VectorEnvTest, StepAgreesWithShadowStatesAcrossEpisodeEnds) {
  auto game = Game::Create(VectorConfig()).value();
  const int kEnvs = 4, kAgents = 3;
  const uint64_t seed = 17, stream = 3;
  VectorEnv venv(game, kEnvs, seed, stream);
  std::vector<State> shadows;
  std::vector<Rng> seed_streams;
  for (int e = 0; e < kEnvs; ++e) {
    shadows.emplace_back(game);
    seed_streams.emplace_back(DeriveSeed(seed, {stream, static_cast<uint64_t>(e)}));
    shadows[e].Reset(seed_streams[e].Next());
  }
  venv.Reset();
  for (int e = 0; e < kEnvs; ++e) {
    EXPECT_EQ(venv.env(e).ToAscii(), shadows[e].ToAscii()) << "env " << e;
    ExpectRowsMatch(venv, e, shadows[e]);
  }
  ASSERT_FALSE(HasFailure()) << "the VectorEnv's episodes are not the shadows'";

  const size_t critic = game->critic_obs_size(), hw = game->layout_size();
  std::vector<float> c_buf(critic), l_buf(hw);
  Rng rng(99);
  int finished_total = 0, timeouts = 0, terminals = 0, layout_changes = 0, obs_changes = 0;
  for (int t = 0; t < 150; ++t) {
    const std::vector<int> actions = RandomActions(venv.masks(), venv.rows(), rng);
    venv.Step(actions);
    std::vector<EpisodeStats> expected_finished;
    for (int e = 0; e < kEnvs; ++e) {
      State& s = shadows[e];
      s.ApplyActions(std::span<const int>(actions).subspan(e * kAgents, kAgents));
      EXPECT_EQ(venv.rewards()[e], static_cast<float>(s.reward())) << "t " << t << " env " << e;
      EXPECT_EQ(venv.terminals()[e], s.terminal() ? 1 : 0) << "t " << t << " env " << e;
      EXPECT_EQ(venv.timeouts()[e], s.timeout() ? 1 : 0) << "t " << t << " env " << e;
      EXPECT_EQ(venv.resets()[e], s.done() ? 1 : 0) << "t " << t << " env " << e;
      if (s.done()) {
        // The final observation of the episode that ended ...
        for (int a = 0; a < kAgents; ++a) {
          const size_t row = static_cast<size_t>(e) * kAgents + a;
          s.CriticObservationTensor(a, c_buf);
          EXPECT_TRUE(BitEqual<float>(venv.final_critic_obs().subspan(row * critic, critic), c_buf))
              << "final critic row " << row << " t " << t;
          if (!BitEqual<float>(venv.critic_obs().subspan(row * critic, critic), c_buf))
            ++obs_changes;
        }
        s.LayoutTensor(l_buf);
        EXPECT_TRUE(BitEqual<float>(venv.final_layouts().subspan(e * hw, hw), l_buf))
            << "final layout env " << e << " t " << t;
        if (!BitEqual<float>(venv.layouts().subspan(e * hw, hw), l_buf)) ++layout_changes;
        expected_finished.push_back(s.stats());
        (s.terminal() ? terminals : timeouts) += 1;
        // ... then the next episode from the env's own seed stream.
        s.Reset(seed_streams[e].Next());
        EXPECT_EQ(venv.env(e).step(), 0);
      }
      EXPECT_EQ(venv.env(e).ToAscii(), s.ToAscii()) << "t " << t << " env " << e;
      EXPECT_EQ(venv.env(e).stats().seed, s.stats().seed);
      ExpectRowsMatch(venv, e, s);
    }
    ASSERT_EQ(venv.finished().size(), expected_finished.size()) << "t " << t;
    for (const EpisodeStats& want : expected_finished) {
      bool found = false;
      for (const EpisodeStats& got : venv.finished()) {
        if (got.seed != want.seed) continue;
        found = true;
        ExpectStatsEqual(got, want);
      }
      EXPECT_TRUE(found) << "episode " << want.seed << " not reported";
    }
    finished_total += static_cast<int>(expected_finished.size());
    if (::testing::Test::HasFailure()) return;
  }
  // max_steps 12 over 150 steps: at least 4 * 150 / 12 episodes ended, of both kinds.
  EXPECT_GE(finished_total, 48);
  EXPECT_GT(timeouts, 0);
  EXPECT_GT(terminals, 0);
  // A reset brings a new board (and with it a new first observation).
  EXPECT_GE(layout_changes, finished_total * 3 / 4);
  EXPECT_GE(obs_changes, finished_total * kAgents * 3 / 4);
}

// Runs `steps` random steps and returns everything the VectorEnv wrote, in order.
struct Trace {
  std::vector<float> floats;
  std::vector<uint8_t> bytes;
  std::vector<uint64_t> finished_seeds;
};

Trace RunTrace(VectorEnv& venv, int steps, uint64_t action_seed,
               const VectorEnv::ParallelFor& parallel_for = nullptr) {
  const VectorEnv& venv_const = venv;
  Trace trace;
  Rng rng(action_seed);
  auto record = [&] {
    for (auto span : {venv_const.actor_obs(), venv_const.critic_obs(), venv_const.layouts(),
                      venv_const.rewards()})
      trace.floats.insert(trace.floats.end(), span.begin(), span.end());
    for (auto span :
         {venv_const.masks(), venv_const.terminals(), venv_const.timeouts(), venv_const.resets()})
      trace.bytes.insert(trace.bytes.end(), span.begin(), span.end());
    const int n = venv_const.num_agents();
    const size_t critic = venv_const.game().critic_obs_size(), hw = venv_const.game().layout_size();
    for (int e = 0; e < venv_const.num_envs(); ++e) {
      if (!venv_const.resets()[e]) continue;
      auto fc =
          venv_const.final_critic_obs().subspan(static_cast<size_t>(e) * n * critic, n * critic);
      auto fl = venv_const.final_layouts().subspan(e * hw, hw);
      trace.floats.insert(trace.floats.end(), fc.begin(), fc.end());
      trace.floats.insert(trace.floats.end(), fl.begin(), fl.end());
    }
    for (const EpisodeStats& st : venv_const.finished()) trace.finished_seeds.push_back(st.seed);
  };
  venv.Reset();
  trace.floats.insert(trace.floats.end(), venv.actor_obs().begin(), venv.actor_obs().end());
  for (int t = 0; t < steps; ++t) {
    venv.Step(RandomActions(venv.masks(), venv.rows(), rng), parallel_for);
    record();
  }
  return trace;
}

TEST(VectorEnvTest, SameSeedAndStreamAreIdentical) {
  auto game = Game::Create(VectorConfig()).value();
  VectorEnv a(game, 3, 5, 2), b(game, 3, 5, 2);
  const Trace ta = RunTrace(a, 60, 8), tb = RunTrace(b, 60, 8);
  ASSERT_EQ(ta.floats.size(), tb.floats.size());
  EXPECT_EQ(std::memcmp(ta.floats.data(), tb.floats.data(), ta.floats.size() * sizeof(float)), 0);
  EXPECT_EQ(ta.bytes, tb.bytes);
  EXPECT_EQ(ta.finished_seeds, tb.finished_seeds);
  EXPECT_FALSE(ta.finished_seeds.empty());
}

// Step over ranges (on threads, or out of order) gives what the serial Step gives, bit for bit,
// with the pockets and the belief (the state's costliest and most cached paths) on.
TEST(VectorEnvTest, SteppingInRangesGivesTheSameBits) {
  config::EnvConfig cfg = VectorConfig();
  cfg.set_observe_pockets(true);
  cfg.set_observe_source_belief(true);
  auto game = Game::Create(cfg).value();
  VectorEnv serial(game, 7, 5, 2), threads(game, 7, 5, 2), reversed(game, 7, 5, 2);
  const Trace want = RunTrace(serial, 80, 8);
  const Trace on_threads =
      RunTrace(threads, 80, 8, [&](int count, const std::function<void(int, int)>& body) {
        EXPECT_EQ(count, 7);
        std::vector<std::thread> pool;
        for (const auto& [begin, end] : {std::pair{0, 1}, std::pair{1, 4}, std::pair{4, 7}})
          pool.emplace_back([&body, begin, end] { body(begin, end); });
        for (std::thread& t : pool) t.join();
      });
  const Trace out_of_order =
      RunTrace(reversed, 80, 8, [&](int count, const std::function<void(int, int)>& body) {
        for (int e = count - 1; e >= 0; --e) body(e, e + 1);
      });
  for (const Trace* got : {&on_threads, &out_of_order}) {
    ASSERT_EQ(got->floats.size(), want.floats.size());
    EXPECT_EQ(
        std::memcmp(got->floats.data(), want.floats.data(), want.floats.size() * sizeof(float)), 0);
    EXPECT_EQ(got->bytes, want.bytes);
    EXPECT_EQ(got->finished_seeds, want.finished_seeds);
  }
  EXPECT_GT(want.finished_seeds.size(), 20u);
}

TEST(VectorEnvTest, DifferentStreamIdsAndSeedsDiffer) {
  auto game = Game::Create(VectorConfig()).value();
  const int kEnvs = 3;
  VectorEnv base(game, kEnvs, 5, 0), other_stream(game, kEnvs, 5, 1), other_seed(game, kEnvs, 6, 0);
  base.Reset();
  other_stream.Reset();
  other_seed.Reset();
  std::set<uint64_t> seeds;
  for (int e = 0; e < kEnvs; ++e) {
    seeds.insert(base.env(e).stats().seed);
    seeds.insert(other_stream.env(e).stats().seed);
    seeds.insert(other_seed.env(e).stats().seed);
  }
  EXPECT_EQ(seeds.size(), static_cast<size_t>(3 * kEnvs)) << "episode seeds collide";
  EXPECT_FALSE(BitEqual<float>(base.critic_obs(), other_stream.critic_obs()));
  EXPECT_FALSE(BitEqual<float>(base.critic_obs(), other_seed.critic_obs()));
  // The boards differ too (not only the readings).
  int same_boards = 0;
  for (int e = 0; e < kEnvs; ++e)
    if (base.env(e).ToAscii() == other_stream.env(e).ToAscii()) ++same_boards;
  EXPECT_LT(same_boards, kEnvs);
  // And the envs of one VectorEnv differ from each other.
  EXPECT_NE(base.env(0).ToAscii(), base.env(1).ToAscii());
}

TEST(VectorEnvTest, ResetAgainStartsTheNextEpisodes) {
  auto game = Game::Create(VectorConfig()).value();
  VectorEnv venv(game, 2, 21, 0);
  venv.Reset();
  const uint64_t first = venv.env(0).stats().seed;
  Rng rng(1);
  venv.Step(RandomActions(venv.masks(), venv.rows(), rng));
  venv.Reset();
  Rng stream(DeriveSeed(21, {0, 0}));
  EXPECT_EQ(first, stream.Next());
  EXPECT_EQ(venv.env(0).stats().seed, stream.Next());
  EXPECT_EQ(venv.env(0).step(), 0);
  EXPECT_TRUE(venv.finished().empty());
  EXPECT_EQ(venv.resets()[0], 1);
  EXPECT_EQ(venv.resets()[1], 1);
  ExpectRowsMatch(venv, 0, venv.env(0));
  ExpectRowsMatch(venv, 1, venv.env(1));
}

TEST(VectorEnvTest, SnapshotRestoreContinuesBitForBit) {
  auto game = Game::Create(VectorConfig()).value();
  const int kEnvs = 3;
  VectorEnv a(game, kEnvs, 9, 4);
  a.Reset();
  Rng rng(3);
  for (int t = 0; t < 17; ++t)
    a.Step(RandomActions(a.masks(), a.rows(), rng));  // past episode ends
  const std::vector<EnvSnapshot> snap = a.Snapshot();
  VectorEnv b(game, kEnvs, 123, 77);  // other seed and stream: everything comes from the snapshot
  b.Reset();
  ASSERT_TRUE(b.Restore(snap).ok());
  for (int e = 0; e < kEnvs; ++e) {
    ExpectRowsMatch(b, e, a.env(e));
    EXPECT_EQ(b.resets()[e], 1);
  }
  Rng ra(11), rb(11);
  for (int t = 0; t < 30; ++t) {
    a.Step(RandomActions(a.masks(), a.rows(), ra));
    b.Step(RandomActions(b.masks(), b.rows(), rb));
    ASSERT_TRUE(BitEqual<float>(a.actor_obs(), b.actor_obs())) << "step " << t;
    ASSERT_TRUE(BitEqual<float>(a.critic_obs(), b.critic_obs())) << "step " << t;
    ASSERT_TRUE(BitEqual<float>(a.rewards(), b.rewards())) << "step " << t;
    ASSERT_EQ(a.finished().size(), b.finished().size());
    for (size_t i = 0; i < a.finished().size(); ++i)
      ExpectStatsEqual(a.finished()[i], b.finished()[i]);
  }
}

TEST(VectorEnvTest, RestoreRejectsBadSnapshotsAndChangesNothing) {
  auto game = Game::Create(VectorConfig()).value();
  VectorEnv venv(game, 2, 9, 4);
  venv.Reset();
  Rng rng(3);
  for (int t = 0; t < 3; ++t) venv.Step(RandomActions(venv.masks(), venv.rows(), rng));
  const std::vector<float> before(venv.actor_obs().begin(), venv.actor_obs().end());
  const std::vector<EnvSnapshot> good = venv.Snapshot();

  std::vector<EnvSnapshot> bad = good;
  bad.pop_back();
  EXPECT_THAT(venv.Restore(bad).message(), ::testing::HasSubstr("1 environments, expected 2"));
  bad = good;
  bad[1].seed_stream = {0, 0, 0, 0};
  EXPECT_THAT(venv.Restore(bad).message(), ::testing::HasSubstr("all zero"));
  bad = good;
  bad[0].actions.push_back(0);
  EXPECT_THAT(venv.Restore(bad).message(), ::testing::HasSubstr("multiple of 3 agents"));
  bad = good;
  const int e = good[0].actions.empty() ? 1 : 0;  // an env whose episode has steps
  ASSERT_FALSE(good[e].actions.empty());
  bad[e].actions[1] = 42;
  EXPECT_THAT(venv.Restore(bad).message(), ::testing::HasSubstr("action 42 of agent 1 at step 0"));
  bad = good;
  bad[0].actions.assign(3 * 13, 8);  // 13 idle steps: past the 12-step limit
  EXPECT_THAT(venv.Restore(bad).message(), ::testing::HasSubstr("ended"));
  EXPECT_TRUE(BitEqual<float>(venv.actor_obs(), before));
  EXPECT_TRUE(venv.Restore(good).ok());
  EXPECT_TRUE(BitEqual<float>(venv.actor_obs(), before));
}

TEST(CurriculumGameTest, AStageKeepsTheFullProblemsReadingsAndPlaysItsOwnArea) {
  config::LocusConfig config;
  config.mutable_env()->set_height(12);
  config.mutable_env()->set_width(12);
  config.mutable_env()->add_strength_values(1e8);
  config.mutable_env()->add_strength_values(1e9);
  auto* stage = config.mutable_train()->add_curriculum();
  stage->set_until_env_steps(100);
  stage->set_playable_size(8);
  stage->set_max_obstacles(0);
  stage->add_strength_values(1e9);
  auto full = Game::CreateStage(config, 1), first = Game::CreateStage(config, 0);
  ASSERT_TRUE(full.ok()) << full.status().ToString();
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_EQ((*full)->config().playable_size(), 0);
  EXPECT_EQ((*first)->config().playable_size(), 8);
  EXPECT_EQ((*first)->config().max_obstacles(), 0);
  EXPECT_EQ((*first)->strengths(), std::vector<double>{1e9});
  // Both normalise readings by the full problem's largest mean reading.
  EXPECT_EQ((*first)->cpm_ref(), (*full)->cpm_ref());
  // Every free cell of a stage's board lies in the centred 8 x 8 square.
  Rng rng(5);
  Board board;
  Game::Scratch scratch;
  for (int i = 0; i < 20; ++i) {
    (*first)->GenerateBoard(rng, &board, &scratch);
    for (int y = 0; y < 12; ++y)
      for (int x = 0; x < 12; ++x)
        if (y < 2 || y >= 10 || x < 2 || x >= 10) {
          EXPECT_EQ(board.obstacle[y * 12 + x], 1);
        }
  }
}

}  // namespace
}  // namespace locus::env

namespace locus::env {
namespace {

// CheckActions, what the Python module checks actions from outside with: the count, then the
// first env and agent whose action is not legal, with the legal ones; legal actions pass.
TEST(VectorEnvTest, CheckActionsNamesTheEnvAgentAndLegalActions) {
  auto game = Game::Create(VectorConfig()).value();
  VectorEnv envs(game, 3, 5, 0);
  envs.Reset();
  const int n = envs.num_agents();
  std::vector<int> actions(envs.rows(), kActionIdle);
  EXPECT_TRUE(envs.CheckActions(actions).ok());
  EXPECT_THAT(envs.CheckActions(std::span<const int>(actions).first(2)).message(),
              ::testing::HasSubstr("2 actions given"));
  actions[n + 1] = 11;
  const Status bad = envs.CheckActions(actions);
  EXPECT_EQ(bad.code(), StatusCode::kInvalidArgument);
  std::string legal;
  for (int i = 0; i < kNumActions; ++i)
    if (envs.env(1).IsLegal(1, i)) legal += fmt::format("{}{}", legal.empty() ? "" : " ", i);
  EXPECT_EQ(bad.message(), "env 1: agent 1: action 11 is not legal here (legal: " + legal + ")");
  actions[n + 1] = kActionIdle;
  actions[2 * n] = -1;
  EXPECT_THAT(envs.CheckActions(actions).message(),
              ::testing::StartsWith("env 2: agent 0: action -1 is not legal"));
}

TEST(StateTest, CheckActionsRefusesAStepAfterTheEnd) {
  auto game = Game::Create(VectorConfig()).value();
  State state(game);
  state.Reset(3);
  std::vector<int> flags(state.num_agents(), kActionFlagNoTarget);
  ASSERT_TRUE(state.CheckActions(flags).ok());
  state.ApplyActions(flags);
  ASSERT_TRUE(state.done());
  EXPECT_EQ(state.CheckActions(flags).code(), StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace locus::env
