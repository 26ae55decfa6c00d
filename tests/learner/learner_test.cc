// Tests of the learner library: evaluation summaries, the model factory, model-forward, and the
// layout autoencoder pre-training.
#include <algorithm>
#include <cmath>
#include <span>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "actor/model_factory.h"
#include "common/config.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/grid.h"
#include "env/types.h"
#include "learner/eval/evaluate.h"
#include "learner/eval/model_forward.h"
#include "learner/pretrain/cae_pretrain.h"

namespace locus::learner {
namespace {

using nlohmann::json;
using ::testing::HasSubstr;

config::LocusConfig SmallConfig() {
  auto config = ParseConfigText(R"(
    seed: 5
    env { height: 10 width: 10 num_agents: 2 window: 5 }
    model { autoencoder { embedding_dim: 16 encoder_hidden: 32 decoder_hidden: 32
                          train_layouts: 20000 heldout_layouts: 300 batch_size: 32 }
            net { hidden: [32, 16] } })",
                                "small");
  EXPECT_TRUE(config.ok()) << config.status().ToString();
  EXPECT_TRUE(ValidateConfig(*config).ok());
  return *config;
}

TEST(EvaluateTest, UniformSummaryAndEpisodeLog) {
  config::EnvConfig env;
  env.set_height(10);
  env.set_width(10);
  env.set_num_agents(2);
  env.set_window(5);
  auto game = env::Game::Create(env).value();
  UniformPolicy policy;
  std::ostringstream log;
  EvalOptions options;
  options.episodes = 30;
  options.seed = 9;
  options.episode_log = &log;
  const EvalSummary summary = Evaluate(game, policy, options);
  EXPECT_EQ(summary.overall.episodes, 30);
  const json j = summary.ToJson();
  EXPECT_EQ(j["episodes"], 30);
  // Uniform never flags: it cannot succeed where there is nothing to step on.
  for (const char* s : {"absent", "unreachable"}) {
    if (j["scenarios"].contains(s)) {
      EXPECT_EQ(j["scenarios"][s]["success_rate"], 0.0) << s;
    }
  }
  // One JSON object per step, and the episode counts agree with the summary.
  std::istringstream lines(log.str());
  std::string line;
  int64_t records = 0, ends = 0;
  while (std::getline(lines, line)) {
    const json r = json::parse(line);
    ++records;
    ASSERT_EQ(r["agents"].size(), 2u);
    ASSERT_EQ(r["agents"][0]["mask"].size(), 11u);
    if (r["step"] == 1) {
      EXPECT_TRUE(r.contains("obstacles"));
    }
    if (r["done"]) ++ends;
  }
  EXPECT_EQ(records, summary.env_steps);
  EXPECT_EQ(ends, 30);
  // Same seed, same evaluation.
  UniformPolicy again;
  options.episode_log = nullptr;
  EXPECT_EQ(Evaluate(game, again, options).ToJson(), j);
}

// Every agent takes the same action at every step.
class ConstantPolicy : public TeamPolicy {
 public:
  explicit ConstantPolicy(int action) : action_(action) {}
  std::string name() const override { return "constant"; }
  void BeginEpisode(const env::State&) override {}
  void Act(const env::State&, std::span<int> actions) override {
    std::fill(actions.begin(), actions.end(), action_);
  }

 private:
  int action_;
};

// The Bayesian searcher's estimate where its team rightly flags "unreachable": the posterior
// mean over the pocket cells, within the enclosure it flagged (at most a 3 x 3 interior and
// its ring: under 3 cells from the source).
TEST(EvaluateTest, TheBayesianSearcherLocalizesTheSourcesItFlagsUnreachable) {
  config::EnvConfig env;
  env.set_height(12);
  env.set_width(12);
  env.set_num_agents(3);
  env.set_window(5);
  env.mutable_scenario_weights()->set_reachable(0);
  env.mutable_scenario_weights()->set_absent(0);
  auto game = env::Game::Create(env).value();
  BayesPolicy policy;
  EvalOptions options;
  options.episodes = 40;
  options.seed = 3;
  const EvalSummary summary = Evaluate(game, policy, options);
  const ScenarioSummary& unreachable = summary.per_scenario[1];
  ASSERT_EQ(unreachable.episodes, 40);
  EXPECT_EQ(unreachable.successes, 40);
  const json where = policy.localization().ToJson(env.cell_size_m());
  ASSERT_FALSE(where.empty());
  EXPECT_EQ(where["flags"], 40);
  EXPECT_LT(where["p90_error_m"].get<double>(), 3 * env.cell_size_m());
}

TEST(EvaluateTest, CountsHowTheFailuresEnded) {
  config::EnvConfig env;
  env.set_height(10);
  env.set_width(10);
  env.set_num_agents(3);
  env.set_window(5);
  env.set_max_steps(20);
  auto game = env::Game::Create(env).value();
  EvalOptions options;
  options.episodes = 60;
  options.seed = 4;
  std::ostringstream log;
  options.episode_log = &log;

  // Always "target unreachable": right on unreachable boards, a wrong flag at step 1 elsewhere.
  ConstantPolicy unreachable(env::kActionFlagUnreachable);
  const json u = Evaluate(game, unreachable, options).ToJson();
  for (const char* s : {"reachable", "unreachable", "absent"}) {
    ASSERT_TRUE(u["scenarios"].contains(s)) << s;
  }
  const json& ur = u["scenarios"]["reachable"];
  const json& ua = u["scenarios"]["absent"];
  EXPECT_EQ(ur["wrong_unreachable_flags"], ur["episodes"]);
  EXPECT_EQ(ur["wrong_absent_flags"], 0);
  EXPECT_EQ(ur["timeouts"], 0);
  EXPECT_EQ(u["scenarios"]["unreachable"]["wrong_unreachable_flags"], 0);
  EXPECT_EQ(u["scenarios"]["unreachable"]["success_rate"], 1.0);
  EXPECT_EQ(ua["wrong_unreachable_flags"], ua["episodes"]);
  EXPECT_EQ(u["overall"]["wrong_unreachable_flags"],
            ur["episodes"].get<int64_t>() + ua["episodes"].get<int64_t>());
  // The episode log names the flag on the last record of each failed episode.
  std::istringstream lines(log.str());
  std::string line;
  int64_t named = 0;
  while (std::getline(lines, line)) {
    const json r = json::parse(line);
    if (!r["done"]) continue;
    if (r["success"]) {
      EXPECT_FALSE(r.contains("wrong_flag"));
    } else {
      EXPECT_EQ(r["wrong_flag"], "unreachable");
      ++named;
    }
  }
  EXPECT_EQ(named, u["overall"]["wrong_unreachable_flags"]);

  // Always "no target": the mirror image.
  options.episode_log = nullptr;
  ConstantPolicy absent(env::kActionFlagNoTarget);
  const json a = Evaluate(game, absent, options).ToJson();
  for (const char* s : {"reachable", "unreachable"}) {
    EXPECT_EQ(a["scenarios"][s]["wrong_absent_flags"], a["scenarios"][s]["episodes"]) << s;
  }
  EXPECT_EQ(a["scenarios"]["absent"]["success_rate"], 1.0);
  EXPECT_EQ(a["overall"]["wrong_unreachable_flags"], 0);

  // Always idle: every episode runs into the step limit (no agent starts on the source).
  ConstantPolicy idle(env::kActionIdle);
  const json i = Evaluate(game, idle, options).ToJson();
  EXPECT_EQ(i["overall"]["timeouts"], 60);
  EXPECT_EQ(i["overall"]["mean_length"], 20.0);
  EXPECT_EQ(i["overall"]["wrong_absent_flags"], 0);
  EXPECT_EQ(i["overall"]["wrong_unreachable_flags"], 0);
}

TEST(ModelFactoryTest, SpecNetworksFollowTheConfig) {
  config::LocusConfig config;  // SPEC defaults
  EXPECT_TRUE(actor::ValidateModelConfig(config).ok());
  nn::ModelBundle b = actor::NewModelBundle(config, nullptr);
  EXPECT_EQ(b.actor->num_params(), 353611);
  EXPECT_EQ(b.actor->spec().in_channels, 9);
  EXPECT_EQ(b.critic->spec().in_channels, 11);
  EXPECT_EQ(b.encoder->out_size(), 128);
  EXPECT_EQ(b.encoder->in_size(), 400);
  config.mutable_model()->mutable_net()->set_pool(9);
  const Status bad = actor::ValidateModelConfig(config);
  EXPECT_FALSE(bad.ok());
  EXPECT_THAT(bad.message(), HasSubstr("model.net.pool"));
}

TEST(ModelForwardTest, ProbabilitiesRespectTheMask) {
  const config::LocusConfig config = SmallConfig();
  nn::ModelBundle model = actor::NewModelBundle(config, nullptr);
  const int obs = model.actor->obs_size(), critic = model.critic->obs_size();
  json o = {{"actor", std::vector<double>(obs, 0.25)},
            {"critic", std::vector<double>(critic, 0.5)},
            {"layout", std::vector<double>(100, 0.0)},
            {"mask", {1, 1, 0, 1, 1, 1, 1, 1, 1, 0, 1}}};
  auto out = ModelForward(model, json{{"observations", {o}}});
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  const json& r = (*out)["outputs"][0];
  double total = 0;
  for (double p : r["probs"]) total += p;
  EXPECT_NEAR(total, 1.0, 1e-5);
  EXPECT_EQ(r["probs"][2], 0.0);
  EXPECT_EQ(r["probs"][9], 0.0);
  EXPECT_NE(r["greedy_action"], 2);
  EXPECT_TRUE(r.contains("value"));
  EXPECT_EQ(r["embedding"].size(), 16u);
  EXPECT_FALSE(r.contains("estimate"));  // no estimate head, no estimator
  // A separate estimator gives the estimate, from the same observation and embedding.
  nn::PolicyNetSpec spec = model.actor->spec();
  spec.heads = {nn::EstimateHead()};
  model.estimator = std::make_unique<nn::PolicyNet<float>>(spec);
  Rng rng(4);
  model.estimator->Init(rng);
  auto with = ModelForward(model, json{{"observations", {o}}});
  ASSERT_TRUE(with.ok()) << with.status().ToString();
  const json& e = (*with)["outputs"][0];
  ASSERT_TRUE(e.contains("estimate"));
  const std::vector<float> obs_in(obs, 0.25f);
  std::vector<float> emb;
  for (double x : r["embedding"]) emb.push_back(static_cast<float>(x));
  model.estimator->Forward(obs_in.data(), emb.data(), 1);
  EXPECT_NEAR(e["estimate"][0].get<double>(), model.estimator->head_output(0)[0], 1e-6);
  EXPECT_NEAR(e["estimate"][1].get<double>(), model.estimator->head_output(0)[1], 1e-6);
  EXPECT_EQ(e["probs"], r["probs"]);  // the actor is untouched
}

TEST(ModelForwardTest, BadInputNamesTheField) {
  const config::LocusConfig config = SmallConfig();
  nn::ModelBundle model = actor::NewModelBundle(config, nullptr);
  auto expect = [&](const json& input, const char* what) {
    auto out = ModelForward(model, input);
    ASSERT_FALSE(out.ok()) << what;
    EXPECT_THAT(out.status().message(), HasSubstr(what));
  };
  const int obs = model.actor->obs_size();
  expect(json::object(), "observations");
  expect({{"observations", {{{"actor", {1, 2, 3}}}}}}, "observations[0].actor has 3 values");
  expect({{"observations",
           {{{"actor", std::vector<double>(obs, 2.0)}, {"layout", std::vector<double>(100, 0)}}}}},
         "[0, 1]");
  expect({{"observations", {{{"actor", std::vector<double>(obs, 0.5)}}}}}, "layout");
  expect({{"observations",
           {{{"actor", std::vector<double>(obs, 0.5)},
             {"layout", std::vector<double>(100, 0)},
             {"mask", std::vector<int>(11, 0)}}}}},
         "no legal action");
}

TEST(ModelFactoryTest, FlagLogitBiasMakesTheFirstFlagsRare) {
  config::LocusConfig config = SmallConfig();
  nn::ModelBundle plain = actor::NewModelBundle(config, nullptr);
  config.mutable_model()->set_flag_logit_bias(-4.0);
  nn::ModelBundle biased = actor::NewModelBundle(config, nullptr);
  // Only the two flag biases differ from the plain initialisation (same seed, same draws).
  const auto a = plain.actor->params(), b = biased.actor->params();
  ASSERT_EQ(a.size(), b.size());
  int differ = 0;
  for (size_t i = 0; i < a.size(); ++i) differ += a[i] != b[i];
  EXPECT_EQ(differ, 2);
  // The starting probabilities: with the head's near-zero weights every legal action has about
  // the same logit, so a flag gets about e^b / (9 + 2 e^b) (b = 0: 1/11).
  Rng rng(7);
  const int obs = plain.actor->obs_size();
  double p_plain = 0, p_biased = 0;
  const int samples = 50;
  for (int k = 0; k < samples; ++k) {
    std::vector<double> actor(obs), layout(100);
    for (double& v : actor) v = rng.Uniform();
    for (double& v : layout) v = rng.Uniform() < 0.2 ? 1.0 : 0.0;
    const json input = {{"observations", {{{"actor", actor}, {"layout", layout}}}}};
    const json out_plain = ModelForward(plain, input).value()["outputs"][0]["probs"];
    const json out_biased = ModelForward(biased, input).value()["outputs"][0]["probs"];
    for (int f : {env::kActionFlagNoTarget, env::kActionFlagUnreachable}) {
      p_plain += out_plain[f].get<double>() / (2 * samples);
      p_biased += out_biased[f].get<double>() / (2 * samples);
    }
  }
  const double expected = std::exp(-4.0) / (9 + 2 * std::exp(-4.0));
  EXPECT_NEAR(p_plain, 1.0 / 11, 0.02);
  EXPECT_NEAR(p_biased, expected, 0.3 * expected);
  // A bias outside [-20, 0] is refused by name.
  config.mutable_model()->set_flag_logit_bias(1.0);
  const Status bad = ValidateConfig(config);
  EXPECT_FALSE(bad.ok());
  EXPECT_THAT(bad.message(), HasSubstr("model.flag_logit_bias"));
}

TEST(ModelFactoryTest, PocketChannelsWidenTheActorAndTheCritic) {
  config::LocusConfig config = SmallConfig();
  const int nn = config.env().window() * config.env().window();
  EXPECT_EQ(actor::NewModelBundle(config, nullptr).actor->obs_size(), 9 * nn);
  config.mutable_env()->set_observe_pockets(true);
  nn::ModelBundle model = actor::NewModelBundle(config, nullptr);
  EXPECT_EQ(model.actor->obs_size(), 11 * nn);
  EXPECT_EQ(model.critic->obs_size(), 13 * nn);
  auto game = env::Game::Create(config.env()).value();
  EXPECT_EQ(model.actor->obs_size(), game->actor_obs_size());
  EXPECT_EQ(model.critic->obs_size(), game->critic_obs_size());
}

TEST(CaePretrainTest, ReconstructionImprovesOverTheUntrainedModel) {
  const config::LocusConfig config = SmallConfig();
  auto game = env::Game::Create(config.env()).value();
  int calls = 0;
  auto result = PretrainAutoencoder(config, game, [&](const CaeProgress& p) {
    ++calls;
    EXPECT_LE(p.layouts_done, p.layouts_total);
  });
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_GE(calls, 1);  // at least the final progress report
  // An untrained autoencoder of the same shape, on the same held-out layouts.
  nn::LayoutCoder<float> enc(result->encoder->spec(), nn::LayoutCoder<float>::Part::kEncoder);
  nn::LayoutCoder<float> dec(result->encoder->spec(), nn::LayoutCoder<float>::Part::kDecoder);
  Rng rng(1);
  enc.Init(rng);
  dec.Init(rng);
  const CaeMetrics untrained = EvaluateAutoencoder(enc, dec, *game, 77, 300);
  const CaeMetrics trained =
      EvaluateAutoencoder(*result->encoder, *result->decoder, *game, 77, 300);
  EXPECT_LT(trained.bce, 0.6 * untrained.bce);
  // Better than the best constant guess ("every cell is free") on the same layouts.
  Rng layouts(77);
  env::Board board;
  env::Game::Scratch scratch;
  int64_t free_cells = 0;
  for (int i = 0; i < 300; ++i) {
    game->GenerateBoard(layouts, &board, &scratch);
    for (uint8_t o : board.obstacle) free_cells += o ? 0 : 1;
  }
  const double constant_guess = free_cells / (300.0 * game->num_cells());
  EXPECT_GT(trained.cell_accuracy, constant_guess + 0.02);
  EXPECT_GT(result->heldout.cell_accuracy, constant_guess + 0.02);
  EXPECT_EQ(result->heldout.pocket_layouts, -1);  // no pocket map without decode_pockets
  EXPECT_FALSE(result->heldout.ToJson().contains("pocket_layouts"));
}

TEST(CaePretrainTest, PocketDecoderLearnsWhichLayoutsShutCellsIn) {
  config::LocusConfig config = SmallConfig();
  config.mutable_model()->mutable_autoencoder()->set_decode_pockets(true);
  auto game = env::Game::Create(config.env()).value();
  auto result = PretrainAutoencoder(config, game, nullptr);
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_EQ(result->decoder->spec().decoder_outputs, 2);
  EXPECT_EQ(result->encoder->spec().decoder_outputs, 2);
  // Count the layouts with a pocket independently of the metrics.
  Rng layouts(77);
  env::Board board;
  env::Game::Scratch scratch;
  std::vector<float> map(game->num_cells());
  int with_pockets = 0;
  for (int i = 0; i < 300; ++i) {
    game->GenerateBoard(layouts, &board, &scratch);
    const env::GridView grid(game->height(), game->width(), board.obstacle);
    with_pockets += env::PocketMap(grid, map, scratch.label, scratch.sizes, scratch.stack) > 0;
  }
  // Every unreachable episode (a third) has its enclosure; up to 6 pieces shut in more.
  ASSERT_GT(with_pockets, 30);
  const CaeMetrics trained =
      EvaluateAutoencoder(*result->encoder, *result->decoder, *game, 77, 300);
  EXPECT_EQ(trained.pocket_layouts, with_pockets);
  // Better than the best constant guess (every layout has a pocket, or none has); 0.79 against
  // 0.62 when this was written.
  const double rate = with_pockets / 300.0;
  EXPECT_GT(trained.pocket_presence_accuracy, std::max(rate, 1.0 - rate) + 0.05);
  EXPECT_GE(result->heldout.pocket_layouts, 1);
  EXPECT_TRUE(result->heldout.ToJson().contains("pocket_presence_accuracy"));
}

TEST(CaePretrainTest, BadTrainingSettingsAreRejected) {
  config::LocusConfig config = SmallConfig();
  config.mutable_model()->mutable_autoencoder()->set_batch_size(0);
  auto game = env::Game::Create(config.env()).value();
  auto result = PretrainAutoencoder(config, game, nullptr);
  ASSERT_FALSE(result.ok());
  EXPECT_THAT(result.status().message(), HasSubstr("model.autoencoder.batch_size"));
}

}  // namespace
}  // namespace locus::learner
