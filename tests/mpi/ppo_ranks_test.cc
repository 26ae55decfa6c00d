// The data-parallel PPO update over MPI: ctest starts this binary as 2 ranks
// (`mpirun -np 2 mpi_test`, tests/CMakeLists.txt). Each rank updates on its share of the streams
// of one rollout; the ranks must end with bit-identical weights, and with the weights that one
// process reaches on the whole rollout, to float rounding (the ranks add each minibatch's
// gradients in another order).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "actor/model_factory.h"
#include "actor/rollout.h"
#include "common/nn/model_bundle.h"
#include "env/game.h"
#include "env/vector_env.h"
#include "learner/mpi/mpi_collective.h"
#include "learner/training/collective.h"
#include "learner/training/ppo.h"
#include "learner/training/rank_share.h"
#include "learner/training/trainer.h"
#include "tests/learner/tagged_rollout.h"
#include "tests/learner/tiny_config.h"

namespace locus::learner {
namespace {

MpiCollective* g_ranks = nullptr;

struct Weights {
  std::vector<float> actor, critic;
  PpoUpdateStats stats;
  double value_mean = 0, value_var = 0;
};

// One rollout of 16 envs x 2 agents (32 streams), the same on every rank.
actor::RolloutBuffer MakeRollout(const config::LocusConfig& config) {
  return TaggedRollout(config, 16, 12);
}

// Two PPO updates on `ro` from the config's initial weights, with `ranks` (null: alone).
Weights Update(const config::LocusConfig& config, const actor::RolloutBuffer& ro,
               Collective* ranks) {
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  PpoUpdater updater(config.ppo(), &bundle);
  updater.set_collective(ranks);
  Rng shuffle(9);
  Weights w;
  for (int u = 0; u < 2; ++u) w.stats = updater.Update(ro, 1e-3, shuffle);
  const auto a = bundle.actor->params(), c = bundle.critic->params();
  w.actor.assign(a.begin(), a.end());
  w.critic.assign(c.begin(), c.end());
  w.value_mean = updater.value_norm().mean();
  w.value_var = updater.value_norm().var();
  return w;
}

// The largest |a - b| over the parameters, and how many differ by more than `tol`.
std::pair<double, int> Compare(const std::vector<float>& a, const std::vector<float>& b,
                               double tol) {
  double worst = 0;
  int beyond = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = std::fabs(static_cast<double>(a[i]) - b[i]);
    worst = std::max(worst, d);
    beyond += d > tol;
  }
  return {worst, beyond};
}

void ExpectRanksMatchOneProcess(config::LocusConfig config) {
  ASSERT_EQ(g_ranks->size(), 2);
  const actor::RolloutBuffer whole = MakeRollout(config);
  const Weights alone = Update(config, whole, nullptr);
  // Rank 0 takes the first 14 streams and rank 1 the other 18: the shares need not be equal.
  const int first = g_ranks->rank() == 0 ? 0 : 14;
  const int count = g_ranks->rank() == 0 ? 14 : whole.streams - 14;
  const Weights ranked = Update(config, SliceStreams(whole, first, count), g_ranks);

  // Every rank holds the very same weights.
  const auto hashes = g_ranks->AllGather(static_cast<int64_t>(HashFloats(ranked.actor)));
  const auto critic_hashes = g_ranks->AllGather(static_cast<int64_t>(HashFloats(ranked.critic)));
  EXPECT_EQ(hashes[0], hashes[1]);
  EXPECT_EQ(critic_hashes[0], critic_hashes[1]);
  // The same steps as one process on the whole rollout: 2 updates x 2 epochs x 9 minibatches,
  // with statistics of the whole rollout.
  EXPECT_EQ(ranked.stats.samples, whole.size());
  EXPECT_EQ(ranked.stats.minibatches, alone.stats.minibatches);
  EXPECT_EQ(ranked.stats.skipped, 0);
  EXPECT_NEAR(ranked.stats.approx_kl, alone.stats.approx_kl, 1e-6);
  EXPECT_NEAR(ranked.stats.policy_loss, alone.stats.policy_loss, 1e-5);
  EXPECT_NEAR(ranked.stats.value_loss, alone.stats.value_loss, 1e-5);
  EXPECT_NEAR(ranked.stats.explained_variance, alone.stats.explained_variance, 1e-9);
  EXPECT_NEAR(ranked.stats.mean_return, alone.stats.mean_return, 1e-9);
  for (int k = 0; k < env::kNumScenarios; ++k) {
    EXPECT_EQ(ranked.stats.scenarios[k].samples, alone.stats.scenarios[k].samples);
    EXPECT_NEAR(ranked.stats.scenarios[k].advantage_std, alone.stats.scenarios[k].advantage_std,
                1e-9);
  }
  EXPECT_NEAR(ranked.value_mean, alone.value_mean, 1e-9);
  EXPECT_NEAR(ranked.value_var, alone.value_var, 1e-9);
  // The weights, to float rounding: every parameter within 1e-5 of one process's. (Adam's first
  // steps are near lr * sign(gradient), so a component whose gradient is zero up to rounding
  // may step either way; no such component is allowed here.)
  const auto [actor_worst, actor_beyond] = Compare(ranked.actor, alone.actor, 1e-5);
  const auto [critic_worst, critic_beyond] = Compare(ranked.critic, alone.critic, 1e-5);
  std::printf("rank %d: max |w(2 ranks) - w(1)| actor %.3g, critic %.3g\n", g_ranks->rank(),
              actor_worst, critic_worst);
  EXPECT_EQ(actor_beyond, 0) << "largest difference " << actor_worst;
  EXPECT_EQ(critic_beyond, 0) << "largest difference " << critic_worst;
  // ... and not trivially: the update moved the weights.
  const Weights start = [&] {
    nn::ModelBundle b = actor::NewModelBundle(config, nullptr);
    Weights w;
    w.actor.assign(b.actor->params().begin(), b.actor->params().end());
    return w;
  }();
  EXPECT_GT(Compare(start.actor, alone.actor, 1e-4).second, 100);
}

TEST(MpiPpoTest, TwoRanksTakeTheStepsOfOneProcess) {
  config::LocusConfig config = TinyConfig();
  config.mutable_ppo()->set_minibatch_size(40);  // 384 samples: 9 minibatches and a tail of 24
  config.mutable_ppo()->set_normalize_values(true);
  config.mutable_ppo()->set_normalize_advantages(true);
  ExpectRanksMatchOneProcess(config);
}

TEST(MpiPpoTest, TwoRanksMatchWithScenarioAdvantagesAndValueClipping) {
  config::LocusConfig config = TinyConfig();
  config.mutable_ppo()->set_normalize_advantages_by_scenario(true);
  config.mutable_ppo()->set_clip_value_loss(true);
  config.mutable_ppo()->set_advantage_clip(2.0);
  ExpectRanksMatchOneProcess(config);
}

TEST(MpiPpoTest, SumsAndBroadcastsGiveEveryRankTheSameValues) {
  std::vector<float> v(1000);
  for (size_t i = 0; i < v.size(); ++i) v[i] = 0.1f * static_cast<float>(i) + g_ranks->rank();
  g_ranks->Sum(v);
  for (size_t i = 0; i < v.size(); i += 97)
    EXPECT_FLOAT_EQ(v[i], 0.2f * static_cast<float>(i) + 1.0f);
  std::vector<float> b(10, static_cast<float>(g_ranks->rank() + 5));
  g_ranks->Broadcast(b, 1);
  EXPECT_EQ(b[3], 6.0f);
  EXPECT_EQ(g_ranks->AllGather(g_ranks->rank() * 10), (std::vector<int64_t>{0, 10}));
}

// Rank 0's source for the distributed learner's ranks: one fixed rollout, or a stop, or a
// failure.
class FixedSource : public ExperienceSource {
 public:
  explicit FixedSource(actor::RolloutBuffer ro) : ro_(std::move(ro)) {}
  Status Attach(spdlog::logger*, const std::string&, const config::LocusConfig&) override {
    return Status::Ok();
  }
  StatusOr<bool> Collect(const model::ModelFile&, actor::RolloutBuffer& out, ScenarioSummary& e,
                         CollectStats& st) override {
    if (fail) return Internal("the actors are gone");
    if (stop) return false;
    out = ro_;
    e.episodes = 7;
    e.successes = 3;
    e.total_length = 81.5;
    e.timeouts = 2;
    st.env_steps = 192;
    st.actors = 2;
    st.chunks = 2;
    st.lag_mean = 0.5;
    st.lag_max = 1;
    return true;
  }
  Status Publish(const model::ModelFile&) override {
    ++published;
    return Status::Ok();
  }
  void Report(const LearnerProgress&) override {}
  std::string Summary() const override { return "fixed"; }
  bool stop = false, fail = false;
  int published = 0;

 private:
  actor::RolloutBuffer ro_;
};

// The distributed learner's ranks: rank 0's update (from its actors) reaches every rank, each
// keeping its half of the streams (what ExpectRanksMatchOneProcess trains on), with rank 0's
// collect statistics and episodes; a stop or a failure on rank 0 reaches them all.
TEST(MpiPpoTest, RankZerosExperienceIsSharedOutByStreams) {
  const config::LocusConfig config = TinyConfig();
  const actor::RolloutBuffer whole = MakeRollout(config);  // 32 streams
  ASSERT_EQ(whole.streams, 32);
  const int rank = g_ranks->rank();
  FixedSource fixed(whole);
  RankShareSource share(g_ranks, rank == 0 ? &fixed : nullptr);
  model::ModelFile weights;
  actor::RolloutBuffer mine;
  ScenarioSummary e;
  CollectStats st;
  auto got = share.Collect(weights, mine, e, st);
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  EXPECT_TRUE(*got);
  const actor::RolloutBuffer expect = SliceStreams(whole, 16 * rank, 16);
  EXPECT_EQ(mine.steps, whole.steps);
  EXPECT_EQ(mine.streams, 16);
  EXPECT_EQ(mine.actor_obs_size, whole.actor_obs_size);
  EXPECT_EQ(mine.actor_obs, expect.actor_obs);
  EXPECT_EQ(mine.critic_obs, expect.critic_obs);
  EXPECT_EQ(mine.embedding, expect.embedding);
  EXPECT_EQ(mine.masks, expect.masks);
  EXPECT_EQ(mine.taken, expect.taken);
  EXPECT_EQ(mine.log_probs, expect.log_probs);
  EXPECT_EQ(mine.values, expect.values);
  EXPECT_EQ(mine.rewards, expect.rewards);
  EXPECT_EQ(mine.next_values, expect.next_values);
  EXPECT_EQ(mine.terminal, expect.terminal);
  EXPECT_EQ(mine.episode_end, expect.episode_end);
  EXPECT_EQ(mine.scenario, expect.scenario);
  EXPECT_NE(mine.actor_obs, SliceStreams(whole, 16 * (1 - rank), 16).actor_obs);
  EXPECT_EQ(st.env_steps, 192);
  EXPECT_EQ(st.chunks, 2);
  EXPECT_DOUBLE_EQ(st.lag_mean, 0.5);
  EXPECT_EQ(st.lag_max, 1);
  EXPECT_EQ(e.episodes, 7);
  EXPECT_EQ(e.successes, 3);
  EXPECT_DOUBLE_EQ(e.total_length, 81.5);
  EXPECT_EQ(e.timeouts, 2);
  // Rank 0 alone publishes.
  ASSERT_TRUE(share.Publish(weights).ok());
  EXPECT_EQ(fixed.published, rank == 0 ? 1 : 0);
  EXPECT_EQ(share.Summary(), rank == 0 ? "fixed" : "");
  // A stop on rank 0 stops every rank; its failure is every rank's error.
  fixed.stop = true;
  got = share.Collect(weights, mine, e, st);
  ASSERT_TRUE(got.ok());
  EXPECT_FALSE(*got);
  fixed.fail = true;
  got = share.Collect(weights, mine, e, st);
  ASSERT_FALSE(got.ok());
  EXPECT_THAT(got.status().message(),
              ::testing::HasSubstr(rank == 0 ? "the actors are gone" : "learner rank 0 could not"));
}

}  // namespace
}  // namespace locus::learner

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  auto ranks = locus::learner::MpiCollective::Create(&argc, &argv);
  if (!ranks.ok()) {
    std::fprintf(stderr, "%s\n", ranks.status().ToString().c_str());
    return 1;
  }
  locus::learner::g_ranks = ranks->get();
  // Only rank 0 prints the test report.
  if ((*ranks)->rank() != 0) {
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
  }
  const int failed = RUN_ALL_TESTS();
  // A rank that failed fails the whole run (mpirun returns the worst exit code).
  return failed;
}
