// Config parsing and validation: SPEC defaults, and errors that name the bad field.
#include "common/config.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <ostream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace locus {
namespace {

using ::testing::HasSubstr;

#ifdef LOCUS_SOURCE_DIR
const std::string kSourceDir = LOCUS_SOURCE_DIR;
#else
const std::string kSourceDir = ".";
#endif

config::LocusConfig ParseOk(const std::string& text) {
  StatusOr<config::LocusConfig> parsed = ParseConfigText(text, "test.textproto");
  EXPECT_TRUE(parsed.ok()) << parsed.status().ToString();
  return parsed.ok() ? *parsed : config::LocusConfig();
}

// Parses (must succeed) and validates `text`; returns the validation status.
Status Validate(const std::string& text) { return ValidateConfig(ParseOk(text)); }

TEST(ConfigTest, EmptyConfigIsValidWithSpecDefaults) {
  const config::LocusConfig cfg = ParseOk("");
  const Status valid = ValidateConfig(cfg);
  EXPECT_TRUE(valid.ok()) << valid.ToString();
  EXPECT_EQ(cfg.seed(), 1u);
  const config::EnvConfig& env = cfg.env();
  EXPECT_EQ(env.height(), 20);
  EXPECT_EQ(env.width(), 20);
  EXPECT_DOUBLE_EQ(env.cell_size_m(), 50.0);  // 1 km / 20 cells
  EXPECT_EQ(env.num_agents(), 4);
  EXPECT_EQ(env.max_obstacles(), 6);
  EXPECT_EQ(env.max_steps(), 100);
  EXPECT_EQ(env.window(), 7);
  EXPECT_DOUBLE_EQ(env.scenario_weights().reachable(), 1.0);
  EXPECT_DOUBLE_EQ(env.scenario_weights().unreachable(), 1.0);
  EXPECT_DOUBLE_EQ(env.scenario_weights().absent(), 1.0);
  EXPECT_EQ(env.strength_values_size(), 0);  // means the paper's grid {1e8, 5e8, 1e9}
  EXPECT_FALSE(env.has_strength_range());
  EXPECT_DOUBLE_EQ(env.attenuation_mu(), 0.1);
  EXPECT_DOUBLE_EQ(env.detector_k(), 0.015);
  EXPECT_DOUBLE_EQ(env.background_cpm(), 50.0);
  EXPECT_DOUBLE_EQ(env.min_distance_m(), 10.0);
  EXPECT_DOUBLE_EQ(env.wrong_flag_penalty(), 500.0);
  EXPECT_DOUBLE_EQ(env.reading_ref_cpm(), 0.0);
  EXPECT_EQ(env.downsample(), config::BILINEAR_ANTIALIAS);
  EXPECT_TRUE(env.flag_actions());
  EXPECT_EQ(env.max_enclosure_interior(), 3);
  EXPECT_EQ(cfg.eval().interval_env_steps(), 40000);
  EXPECT_EQ(cfg.eval().test_env_steps(), 4000);
}

TEST(ConfigTest, ParsesFields) {
  const config::LocusConfig cfg = ParseOk(R"(
    seed: 77
    env { height: 30 width: 40 num_agents: 5 window: 9 strength_values: [2e8, 3e8]
          downsample: BILINEAR flag_actions: false }
  )");
  EXPECT_TRUE(ValidateConfig(cfg).ok()) << ValidateConfig(cfg).ToString();
  EXPECT_EQ(cfg.seed(), 77u);
  EXPECT_EQ(cfg.env().height(), 30);
  EXPECT_EQ(cfg.env().width(), 40);
  EXPECT_EQ(cfg.env().num_agents(), 5);
  EXPECT_EQ(cfg.env().window(), 9);
  ASSERT_EQ(cfg.env().strength_values_size(), 2);
  EXPECT_DOUBLE_EQ(cfg.env().strength_values(1), 3e8);
  EXPECT_EQ(cfg.env().downsample(), config::BILINEAR);
  EXPECT_FALSE(cfg.env().flag_actions());
}

struct BadCase {
  const char* text;
  std::vector<std::string> must_contain;
};

void PrintTo(const BadCase& c, std::ostream* os) { *os << '"' << c.text << '"'; }

class InvalidConfigTest : public ::testing::TestWithParam<BadCase> {};

TEST_P(InvalidConfigTest, RejectedWithMessageNamingTheField) {
  const BadCase& c = GetParam();
  const Status s = Validate(c.text);
  ASSERT_FALSE(s.ok()) << c.text;
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << c.text;
  for (const std::string& part : c.must_contain)
    EXPECT_THAT(s.message(), HasSubstr(part)) << c.text;
}

INSTANTIATE_TEST_SUITE_P(
    Fields, InvalidConfigTest,
    ::testing::Values(
        BadCase{"env { num_agents: 0 }", {"env.num_agents", "0"}},
        BadCase{"env { num_agents: 65 }", {"env.num_agents", "65"}},
        BadCase{"env { window: 6 }", {"env.window", "6", "must be odd"}},
        BadCase{"env { window: 1 }", {"env.window"}},
        BadCase{"env { height: 10 width: 12 window: 11 }", {"env.window", "11"}},
        BadCase{"env { height: 0 }", {"env.height", "0"}},
        BadCase{"env { height: 9 }", {"env.height", "9"}},
        BadCase{"env { width: 101 }", {"env.width", "101"}},
        BadCase{"env { cell_size_m: 0 }", {"env.cell_size_m"}},
        BadCase{"env { cell_size_m: nan }", {"env.cell_size_m"}},
        BadCase{"env { max_steps: 0 }", {"env.max_steps"}},
        BadCase{"env { max_obstacles: -1 }", {"env.max_obstacles"}},
        BadCase{"env { strength_values: -1 }", {"env.strength_values[0]", "-1"}},
        BadCase{"env { strength_values: [1e8, 0] }", {"env.strength_values[1]"}},
        BadCase{"env { strength_values: 1e8 strength_range { min: 1e8 max: 1e9 } }",
                {"strength_values", "strength_range"}},
        BadCase{"env { strength_range { min: 1e9 max: 1e8 } }", {"env.strength_range"}},
        BadCase{"env { strength_range { min: -5 } }", {"env.strength_range.min"}},
        BadCase{"env { scenario_weights { reachable: 0 unreachable: 0 absent: 0 } }",
                {"env.scenario_weights"}},
        BadCase{"env { scenario_weights { absent: -1 } }", {"env.scenario_weights.absent"}},
        BadCase{"env { attenuation_mu: -0.1 }", {"env.attenuation_mu"}},
        BadCase{"env { detector_k: 0 }", {"env.detector_k"}},
        BadCase{"env { background_cpm: -1 }", {"env.background_cpm"}},
        BadCase{"env { min_distance_m: 0 }", {"env.min_distance_m"}},
        BadCase{"env { wrong_flag_penalty: -500 }", {"env.wrong_flag_penalty"}},
        BadCase{"env { reading_ref_cpm: -1 }", {"env.reading_ref_cpm"}},
        BadCase{"env { max_enclosure_interior: 9 }", {"env.max_enclosure_interior"}},
        BadCase{"env { assumed { map_missing: 1.5 } }", {"env.assumed.map_missing"}},
        BadCase{"env { assumed { map_added: -0.1 } }", {"env.assumed.map_added"}},
        BadCase{"env { assumed { detector_k: 0 } }", {"env.assumed.detector_k"}},
        BadCase{"eval { interval_env_steps: 0 }", {"eval.interval_env_steps"}},
        BadCase{"eval { test_env_steps: 0 }", {"eval.test_env_steps"}},
        BadCase{"train { average_policy_fraction: 1.5 }", {"train.average_policy_fraction", "1.5"}},
        BadCase{"train { average_policy_fraction: -0.1 }", {"train.average_policy_fraction"}},
        BadCase{"dist { hung_actor_s: 1 }", {"dist.hung_actor_s", "1"}},
        BadCase{"dist { sync_quorum: 0 }", {"dist.sync_quorum", "0", "(0, 1]"}},
        BadCase{"dist { sync_quorum: 1.5 }", {"dist.sync_quorum", "1.5"}},
        BadCase{"dist { straggler_grace: -1 }", {"dist.straggler_grace", "-1"}},
        BadCase{"env { observe_source_belief: true } model { flag_belief_threshold: 0.6 }",
                {"model.flag_belief_threshold", "0.6"}},
        BadCase{"model { flag_belief_threshold: 0.01 }",
                {"model.flag_belief_threshold", "env.observe_source_belief"}},
        BadCase{"env { playable_size: 4 }", {"env.playable_size", "4", "[7, 20]"}},
        BadCase{"env { playable_size: 21 }", {"env.playable_size", "21"}},
        BadCase{"env { scenario_weights { unreachable: 0 } playable_size: 4 }",
                {"env.playable_size", "[5, 20]"}},
        BadCase{"train { curriculum { until_env_steps: 0 } }",
                {"train.curriculum[0].until_env_steps", "0"}},
        BadCase{"train { total_env_steps: 100 curriculum { until_env_steps: 101 } }",
                {"train.curriculum[0].until_env_steps", "101", "100"}},
        BadCase{"train { curriculum { until_env_steps: 50 } curriculum { until_env_steps: 50 } }",
                {"train.curriculum[1].until_env_steps", "50"}},
        BadCase{"train { curriculum { until_env_steps: 50 playable_size: 3 } }",
                {"train.curriculum[0].playable_size", "3"}},
        BadCase{"train { curriculum { until_env_steps: 50 max_obstacles: 7 } }",
                {"train.curriculum[0].max_obstacles", "7", "[-1, 6]"}},
        BadCase{"train { curriculum { until_env_steps: 50 strength_values: [1e9, 0] } }",
                {"train.curriculum[0].strength_values[1]"}},
        BadCase{"train { imitation { expert: \"oracle\" } }",
                {"train.imitation.expert", "oracle", "bayes"}},
        BadCase{"train { imitation { coef: -1 } }", {"train.imitation.coef", "-1"}},
        BadCase{"train { imitation { final_coef: nan } }", {"train.imitation.final_coef"}},
        BadCase{"train { imitation { anneal_from_env_steps: 10 anneal_until_env_steps: 5 } }",
                {"train.imitation.anneal_until_env_steps", "5"}},
        BadCase{"train { imitation { flag_threshold: 0.5 } }",
                {"train.imitation.flag_threshold", "0.5", "(0.5, 1)"}}));

TEST(ConfigTest, ImitationCoefficientFollowsItsScheduleOfEnvSteps) {
  auto config = ParseConfigText(R"(
      train { imitation { coef: 2 anneal_from_env_steps: 100 anneal_until_env_steps: 300
                          final_coef: 0.5 } })",
                                "i");
  ASSERT_TRUE(config.ok()) << config.status().ToString();
  ASSERT_TRUE(ValidateConfig(*config).ok()) << ValidateConfig(*config).ToString();
  const auto& train = config->train();
  EXPECT_EQ(ImitationCoefAt(train, 0), 2.0);
  EXPECT_EQ(ImitationCoefAt(train, 99), 2.0);
  EXPECT_EQ(ImitationCoefAt(train, 100), 2.0);
  EXPECT_DOUBLE_EQ(ImitationCoefAt(train, 200), 1.25);
  EXPECT_DOUBLE_EQ(ImitationCoefAt(train, 250), 0.875);
  EXPECT_EQ(ImitationCoefAt(train, 300), 0.5);
  EXPECT_EQ(ImitationCoefAt(train, 1'000'000), 0.5);
  EXPECT_EQ(ImitationCoefAt(config::TrainConfig(), 0), 0.0);  // no imitation
}

TEST(ConfigTest, CurriculumStagesFollowTheRunsEnvSteps) {
  auto config = ParseConfigText(R"(
      env { strength_range { min: 1e8 max: 1e9 } max_obstacles: 5 }
      train { total_env_steps: 1000
              curriculum { until_env_steps: 100 playable_size: 10 max_obstacles: 1
                           strength_values: [1e9] }
              curriculum { until_env_steps: 300 playable_size: 14 } })",
                                "c");
  ASSERT_TRUE(config.ok()) << config.status().ToString();
  ASSERT_TRUE(ValidateConfig(*config).ok()) << ValidateConfig(*config).ToString();
  const auto& train = config->train();
  EXPECT_EQ(CurriculumStageAt(train, 0), 0);
  EXPECT_EQ(CurriculumStageAt(train, 99), 0);
  EXPECT_EQ(CurriculumStageAt(train, 100), 1);
  EXPECT_EQ(CurriculumStageAt(train, 299), 1);
  EXPECT_EQ(CurriculumStageAt(train, 300), 2);
  EXPECT_EQ(CurriculumStageAt(train, 5000), 2);
  EXPECT_EQ(CurriculumStageAt(config::TrainConfig(), 0), 0);  // no curriculum: env itself

  const config::EnvConfig first = CurriculumEnv(*config, 0);
  EXPECT_EQ(first.playable_size(), 10);
  EXPECT_EQ(first.max_obstacles(), 1);
  EXPECT_FALSE(first.has_strength_range());  // the stage's set replaces the env's range
  ASSERT_EQ(first.strength_values_size(), 1);
  EXPECT_EQ(first.strength_values(0), 1e9);
  const config::EnvConfig second = CurriculumEnv(*config, 1);
  EXPECT_EQ(second.playable_size(), 14);
  EXPECT_EQ(second.max_obstacles(), 5);  // -1: the env's
  EXPECT_TRUE(second.has_strength_range());
  const config::EnvConfig past = CurriculumEnv(*config, 2);
  EXPECT_EQ(past.SerializeAsString(), config->env().SerializeAsString());
}

TEST(ConfigTest, BoundaryValuesAreValid) {
  for (const char* text : {
           "env { num_agents: 1 }",
           "env { num_agents: 64 }",
           "env { height: 10 width: 10 window: 3 }",
           "env { height: 10 width: 10 window: 9 }",
           "env { height: 100 width: 100 window: 99 }",
           "env { num_agents: 2 }",
           "env { num_agents: 5 }",
           "env { max_obstacles: 0 }",
           "env { attenuation_mu: 0 background_cpm: 0 wrong_flag_penalty: 0 }",
           "env { strength_range { min: 1e8 max: 1e8 } }",
           "env { scenario_weights { reachable: 1 unreachable: 0 absent: 0 } }",
       }) {
    const Status s = Validate(text);
    EXPECT_TRUE(s.ok()) << text << ": " << s.ToString();
  }
}

TEST(ConfigTest, UnknownFieldIsParseErrorNamingTheField) {
  StatusOr<config::LocusConfig> parsed =
      ParseConfigText("env {\n  num_agentz: 3\n}\n", "my.textproto");
  ASSERT_FALSE(parsed.ok());
  EXPECT_EQ(parsed.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(parsed.status().message(), HasSubstr("num_agentz"));
  EXPECT_THAT(parsed.status().message(), HasSubstr("my.textproto:2:"));  // file and line
}

TEST(ConfigTest, UnknownTopLevelFieldIsParseError) {
  StatusOr<config::LocusConfig> parsed = ParseConfigText("learning_rate: 0.1\n", "x.textproto");
  ASSERT_FALSE(parsed.ok());
  EXPECT_THAT(parsed.status().message(), HasSubstr("learning_rate"));
}

TEST(ConfigTest, MalformedValueIsParseError) {
  for (const char* text : {"env { height: abc }", "env { height: 1.5 }", "env { height: }",
                           "env { flag_actions: maybe }", "env { downsample: NEAREST }",
                           "env { height: 20", "seed: -1"}) {
    StatusOr<config::LocusConfig> parsed = ParseConfigText(text, "bad.textproto");
    ASSERT_FALSE(parsed.ok()) << text;
    EXPECT_EQ(parsed.status().code(), StatusCode::kInvalidArgument) << text;
    EXPECT_THAT(parsed.status().message(), HasSubstr("bad.textproto:1:")) << text;
  }
}

TEST(ConfigTest, MalformedValueMessageNamesFieldOrValue) {
  StatusOr<config::LocusConfig> parsed = ParseConfigText("env { downsample: NEAREST }", "b");
  ASSERT_FALSE(parsed.ok());
  EXPECT_THAT(parsed.status().message(), HasSubstr("NEAREST"));
  parsed = ParseConfigText("env { height: abc }", "b");
  ASSERT_FALSE(parsed.ok());
  EXPECT_THAT(parsed.status().message(), HasSubstr("abc"));
}

TEST(ConfigTest, LoadMissingFileIsNotFound) {
  const std::string path = kSourceDir + "/deploy/configs/does_not_exist.textproto";
  StatusOr<config::LocusConfig> loaded = LoadConfigFile(path);
  ASSERT_FALSE(loaded.ok());
  EXPECT_EQ(loaded.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(loaded.status().message(), HasSubstr("does_not_exist.textproto"));
}

TEST(ConfigTest, LoadValidatesAndNamesFileAndField) {
  const std::string path = ::testing::TempDir() + "/locus_config_test_invalid.textproto";
  {
    std::ofstream out(path);
    out << "env { window: 6 }\n";
  }
  StatusOr<config::LocusConfig> loaded = LoadConfigFile(path);
  std::remove(path.c_str());
  ASSERT_FALSE(loaded.ok());
  EXPECT_EQ(loaded.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(loaded.status().message(), HasSubstr(path));
  EXPECT_THAT(loaded.status().message(), HasSubstr("env.window"));
}

TEST(ConfigTest, LoadParseErrorNamesFile) {
  const std::string path = ::testing::TempDir() + "/locus_config_test_parse.textproto";
  {
    std::ofstream out(path);
    out << "seed: 3\nenv { bogus_field: 1 }\n";
  }
  StatusOr<config::LocusConfig> loaded = LoadConfigFile(path);
  std::remove(path.c_str());
  ASSERT_FALSE(loaded.ok());
  EXPECT_EQ(loaded.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(loaded.status().message(), HasSubstr(path + ":2:"));
  EXPECT_THAT(loaded.status().message(), HasSubstr("bogus_field"));
}

TEST(ConfigTest, EveryShippedConfigLoadsAndValidates) {
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(kSourceDir + "/deploy/configs")) {
    if (entry.path().extension() != ".textproto") continue;
    ++files;
    StatusOr<config::LocusConfig> loaded = LoadConfigFile(entry.path().string());
    ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
    EXPECT_TRUE(ValidateConfig(*loaded).ok()) << entry.path();
  }
  EXPECT_GE(files, 3);  // default, quick, nav_ablation
}

TEST(ConfigTest, DefaultConfigFileLoadsAndMatchesDefaults) {
  StatusOr<config::LocusConfig> loaded =
      LoadConfigFile(kSourceDir + "/deploy/configs/default.textproto");
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_TRUE(ValidateConfig(*loaded).ok());
  const config::EnvConfig& env = loaded->env();
  const config::EnvConfig defaults;
  EXPECT_EQ(env.height(), defaults.height());
  EXPECT_EQ(env.width(), defaults.width());
  EXPECT_DOUBLE_EQ(env.cell_size_m(), defaults.cell_size_m());
  EXPECT_EQ(env.num_agents(), defaults.num_agents());
  EXPECT_EQ(env.max_obstacles(), defaults.max_obstacles());
  EXPECT_EQ(env.max_steps(), defaults.max_steps());
  EXPECT_EQ(env.window(), defaults.window());
  EXPECT_DOUBLE_EQ(env.attenuation_mu(), defaults.attenuation_mu());
  EXPECT_DOUBLE_EQ(env.detector_k(), defaults.detector_k());
  EXPECT_DOUBLE_EQ(env.background_cpm(), defaults.background_cpm());
  EXPECT_DOUBLE_EQ(env.min_distance_m(), defaults.min_distance_m());
  EXPECT_DOUBLE_EQ(env.wrong_flag_penalty(), defaults.wrong_flag_penalty());
  // The file writes the paper's strength grid out explicitly.
  ASSERT_EQ(env.strength_values_size(), 3);
  EXPECT_DOUBLE_EQ(env.strength_values(0), 1e8);
  EXPECT_DOUBLE_EQ(env.strength_values(1), 5e8);
  EXPECT_DOUBLE_EQ(env.strength_values(2), 1e9);
}

TEST(ConfigTest, ConfigToTextRoundTrips) {
  const config::LocusConfig cfg = ParseOk(R"(
    seed: 5
    env { height: 12 width: 14 window: 5 num_agents: 3 strength_range { min: 2e8 max: 4e8 }
          downsample: BILINEAR reading_ref_cpm: 1234.5 }
    eval { test_env_steps: 99 }
  )");
  const std::string text = ConfigToText(cfg);
  EXPECT_THAT(text, HasSubstr("height: 12"));
  const config::LocusConfig back = ParseOk(text);
  EXPECT_EQ(back.SerializeAsString(), cfg.SerializeAsString());
}

}  // namespace
}  // namespace locus

namespace locus {
namespace {

TEST(ConfigTest, ModelFieldsAreRangeChecked) {
  struct Case {
    const char* text;
    const char* names;
  };
  for (const Case& c :
       {Case{"model { threads: 0 }", "model.threads"},
        Case{"model { autoencoder { batch_size: 0 } }", "model.autoencoder.batch_size"},
        Case{"model { autoencoder { learning_rate: -1 } }", "model.autoencoder.learning_rate"},
        Case{"model { autoencoder { train_layouts: 0 } }", "model.autoencoder.train_layouts"},
        Case{"model { net { hidden: [512, 0] } }", "model.net.hidden[1]"}}) {
    const Status s = Validate(c.text);
    EXPECT_FALSE(s.ok()) << c.text;
    EXPECT_THAT(s.message(), HasSubstr(c.names)) << c.text;
  }
  EXPECT_TRUE(Validate("model { threads: 2 autoencoder { batch_size: 64 } }").ok());
}

}  // namespace
}  // namespace locus
