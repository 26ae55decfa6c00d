// The transfer-learned estimator: data at the flag step, the frozen trunk and action head, the
// head's training and its comparisons, the deployed model, the evaluation's localization error,
// and the error for a policy that never flags.
#include "learner/pretrain/estimator.h"

#include <cmath>
#include <map>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "actor/model_factory.h"
#include "common/nn/model_bundle.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/state.h"
#include "learner/eval/evaluate.h"
#include "learner/eval/model_policy.h"
#include "tests/learner/tiny_config.h"

namespace locus::learner {
namespace {

// A tiny policy whose greedy choice is always `action` (a large bias on it).
model::ModelFile PolicyThatAlways(int action) {
  const config::LocusConfig config = TinyConfig();
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  for (const auto& s : bundle.actor->slots())
    if (s.name == "head.action.bias") bundle.actor->params()[s.offset + action] = 100.0f;
  model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = config;
  return file;
}

EstimatorOptions Small() {
  EstimatorOptions o;
  o.episodes = 120;
  o.epochs = 15;
  o.batch_size = 16;
  o.learning_rate = 3e-3;
  return o;
}

TEST(EstimatorTest, RecordsEveryAgentAtTheFlagStepWithTheSourceCell) {
  model::ModelFile file = PolicyThatAlways(10);
  auto bundle = nn::ModelBundle::FromFile(file, "test");
  ASSERT_TRUE(bundle.ok());
  auto data = CollectEstimatorData(*bundle, TinyConfig(), Small());
  ASSERT_TRUE(data.ok()) << data.status().ToString();
  EXPECT_EQ(data->episodes_rolled, 120);
  EXPECT_EQ(data->episodes_flagged, 120);  // the team flags at its first step
  const int agents = TinyConfig().env().num_agents();
  ASSERT_EQ(data->episode.size(), static_cast<size_t>(120 * agents));
  EXPECT_EQ(data->obs.size(), data->episode.size() * data->obs_size);
  ASSERT_EQ(data->geometric.size(), data->target.size());
  for (size_t r = 0; r < data->episode.size(); ++r) {
    EXPECT_GT(data->target[2 * r], 0.0f);
    EXPECT_LT(data->target[2 * r], 1.0f);
    EXPECT_GT(data->geometric[2 * r + 1], 0.0f);
    EXPECT_LT(data->geometric[2 * r + 1], 1.0f);
    if (r % agents) {
      EXPECT_EQ(data->target[2 * r], data->target[2 * (r - 1)]);  // one source per episode
      EXPECT_EQ(data->geometric[2 * r], data->geometric[2 * (r - 1)]);
    }
  }
}

TEST(EstimatorTest, EachVariantTrainsWhatItShouldAndTheBestDeployableOneIsDeployed) {
  const model::ModelFile file = PolicyThatAlways(10);
  auto result = FitEstimator(file, TinyConfig(), Small());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  std::map<std::string, EstimatorVariantResult> by;
  for (const auto& v : result->variants) by[v.variant] = v;
  EXPECT_THAT(by, ::testing::SizeIs(8));
  ASSERT_EQ(result->variants.size(), 8u);
  EXPECT_EQ(result->variants[0].variant, "transfer");
  EXPECT_EQ(by["mean_baseline"].trained_params, 0);
  // The geometric baseline: the centroid of what no agent can reach, which holds the source of
  // every unreachable board, beats the mean position (with no training; 68 m against 129 m).
  EXPECT_EQ(by["enclosure_centroid"].trained_params, 0);
  EXPECT_LT(by["enclosure_centroid"].mean_error_m, 0.7 * by["mean_baseline"].mean_error_m);
  EXPECT_EQ(by["transfer"].trained_params, 16 * 2 + 2);  // the 16 -> 2 head only
  EXPECT_EQ(by["transfer_on_centroid"].trained_params, 16 * 2 + 2);
  EXPECT_GT(by["scratch"].trained_params, by["transfer"].trained_params);  // trains the trunk
  EXPECT_EQ(by["scratch_on_centroid"].trained_params, by["scratch"].trained_params);
  // On the policy's convolutions: the fully connected layers and the head train, the
  // convolutions do not.
  EXPECT_GT(by["policy_conv_trained_fc"].trained_params, by["transfer"].trained_params);
  EXPECT_LT(by["policy_conv_trained_fc"].trained_params, by["scratch"].trained_params);
  // The correction to the centroid starts from it (a head of small outputs) and ends near it:
  // it cannot be as far off as the mean position.
  EXPECT_LT(by["transfer_on_centroid"].mean_error_m, by["mean_baseline"].mean_error_m);
  EXPECT_GT(result->validation_rows, 0);
  // Training lowers the loss of every variant.
  for (const std::string v :
       {"transfer", "random_frozen_trunk", "scratch", "policy_conv_trained_fc",
        "transfer_on_centroid", "scratch_on_centroid"}) {
    double first = -1, last = -1;
    for (const auto& e : result->curve)
      if (e.variant == v) {
        if (first < 0) first = e.train_mse;
        last = e.train_mse;
      }
    EXPECT_LT(last, first) << v;
  }
  for (const auto& v : result->variants) {
    EXPECT_GT(v.mean_error_m, 0.0) << v.variant;
    EXPECT_LT(v.mean_error_m, 250.0 * 1.5);  // within the area's diagonal
  }
  // The deployed estimate is the deployable variant (no correction to the centroid) of the
  // lowest mean error.
  for (const auto& v : result->variants)
    if (v.trained_params > 0 && !v.variant.ends_with("_on_centroid")) {
      EXPECT_LE(by[result->deployed_variant].mean_error_m, v.mean_error_m) << v.variant;
    }
  EXPECT_FALSE(result->deployed_variant.ends_with("_on_centroid"));
  auto deployed = nn::ModelBundle::FromFile(result->deployed, "deployed");
  auto policy = nn::ModelBundle::FromFile(file, "policy");
  ASSERT_TRUE(deployed.ok()) << deployed.status().ToString();
  ASSERT_TRUE(policy.ok());
  ASSERT_NE(deployed->estimate_net(), nullptr);
  if (result->deployed_variant != "transfer") {  // a network of its own; the actor untouched
    EXPECT_NE(deployed->estimator, nullptr);
    EXPECT_TRUE(std::equal(policy->actor->params().begin(), policy->actor->params().end(),
                           deployed->actor->params().begin(), deployed->actor->params().end()));
  }
}

// Without the comparisons the transfer head is deployed: the policy's trunk and action head bit
// for bit, plus the estimate head.
TEST(EstimatorTest, TheTransferHeadJoinsTheActorAndKeepsThePolicy) {
  const model::ModelFile file = PolicyThatAlways(10);
  EstimatorOptions options = Small();
  options.comparisons = false;
  auto result = FitEstimator(file, TinyConfig(), options);
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_EQ(result->deployed_variant, "transfer");
  auto deployed = nn::ModelBundle::FromFile(result->deployed, "deployed");
  auto policy = nn::ModelBundle::FromFile(file, "policy");
  ASSERT_TRUE(deployed.ok()) << deployed.status().ToString();
  ASSERT_TRUE(policy.ok());
  nn::PolicyNet<float>& two = *deployed->actor;
  nn::PolicyNet<float>& one = *policy->actor;
  ASSERT_GE(two.head_index("estimate"), 0);
  ASSERT_GE(two.head_index("action"), 0);
  EXPECT_EQ(deployed->estimator, nullptr);
  EXPECT_FALSE(result->deployed.has_training());
  Rng rng(3);
  std::vector<float> obs(static_cast<size_t>(4) * one.obs_size()),
      emb(4 * one.spec().embedding_dim);
  for (auto& x : obs) x = static_cast<float>(rng.Uniform());
  for (auto& x : emb) x = static_cast<float>(rng.Uniform());
  one.Forward(obs.data(), emb.data(), 4);
  std::vector<float> a(one.head_output(one.head_index("action")),
                       one.head_output(one.head_index("action")) + 44);
  two.Forward(obs.data(), emb.data(), 4);
  std::vector<float> b(two.head_output(two.head_index("action")),
                       two.head_output(two.head_index("action")) + 44);
  EXPECT_EQ(a, b);
}

// locus-eval's localization: at each right "unreachable" flag, the error of the team's mean
// estimate, here recomputed by hand for the first episode; a model without an estimate has none.
TEST(EstimatorTest, EvaluationMeasuresTheDeployedEstimateAtEachUnreachableFlag) {
  const model::ModelFile file = PolicyThatAlways(10);  // flags at its first step
  EstimatorOptions options = Small();
  options.comparisons = false;
  auto result = FitEstimator(file, TinyConfig(), options);
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  auto deployed = nn::ModelBundle::FromFile(result->deployed, "deployed");
  ASSERT_TRUE(deployed.ok());
  config::LocusConfig config = TinyConfig();
  auto* w = config.mutable_env()->mutable_scenario_weights();
  w->set_reachable(0);
  w->set_absent(0);
  w->set_unreachable(1);
  auto game = env::Game::Create(config.env());
  ASSERT_TRUE(game.ok());
  EvalOptions eval;
  eval.episodes = 12;
  eval.seed = 5;
  GreedyModelPolicy with(&*deployed);
  Evaluate(*game, with, eval);
  const std::vector<double>& errors = with.localization().errors_m;
  ASSERT_EQ(errors.size(), 12u);
  env::State state(*game);
  state.Reset(DeriveSeed(eval.seed, {0}));
  std::vector<float> layout((*game)->layout_size()), obs((*game)->actor_obs_size());
  state.LayoutTensor(layout);
  const float* e = deployed->encoder->Forward(layout.data(), 1);
  const std::vector<float> emb(e, e + deployed->actor->spec().embedding_dim);
  double x = 0, y = 0;
  for (int a = 0; a < state.num_agents(); ++a) {
    state.ObservationTensor(a, obs);
    deployed->estimate_net()->Forward(obs.data(), emb.data(), 1);
    const float* p =
        deployed->estimate_net()->head_output(deployed->estimate_net()->head_index("estimate"));
    x += p[0];
    y += p[1];
  }
  const auto& env_cfg = config.env();
  const env::Cell s = state.board().source;
  const double expected =
      std::hypot((x / state.num_agents() * env_cfg.width() - (s.x + 0.5)) * env_cfg.cell_size_m(),
                 (y / state.num_agents() * env_cfg.height() - (s.y + 0.5)) * env_cfg.cell_size_m());
  EXPECT_NEAR(errors[0], expected, 1e-3);
  const nlohmann::json j = with.localization().ToJson(env_cfg.cell_size_m());
  EXPECT_EQ(j["flags"], 12);
  EXPECT_LE(j["median_error_m"].get<double>(), j["p90_error_m"].get<double>());
  auto policy = nn::ModelBundle::FromFile(file, "policy");
  ASSERT_TRUE(policy.ok());
  GreedyModelPolicy without(&*policy);
  Evaluate(*game, without, eval);
  EXPECT_TRUE(without.localization().errors_m.empty());
  EXPECT_TRUE(without.localization().ToJson(50).empty());
}

TEST(EstimatorTest, APolicyThatNeverFlagsIsAClearError) {
  auto result = FitEstimator(PolicyThatAlways(8), TinyConfig(), Small());
  ASSERT_FALSE(result.ok());
  EXPECT_THAT(result.status().message(),
              ::testing::HasSubstr("flagged 'unreachable' in only 0 of 120"));
}

// A policy of another grid (its layout encoder embeds 10 x 10 layouts) on a 12 x 12 config of the
// same window, whose observations have the same size, is refused by name before any episode.
TEST(EstimatorTest, APolicyWhoseEncoderDoesNotFitTheGridIsAClearError) {
  config::LocusConfig other = TinyConfig();
  other.mutable_env()->set_height(12);
  other.mutable_env()->set_width(12);
  auto result = FitEstimator(PolicyThatAlways(10), other, Small());
  ASSERT_FALSE(result.ok());
  EXPECT_THAT(result.status().message(), ::testing::HasSubstr("the config's grid is 12 x 12"));
}

}  // namespace
}  // namespace locus::learner
