#include "common/config.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <string>

#include <fmt/format.h>
#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/text_format.h>

namespace locus {
namespace {

class CollectErrors : public google::protobuf::io::ErrorCollector {
 public:
  explicit CollectErrors(std::string_view source) : source_(source) {}
  void AddError(int line, google::protobuf::io::ColumnNumber column,
                const std::string& message) override {
    if (first_.empty())
      first_ = fmt::format("{}:{}:{}: {}", source_, line + 1, column + 1, message);
  }
  void AddWarning(int, google::protobuf::io::ColumnNumber, const std::string&) override {}
  const std::string& first() const { return first_; }

 private:
  std::string source_;
  std::string first_;
};

// Range checks that produce "prefix.field = value is out of range [lo, hi]".
template <typename T>
Status CheckRange(std::string_view prefix, std::string_view field, T value, T lo, T hi) {
  if constexpr (std::is_floating_point_v<T>) {
    if (!std::isfinite(value))
      return InvalidArgument(fmt::format("{}.{} = {} must be finite", prefix, field, value));
  }
  if (value < lo || value > hi)
    return InvalidArgument(
        fmt::format("{}.{} = {} is out of range [{}, {}]", prefix, field, value, lo, hi));
  return Status::Ok();
}

Status CheckPositive(std::string_view prefix, std::string_view field, double value) {
  if (!std::isfinite(value) || value <= 0.0)
    return InvalidArgument(
        fmt::format("{}.{} = {} must be a finite number > 0", prefix, field, value));
  return Status::Ok();
}

Status CheckNonNegative(std::string_view prefix, std::string_view field, double value) {
  if (!std::isfinite(value) || value < 0.0)
    return InvalidArgument(
        fmt::format("{}.{} = {} must be a finite number >= 0", prefix, field, value));
  return Status::Ok();
}

}  // namespace

StatusOr<config::LocusConfig> ParseConfigText(std::string_view text, std::string_view source_name) {
  config::LocusConfig config;
  CollectErrors errors(source_name);
  google::protobuf::TextFormat::Parser parser;
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(std::string(text), &config)) {
    return InvalidArgument(errors.first().empty() ? fmt::format("{}: parse error", source_name)
                                                  : errors.first());
  }
  return config;
}

StatusOr<config::LocusConfig> LoadConfigFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return NotFound(fmt::format("config file '{}' cannot be read", path));
  std::stringstream buffer;
  buffer << in.rdbuf();
  StatusOr<config::LocusConfig> config = ParseConfigText(buffer.str(), path);
  if (!config.ok()) return config.status();
  Status valid = ValidateConfig(*config);
  if (!valid.ok()) return InvalidArgument(fmt::format("{}: {}", path, valid.message()));
  return config;
}

Status ValidateEnvConfig(const config::EnvConfig& env, std::string_view p) {
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "height", env.height(), 10, 100));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "width", env.width(), 10, 100));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "cell_size_m", env.cell_size_m()));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "num_agents", env.num_agents(), 1, 64));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "max_obstacles", env.max_obstacles(), 0, 1000));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "max_steps", env.max_steps(), 1, 100000));
  const int max_window = std::min(env.height(), env.width());
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "window", env.window(), 3, max_window));
  if (env.window() % 2 == 0)
    return InvalidArgument(fmt::format("{}.window = {} must be odd", p, env.window()));
  const auto& w = env.scenario_weights();
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "scenario_weights.reachable", w.reachable()));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "scenario_weights.unreachable", w.unreachable()));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "scenario_weights.absent", w.absent()));
  if (w.reachable() + w.unreachable() + w.absent() <= 0.0)
    return InvalidArgument(fmt::format("{}.scenario_weights: at least one weight must be > 0", p));
  if (env.strength_values_size() > 0 && env.has_strength_range())
    return InvalidArgument(
        fmt::format("{}: set at most one of strength_values and strength_range", p));
  for (int i = 0; i < env.strength_values_size(); ++i)
    LOCUS_RETURN_IF_ERROR(
        CheckPositive(p, fmt::format("strength_values[{}]", i), env.strength_values(i)));
  if (env.has_strength_range()) {
    LOCUS_RETURN_IF_ERROR(CheckPositive(p, "strength_range.min", env.strength_range().min()));
    LOCUS_RETURN_IF_ERROR(CheckPositive(p, "strength_range.max", env.strength_range().max()));
    if (env.strength_range().min() > env.strength_range().max())
      return InvalidArgument(fmt::format("{}.strength_range: min = {} > max = {}", p,
                                         env.strength_range().min(), env.strength_range().max()));
  }
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "attenuation_mu", env.attenuation_mu()));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "detector_k", env.detector_k()));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "background_cpm", env.background_cpm()));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "min_distance_m", env.min_distance_m()));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "wrong_flag_penalty", env.wrong_flag_penalty()));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "reading_ref_cpm", env.reading_ref_cpm()));
  LOCUS_RETURN_IF_ERROR(
      CheckRange(p, "max_enclosure_interior", env.max_enclosure_interior(), 1, 8));
  if (w.unreachable() > 0 && env.max_enclosure_interior() + 2 > std::min(env.height(), env.width()))
    return InvalidArgument(
        fmt::format("{}.max_enclosure_interior = {} does not fit a closed ring in a {} x {} grid",
                    p, env.max_enclosure_interior(), env.height(), env.width()));
  if (env.has_assumed()) {
    const config::AssumedPhysics& a = env.assumed();
    if (a.has_attenuation_mu())
      LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "assumed.attenuation_mu", a.attenuation_mu()));
    if (a.has_detector_k())
      LOCUS_RETURN_IF_ERROR(CheckPositive(p, "assumed.detector_k", a.detector_k()));
    if (a.has_background_cpm())
      LOCUS_RETURN_IF_ERROR(CheckPositive(p, "assumed.background_cpm", a.background_cpm()));
    for (int i = 0; i < a.strength_values_size(); ++i)
      LOCUS_RETURN_IF_ERROR(
          CheckPositive(p, fmt::format("assumed.strength_values[{}]", i), a.strength_values(i)));
    LOCUS_RETURN_IF_ERROR(CheckRange(p, "assumed.map_missing", a.map_missing(), 0.0, 1.0));
    LOCUS_RETURN_IF_ERROR(CheckRange(p, "assumed.map_added", a.map_added(), 0.0, 1.0));
    if (a.has_scenario_weights()) {
      const auto& aw = a.scenario_weights();
      LOCUS_RETURN_IF_ERROR(
          CheckNonNegative(p, "assumed.scenario_weights.reachable", aw.reachable()));
      LOCUS_RETURN_IF_ERROR(
          CheckNonNegative(p, "assumed.scenario_weights.unreachable", aw.unreachable()));
      LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "assumed.scenario_weights.absent", aw.absent()));
      if (aw.reachable() + aw.unreachable() + aw.absent() <= 0)
        return InvalidArgument(
            fmt::format("{}.assumed.scenario_weights: at least one weight must be > 0", p));
    }
  }
  if (env.has_decoy_enclosures()) {
    const config::CountRange& d = env.decoy_enclosures();
    LOCUS_RETURN_IF_ERROR(CheckRange(p, "decoy_enclosures.min", d.min(), 1, 8));
    LOCUS_RETURN_IF_ERROR(CheckRange(p, "decoy_enclosures.max", d.max(), 1, 8));
    if (d.min() > d.max())
      return InvalidArgument(
          fmt::format("{}.decoy_enclosures: min = {} > max = {}", p, d.min(), d.max()));
    if (env.max_enclosure_interior() + 2 > std::min(env.height(), env.width()))
      return InvalidArgument(fmt::format(
          "{}.decoy_enclosures: max_enclosure_interior = {} does not fit a closed ring in a {} x "
          "{} grid",
          p, env.max_enclosure_interior(), env.height(), env.width()));
  }
  if (env.playable_size() != 0) {
    // Room for a closed ring and the team outside it.
    const int smallest = w.unreachable() > 0 ? std::max(5, env.max_enclosure_interior() + 4) : 5;
    if (env.playable_size() < smallest || env.playable_size() > max_window)
      return InvalidArgument(fmt::format("{}.playable_size = {} is out of range: 0 or [{}, {}]", p,
                                         env.playable_size(), smallest, max_window));
  }
  return Status::Ok();
}

int CurriculumStageAt(const config::TrainConfig& train, int64_t env_steps) {
  int stage = 0;
  while (stage < train.curriculum_size() && env_steps >= train.curriculum(stage).until_env_steps())
    ++stage;
  return stage;
}

config::EnvConfig CurriculumEnv(const config::LocusConfig& config, int stage) {
  config::EnvConfig env = config.env();
  if (stage < 0 || stage >= config.train().curriculum_size()) return env;
  const config::CurriculumStage& c = config.train().curriculum(stage);
  env.set_playable_size(c.playable_size());
  if (c.max_obstacles() >= 0) env.set_max_obstacles(c.max_obstacles());
  if (c.strength_values_size() > 0) {
    env.clear_strength_range();
    *env.mutable_strength_values() = c.strength_values();
  }
  return env;
}

double ImitationCoefAt(const config::TrainConfig& train, int64_t env_steps) {
  if (!train.has_imitation()) return 0.0;
  const config::ImitationConfig& im = train.imitation();
  if (env_steps < im.anneal_from_env_steps()) return im.coef();
  if (env_steps >= im.anneal_until_env_steps()) return im.final_coef();
  const double f = static_cast<double>(env_steps - im.anneal_from_env_steps()) /
                   static_cast<double>(im.anneal_until_env_steps() - im.anneal_from_env_steps());
  return im.coef() + f * (im.final_coef() - im.coef());
}

namespace {
Status ValidateImitationConfig(const config::TrainConfig& train) {
  if (!train.has_imitation()) return Status::Ok();
  const config::ImitationConfig& im = train.imitation();
  const std::string_view p = "train.imitation";
  if (im.expert() != "bayes")
    return InvalidArgument(
        fmt::format("train.imitation.expert = \"{}\" is not an expert: \"bayes\"", im.expert()));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "coef", im.coef(), 0.0, 1000.0));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "final_coef", im.final_coef(), 0.0, 1000.0));
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>(p, "anneal_from_env_steps", im.anneal_from_env_steps(),
                                            0, 1'000'000'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>(p, "anneal_until_env_steps",
                                            im.anneal_until_env_steps(), im.anneal_from_env_steps(),
                                            1'000'000'000'000));
  if (!(im.flag_threshold() > 0.5 && im.flag_threshold() < 1.0))
    return InvalidArgument(fmt::format(
        "train.imitation.flag_threshold = {} is out of range (0.5, 1)", im.flag_threshold()));
  return Status::Ok();
}
}  // namespace

Status ValidateConfig(const config::LocusConfig& config) {
  LOCUS_RETURN_IF_ERROR(ValidateEnvConfig(config.env()));
  const auto& eval = config.eval();
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>("eval", "interval_env_steps", eval.interval_env_steps(),
                                            1, 1'000'000'000'000));
  LOCUS_RETURN_IF_ERROR(
      CheckRange<int64_t>("eval", "test_env_steps", eval.test_env_steps(), 1, 1'000'000'000));
  // Architecture sizes are checked against the env by actor::ValidateModelConfig; the plain
  // ranges are checked here, once, with everything else.
  const auto& model = config.model();
  LOCUS_RETURN_IF_ERROR(CheckRange("model", "threads", model.threads(), 1, 64));
  LOCUS_RETURN_IF_ERROR(
      CheckRange("model", "flag_logit_bias", model.flag_logit_bias(), -20.0, 0.0));
  LOCUS_RETURN_IF_ERROR(
      CheckRange("model", "flag_belief_threshold", model.flag_belief_threshold(), 0.0, 0.5));
  if (model.flag_belief_threshold() > 0.0 && !config.env().observe_source_belief())
    return InvalidArgument(
        "model.flag_belief_threshold needs env.observe_source_belief: the flags are masked by "
        "the observation's belief channels");
  const auto& ae = model.autoencoder();
  LOCUS_RETURN_IF_ERROR(
      CheckRange("model.autoencoder", "embedding_dim", ae.embedding_dim(), 1, 4096));
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>("model.autoencoder", "train_layouts",
                                            ae.train_layouts(), 1, 1'000'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>("model.autoencoder", "heldout_layouts",
                                            ae.heldout_layouts(), 1, 100'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange("model.autoencoder", "batch_size", ae.batch_size(), 1, 65536));
  LOCUS_RETURN_IF_ERROR(CheckPositive("model.autoencoder", "learning_rate", ae.learning_rate()));
  for (int i = 0; i < model.net().hidden_size(); ++i)
    LOCUS_RETURN_IF_ERROR(CheckRange("model.net", fmt::format("hidden[{}]", i).c_str(),
                                     model.net().hidden(i), 1, 16384));
  LOCUS_RETURN_IF_ERROR(ValidatePpoConfig(config.ppo()));
  LOCUS_RETURN_IF_ERROR(ValidateDdqnConfig(config.ddqn()));
  const auto& train = config.train();
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>("train", "total_env_steps", train.total_env_steps(), 1,
                                            1'000'000'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange("train", "checkpoint_every_updates",
                                   train.checkpoint_every_updates(), 1, 1'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange("train", "keep_checkpoints", train.keep_checkpoints(), 1, 1000));
  LOCUS_RETURN_IF_ERROR(
      CheckRange("train", "average_policy_fraction", train.average_policy_fraction(), 0.0, 1.0));
  int64_t stage_start = 0;
  for (int i = 0; i < train.curriculum_size(); ++i) {
    const auto& c = train.curriculum(i);
    const std::string p = fmt::format("train.curriculum[{}]", i);
    LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>(p, "until_env_steps", c.until_env_steps(),
                                              stage_start + 1, train.total_env_steps()));
    stage_start = c.until_env_steps();
    LOCUS_RETURN_IF_ERROR(
        CheckRange(p, "max_obstacles", c.max_obstacles(), -1, config.env().max_obstacles()));
    for (int k = 0; k < c.strength_values_size(); ++k)
      LOCUS_RETURN_IF_ERROR(
          CheckPositive(p, fmt::format("strength_values[{}]", k), c.strength_values(k)));
    // playable_size and the rest, as the stage's env.
    LOCUS_RETURN_IF_ERROR(ValidateEnvConfig(CurriculumEnv(config, i), p));
  }
  LOCUS_RETURN_IF_ERROR(ValidateImitationConfig(train));
  const auto& dist = config.dist();
  LOCUS_RETURN_IF_ERROR(CheckRange("dist", "max_policy_lag", dist.max_policy_lag(), 0, 100));
  LOCUS_RETURN_IF_ERROR(CheckRange("dist", "chunk_steps", dist.chunk_steps(), 0, 100000));
  LOCUS_RETURN_IF_ERROR(CheckRange("dist", "domain_id", dist.domain_id(), 0, 232));
  LOCUS_RETURN_IF_ERROR(CheckRange("dist", "actor_timeout_s", dist.actor_timeout_s(), 0.1, 3600.0));
  LOCUS_RETURN_IF_ERROR(CheckRange("dist", "heartbeat_period_s", dist.heartbeat_period_s(), 0.01,
                                   dist.actor_timeout_s() / 2));
  LOCUS_RETURN_IF_ERROR(
      CheckRange("dist", "sync_patience_s", dist.sync_patience_s(), 0.1, 86400.0));
  if (!(dist.sync_quorum() > 0.0 && dist.sync_quorum() <= 1.0))
    return InvalidArgument(
        fmt::format("dist.sync_quorum = {} is out of range (0, 1]", dist.sync_quorum()));
  LOCUS_RETURN_IF_ERROR(CheckRange("dist", "straggler_grace", dist.straggler_grace(), 0.0, 100.0));
  if (dist.hung_actor_s() != 0.0)
    LOCUS_RETURN_IF_ERROR(
        CheckRange("dist", "hung_actor_s", dist.hung_actor_s(), dist.actor_timeout_s(), 86400.0));
  return Status::Ok();
}

Status ValidatePpoConfig(const config::PpoConfig& ppo) {
  const std::string_view p = "ppo";
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "num_envs", ppo.num_envs(), 1, 4096));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "horizon_env_steps", ppo.horizon_env_steps(), 1, 10'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "epochs", ppo.epochs(), 1, 1000));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "advantage_clip", ppo.advantage_clip(), 0.0, 1000.0));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "minibatch_size", ppo.minibatch_size(), 1, 1'000'000));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "learning_rate", ppo.learning_rate()));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "gamma", ppo.gamma(), 0.0, 1.0));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "gae_lambda", ppo.gae_lambda(), 0.0, 1.0));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "clip", ppo.clip(), 1e-6, 10.0));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "value_coef", ppo.value_coef()));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "entropy_coef", ppo.entropy_coef()));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "max_grad_norm", ppo.max_grad_norm()));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "value_clip", ppo.value_clip()));
  LOCUS_RETURN_IF_ERROR(CheckNonNegative(p, "target_kl", ppo.target_kl()));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "adam_epsilon", ppo.adam_epsilon()));
  return Status::Ok();
}

Status ValidateDdqnConfig(const config::DdqnConfig& d) {
  const std::string_view p = "ddqn";
  for (int i = 0; i < d.net().hidden_size(); ++i)
    LOCUS_RETURN_IF_ERROR(
        CheckRange("ddqn.net", fmt::format("hidden[{}]", i).c_str(), d.net().hidden(i), 1, 16384));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "num_envs", d.num_envs(), 1, 4096));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "replay_capacity", d.replay_capacity(), 1, 10'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "batch_size", d.batch_size(), 1, 65536));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "learning_rate", d.learning_rate()));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "gamma", d.gamma(), 0.0, 1.0));
  LOCUS_RETURN_IF_ERROR(
      CheckRange(p, "train_every_env_steps", d.train_every_env_steps(), 1, 1'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>(p, "learning_starts_env_steps",
                                            d.learning_starts_env_steps(), 0, 1'000'000'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange<int64_t>(p, "target_update_env_steps",
                                            d.target_update_env_steps(), 1, 1'000'000'000'000));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "epsilon_start", d.epsilon_start(), 0.0, 1.0));
  LOCUS_RETURN_IF_ERROR(CheckRange(p, "epsilon_end", d.epsilon_end(), 0.0, 1.0));
  LOCUS_RETURN_IF_ERROR(
      CheckRange(p, "epsilon_decay_fraction", d.epsilon_decay_fraction(), 0.0, 1.0));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "reward_scale", d.reward_scale()));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "huber_delta", d.huber_delta()));
  LOCUS_RETURN_IF_ERROR(CheckPositive(p, "max_grad_norm", d.max_grad_norm()));
  if (d.has_q_init()) LOCUS_RETURN_IF_ERROR(CheckRange(p, "q_init", d.q_init(), -1e6, 1e6));
  return Status::Ok();
}

std::string ConfigToText(const config::LocusConfig& config) {
  std::string out;
  google::protobuf::TextFormat::Printer printer;
  printer.PrintToString(config, &out);
  return out;
}

int ChunkSteps(const config::LocusConfig& config) {
  if (config.dist().chunk_steps() > 0) return config.dist().chunk_steps();
  const int envs = config.ppo().num_envs();
  return (config.ppo().horizon_env_steps() + envs - 1) / envs;
}

}  // namespace locus
