// PpoUpdater::Update is one path for one process and for R data-parallel ranks: one rank's
// collective is the identity. A process that is one of two ranks, the other holding none of
// the rollout (its sums add nothing), takes the very steps of a process alone: the same bits
// in both networks, the value normaliser and every statistic, with every option that changes
// what the ranks sum (value normalisation, per-minibatch or per-scenario advantages, value
// clipping, a KL stop).
#include "learner/training/ppo.h"

#include <cstring>
#include <vector>

#include <gtest/gtest.h>

#include "actor/model_factory.h"
#include "actor/rollout.h"
#include "common/nn/model_bundle.h"
#include "learner/training/collective.h"
#include "tests/learner/tagged_rollout.h"
#include "tests/learner/tiny_config.h"

namespace locus::learner {
namespace {

// Rank 0 of 2, whose partner holds no streams: every sum adds nothing to this rank's values.
class IdlePartnerCollective final : public Collective {
 public:
  int rank() const override { return 0; }
  int size() const override { return 2; }
  void Sum(std::span<float>) override { ++sums_; }
  void Sum(std::span<double>) override { ++sums_; }
  void Broadcast(std::span<float>, int) override {}
  std::vector<int64_t> AllGather(int64_t value) override {
    // The partner's steps are this rank's (the ranks must agree on them); its streams are 0.
    const bool steps = gathers_++ % 2 == 0;
    return {value, steps ? value : 0};
  }
  std::string Describe() const override { return "rank 0 of 2 (idle partner)"; }
  int sums() const { return sums_; }

 private:
  int sums_ = 0, gathers_ = 0;
};

struct Result {
  std::vector<float> actor, critic;
  std::vector<PpoUpdateStats> stats;
  double value_mean = 0, value_var = 0;
};

Result TwoUpdates(const config::LocusConfig& config, const actor::RolloutBuffer& ro,
                  Collective* ranks) {
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  PpoUpdater updater(config.ppo(), &bundle);
  updater.set_collective(ranks);
  Rng shuffle(9);
  Result r;
  for (int u = 0; u < 2; ++u) r.stats.push_back(updater.Update(ro, 1e-3, shuffle));
  r.actor.assign(bundle.actor->params().begin(), bundle.actor->params().end());
  r.critic.assign(bundle.critic->params().begin(), bundle.critic->params().end());
  r.value_mean = updater.value_norm().mean();
  r.value_var = updater.value_norm().var();
  return r;
}

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

void ExpectSameSteps(const config::LocusConfig& config) {
  const actor::RolloutBuffer ro = TaggedRollout(config, 6, 10);

  const Result alone = TwoUpdates(config, ro, nullptr);
  IdlePartnerCollective partner;
  const Result ranked = TwoUpdates(config, ro, &partner);
  EXPECT_GT(partner.sums(), 10);  // the ranks' sums were taken
  EXPECT_EQ(HashFloats(ranked.actor), HashFloats(alone.actor));
  EXPECT_EQ(HashFloats(ranked.critic), HashFloats(alone.critic));
  EXPECT_TRUE(SameBits(ranked.value_mean, alone.value_mean));
  EXPECT_TRUE(SameBits(ranked.value_var, alone.value_var));
  for (size_t u = 0; u < alone.stats.size(); ++u) {
    const PpoUpdateStats &a = alone.stats[u], &b = ranked.stats[u];
    EXPECT_GT(a.minibatches, 0);
    EXPECT_EQ(b.minibatches, a.minibatches);
    EXPECT_EQ(b.epochs, a.epochs);
    EXPECT_EQ(b.samples, a.samples);
    EXPECT_EQ(b.sample_passes, a.sample_passes);
    for (auto [x, y] : {std::pair{a.policy_loss, b.policy_loss},
                        {a.value_loss, b.value_loss},
                        {a.entropy, b.entropy},
                        {a.approx_kl, b.approx_kl},
                        {a.explained_variance, b.explained_variance},
                        {a.actor_grad_norm, b.actor_grad_norm},
                        {a.mean_return, b.mean_return},
                        {a.scenarios[1].advantage_std, b.scenarios[1].advantage_std}})
      EXPECT_TRUE(SameBits(x, y)) << x << " vs " << y;
  }
  // ... and the update did move the weights.
  nn::ModelBundle start = actor::NewModelBundle(config, nullptr);
  EXPECT_NE(HashFloats(start.actor->params()), HashFloats(alone.actor));
}

TEST(PpoOnePathTest, AnIdleSecondRankChangesNoBitOfTheUpdate) { ExpectSameSteps(TinyConfig()); }

TEST(PpoOnePathTest, AnIdleSecondRankChangesNoBitWithEveryNormalisation) {
  config::LocusConfig config = TinyConfig();
  config::PpoConfig& p = *config.mutable_ppo();
  p.set_normalize_values(true);
  p.set_clip_value_loss(true);
  p.set_epochs(3);
  p.set_target_kl(0.05);
  ExpectSameSteps(config);
  p.set_normalize_advantages_by_scenario(true);
  ExpectSameSteps(config);
  p.set_normalize_advantages(false);
  p.set_normalize_advantages_by_scenario(false);
  ExpectSameSteps(config);
}

}  // namespace
}  // namespace locus::learner
