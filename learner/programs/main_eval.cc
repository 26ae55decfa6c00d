// locus-eval: evaluates a policy (the `uniform` baseline, or a trained model file with --model)
// and prints a summary; `model-forward` runs a model on observations given as JSON.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <system_error>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_bundle.h"
#include "common/nn/threads.h"
#include "env/game.h"
#include "learner/eval/ddqn_policy.h"
#include "learner/eval/evaluate.h"
#include "learner/eval/model_forward.h"
#include "learner/eval/model_policy.h"
#include "learner/replay/replay.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "locus-eval: error: %s\n", message.c_str());
  return 2;
}

locus::learner::ReplaySelection Selection(const std::vector<int64_t>& episodes) {
  if (episodes.empty()) return {};
  return locus::learner::ReplaySelection(std::set<int64_t>(episodes.begin(), episodes.end()));
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locus-eval: evaluate a team policy on the radiation localization environment"};
  std::string policy_name = "uniform";
  std::string config_path;
  int64_t episodes = 100;
  std::optional<uint64_t> seed;
  std::string scenario_name;
  std::optional<double> strength;
  bool sample = false;
  std::string episode_log_path;
  bool json_output = false;
  app.add_option("--policy", policy_name,
                 "Policy to evaluate: uniform (the lawnmower sweep), bayes (the Bayesian searcher: "
                 "env/bayes_search.h) or oracle (knows the board: the lowest length and cost)")
      ->check(CLI::IsMember({"uniform", "bayes", "oracle"}));
  locus::env::BayesSearch::Options bayes;
  app.add_option("--bayes-threshold", bayes.flag_threshold,
                 "With --policy bayes: the posterior P(no source) or P(in a pocket) at which the "
                 "team flags")
      ->check(CLI::Range(0.5, 1.0));
  app.add_option("--bayes-walkers", bayes.walkers,
                 "With --policy bayes: agents that walk toward the most likely cell (the others "
                 "stay idle)")
      ->check(CLI::Range(1, 64));
  std::string eval_model_path;
  app.add_option("--model", eval_model_path,
                 "Evaluate this model file's actor, greedy (masked argmax); the config defaults to "
                 "the one saved in the model")
      ->check(CLI::ExistingFile);
  app.add_option("--config", config_path, "Run config (text-format LocusConfig)")
      ->check(CLI::ExistingFile);
  app.add_option("--episodes", episodes, "Number of episodes")->check(CLI::Range(1, 100000000));
  app.add_option("--seed", seed, "Evaluation seed (default: the config's seed)");
  app.add_option("--scenario", scenario_name, "Evaluate only this scenario")
      ->check(CLI::IsMember({"reachable", "unreachable", "absent"}));
  app.add_option("--strength", strength,
                 "Every source this strength S (the readings keep the config's normalisation)")
      ->check(CLI::PositiveNumber);
  app.add_flag("--sample", sample,
               "With --model: sample each action from the masked softmax (the stochastic policy "
               "training plays) instead of the greedy argmax; seeded by --seed");
  app.add_option("--episode-log", episode_log_path, "Write one JSON object per step (JSON Lines)");
  app.add_flag("--json", json_output, "Print the summary as JSON");
  std::string render_dir;
  std::vector<int64_t> render_episodes;
  app.add_option("--render", render_dir,
                 "Draw chosen episodes into this directory, each as a PNG of the whole episode and "
                 "an animated GIF of its steps (default: each scenario's first episode and first "
                 "failure); the episode log they are drawn from is DIR/episodes.jsonl unless "
                 "--episode-log names it");
  app.add_option("--render-episodes", render_episodes,
                 "With --render: the episodes to draw, as indices from 0 (comma-separated)")
      ->delimiter(',')
      ->check(CLI::NonNegativeNumber);
  auto* render = app.add_subcommand(
      "render", "draw episodes of an episode log (locus-eval --episode-log) as PNG and GIF");
  std::string render_log;
  std::vector<int64_t> render_list;
  render->add_option("--episode-log", render_log, "The episode log (JSON Lines)")
      ->required()
      ->check(CLI::ExistingFile);
  render->add_option("--out", render_dir, "Directory to write the pictures into")->required();
  render
      ->add_option("--episodes", render_list,
                   "The episodes to draw, as indices from 0 (comma-separated; default: each "
                   "scenario's first episode and first failure)")
      ->delimiter(',')
      ->check(CLI::NonNegativeNumber);
  render->add_flag("--json", json_output, "Print the files written as JSON");
  auto* forward =
      app.add_subcommand("model-forward", "run a model on observations from a JSON file");
  std::string model_path, input_path;
  forward->add_option("--model", model_path, "Model file")->required()->check(CLI::ExistingFile);
  forward->add_option("--input", input_path, "Observations (JSON, docs/MODEL_FORMAT.md)")
      ->required()
      ->check(CLI::ExistingFile);
  forward->add_flag("--json", json_output, "Print JSON (the only output format)");
  // The evaluation options are required only without a subcommand.
  app.require_subcommand(0, 1);
  CLI11_PARSE(app, argc, argv);
  if (render->parsed()) {
    auto written =
        locus::learner::RenderLoggedEpisodes(render_log, render_dir, Selection(render_list), {});
    if (!written.ok()) return Fail(written.status().message());
    nlohmann::json files = nlohmann::json::array();
    for (const auto& path : *written) files.push_back(path.string());
    if (json_output)
      std::cout << nlohmann::json{{"episode_log", render_log}, {"written", files}}.dump(2)
                << std::endl;
    else
      for (const auto& path : *written) std::cout << "wrote " << path.string() << "\n";
    return 0;
  }
  if (!render_episodes.empty() && render_dir.empty())
    return Fail("--render-episodes needs --render DIR");
  for (int64_t e : render_episodes)
    if (e >= episodes)
      return Fail(fmt::format("--render-episodes {}: only {} episodes are evaluated (0 to {})", e,
                              episodes, episodes - 1));
  if (!render_dir.empty() && episode_log_path.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(render_dir, ec);
    if (ec) return Fail(fmt::format("--render: cannot create {}: {}", render_dir, ec.message()));
    episode_log_path = (std::filesystem::path(render_dir) / "episodes.jsonl").string();
  }
  if (forward->parsed()) {
    auto model = locus::nn::ModelBundle::Load(model_path);
    if (!model.ok()) return Fail(model.status().message());
    auto text = locus::ReadFile(input_path);
    if (!text.ok()) return Fail(text.status().message());
    nlohmann::json input = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
    if (input.is_discarded()) return Fail(input_path + ": not valid JSON");
    auto out = locus::learner::ModelForward(*model, input);
    if (!out.ok()) return Fail(input_path + ": " + out.status().message());
    std::cout << out->dump(2) << std::endl;
    return 0;
  }
  std::optional<locus::nn::ModelBundle> model;
  std::optional<locus::learner::DdqnModel> ddqn;  // a DDQN baseline's model file
  locus::config::LocusConfig model_config;
  if (!eval_model_path.empty()) {
    if (app.count("--policy") > 0 && policy_name != "model")
      return Fail("give either --policy or --model, not both");
    auto file = locus::nn::ReadModelFile(eval_model_path);
    if (!file.ok()) return Fail(file.status().message());
    if (config_path.empty() && !file->has_config())
      return Fail(eval_model_path + " carries no config: give --config");
    model_config = file->config();
    if (locus::learner::IsDdqnModelFile(*file)) {
      if (sample) return Fail("--sample: a DDQN model has no stochastic policy (it is greedy)");
      auto loaded = locus::learner::LoadDdqnModel(*file, eval_model_path);
      if (!loaded.ok()) return Fail(loaded.status().message());
      ddqn = std::move(loaded).value();
    } else {
      auto bundle = locus::nn::ModelBundle::FromFile(*file, eval_model_path);
      if (!bundle.ok()) return Fail(bundle.status().message());
      model = std::move(bundle).value();
    }
  } else if (config_path.empty()) {
    return Fail("--config is required");
  }
  locus::StatusOr<locus::config::LocusConfig> config = model_config;
  if (!config_path.empty()) config = locus::LoadConfigFile(config_path);
  if (!config.ok()) return Fail(config.status().message());
  if (config_path.empty()) config_path = eval_model_path + " (saved config)";
  std::optional<locus::env::Scenario> scenario;
  if (!scenario_name.empty()) {
    scenario.emplace();
    if (!locus::env::ParseScenario(scenario_name, &*scenario))
      return Fail("unknown scenario " + scenario_name);
  }
  // A model plays --config's boards as it was trained to observe them (env::ObservedAs).
  locus::config::EnvConfig problem = config->env();
  if (!eval_model_path.empty() && model_config.has_env()) {
    auto observed = locus::env::ObservedAs(problem, model_config.env());
    if (!observed.ok())
      return Fail(eval_model_path + "'s saved config: " + observed.status().message());
    problem = *observed;
  }
  auto restricted = locus::learner::RestrictEnv(problem, scenario, strength);
  if (!restricted.ok()) return Fail(restricted.status().message());
  const locus::config::EnvConfig& env_config = *restricted;
  auto game = locus::env::Game::Create(env_config);
  if (!game.ok()) return Fail(game.status().message());

  std::ofstream episode_log;
  locus::learner::EvalOptions options;
  options.episodes = episodes;
  options.seed = seed.value_or(config->seed());
  if (!episode_log_path.empty()) {
    episode_log.open(episode_log_path);
    if (!episode_log) return Fail(fmt::format("cannot write episode log '{}'", episode_log_path));
    options.episode_log = &episode_log;
  }

  std::unique_ptr<locus::learner::TeamPolicy> policy;
  if (ddqn) {
    locus::Status fits = locus::learner::CheckDdqnFitsEnv(*ddqn->net, env_config, eval_model_path);
    if (!fits.ok()) return Fail(fits.message());
    locus::nn::SetNumThreads(1);
    policy = std::make_unique<locus::learner::DdqnPolicy>(
        ddqn->net.get(), fmt::format("ddqn ({} env steps)", ddqn->env_steps));
  } else if (model) {
    locus::Status fits =
        locus::learner::CheckModelFitsGame(*model, **game, env_config, eval_model_path);
    if (!fits.ok()) return Fail(fits.message());
    locus::nn::SetNumThreads(1);  // batch-N decisions: one thread is fastest
    // --sample: the stochastic policy, from its own stream of the evaluation seed.
    policy = std::make_unique<locus::learner::GreedyModelPolicy>(
        &*model, fmt::format("model v{}{}", model->policy_version, sample ? " (sampled)" : ""),
        sample ? std::optional<uint64_t>(locus::DeriveSeed(options.seed, {0x5A3B1E}))
               : std::nullopt);
    static_cast<locus::learner::GreedyModelPolicy&>(*policy).set_flag_belief_threshold(
        config->model().flag_belief_threshold());
  } else if (policy_name == "bayes") {
    policy = std::make_unique<locus::learner::BayesPolicy>(bayes);
  } else if (policy_name == "oracle") {
    policy = std::make_unique<locus::learner::OraclePolicy>();
  } else {
    policy = std::make_unique<locus::learner::UniformPolicy>();
  }
  const locus::learner::EvalSummary summary = locus::learner::Evaluate(*game, *policy, options);
  if (episode_log.is_open()) {
    episode_log.close();
    if (!episode_log) return Fail(fmt::format("writing episode log '{}' failed", episode_log_path));
  }

  std::vector<std::filesystem::path> rendered;
  if (!render_dir.empty()) {
    auto written = locus::learner::RenderLoggedEpisodes(episode_log_path, render_dir,
                                                        Selection(render_episodes), {});
    if (!written.ok()) return Fail(written.status().message());
    rendered = std::move(written).value();
  }

  nlohmann::json out = summary.ToJson();
  if (!render_dir.empty()) {
    out["rendered"] = nlohmann::json::array();
    for (const auto& path : rendered) out["rendered"].push_back(path.string());
  }
  // The localization error at the right "unreachable" flags (models that estimate, and the
  // Bayesian searcher's posterior mean), or empty.
  nlohmann::json where = nlohmann::json::object();
  if (model)
    where = static_cast<const locus::learner::GreedyModelPolicy&>(*policy).localization().ToJson(
        env_config.cell_size_m());
  else if (policy_name == "bayes")
    where = static_cast<const locus::learner::BayesPolicy&>(*policy).localization().ToJson(
        env_config.cell_size_m());
  if (model)
    out["decisions"] =
        static_cast<const locus::learner::GreedyModelPolicy&>(*policy).decisions().ToJson();
  if (!where.empty()) out["localization"] = where;
  out["policy"] = policy->name();
  if (model) out["model"] = eval_model_path;
  out["seed"] = options.seed;
  out["config"] = config_path;
  if (strength) out["strength"] = *strength;
  if (json_output) {
    std::cout << out.dump(2) << std::endl;
    return 0;
  }
  std::cout << fmt::format("policy {} | {} episodes | seed {}\n", policy->name(), episodes,
                           options.seed);
  // The last three columns: the episodes a wrong "no target" or "target unreachable" majority
  // flag ended, and the time-outs.
  std::cout << fmt::format("{:<12} {:>8} {:>9} {:>9} {:>9} {:>10} {:>9} {:>9} {:>9}\n", "scenario",
                           "episodes", "success", "length", "cost", "return", "wrong:abs",
                           "wrong:unr", "timeouts");
  auto row = [](const std::string& name, const locus::learner::ScenarioSummary& s) {
    std::cout << fmt::format(
        "{:<12} {:>8} {:>8.1f}% {:>9.2f} {:>9.2f} {:>10.2f} {:>9} {:>9} {:>9}\n", name, s.episodes,
        100.0 * s.success_rate(), s.mean_length(), s.mean_cost(), s.mean_return(),
        s.wrong_absent_flags, s.wrong_unreachable_flags, s.timeouts);
  };
  for (int s = 0; s < locus::env::kNumScenarios; ++s) {
    if (summary.per_scenario[s].episodes == 0) continue;
    row(std::string(locus::env::ScenarioName(static_cast<locus::env::Scenario>(s))),
        summary.per_scenario[s]);
  }
  row("overall", summary.overall);
  if (model) {
    const auto& d = static_cast<const locus::learner::GreedyModelPolicy&>(*policy).decisions();
    int64_t total = 0;
    for (int64_t c : d.chosen) total += c;
    const auto share = [&](int64_t c) { return total > 0 ? 100.0 * c / total : 0.0; };
    std::cout << fmt::format(
        "decisions: {} | move {:.1f}% idle {:.1f}% no-target {:.1f}% unreachable {:.1f}% | "
        "idle with more mass on the moves: {} ({:.1f}% of idles)\n",
        total, share(d.chosen[0]), share(d.chosen[1]), share(d.chosen[2]), share(d.chosen[3]),
        d.idle_outweighed, d.chosen[1] > 0 ? 100.0 * d.idle_outweighed / d.chosen[1] : 0.0);
  }
  if (!where.empty())
    std::cout << fmt::format(
        "source estimate at {} right 'unreachable' flags: mean error {:.1f} m, median {:.1f} "
        "m, 90% within {:.1f} m, {:.1f}% within one cell\n",
        where["flags"].get<int64_t>(), where["mean_error_m"].get<double>(),
        where["median_error_m"].get<double>(), where["p90_error_m"].get<double>(),
        100.0 * where["within_one_cell"].get<double>());
  if (!rendered.empty()) {
    std::cout << fmt::format("rendered {} files into {}:\n", rendered.size(), render_dir);
    for (const auto& path : rendered) std::cout << "  " << path.filename().string() << "\n";
  }
  return 0;
}
