// Tests of rollouts, the PPO update and the serial trainer: rollout bookkeeping (values,
// bootstraps, log-probs), the value normaliser, the direction of a PPO step, checkpoints that
// resume to the same result as an uninterrupted run, and the run directory's guard rails.
#include "learner/training/trainer.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "actor/model_factory.h"
#include "actor/rollout.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/losses.h"
#include "common/nn/model_bundle.h"
#include "common/nn/model_io.h"
#include "env/bayes_search.h"
#include "env/game.h"
#include "env/types.h"
#include "env/vector_env.h"
#include "learner/eval/model_policy.h"
#include "learner/training/ppo.h"
#include "learner/training/warm_start.h"
#include "tests/learner/tiny_config.h"

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

std::string TempRunDir(const std::string& name) {
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_trainer_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  return dir.string();
}

std::vector<std::vector<std::string>> ReadCsv(const fs::path& path) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) cells.push_back(cell);
    rows.push_back(cells);
  }
  return rows;
}

// train.csv without its wall-clock columns (seconds, env_steps_per_s, the time split and the
// update's GFLOP/s), found by name in the header.
std::vector<std::vector<std::string>> TrainRowsWithoutTimes(const fs::path& path) {
  auto rows = ReadCsv(path);
  if (rows.empty()) return rows;
  const std::vector<std::string> wall = {"seconds",   "env_steps_per_s", "rollout_s",
                                         "update_s",  "gae_s",           "epochs_s",
                                         "publish_s", "eval_s",          "update_gflops"};
  std::vector<size_t> drop;
  for (size_t c = 0; c < rows[0].size(); ++c)
    if (std::find(wall.begin(), wall.end(), rows[0][c]) != wall.end()) drop.push_back(c);
  EXPECT_EQ(drop.size(), wall.size()) << "train.csv lacks a wall-clock column";
  for (auto& r : rows)
    for (auto c = drop.rbegin(); c != drop.rend(); ++c)
      if (*c < r.size()) r.erase(r.begin() + static_cast<std::ptrdiff_t>(*c));
  return rows;
}

TEST(RunningMeanStdTest, MatchesTheStatisticsOfEverythingSeen) {
  std::vector<float> x = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, -3, 40};
  RunningMeanStd rms;
  rms.Update(x.data(), 5);
  rms.Update(x.data() + 5, 4);
  rms.Update(x.data() + 9, 3);
  double mean = 0, var = 0;
  for (float v : x) mean += v;
  mean /= x.size();
  for (float v : x) var += (v - mean) * (v - mean);
  var /= x.size();
  EXPECT_NEAR(rms.mean(), mean, 1e-12);
  EXPECT_NEAR(rms.var(), var, 1e-9);
  EXPECT_EQ(rms.count(), 12);
  RunningMeanStd copy;
  ASSERT_TRUE(copy.FromProto(rms.ToProto()).ok());
  EXPECT_EQ(copy.mean(), rms.mean());
  model::RunningStatsState bad = rms.ToProto();
  bad.set_var(-1);
  EXPECT_THAT(copy.FromProto(bad).message(), HasSubstr("invalid"));
}

TEST(ExplainedVarianceTest, PerfectConstantAndUselessPredictions) {
  const std::vector<float> y = {1, 2, 3, 4};
  EXPECT_NEAR(ExplainedVariance(y.data(), y.data(), 4), 1.0, 1e-12);
  const std::vector<float> mean(4, 2.5f);
  EXPECT_NEAR(ExplainedVariance(mean.data(), y.data(), 4), 0.0, 1e-12);
  const std::vector<float> neg = {4, 3, 2, 1};
  EXPECT_NEAR(ExplainedVariance(neg.data(), y.data(), 4), -3.0, 1e-12);
}

class RolloutTest : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = TinyConfig();
    game_ = env::Game::Create(config_.env()).value();
    bundle_ = actor::NewModelBundle(config_, nullptr);
  }
  config::LocusConfig config_;
  std::shared_ptr<const env::Game> game_;
  nn::ModelBundle bundle_;
};

TEST_F(RolloutTest, SamplesCarryValuesBootstrapsAndLogProbs) {
  env::VectorEnv venv(game_, 3, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle_, &venv);
  Rng rng(5);
  actor::RolloutBuffer ro;
  int episodes = 0;
  const actor::ValueScale scale{2.0, 3.0};  // a de-normalisation, to see it applied everywhere
  ASSERT_TRUE(worker.Collect(30, rng, scale, ro, [&](const env::EpisodeStats&) { ++episodes; }));
  ASSERT_EQ(ro.size(), 30 * 3 * 2);
  EXPECT_GT(episodes, 0);
  int timeouts = 0, terminals = 0;
  std::vector<float> logp(env::kNumActions);
  auto& critic = *bundle_.critic;
  for (int t = 0; t < ro.steps; ++t) {
    for (int r = 0; r < ro.streams; ++r) {
      const size_t i = static_cast<size_t>(t) * ro.streams + r;
      const uint8_t* mask = ro.masks.data() + i * env::kNumActions;
      ASSERT_TRUE(mask[ro.taken[i]]) << "a masked action was sampled";
      // The behaviour log-prob is the actor's, under the mask.
      bundle_.actor->Forward(ro.actor_obs.data() + i * ro.actor_obs_size,
                             ro.embedding.data() + i * ro.embedding_dim, 1);
      nn::MaskedLogSoftmax(bundle_.actor->head_output(0), mask, 1, env::kNumActions, logp.data());
      EXPECT_NEAR(ro.log_probs[i], logp[ro.taken[i]], 1e-4);
      // The value is the critic's of the privileged input, de-normalised.
      critic.Forward(ro.critic_obs.data() + i * ro.critic_obs_size,
                     ro.embedding.data() + i * ro.embedding_dim, 1);
      EXPECT_NEAR(ro.values[i], scale(critic.head_output(0)[0]), 1e-4);
      // Both agents of an env share the reward and the flags.
      const size_t mate = i ^ 1;
      EXPECT_EQ(ro.rewards[i], ro.rewards[mate]);
      EXPECT_EQ(ro.episode_end[i], ro.episode_end[mate]);
      if (ro.terminal[i]) {
        ++terminals;
        EXPECT_TRUE(ro.episode_end[i]);
        EXPECT_EQ(ro.next_values[i], 0.0f);
      } else if (ro.episode_end[i]) {
        ++timeouts;  // bootstrapped from the final state: a critic value, not the next episode's
        if (t + 1 < ro.steps) {
          EXPECT_NE(ro.next_values[i], ro.values[i + ro.streams]);
        }
        EXPECT_NE(ro.next_values[i], 0.0f);
      } else if (t + 1 < ro.steps) {
        EXPECT_EQ(ro.next_values[i], ro.values[i + ro.streams]);
      }
    }
  }
  EXPECT_GT(timeouts, 0);  // 12-step episodes in 30 steps
  // Collecting again continues the same episodes (no reset between rollouts).
  actor::RolloutBuffer again;
  ASSERT_TRUE(worker.Collect(2, rng, scale, again, {}));
  (void)terminals;
}

// train.imitation: each sample's label is what a BayesSearch following that env's episode from
// its start would do there, and a worker on envs restored from a snapshot mid-episode (a
// resumed run) labels the rest of those episodes the same.
TEST_F(RolloutTest, ExpertLabelsAreTheSearchersActionsAndSurviveARestore) {
  env::VectorEnv venv(game_, 3, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle_, &venv);
  const env::BayesSearch::Options options;
  worker.set_expert(options);
  Rng rng(5);
  actor::RolloutBuffer ro;
  ASSERT_TRUE(worker.Collect(20, rng, {}, ro, {}));
  // The same episodes replayed with the actions taken, each followed by its own searcher.
  env::VectorEnv ref(game_, 3, 11, 1);
  ref.Reset();
  std::vector<env::BayesSearch> searchers(3, env::BayesSearch(options));
  std::vector<uint8_t> fresh(3, 1);
  std::vector<int> acts(2), taken(6);
  std::array<int, env::kNumActions> kinds{};
  for (int t = 0; t < ro.steps; ++t) {
    for (int e = 0; e < 3; ++e) {
      if (fresh[e]) searchers[e].Reset(ref.env(e));
      fresh[e] = 0;
      searchers[e].Act(ref.env(e), acts);
      for (int a = 0; a < 2; ++a) {
        const size_t i = static_cast<size_t>(t) * ro.streams + e * 2 + a;
        ASSERT_EQ(ro.expert[i], acts[a]) << "step " << t << " env " << e << " agent " << a;
        ASSERT_TRUE(ro.masks[i * env::kNumActions + acts[a]]);
        ++kinds[acts[a]];
      }
    }
    std::copy_n(ro.taken.begin() + static_cast<size_t>(t) * ro.streams, 6, taken.begin());
    ref.Step(taken);
    for (int e = 0; e < 3; ++e) fresh[e] = ref.resets()[e];
  }
  // The labels are the searcher's kinds of action: a walker's moves and the others' idling.
  EXPECT_GT(std::accumulate(kinds.begin(), kinds.begin() + env::kNumMoves, 0), 0);
  EXPECT_GT(kinds[env::kActionIdle], 0);

  // A worker on a copy of the envs, mid-episode, labels the next steps as the first one does.
  env::VectorEnv restored(game_, 3, 11, 1);
  ASSERT_TRUE(restored.Restore(venv.Snapshot()).ok());
  actor::RolloutWorker second(&bundle_, &restored);
  second.set_expert(options);
  Rng rng2 = rng;
  actor::RolloutBuffer a, b;
  ASSERT_TRUE(worker.Collect(10, rng, {}, a, {}));
  ASSERT_TRUE(second.Collect(10, rng2, {}, b, {}));
  EXPECT_EQ(a.taken, b.taken);
  EXPECT_EQ(a.expert, b.expert);
  // Without an expert every label is -1.
  worker.clear_expert();
  ASSERT_TRUE(worker.Collect(2, rng, {}, a, {}));
  EXPECT_TRUE(std::all_of(a.expert.begin(), a.expert.end(), [](int32_t x) { return x == -1; }));
}

// model.flag_belief_threshold: the worker masks a flag exactly where the observation's belief
// plane for it is below the threshold, samples only what is left, and stores that mask.
TEST_F(RolloutTest, TheFlagRuleMasksTheFlagsTheBeliefRulesOutInTheSamples) {
  config::LocusConfig cfg = config_;
  cfg.mutable_env()->set_observe_source_belief(true);
  cfg.mutable_model()->set_flag_belief_threshold(0.05);
  auto game = env::Game::Create(cfg.env()).value();
  nn::ModelBundle bundle = actor::NewModelBundle(cfg, nullptr);
  env::VectorEnv venv(game, 4, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle, &venv);
  worker.set_flag_belief_threshold(0.05);
  Rng rng(5);
  actor::RolloutBuffer ro;
  ASSERT_TRUE(worker.Collect(40, rng, {}, ro, {}));
  const int nn = cfg.env().window() * cfg.env().window(), channels = game->actor_channels();
  int masked = 0, kept = 0;
  for (int64_t i = 0; i < ro.size(); ++i) {
    const float* obs = ro.actor_obs.data() + i * ro.actor_obs_size;
    const uint8_t* mask = ro.masks.data() + i * env::kNumActions;
    ASSERT_TRUE(mask[ro.taken[i]]) << "a masked action was sampled";
    const float absent = obs[(channels - 2) * nn], unreachable = obs[(channels - 1) * nn];
    EXPECT_EQ(mask[env::kActionFlagNoTarget], absent >= 0.05f ? 1 : 0) << i;
    EXPECT_EQ(mask[env::kActionFlagUnreachable], unreachable >= 0.05f ? 1 : 0) << i;
    masked += (absent < 0.05f) + (unreachable < 0.05f);
    kept += (absent >= 0.05f) + (unreachable >= 0.05f);
  }
  EXPECT_GT(masked, 0);
  EXPECT_GT(kept, 0);
}

TEST_F(RolloutTest, RaisedStopFlagEndsCollection) {
  env::VectorEnv venv(game_, 2, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle_, &venv);
  std::atomic<bool> stop{true};
  worker.set_stop(&stop);
  Rng rng(5);
  actor::RolloutBuffer ro;
  EXPECT_FALSE(worker.Collect(5, rng, {}, ro, {}));
  EXPECT_FALSE(worker.preempted());
}

// The preemption test (a sync actor's "newer weights have come"): asked between steps, it ends
// the rollout at the step it first holds, says so, and leaves the envs where they were.
TEST_F(RolloutTest, APreemptionEndsCollectionAtTheStepItHolds) {
  env::VectorEnv venv(game_, 2, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle_, &venv);
  int asked = 0;
  worker.set_preempt([&] { return ++asked == 4; });
  Rng rng(5);
  actor::RolloutBuffer ro;
  EXPECT_FALSE(worker.Collect(10, rng, {}, ro, {}));
  EXPECT_TRUE(worker.preempted());
  EXPECT_EQ(asked, 4);  // three steps taken, the fourth not
  // Without it holding, the next rollout is whole.
  EXPECT_TRUE(worker.Collect(10, rng, {}, ro, {}));
  EXPECT_FALSE(worker.preempted());
}

// One-step episodes where the idle action (always legal) earns +1 and every other action -1:
// after a PPO update the actions taken with a positive advantage have become more likely and
// those with a negative one less likely (the log-ratio against the behaviour policy, which the
// clipped surrogate maximises times the advantage).
TEST_F(RolloutTest, UpdateMovesThePolicyTowardPositiveAdvantages) {
  env::VectorEnv venv(game_, 16, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle_, &venv);
  Rng rng(5);
  actor::RolloutBuffer ro;
  ASSERT_TRUE(worker.Collect(8, rng, {}, ro, {}));
  int good = 0;
  for (int64_t i = 0; i < ro.size(); ++i) {
    good += ro.taken[i] == env::kActionIdle;
    ro.rewards[i] = ro.taken[i] == env::kActionIdle ? 1.0f : -1.0f;
    ro.terminal[i] = ro.episode_end[i] = 1;
    ro.next_values[i] = 0.0f;
    ro.values[i] = 0.0f;  // so the advantage is the reward itself
  }
  ASSERT_GT(good, 5);
  auto mean_log_ratio = [&](bool positive) {
    double sum = 0;
    int count = 0;
    std::vector<float> logp(env::kNumActions);
    for (int64_t i = 0; i < ro.size(); ++i) {
      if ((ro.rewards[i] > 0) != positive) continue;
      bundle_.actor->Forward(ro.actor_obs.data() + i * ro.actor_obs_size,
                             ro.embedding.data() + i * ro.embedding_dim, 1);
      nn::MaskedLogSoftmax(bundle_.actor->head_output(0), ro.masks.data() + i * env::kNumActions, 1,
                           env::kNumActions, logp.data());
      sum += logp[ro.taken[i]] - ro.log_probs[i];
      ++count;
    }
    return sum / count;
  };
  EXPECT_NEAR(mean_log_ratio(true), 0.0, 1e-5);  // before: the behaviour policy itself
  config::PpoConfig ppo = config_.ppo();
  ppo.set_epochs(4);
  ppo.set_entropy_coef(0.0);
  PpoUpdater updater(ppo, &bundle_);
  Rng shuffle(1);
  PpoUpdateStats st = updater.Update(ro, 1e-3, shuffle);
  EXPECT_GT(mean_log_ratio(true), 0.01);
  EXPECT_LT(mean_log_ratio(false), -0.001);
  EXPECT_EQ(st.epochs, 4);
  EXPECT_GT(st.minibatches, 0);
  EXPECT_EQ(st.skipped, 0);
  EXPECT_GT(st.approx_kl, 0.0);
  EXPECT_EQ(st.samples, ro.size());
  EXPECT_EQ(updater.actor_optimizer().steps(), st.minibatches);
}

TEST_F(RolloutTest, SamplesCarryTheirEpisodesScenario) {
  env::VectorEnv venv(game_, 6, 11, 1);
  venv.Reset();
  std::vector<uint8_t> first(6);
  for (int e = 0; e < 6; ++e) first[e] = static_cast<uint8_t>(venv.env(e).scenario());
  actor::RolloutWorker worker(&bundle_, &venv);
  Rng rng(5);
  actor::RolloutBuffer ro;
  ASSERT_TRUE(worker.Collect(40, rng, {}, ro, {}));
  const int n = config_.env().num_agents();
  std::array<int, env::kNumScenarios> seen{};
  for (int t = 0; t < ro.steps; ++t)
    for (int e = 0; e < 6; ++e)
      for (int a = 0; a < n; ++a) {
        const size_t i = static_cast<size_t>(t) * ro.streams + e * n + a;
        ASSERT_LT(ro.scenario[i], env::kNumScenarios);
        ++seen[ro.scenario[i]];
        if (t == 0) {
          EXPECT_EQ(ro.scenario[i], first[e]);
        }
        // Within an episode the scenario stays; it may change only after an episode end.
        if (t > 0 && !ro.episode_end[i - ro.streams]) {
          EXPECT_EQ(ro.scenario[i], ro.scenario[i - ro.streams]);
        }
      }
  EXPECT_GT(seen[0], 0);
  // A buffer that was not collected here (chunks) knows no scenario.
  actor::RolloutBuffer other;
  other.Resize(2, 4, 6, 7, 3, env::kNumActions);
  for (uint8_t k : other.scenario) EXPECT_EQ(k, actor::RolloutBuffer::kUnknownScenario);
}

TEST(AdvantageNormalisationTest, EachScenarioIsStandardisedOnItsOwn) {
  // Reachable advantages of scale 0.01, unreachable ones of scale 100 around 300, two samples
  // of an unknown scenario (chunks), and an absent one alone.
  const uint8_t unknown = actor::RolloutBuffer::kUnknownScenario;
  std::vector<uint8_t> scenario = {0, 1, 0, 1, 0, 1, unknown, unknown, 2};
  std::vector<float> adv = {0.01f, 400, -0.01f, 200, 0.02f, 300, 5, 7, 42};
  NormalizeAdvantagesByScenario(scenario, adv);
  auto stats = [&](uint8_t k) {
    double m = 0, n = 0, v = 0;
    for (size_t i = 0; i < adv.size(); ++i)
      if (scenario[i] == k) m += adv[i], ++n;
    m /= n;
    for (size_t i = 0; i < adv.size(); ++i)
      if (scenario[i] == k) v += (adv[i] - m) * (adv[i] - m);
    return std::pair{m, std::sqrt(v / (n - 1))};
  };
  for (uint8_t k : {uint8_t{0}, uint8_t{1}, unknown}) {
    EXPECT_NEAR(stats(k).first, 0.0, 1e-5) << int{k};
    EXPECT_NEAR(stats(k).second, 1.0, 1e-4) << int{k};
  }
  // Within a scenario the order is kept: the largest advantage stays the largest.
  EXPECT_GT(adv[4], adv[0]);
  EXPECT_GT(adv[0], adv[2]);
  EXPECT_NEAR(adv[1], 1.0, 1e-4);
  EXPECT_NEAR(adv[3], -1.0, 1e-4);
  EXPECT_NEAR(adv[8], 0.0, 1e-6);  // a group of one: centred, no scale
}

TEST(AdvantageNormalisationTest, AdvantageClipBoundsTheSurrogate) {
  // Two samples at ratio 1 (log-probs equal the behaviour's), raw advantages +10 and -6.
  const int k = env::kNumActions;
  std::vector<float> logits(2 * k, 0.0f), values = {0, 0};
  std::vector<uint8_t> masks(2 * k, 1);
  const std::vector<int32_t> taken = {3, 4};
  const float lp = -std::log(static_cast<float>(k));
  const std::vector<float> old_logp = {lp, lp}, adv = {10, -6}, ret = {0, 0}, oldv = {0, 0};
  nn::PpoMinibatch<float> mb;
  mb.size = 2;
  mb.actions = k;
  mb.masks = masks.data();
  mb.taken = taken.data();
  mb.old_log_probs = old_logp.data();
  mb.advantages = adv.data();
  mb.returns = ret.data();
  mb.old_values = oldv.data();
  std::vector<float> logp(2 * k), d_logits(2 * k), d_values(2);
  nn::PpoLossOptions o;
  o.normalize_advantages = false;
  o.entropy_coef = 0;
  auto loss = [&] {
    return nn::PpoLoss(mb, logits.data(), values.data(), o, logp.data(), d_logits.data(),
                       d_values.data())
        .policy_loss;
  };
  EXPECT_NEAR(loss(), -(10 - 6) / 2.0, 1e-5);
  o.advantage_clip = 2.0;
  EXPECT_NEAR(loss(), -(2 - 2) / 2.0, 1e-5);
  o.advantage_clip = 8.0;
  EXPECT_NEAR(loss(), -(8 - 6) / 2.0, 1e-5);
  // A negative clip is refused by name.
  config::LocusConfig config;
  config.mutable_ppo()->set_advantage_clip(-1);
  EXPECT_THAT(ValidateConfig(config).message(), HasSubstr("ppo.advantage_clip"));
}

// With ppo.normalize_advantages_by_scenario the update still moves the policy toward the
// actions with a positive advantage, and the statistics report each scenario's raw signal.
TEST_F(RolloutTest, UpdateWithScenarioNormalisationReportsEachScenariosSignal) {
  env::VectorEnv venv(game_, 16, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle_, &venv);
  Rng rng(5);
  actor::RolloutBuffer ro;
  ASSERT_TRUE(worker.Collect(8, rng, {}, ro, {}));
  for (int64_t i = 0; i < ro.size(); ++i) {
    ro.scenario[i] = static_cast<uint8_t>(i % 2);  // reachable / unreachable, interleaved
    const float sign = ro.taken[i] == env::kActionIdle ? 1.0f : -1.0f;
    ro.rewards[i] = i % 2 == 0 ? 0.01f * sign : 100.0f * sign - 300.0f;
    ro.terminal[i] = ro.episode_end[i] = 1;
    ro.next_values[i] = 0.0f;
    ro.values[i] = 0.0f;
  }
  config::PpoConfig ppo = config_.ppo();
  ppo.set_epochs(4);
  ppo.set_entropy_coef(0.0);
  ppo.set_normalize_advantages_by_scenario(true);
  ppo.set_advantage_clip(3.0);
  PpoUpdater updater(ppo, &bundle_);
  Rng shuffle(1);
  const PpoUpdateStats st = updater.Update(ro, 1e-3, shuffle);
  double idle = 0, other = 0;
  int n_idle = 0, n_other = 0;
  std::vector<float> logp(env::kNumActions);
  for (int64_t i = 0; i < ro.size(); ++i) {
    bundle_.actor->Forward(ro.actor_obs.data() + i * ro.actor_obs_size,
                           ro.embedding.data() + i * ro.embedding_dim, 1);
    nn::MaskedLogSoftmax(bundle_.actor->head_output(0), ro.masks.data() + i * env::kNumActions, 1,
                         env::kNumActions, logp.data());
    const double r = logp[ro.taken[i]] - ro.log_probs[i];
    if (ro.taken[i] == env::kActionIdle) {
      idle += r;
      ++n_idle;
    } else {
      other += r;
      ++n_other;
    }
  }
  ASSERT_GT(n_idle, 5);
  EXPECT_GT(idle / n_idle, 0.01);
  EXPECT_LT(other / n_other, -0.001);
  EXPECT_EQ(st.scenarios[0].samples + st.scenarios[1].samples, ro.size());
  EXPECT_EQ(st.scenarios[2].samples, 0);
  EXPECT_LT(st.scenarios[0].advantage_std, 0.011);
  EXPECT_GT(st.scenarios[1].advantage_std, 50);
  EXPECT_NEAR(st.scenarios[1].advantage_mean, st.scenarios[1].return_mean, 1e-3);
  EXPECT_LT(st.scenarios[1].advantage_mean, -200);
  ASSERT_EQ(st.epoch_kl.size(), 4u);
  EXPECT_EQ(st.epoch_clip.size(), 4u);
  EXPECT_GT(st.epoch_kl.back(), 0.0);
}

TEST_F(RolloutTest, GreedyPolicyIsTheMaskedArgmaxAndEvaluationIsRepeatable) {
  GreedyModelPolicy policy(&bundle_);
  env::State state(game_);
  state.Reset(99);
  policy.BeginEpisode(state);
  std::vector<int> actions(2);
  policy.Act(state, actions);
  std::vector<float> obs(game_->actor_obs_size()), layout(game_->layout_size());
  std::vector<uint8_t> mask(env::kNumActions);
  state.LayoutTensor(layout);
  std::vector<float> emb(bundle_.encoder->Forward(layout.data(), 1),
                         bundle_.encoder->Forward(layout.data(), 1) + 8);
  for (int a = 0; a < 2; ++a) {
    state.ObservationTensor(a, obs);
    state.LegalActionMask(a, mask);
    bundle_.actor->Forward(obs.data(), emb.data(), 1);
    EXPECT_EQ(actions[a],
              nn::MaskedArgmax(bundle_.actor->head_output(0), mask.data(), env::kNumActions));
  }
  const EvalSummary a = EvaluateGreedy(bundle_, game_, 200, 3, 4);
  const EvalSummary b = EvaluateGreedy(bundle_, game_, 200, 3, 4);
  EXPECT_GT(a.overall.episodes, 0);
  EXPECT_EQ(a.ToJson(), b.ToJson());
}

TEST(DecisionStatsTest, CountsTheChosenKindAndTheMassOnEachKind) {
  DecisionStats d;
  // Idle 0.4 against eight moves of 0.07 (0.56 together): the argmax idles although the
  // policy would rather move.
  std::array<float, env::kNumActions> p{};
  for (int i = 0; i < 8; ++i) p[i] = 0.07f;
  p[env::kActionIdle] = 0.4f;
  p[env::kActionFlagNoTarget] = 0.04f;
  d.Add(env::kActionIdle, p.data());
  // A move with all the mass on moves.
  std::array<float, env::kNumActions> q{};
  q[3] = 1.0f;
  d.Add(3, q.data());
  d.Add(env::kActionFlagUnreachable, p.data());
  EXPECT_EQ(d.chosen, (std::array<int64_t, 4>{1, 1, 0, 1}));
  EXPECT_EQ(d.idle_outweighed, 1);
  const nlohmann::json j = d.ToJson();
  EXPECT_EQ(j["decisions"], 3);
  EXPECT_NEAR(j["idle"]["mean_mass"]["move"].get<double>(), 0.56, 1e-6);
  EXPECT_NEAR(j["idle"]["mean_mass"]["idle"].get<double>(), 0.4, 1e-6);
  EXPECT_NEAR(j["idle"]["mean_mass"]["no_target"].get<double>(), 0.04, 1e-6);
  EXPECT_NEAR(j["move"]["mean_mass"]["move"].get<double>(), 1.0, 1e-6);
  EXPECT_NEAR(j["unreachable"]["share"].get<double>(), 1.0 / 3, 1e-9);
  EXPECT_EQ(j["no_target"]["chosen"], 0);
}

TEST_F(RolloutTest, GreedyPolicyCountsOneDecisionPerAgentAndStep) {
  GreedyModelPolicy policy(&bundle_);
  EvalOptions options;
  options.episodes = 5;
  options.seed = 11;
  const EvalSummary summary = Evaluate(game_, policy, options);
  int64_t total = 0;
  for (int64_t c : policy.decisions().chosen) total += c;
  EXPECT_EQ(total, static_cast<int64_t>(std::llround(summary.overall.total_length)) * 2);
}

TEST_F(RolloutTest, SampledPolicyDrawsFromTheMaskedSoftmaxRepeatablyPerSeed) {
  // The untrained actor is near uniform: sampled actions vary, greedy ones do not; every sampled
  // action is legal, and the same seed gives the same actions.
  env::State state(game_);
  state.Reset(99);
  GreedyModelPolicy greedy(&bundle_), one(&bundle_, "s", 5), two(&bundle_, "s", 5),
      other(&bundle_, "s", 6);
  for (auto* p : {&greedy, &one, &two, &other}) p->BeginEpisode(state);
  std::vector<int> g(2), x(2), y(2), z(2);
  std::set<int> seen;
  int differs_from_greedy = 0, differs_by_seed = 0;
  std::vector<uint8_t> mask(env::kNumActions);
  for (int i = 0; i < 200; ++i) {
    greedy.Act(state, g);
    one.Act(state, x);
    two.Act(state, y);
    other.Act(state, z);
    ASSERT_EQ(x, y) << "same seed, call " << i;
    for (int a = 0; a < 2; ++a) {
      state.LegalActionMask(a, mask);
      ASSERT_TRUE(mask[x[a]]) << "sampled a masked action";
      seen.insert(x[a]);
      differs_from_greedy += x[a] != g[a];
      differs_by_seed += x[a] != z[a];
    }
  }
  EXPECT_GE(seen.size(), 4u);
  EXPECT_GT(differs_from_greedy, 100);
  EXPECT_GT(differs_by_seed, 100);
}

TEST_F(RolloutTest, GreedyEvaluationRunsEveryEpisodeStartedWithinTheBudgetToItsEnd) {
  // No flag actions and no source: every episode times out after max_steps (12). With a budget
  // of 200 steps on 4 envs (50 each), each env starts episodes at steps 0, 12, 24, 36 and 48:
  // all five count, the last one run to step 60. Dropping the episode in flight at step 50
  // would give 16 episodes and 192 steps.
  config::LocusConfig config = config_;
  config.mutable_env()->set_flag_actions(false);
  auto* weights = config.mutable_env()->mutable_scenario_weights();
  weights->set_reachable(0.0);
  weights->set_unreachable(0.0);
  weights->set_absent(1.0);
  auto game = env::Game::Create(config.env());
  ASSERT_TRUE(game.ok()) << game.status().ToString();
  const EvalSummary s = EvaluateGreedy(bundle_, *game, 200, 3, 4);
  EXPECT_EQ(s.overall.episodes, 20);
  EXPECT_EQ(s.env_steps, 240);
}

TEST(TrainerTest, TimeSplitAccountsForTheLoopAndTheLogShowsProgress) {
  const config::LocusConfig config = TinyConfig();
  const std::string dir = TempRunDir("time");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  auto r = TrainSerial(&config, opts);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const TimeSplit& t = r->time;
  EXPECT_EQ(t.updates, 4);
  EXPECT_EQ(t.env_steps, 192);
  EXPECT_GT(t.collect_s, 0);
  EXPECT_GT(t.epochs_s, 0);
  EXPECT_GT(t.update_flops, 0);
  EXPECT_GT(t.eval_s, 0);  // evaluations at 96 and 192 env steps
  EXPECT_GE(t.publish_s, 0);
  EXPECT_LE(t.collect_s + t.gae_s + t.epochs_s + t.publish_s + t.eval_s, t.wall_s);
  // The FLOPs are 6 x (actor + critic multiply-adds) per sample through the epochs.
  auto bundle = nn::ModelBundle::Load(r->policy_path);
  ASSERT_TRUE(bundle.ok());
  const double macs =
      static_cast<double>(bundle->actor->MacsPerSample() + bundle->critic->MacsPerSample());
  // Every minibatch is a full 40 samples here: 96 samples per update are 40 + 40, and the
  // 16-sample tail is folded away.
  const auto rows = ReadCsv(fs::path(dir) / "train.csv");
  ASSERT_EQ(rows.size(), 5u);
  const auto col = std::find(rows[0].begin(), rows[0].end(), "minibatches") - rows[0].begin();
  double passes = 0;
  for (size_t i = 1; i < rows.size(); ++i) passes += 40 * std::stod(rows[i][col]);
  EXPECT_EQ(passes, 40 * 2 * 2 * 4);
  EXPECT_NEAR(t.update_flops, 6 * macs * passes, 1e-6 * t.update_flops);
  // The log names the progress and, once a rate is known, the time left.
  const std::string log = ReadFile((fs::path(dir) / "learner.log").string()).value();
  EXPECT_THAT(log, HasSubstr("update 2 | 96 env steps 50.0% ETA "));
  EXPECT_THAT(log, HasSubstr("update 4 | 192 env steps 100.0% ETA 0s"));
  EXPECT_THAT(log, HasSubstr("this process: 4 updates, 192 env steps in"));
}

TEST(TrainerTest, ResumedRunEqualsUninterruptedRun) {
  const config::LocusConfig config = TinyConfig();
  const std::string full = TempRunDir("full"), split = TempRunDir("split");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = full;
  auto a = TrainSerial(&config, opts);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_EQ(a->updates, 4);  // 192 env steps at 48 per update
  EXPECT_EQ(a->env_steps, 192);
  EXPECT_FALSE(a->interrupted);

  opts.run_dir = split;
  opts.stop_after_updates = 2;
  auto b1 = TrainSerial(&config, opts);
  ASSERT_TRUE(b1.ok()) << b1.status().ToString();
  EXPECT_EQ(b1->updates, 2);
  opts.stop_after_updates = 0;
  opts.resume = true;
  auto b2 = TrainSerial(nullptr, opts);
  ASSERT_TRUE(b2.ok()) << b2.status().ToString();
  EXPECT_EQ(b2->updates, 4);

  auto pa = nn::ModelBundle::Load(a->policy_path), pb = nn::ModelBundle::Load(b2->policy_path);
  ASSERT_TRUE(pa.ok() && pb.ok());
  EXPECT_EQ(pa->policy_version, 4);
  EXPECT_EQ(pb->policy_version, 4);
  const auto xa = pa->actor->params(), xb = pb->actor->params();
  ASSERT_EQ(xa.size(), xb.size());
  EXPECT_EQ(std::memcmp(xa.data(), xb.data(), xa.size() * sizeof(float)), 0)
      << "actor weights differ";
  const auto ca = pa->critic->params(), cb = pb->critic->params();
  EXPECT_EQ(std::memcmp(ca.data(), cb.data(), ca.size() * sizeof(float)), 0)
      << "critic weights differ";
  // Same metrics row for row (wall-clock columns aside), and the same evaluations.
  const auto ta = TrainRowsWithoutTimes(fs::path(full) / "train.csv");
  EXPECT_EQ(ta.size(), 5u);  // header + 4 updates
  EXPECT_EQ(ta, TrainRowsWithoutTimes(fs::path(split) / "train.csv"));
  const auto ea = ReadCsv(fs::path(full) / "eval.csv");
  EXPECT_EQ(ea.size(), 4u);  // header + evals at 0, 96, 192 env steps
  EXPECT_EQ(ea, ReadCsv(fs::path(split) / "eval.csv"));
  // The newest keep_checkpoints = 2 are kept; the pre-trained encoder was saved for the run.
  EXPECT_TRUE(fs::exists(fs::path(full) / "checkpoints" / "ckpt-00000004.pb"));
  EXPECT_TRUE(fs::exists(fs::path(full) / "checkpoints" / "ckpt-00000003.pb"));
  EXPECT_FALSE(fs::exists(fs::path(full) / "checkpoints" / "ckpt-00000002.pb"));
  EXPECT_TRUE(fs::exists(fs::path(full) / "encoder.pb"));
  EXPECT_TRUE(fs::exists(fs::path(full) / "config.textproto"));
  fs::remove_all(full);
  fs::remove_all(split);
}

// The tiny run, 5 updates long, with a two-stage curriculum: updates 1-2 on a 7 x 7 playable
// square with no obstacle pieces, updates 3-4 on an 8 x 8 one with S = 5e8, update 5 on env
// itself.
config::LocusConfig TinyCurriculumConfig() {
  config::LocusConfig config = TinyConfig();
  config.mutable_train()->set_total_env_steps(240);
  auto* first = config.mutable_train()->add_curriculum();
  first->set_until_env_steps(96);
  first->set_playable_size(7);
  first->set_max_obstacles(0);
  auto* second = config.mutable_train()->add_curriculum();
  second->set_until_env_steps(192);
  second->set_playable_size(8);
  second->add_strength_values(5e8);
  EXPECT_TRUE(ValidateConfig(config).ok()) << ValidateConfig(config).ToString();
  return config;
}

TEST(TrainerTest, CurriculumIsDeterministicAndSurvivesResumeBitForBit) {
  const config::LocusConfig config = TinyCurriculumConfig();
  const std::string full = TempRunDir("cur_full");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = full;
  auto a = TrainSerial(&config, opts);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_EQ(a->updates, 5);
  const std::string log = ReadFile((fs::path(full) / "learner.log").string()).value();
  EXPECT_THAT(log, HasSubstr("curriculum stage 1 of 2 (until 96 env steps): a 7 x 7 playable "
                             "area, up to 0 obstacle pieces"));
  EXPECT_THAT(log, HasSubstr("curriculum stage 2 of 2 (until 192 env steps): a 8 x 8 playable "
                             "area, up to 6 obstacle pieces, S in {5e+08}"));
  EXPECT_THAT(log, HasSubstr("curriculum: past its 2 stages at 192 env steps"));
  // Each checkpoint names the stage its environments play.
  for (const auto& [update, stage] : {std::pair{3, 1}, {4, 1}, {5, 2}}) {
    auto ckpt = nn::ReadModelFile(
        (fs::path(full) / "checkpoints" / fmt::format("ckpt-{:08d}.pb", update)).string());
    if (update == 3) {  // keep_checkpoints 2: only 4 and 5 are left
      EXPECT_FALSE(ckpt.ok());
      continue;
    }
    ASSERT_TRUE(ckpt.ok()) << ckpt.status().ToString();
    EXPECT_EQ(ckpt->training().curriculum_stage(), stage) << "update " << update;
  }

  // The same run without the curriculum ends elsewhere: the stages change the episodes.
  config::LocusConfig plain = config;
  plain.mutable_train()->clear_curriculum();
  const std::string other = TempRunDir("cur_plain");
  opts.run_dir = other;
  auto p = TrainSerial(&plain, opts);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  auto pa = nn::ModelBundle::Load(a->policy_path), pp = nn::ModelBundle::Load(p->policy_path);
  ASSERT_TRUE(pa.ok() && pp.ok());
  const auto xa = pa->actor->params();
  EXPECT_NE(std::memcmp(xa.data(), pp->actor->params().data(), xa.size() * sizeof(float)), 0);

  // Stopped at a stage boundary (update 2: its checkpoint's envs are stage 1's, the next update
  // starts stage 2) and inside a stage (update 3: update 4 goes on with the episodes of stage 2
  // under way), then resumed: the same run, bit for bit.
  for (const int stop : {2, 3}) {
    const std::string split = TempRunDir(fmt::format("cur_split{}", stop));
    opts.run_dir = split;
    opts.resume = false;
    opts.stop_after_updates = stop;
    ASSERT_TRUE(TrainSerial(&config, opts).ok());
    opts.stop_after_updates = 0;
    opts.resume = true;
    auto b = TrainSerial(nullptr, opts);
    ASSERT_TRUE(b.ok()) << b.status().ToString();
    EXPECT_EQ(b->updates, 5);
    auto pb = nn::ModelBundle::Load(b->policy_path);
    ASSERT_TRUE(pb.ok());
    EXPECT_EQ(std::memcmp(xa.data(), pb->actor->params().data(), xa.size() * sizeof(float)), 0)
        << "actor weights differ after a resume at update " << stop;
    EXPECT_EQ(TrainRowsWithoutTimes(fs::path(full) / "train.csv"),
              TrainRowsWithoutTimes(fs::path(split) / "train.csv"))
        << "resumed at update " << stop;
    fs::remove_all(split);
  }
  fs::remove_all(full);
  fs::remove_all(other);
}

// The actor's weights in a checkpoint of `dir`.
std::vector<float> ActorOf(const std::string& dir, int update) {
  const fs::path path = fs::path(dir) / "checkpoints" / fmt::format("ckpt-{:08d}.pb", update);
  auto b = nn::ModelBundle::Load(path.string());
  EXPECT_TRUE(b.ok()) << b.status().ToString();
  if (!b.ok()) return {};
  return std::vector<float>(b->actor->params().begin(), b->actor->params().end());
}

TEST(TrainerTest, ANewRunDropsTheRowsOfAnAbortedStart) {
  // A start that died before its first checkpoint left an evaluation and an update row.
  const config::LocusConfig config = TinyConfig();
  const std::string dir = TempRunDir("aborted");
  fs::create_directories(dir);
  ASSERT_TRUE(WriteFileAtomic((fs::path(dir) / "eval.csv").string(), "update,x\n0,stale\n").ok());
  ASSERT_TRUE(WriteFileAtomic((fs::path(dir) / "train.csv").string(), "update,x\n1,stale\n").ok());
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  opts.stop_after_updates = 2;
  ASSERT_TRUE(TrainSerial(&config, opts).ok());
  const auto eval = ReadCsv(fs::path(dir) / "eval.csv");
  ASSERT_EQ(eval.size(), 3u);  // header, the evaluations at 0 and 96 env steps
  EXPECT_EQ(eval[1][0], "0");
  EXPECT_NE(eval[1][1], "stale");
  EXPECT_EQ(ReadCsv(fs::path(dir) / "train.csv").size(), 3u);
  fs::remove_all(dir);
}

TEST(TrainerTest, AveragedPolicyIsTheMeanOfTheLastUpdatesActors) {
  config::LocusConfig config = TinyConfig();
  config.mutable_train()->set_keep_checkpoints(10);
  // 4 updates of 48 env steps: the last half of 192 env steps is updates 3 and 4.
  config.mutable_train()->set_average_policy_fraction(0.5);
  const std::string dir = TempRunDir("average");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  auto r = TrainSerial(&config, opts);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->updates, 4);

  const std::vector<float> w3 = ActorOf(dir, 3), w4 = ActorOf(dir, 4);
  ASSERT_EQ(w3.size(), w4.size());
  auto policy = nn::ReadModelFile(r->policy_path);
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  EXPECT_EQ(nn::FindNetwork(*policy, "actor_average"), nullptr);  // folded into the actor
  EXPECT_FALSE(policy->has_training());
  auto pb = nn::ModelBundle::FromFile(*policy, "policy");
  ASSERT_TRUE(pb.ok()) << pb.status().ToString();
  const auto avg = pb->actor->params();
  ASSERT_EQ(avg.size(), w4.size());
  double moved = 0.0;
  for (size_t i = 0; i < avg.size(); ++i) {
    ASSERT_NEAR(avg[i], 0.5f * (w3[i] + w4[i]), 1e-6) << "weight " << i;
    moved = std::max(moved, static_cast<double>(std::abs(w4[i] - w3[i])));
  }
  EXPECT_GT(moved, 1e-4);  // the two updates differ, so the mean is neither of them

  // The checkpoints say how many updates their mean holds; the critic is the last update's.
  auto c2 = nn::ReadModelFile((fs::path(dir) / "checkpoints" / "ckpt-00000002.pb").string());
  auto c4 = nn::ReadModelFile((fs::path(dir) / "checkpoints" / "ckpt-00000004.pb").string());
  ASSERT_TRUE(c2.ok() && c4.ok());
  EXPECT_EQ(c2->training().averaged_updates(), 0);
  EXPECT_EQ(nn::FindNetwork(*c2, "actor_average"), nullptr);
  EXPECT_EQ(c4->training().averaged_updates(), 2);
  // policy.pb keeps the critic's value scale of the last update.
  ASSERT_TRUE(policy->has_value_norm());
  EXPECT_EQ(policy->value_norm().mean(), c4->training().value_norm().mean());
  EXPECT_EQ(policy->value_norm().var(), c4->training().value_norm().var());
  EXPECT_GT(policy->value_norm().count(), 0.0);
  auto b4 = nn::ModelBundle::FromFile(*c4, "ckpt 4");
  ASSERT_TRUE(b4.ok());
  const auto ca = pb->critic->params(), cb = b4->critic->params();
  EXPECT_EQ(std::memcmp(ca.data(), cb.data(), ca.size() * sizeof(float)), 0);
  fs::remove_all(dir);
}

TEST(TrainerTest, ResumedRunSavesTheSameAveragedPolicy) {
  config::LocusConfig config = TinyConfig();
  config.mutable_train()->set_average_policy_fraction(0.75);  // updates 2, 3 and 4
  const std::string full = TempRunDir("avg_full"), split = TempRunDir("avg_split");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = full;
  auto a = TrainSerial(&config, opts);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  opts.run_dir = split;
  opts.stop_after_updates = 3;  // the checkpoint holds a mean of updates 2 and 3
  ASSERT_TRUE(TrainSerial(&config, opts).ok());
  opts.stop_after_updates = 0;
  opts.resume = true;
  auto b = TrainSerial(nullptr, opts);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(b->updates, 4);
  auto pa = nn::ModelBundle::Load(a->policy_path), pb = nn::ModelBundle::Load(b->policy_path);
  ASSERT_TRUE(pa.ok() && pb.ok());
  const auto xa = pa->actor->params(), xb = pb->actor->params();
  ASSERT_EQ(xa.size(), xb.size());
  EXPECT_EQ(std::memcmp(xa.data(), xb.data(), xa.size() * sizeof(float)), 0)
      << "the averaged actor differs after a resume";
  // And it is not the last update's actor.
  const std::vector<float> last = ActorOf(full, 4);
  EXPECT_NE(std::memcmp(xa.data(), last.data(), xa.size() * sizeof(float)), 0);

  // A newest checkpoint that has lost its mean is skipped, with the reason in the log; the run
  // redoes update 4 from checkpoint 3 and saves the same policy again.
  const std::string newest = (fs::path(split) / "checkpoints" / "ckpt-00000004.pb").string();
  auto file = nn::ReadModelFile(newest);
  ASSERT_TRUE(file.ok());
  auto* nets = file->mutable_networks();
  for (int i = 0; i < nets->size(); ++i)
    if (nets->Get(i).name() == "actor_average") nets->DeleteSubrange(i--, 1);
  ASSERT_TRUE(nn::WriteModelFile(newest, *file).ok());
  auto c = TrainSerial(nullptr, opts);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c->updates, 4);
  EXPECT_THAT(ReadFile((fs::path(split) / "learner.log").string()).value(),
              HasSubstr("no network 'actor_average'"));
  auto pc = nn::ModelBundle::Load(c->policy_path);
  ASSERT_TRUE(pc.ok());
  EXPECT_EQ(std::memcmp(xa.data(), pc->actor->params().data(), xa.size() * sizeof(float)), 0);
  fs::remove_all(full);
  fs::remove_all(split);
}

TEST(TrainerTest, ResumeSkipsACorruptNewestCheckpointAndKeepsIt) {
  config::LocusConfig config = TinyConfig();
  const std::string dir = TempRunDir("corrupt");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  opts.stop_after_updates = 2;
  ASSERT_TRUE(TrainSerial(&config, opts).ok());
  const fs::path newest = fs::path(dir) / "checkpoints" / "ckpt-00000002.pb";
  std::string bytes = ReadFile(newest.string()).value();
  bytes[bytes.size() / 2] ^= 0x5A;
  ASSERT_TRUE(WriteFileAtomic(newest.string(), bytes).ok());

  auto found = FindLatestCheckpoint(dir);
  ASSERT_TRUE(found.ok()) << found.status().ToString();
  EXPECT_THAT(found->path, HasSubstr("ckpt-00000001.pb"));
  ASSERT_EQ(found->skipped.size(), 1u);
  EXPECT_THAT(found->skipped[0], HasSubstr("ckpt-00000002.pb"));

  opts.resume = true;
  opts.stop_after_updates = 3;
  auto resumed = TrainSerial(nullptr, opts);
  ASSERT_TRUE(resumed.ok()) << resumed.status().ToString();
  EXPECT_EQ(resumed->updates, 3);
  // train.csv was rewound to update 1 and continued: rows 1, 2, 3 once each.
  const auto rows = ReadCsv(fs::path(dir) / "train.csv");
  ASSERT_EQ(rows.size(), 4u);
  EXPECT_EQ(rows[1][0], "1");
  EXPECT_EQ(rows[2][0], "2");
  EXPECT_EQ(rows[3][0], "3");
  auto log = ReadFile((fs::path(dir) / "learner.log").string());
  ASSERT_TRUE(log.ok());
  EXPECT_THAT(*log, HasSubstr("skipping checkpoint"));
  fs::remove_all(dir);
}

TEST(TrainerTest, StopFlagCheckpointsTheLastCompleteUpdate) {
  config::LocusConfig config = TinyConfig();
  const std::string dir = TempRunDir("stop");
  std::atomic<bool> stop{false};
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  opts.stop_after_updates = 1;
  ASSERT_TRUE(TrainSerial(&config, opts).ok());
  stop = true;  // as a signal handler would, before the next update finishes
  opts.resume = true;
  opts.stop_after_updates = 0;
  opts.stop = &stop;
  auto r = TrainSerial(nullptr, opts);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_TRUE(r->interrupted);
  EXPECT_EQ(r->updates, 1);
  EXPECT_TRUE(fs::exists(fs::path(dir) / "checkpoints" / "ckpt-00000001.pb"));
  auto policy = nn::ModelBundle::Load((fs::path(dir) / "policy.pb").string());
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  EXPECT_EQ(policy->policy_version, 1);
  fs::remove_all(dir);
}

// An experience source that collects like one actor would, then fails as a lost transport would.
class FailingSource : public ExperienceSource {
 public:
  explicit FailingSource(int good_collects) : good_(good_collects) {}
  Status Attach(spdlog::logger*, const std::string&, const config::LocusConfig& config) override {
    config_ = config;
    game_ = env::Game::Create(config.env()).value();
    venv_ = std::make_unique<env::VectorEnv>(game_, config.ppo().num_envs(), 3, 4);
    venv_->Reset();
    return Status::Ok();
  }
  StatusOr<bool> Collect(const model::ModelFile& weights, actor::RolloutBuffer& out,
                         ScenarioSummary& episodes, CollectStats& stats) override {
    if (collects_++ >= good_) return Status(StatusCode::kUnavailable, "the transport is gone");
    stages_.push_back(weights.curriculum_stage());
    auto bundle = nn::ModelBundle::FromFile(weights, "weights");
    if (!bundle.ok()) return bundle.status();
    bundle_ = std::move(*bundle);
    actor::RolloutWorker worker(&bundle_, venv_.get());
    const int steps = config_.ppo().horizon_env_steps() / config_.ppo().num_envs();
    if (!worker.Collect(steps, rng_, actor::ValueScale{0.0, 1.0}, out,
                        [&](const env::EpisodeStats& e) { episodes.Add(e); }))
      return false;
    stats.env_steps = int64_t{steps} * config_.ppo().num_envs();
    stats.actors = stats.chunks = 1;
    return true;
  }
  Status Publish(const model::ModelFile&) override {
    ++published_;
    return Status::Ok();
  }
  void Report(const LearnerProgress&) override {}
  std::string Summary() const override { return "fake"; }
  int published_ = 0;
  std::vector<int> stages_;  // the curriculum stage of the weights of each collect

 private:
  int good_, collects_ = 0;
  config::LocusConfig config_;
  std::shared_ptr<const env::Game> game_;
  std::unique_ptr<env::VectorEnv> venv_;
  nn::ModelBundle bundle_;
  Rng rng_{9};
};

TEST(TrainerTest, DistributedLearnerNamesEachUpdatesCurriculumStageInItsWeights) {
  const config::LocusConfig config = TinyCurriculumConfig();
  const std::string dir = TempRunDir("cur_dist");
  FailingSource source(10);
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  opts.source = &source;
  auto r = TrainSerial(&config, opts);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->updates, 5);
  // 48 env steps per update; the stages end at 96 and 192 env steps.
  EXPECT_EQ(source.stages_, (std::vector<int>{0, 0, 1, 1, 2}));
  const std::string log = ReadFile((fs::path(dir) / "learner.log").string()).value();
  EXPECT_THAT(log, HasSubstr("curriculum stage 2 of 2 (until 192 env steps)"));
  EXPECT_THAT(log, HasSubstr("curriculum: past its 2 stages at 192 env steps"));
  auto ckpt = nn::ReadModelFile((fs::path(dir) / "checkpoints" / "ckpt-00000004.pb").string());
  ASSERT_TRUE(ckpt.ok()) << ckpt.status().ToString();
  EXPECT_EQ(ckpt->training().curriculum_stage(), 1);
  fs::remove_all(dir);
}

TEST(TrainerTest, SourceFailureEndsTheRunWithACheckpointOfTheLastCompleteUpdate) {
  config::LocusConfig config = TinyConfig();
  config.mutable_train()->set_total_env_steps(100000);
  config.mutable_train()->set_checkpoint_every_updates(1000);  // no periodic checkpoint
  const std::string dir = TempRunDir("source_failure");
  FailingSource source(3);
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  opts.source = &source;
  auto r = TrainSerial(&config, opts);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kUnavailable);
  EXPECT_THAT(r.status().ToString(), HasSubstr("the transport is gone"));
  EXPECT_EQ(source.published_, 3);
  const fs::path ckpt = fs::path(dir) / "checkpoints" / "ckpt-00000003.pb";
  ASSERT_TRUE(fs::exists(ckpt));
  auto saved = nn::ReadModelFile(ckpt.string());
  ASSERT_TRUE(saved.ok()) << saved.status().ToString();
  EXPECT_EQ(saved->training().update(), 3);
  auto policy = nn::ModelBundle::Load((fs::path(dir) / "policy.pb").string());
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  EXPECT_EQ(policy->policy_version, 3);
  EXPECT_THAT(ReadFile((fs::path(dir) / "learner.log").string()).value(),
              HasSubstr("saving the last complete update (3) before stopping"));
  fs::remove_all(dir);
}

// train.imitation: the coefficient each update used follows the schedule (1 until 96 env steps,
// then to 0 at 144), the labels pull the actor (another run than without them), and a resume
// inside the schedule gives the same run bit for bit.
TEST(TrainerTest, ImitationScheduleIsDeterministicAndSurvivesResumeBitForBit) {
  config::LocusConfig config = TinyConfig();
  auto* im = config.mutable_train()->mutable_imitation();
  im->set_anneal_from_env_steps(48);
  im->set_anneal_until_env_steps(144);
  ASSERT_TRUE(ValidateConfig(config).ok()) << ValidateConfig(config).ToString();
  const std::string full = TempRunDir("im_full");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = full;
  auto a = TrainSerial(&config, opts);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_EQ(a->updates, 4);
  // The updates start at 0, 48, 96 and 144 env steps.
  const auto rows = ReadCsv(fs::path(full) / "train.csv");
  ASSERT_EQ(rows.size(), 5u);
  const auto column = [&](const std::string& name) {
    const auto at = std::find(rows[0].begin(), rows[0].end(), name) - rows[0].begin();
    EXPECT_LT(static_cast<size_t>(at), rows[0].size()) << name;
    std::vector<double> v;
    for (size_t r = 1; r < rows.size(); ++r) v.push_back(std::stod(rows[r][at]));
    return v;
  };
  EXPECT_EQ(column("imitation_coef"), (std::vector<double>{1.0, 1.0, 0.5, 0.0}));
  const std::vector<double> loss = column("imitation_loss"), agree = column("expert_agreement");
  for (int u = 0; u < 3; ++u) {
    EXPECT_GT(loss[u], 0.0) << "update " << u + 1;
    EXPECT_GT(agree[u], 0.0) << "update " << u + 1;
  }
  // Past the schedule's end with final_coef 0 the labels are no longer made.
  EXPECT_EQ(loss[3], 0.0);
  EXPECT_EQ(agree[3], 0.0);

  // Whether two policy files' actors hold the same bits.
  const auto same_actor = [](const std::string& x, const std::string& y) {
    auto px = nn::ModelBundle::Load(x), py = nn::ModelBundle::Load(y);
    EXPECT_TRUE(px.ok() && py.ok()) << x << " " << y;
    if (!px.ok() || !py.ok()) return false;
    const auto wx = px->actor->params(), wy = py->actor->params();
    return wx.size() == wy.size() &&
           std::memcmp(wx.data(), wy.data(), wx.size() * sizeof(float)) == 0;
  };
  config::LocusConfig plain = config;
  plain.mutable_train()->clear_imitation();
  const std::string other = TempRunDir("im_plain");
  opts.run_dir = other;
  auto p = TrainSerial(&plain, opts);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_FALSE(same_actor(a->policy_path, p->policy_path)) << "the labels changed nothing";

  const std::string split = TempRunDir("im_split");
  opts.run_dir = split;
  opts.stop_after_updates = 2;
  ASSERT_TRUE(TrainSerial(&config, opts).ok());
  opts.stop_after_updates = 0;
  opts.resume = true;
  auto b = TrainSerial(nullptr, opts);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_TRUE(same_actor(a->policy_path, b->policy_path))
      << "actor weights differ after a resume at update 2";
  EXPECT_EQ(TrainRowsWithoutTimes(fs::path(full) / "train.csv"),
            TrainRowsWithoutTimes(fs::path(split) / "train.csv"));

  // The distributed learner has no labels: it refuses the field by name.
  FailingSource source(10);
  TrainerOptions dist;
  dist.log_to_stderr = false;
  dist.run_dir = TempRunDir("im_dist");
  dist.source = &source;
  EXPECT_THAT(TrainSerial(&config, dist).status().message(),
              HasSubstr("train.imitation needs the serial learner"));
  for (const std::string& dir : {full, other, split, dist.run_dir}) fs::remove_all(dir);
}

TEST(TrainerTest, GuardRailsNameTheProblem) {
  config::LocusConfig config = TinyConfig();
  const std::string dir = TempRunDir("guard");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = dir;
  opts.resume = true;
  EXPECT_THAT(TrainSerial(&config, opts).status().message(), HasSubstr("no checkpoint to resume"));
  opts.resume = false;
  opts.stop_after_updates = 1;
  ASSERT_TRUE(TrainSerial(&config, opts).ok());
  // A new run must not overwrite an existing one.
  EXPECT_THAT(TrainSerial(&config, opts).status().message(),
              HasSubstr("already holds a training run"));
  // Resuming with a config that changes more than `train` is refused, naming the field.
  config::LocusConfig other = config;
  other.mutable_ppo()->set_epochs(3);
  opts.resume = true;
  EXPECT_THAT(TrainSerial(&other, opts).status().message(), HasSubstr("epochs"));
  // Changing only `train` (a longer run) and the thread count is allowed.
  other = config;
  other.mutable_train()->set_total_env_steps(240);
  other.mutable_model()->set_threads(2);
  opts.stop_after_updates = 0;
  auto longer = TrainSerial(&other, opts);
  ASSERT_TRUE(longer.ok()) << longer.status().ToString();
  EXPECT_EQ(longer->env_steps, 240);
  // A bad value is rejected before anything runs.
  config::LocusConfig bad = config;
  bad.mutable_ppo()->set_gamma(1.5);
  EXPECT_THAT(ValidateConfig(bad).message(), HasSubstr("ppo.gamma = 1.5 is out of range"));
  fs::remove_all(dir);
}

// The obs of `names` picked by channel name from a batch laid out by `from` (n n per channel).
std::vector<float> PickChannels(const std::vector<float>& obs, const std::vector<std::string>& from,
                                const std::vector<std::string>& names, int nn, int batch) {
  std::vector<float> out;
  for (int b = 0; b < batch; ++b)
    for (const std::string& name : names) {
      const auto c = std::find(from.begin(), from.end(), name) - from.begin();
      const float* p = obs.data() + (static_cast<size_t>(b) * from.size() + c) * nn;
      out.insert(out.end(), p, p + nn);
    }
  return out;
}

TEST(TrainerTest, WarmStartWithMoreChannelsBeginsWithTheSameActorAndCritic) {
  const config::LocusConfig plain = TinyConfig();
  const std::string first = TempRunDir("warm_from"), second = TempRunDir("warm_to");
  TrainerOptions opts;
  opts.log_to_stderr = false;
  opts.run_dir = first;
  auto a = TrainSerial(&plain, opts);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  const std::string ckpt = (fs::path(first) / "checkpoints" / "ckpt-00000004.pb").string();
  auto from = nn::ReadModelFile(ckpt);
  ASSERT_TRUE(from.ok());
  auto old = nn::ModelBundle::FromFile(*from, "from");
  ASSERT_TRUE(old.ok()) << old.status().ToString();

  config::LocusConfig wide = plain;
  wide.mutable_env()->set_observe_pockets(true);
  wide.mutable_env()->set_observe_team_flags(true);
  wide.mutable_env()->set_observe_time(true);
  wide.mutable_env()->set_critic_state_channels(true);
  wide.mutable_train()->set_init_from(ckpt);
  wide.mutable_train()->set_total_env_steps(48);
  nn::ModelBundle bundle = actor::NewModelBundle(wide, nullptr);
  auto report = WarmStart(*from, "from", wide, bundle);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  EXPECT_TRUE(report->critic);
  EXPECT_EQ(report->new_channels,
            (std::vector<std::string>{"pockets_local", "pockets_global", "flags_no_target",
                                      "flags_unreachable", "time"}));
  // Any values in the new channels: the same logits and values as before the warm start.
  const int nn = 25, batch = 6, dim = bundle.actor->spec().embedding_dim;
  Rng rng(3);
  const auto random = [&](size_t size) {
    std::vector<float> v(size);
    for (float& x : v) x = static_cast<float>(rng.Uniform());
    return v;
  };
  const std::vector<float> embedding = random(static_cast<size_t>(batch) * dim);
  const auto same = [&](nn::PolicyNet<float>& before, nn::PolicyNet<float>& after,
                        const std::vector<std::string>& old_names,
                        const std::vector<std::string>& new_names, int head, int outputs) {
    const std::vector<float> obs = random(static_cast<size_t>(batch) * new_names.size() * nn);
    const std::vector<float> picked = PickChannels(obs, new_names, old_names, nn, batch);
    before.Forward(picked.data(), embedding.data(), batch);
    after.Forward(obs.data(), embedding.data(), batch);
    for (int i = 0; i < batch * outputs; ++i)
      EXPECT_NEAR(after.head_output(head)[i], before.head_output(head)[i], 1e-4) << i;
  };
  same(*old->actor, *bundle.actor, env::Game::ActorChannelNames(plain.env()),
       env::Game::ActorChannelNames(wide.env()), bundle.actor->head_index("action"),
       env::kNumActions);
  same(*old->critic, *bundle.critic, env::Game::CriticChannelNames(plain.env()),
       env::Game::CriticChannelNames(wide.env()), bundle.critic->head_index("value"), 1);

  // A run with train.init_from starts there and says so.
  opts.run_dir = second;
  auto b = TrainSerial(&wide, opts);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(b->updates, 1);
  auto log = ReadFile((fs::path(second) / "learner.log").string());
  ASSERT_TRUE(log.ok()) << log.status().ToString();
  EXPECT_THAT(*log, HasSubstr("new input channels at weight 0: pockets_local, pockets_global, "
                              "flags_no_target, flags_unreachable, time"));

  // What cannot carry over is named: a channel the new run drops, a layer of another size.
  config::LocusConfig narrow = plain;
  nn::ModelBundle wide_bundle = actor::NewModelBundle(wide, nullptr);
  model::ModelFile wide_file = wide_bundle.ToFile();
  *wide_file.mutable_config() = wide;
  nn::ModelBundle narrow_bundle = actor::NewModelBundle(narrow, nullptr);
  const std::vector<float> before(narrow_bundle.actor->params().begin(),
                                  narrow_bundle.actor->params().end());
  EXPECT_THAT(WarmStart(wide_file, "wide.pb", narrow, narrow_bundle).status().message(),
              HasSubstr("wide.pb: network 'actor' observes channel 'pockets_local', which the new "
                        "run's config does not have"));
  EXPECT_TRUE(std::equal(before.begin(), before.end(), narrow_bundle.actor->params().begin()));
  config::LocusConfig bigger = plain;
  bigger.mutable_model()->mutable_net()->set_hidden(0, 24);
  nn::ModelBundle bigger_bundle = actor::NewModelBundle(bigger, nullptr);
  EXPECT_THAT(WarmStart(*from, "from", bigger, bigger_bundle).status().message(),
              HasSubstr("tensor 'mlp.fc1.weight' has shape [16, 24], the new run's is [24, 24]"));
  config::LocusConfig missing = wide;
  missing.mutable_train()->set_init_from(first + "/no-such.pb");
  opts.run_dir = TempRunDir("warm_missing");
  EXPECT_THAT(TrainSerial(&missing, opts).status().message(), HasSubstr("train.init_from"));
  fs::remove_all(opts.run_dir);
  fs::remove_all(first);
  fs::remove_all(second);
}

}  // namespace
}  // namespace locus::learner
