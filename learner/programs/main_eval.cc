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

// The command line: the evaluation's options, then those of the subcommands `render` and
// `model-forward`.
struct EvalArgs {
  std::string policy_name = "uniform";
  bool policy_given = false;  // --policy was on the command line
  std::string config_path;
  int64_t episodes = 100;
  std::optional<uint64_t> seed;
  std::string scenario_name;
  std::optional<double> strength;
  bool sample = false;
  std::string episode_log_path;
  bool json_output = false;
  locus::env::BayesSearch::Options bayes;
  std::optional<double> flag_belief_threshold;  // overrides the model's model.flag_belief_threshold
  std::string eval_model_path;
  std::string render_dir;  // --render, or render's --out
  std::vector<int64_t> render_episodes;
  // render
  std::string render_log;
  std::vector<int64_t> render_list;
  // model-forward
  std::string model_path, input_path;
};

void AddEvalOptions(CLI::App& app, EvalArgs& a) {
  app.add_option("--policy", a.policy_name,
                 "Policy to evaluate: uniform (the lawnmower sweep), bayes (the Bayesian searcher: "
                 "env/bayes_search.h) or oracle (knows the board: the lowest length and cost)")
      ->check(CLI::IsMember({"uniform", "bayes", "oracle"}));
  app.add_option("--flag-belief-threshold", a.flag_belief_threshold,
                 "With --model: the flag rule's threshold in place of the model's "
                 "model.flag_belief_threshold (a flag is masked while the belief gives its "
                 "scenario less; 0: off)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--bayes-threshold", a.bayes.flag_threshold,
                 "With --policy bayes: the posterior P(no source) or P(in a pocket) at which the "
                 "team flags")
      ->check(CLI::Range(0.5, 1.0));
  app.add_option("--bayes-walkers", a.bayes.walkers,
                 "With --policy bayes: agents that walk toward the most likely cell (the others "
                 "stay idle)")
      ->check(CLI::Range(1, 64));
  app.add_option("--model", a.eval_model_path,
                 "Evaluate this model file's actor, greedy (masked argmax); the config defaults to "
                 "the one saved in the model")
      ->check(CLI::ExistingFile);
  app.add_option("--config", a.config_path, "Run config (text-format LocusConfig)")
      ->check(CLI::ExistingFile);
  app.add_option("--episodes", a.episodes, "Number of episodes")->check(CLI::Range(1, 100000000));
  app.add_option("--seed", a.seed, "Evaluation seed (default: the config's seed)");
  app.add_option("--scenario", a.scenario_name, "Evaluate only this scenario")
      ->check(CLI::IsMember({"reachable", "unreachable", "absent"}));
  app.add_option("--strength", a.strength,
                 "Every source this strength S (the readings keep the config's normalisation)")
      ->check(CLI::PositiveNumber);
  app.add_flag("--sample", a.sample,
               "With --model: sample each action from the masked softmax (the stochastic policy "
               "training plays) instead of the greedy argmax; seeded by --seed");
  app.add_option("--episode-log", a.episode_log_path,
                 "Write one JSON object per step (JSON Lines)");
  app.add_flag("--json", a.json_output, "Print the summary as JSON");
  app.add_option("--render", a.render_dir,
                 "Draw chosen episodes into this directory, each as a PNG of the whole episode and "
                 "an animated GIF of its steps (default: each scenario's first episode and first "
                 "failure); the episode log they are drawn from is DIR/episodes.jsonl unless "
                 "--episode-log names it");
  app.add_option("--render-episodes", a.render_episodes,
                 "With --render: the episodes to draw, as indices from 0 (comma-separated)")
      ->delimiter(',')
      ->check(CLI::NonNegativeNumber);
}

CLI::App* AddRenderCommand(CLI::App& app, EvalArgs& a) {
  auto* render = app.add_subcommand(
      "render", "draw episodes of an episode log (locus-eval --episode-log) as PNG and GIF");
  render->add_option("--episode-log", a.render_log, "The episode log (JSON Lines)")
      ->required()
      ->check(CLI::ExistingFile);
  render->add_option("--out", a.render_dir, "Directory to write the pictures into")->required();
  render
      ->add_option("--episodes", a.render_list,
                   "The episodes to draw, as indices from 0 (comma-separated; default: each "
                   "scenario's first episode and first failure)")
      ->delimiter(',')
      ->check(CLI::NonNegativeNumber);
  render->add_flag("--json", a.json_output, "Print the files written as JSON");
  return render;
}

CLI::App* AddForwardCommand(CLI::App& app, EvalArgs& a) {
  auto* forward =
      app.add_subcommand("model-forward", "run a model on observations from a JSON file");
  forward->add_option("--model", a.model_path, "Model file")->required()->check(CLI::ExistingFile);
  forward->add_option("--input", a.input_path, "Observations (JSON, docs/MODEL_FORMAT.md)")
      ->required()
      ->check(CLI::ExistingFile);
  forward->add_flag("--json", a.json_output, "Print JSON (the only output format)");
  return forward;
}

// `locus-eval render`: draws episodes of an episode log.
int RunRender(const EvalArgs& a) {
  auto written = locus::learner::RenderLoggedEpisodes(a.render_log, a.render_dir,
                                                      Selection(a.render_list), {});
  if (!written.ok()) return Fail(written.status().message());
  nlohmann::json files = nlohmann::json::array();
  for (const auto& path : *written) files.push_back(path.string());
  if (a.json_output)
    std::cout << nlohmann::json{{"episode_log", a.render_log}, {"written", files}}.dump(2)
              << std::endl;
  else
    for (const auto& path : *written) std::cout << "wrote " << path.string() << "\n";
  return 0;
}

// `locus-eval model-forward`: runs a model on observations from a JSON file.
int RunModelForward(const EvalArgs& a) {
  auto model = locus::nn::ModelBundle::Load(a.model_path);
  if (!model.ok()) return Fail(model.status().message());
  auto text = locus::ReadFile(a.input_path);
  if (!text.ok()) return Fail(text.status().message());
  nlohmann::json input = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (input.is_discarded()) return Fail(a.input_path + ": not valid JSON");
  auto out = locus::learner::ModelForward(*model, input);
  if (!out.ok()) return Fail(a.input_path + ": " + out.status().message());
  std::cout << out->dump(2) << std::endl;
  return 0;
}

// Checks --render-episodes, and with --render and no --episode-log creates the directory and
// logs the episodes into DIR/episodes.jsonl.
locus::Status PrepareRender(EvalArgs& a) {
  if (!a.render_episodes.empty() && a.render_dir.empty())
    return locus::InvalidArgument("--render-episodes needs --render DIR");
  for (int64_t e : a.render_episodes)
    if (e >= a.episodes)
      return locus::InvalidArgument(
          fmt::format("--render-episodes {}: only {} episodes are evaluated (0 to {})", e,
                      a.episodes, a.episodes - 1));
  if (!a.render_dir.empty() && a.episode_log_path.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(a.render_dir, ec);
    if (ec)
      return locus::InvalidArgument(
          fmt::format("--render: cannot create {}: {}", a.render_dir, ec.message()));
    a.episode_log_path = (std::filesystem::path(a.render_dir) / "episodes.jsonl").string();
  }
  return locus::Status::Ok();
}

// --model's file: a model's networks or a DDQN baseline's, and the config saved with it.
struct EvalModel {
  std::optional<locus::nn::ModelBundle> model;
  std::optional<locus::learner::DdqnModel> ddqn;  // a DDQN baseline's model file
  locus::config::LocusConfig config;
};

// Reads --model (when given) and the run config: --config, else the model's saved one. Without
// --config, a.config_path becomes the config's description for the summary.
locus::StatusOr<locus::config::LocusConfig> LoadModelAndConfig(EvalArgs& a, EvalModel* m) {
  if (!a.eval_model_path.empty()) {
    if (a.policy_given && a.policy_name != "model")
      return locus::InvalidArgument("give either --policy or --model, not both");
    auto file = locus::nn::ReadModelFile(a.eval_model_path);
    if (!file.ok()) return file.status();
    if (a.config_path.empty() && !file->has_config())
      return locus::InvalidArgument(a.eval_model_path + " carries no config: give --config");
    m->config = file->config();
    if (locus::learner::IsDdqnModelFile(*file)) {
      if (a.sample)
        return locus::InvalidArgument(
            "--sample: a DDQN model has no stochastic policy (it is greedy)");
      auto loaded = locus::learner::LoadDdqnModel(*file, a.eval_model_path);
      if (!loaded.ok()) return loaded.status();
      m->ddqn = std::move(loaded).value();
    } else {
      auto bundle = locus::nn::ModelBundle::FromFile(*file, a.eval_model_path);
      if (!bundle.ok()) return bundle.status();
      m->model = std::move(bundle).value();
    }
  } else if (a.config_path.empty()) {
    return locus::InvalidArgument("--config is required");
  }
  locus::StatusOr<locus::config::LocusConfig> config = m->config;
  if (!a.config_path.empty()) config = locus::LoadConfigFile(a.config_path);
  if (!config.ok()) return config.status();
  if (a.config_path.empty()) a.config_path = a.eval_model_path + " (saved config)";
  return config;
}

// The environment evaluated: the config's, as --model observes it, restricted to --scenario and
// --strength.
locus::StatusOr<locus::config::EnvConfig> EvalEnv(const EvalArgs& a,
                                                  const locus::config::LocusConfig& config,
                                                  const EvalModel& m) {
  std::optional<locus::env::Scenario> scenario;
  if (!a.scenario_name.empty()) {
    scenario.emplace();
    if (!locus::env::ParseScenario(a.scenario_name, &*scenario))
      return locus::InvalidArgument("unknown scenario " + a.scenario_name);
  }
  // A model plays --config's boards as it was trained to observe them (env::ObservedAs).
  locus::config::EnvConfig problem = config.env();
  if (!a.eval_model_path.empty() && m.config.has_env()) {
    auto observed = locus::env::ObservedAs(problem, m.config.env());
    if (!observed.ok())
      return locus::InvalidArgument(a.eval_model_path +
                                    "'s saved config: " + observed.status().message());
    problem = *observed;
  }
  return locus::learner::RestrictEnv(problem, scenario, a.strength);
}

// The team policy evaluated: the model's, the DDQN's or the scripted --policy. `seed` is the
// evaluation's, from which --sample's stream derives.
locus::StatusOr<std::unique_ptr<locus::learner::TeamPolicy>> MakePolicy(
    const EvalArgs& a, const locus::config::LocusConfig& config, EvalModel& m,
    const locus::env::Game& game, const locus::config::EnvConfig& env_config, uint64_t seed) {
  std::unique_ptr<locus::learner::TeamPolicy> policy;
  if (m.ddqn) {
    locus::Status fits =
        locus::learner::CheckDdqnFitsEnv(*m.ddqn->net, env_config, a.eval_model_path);
    if (!fits.ok()) return fits;
    locus::nn::SetNumThreads(1);
    policy = std::make_unique<locus::learner::DdqnPolicy>(
        m.ddqn->net.get(), fmt::format("ddqn ({} env steps)", m.ddqn->env_steps));
  } else if (m.model) {
    locus::Status fits =
        locus::learner::CheckModelFitsGame(*m.model, game, env_config, a.eval_model_path);
    if (!fits.ok()) return fits;
    locus::nn::SetNumThreads(1);  // batch-N decisions: one thread is fastest
    // --sample: the stochastic policy, from its own stream of the evaluation seed.
    policy = std::make_unique<locus::learner::GreedyModelPolicy>(
        &*m.model,
        fmt::format("model v{}{}", m.model->policy_version, a.sample ? " (sampled)" : ""),
        a.sample ? std::optional<uint64_t>(locus::DeriveSeed(seed, {0x5A3B1E})) : std::nullopt);
    static_cast<locus::learner::GreedyModelPolicy&>(*policy).set_flag_belief_threshold(
        a.flag_belief_threshold.value_or(config.model().flag_belief_threshold()));
  } else if (a.policy_name == "bayes") {
    policy = std::make_unique<locus::learner::BayesPolicy>(a.bayes);
  } else if (a.policy_name == "oracle") {
    policy = std::make_unique<locus::learner::OraclePolicy>();
  } else {
    policy = std::make_unique<locus::learner::UniformPolicy>();
  }
  return policy;
}

// The localization error at the right "unreachable" flags (models that estimate, and the
// Bayesian searcher's posterior mean), or empty.
nlohmann::json Localization(const EvalArgs& a, const EvalModel& m,
                            const locus::learner::TeamPolicy& policy, double cell_size_m) {
  if (m.model)
    return static_cast<const locus::learner::GreedyModelPolicy&>(policy).localization().ToJson(
        cell_size_m);
  if (a.policy_name == "bayes")
    return static_cast<const locus::learner::BayesPolicy&>(policy).localization().ToJson(
        cell_size_m);
  return nlohmann::json::object();
}

// What was evaluated and how it did, for the summary.
struct EvalOutcome {
  locus::learner::EvalSummary summary;
  uint64_t seed = 0;
  nlohmann::json where;  // Localization()
  std::vector<std::filesystem::path> rendered;
};

nlohmann::json SummaryJson(const EvalArgs& a, const EvalModel& m,
                           const locus::learner::TeamPolicy& policy, const EvalOutcome& r) {
  nlohmann::json out = r.summary.ToJson();
  if (!a.render_dir.empty()) {
    out["rendered"] = nlohmann::json::array();
    for (const auto& path : r.rendered) out["rendered"].push_back(path.string());
  }
  if (m.model)
    out["decisions"] =
        static_cast<const locus::learner::GreedyModelPolicy&>(policy).decisions().ToJson();
  if (!r.where.empty()) out["localization"] = r.where;
  out["policy"] = policy.name();
  if (m.model) out["model"] = a.eval_model_path;
  out["seed"] = r.seed;
  out["config"] = a.config_path;
  if (a.strength) out["strength"] = *a.strength;
  return out;
}

// The summary as a table, a row per scenario evaluated and overall, then the model's decisions,
// the localization error and the files rendered.
void PrintSummary(const EvalArgs& a, const EvalModel& m, const locus::learner::TeamPolicy& policy,
                  const EvalOutcome& r) {
  std::cout << fmt::format("policy {} | {} episodes | seed {}\n", policy.name(), a.episodes,
                           r.seed);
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
    if (r.summary.per_scenario[s].episodes == 0) continue;
    row(std::string(locus::env::ScenarioName(static_cast<locus::env::Scenario>(s))),
        r.summary.per_scenario[s]);
  }
  row("overall", r.summary.overall);
  if (m.model) {
    const auto& d = static_cast<const locus::learner::GreedyModelPolicy&>(policy).decisions();
    int64_t total = 0;
    for (int64_t c : d.chosen) total += c;
    const auto share = [&](int64_t c) { return total > 0 ? 100.0 * c / total : 0.0; };
    std::cout << fmt::format(
        "decisions: {} | move {:.1f}% idle {:.1f}% no-target {:.1f}% unreachable {:.1f}% | "
        "idle with more mass on the moves: {} ({:.1f}% of idles)\n",
        total, share(d.chosen[0]), share(d.chosen[1]), share(d.chosen[2]), share(d.chosen[3]),
        d.idle_outweighed, d.chosen[1] > 0 ? 100.0 * d.idle_outweighed / d.chosen[1] : 0.0);
  }
  const nlohmann::json& where = r.where;
  if (!where.empty())
    std::cout << fmt::format(
        "source estimate at {} right 'unreachable' flags: mean error {:.1f} m, median {:.1f} "
        "m, 90% within {:.1f} m, {:.1f}% within one cell\n",
        where["flags"].get<int64_t>(), where["mean_error_m"].get<double>(),
        where["median_error_m"].get<double>(), where["p90_error_m"].get<double>(),
        100.0 * where["within_one_cell"].get<double>());
  if (!r.rendered.empty()) {
    std::cout << fmt::format("rendered {} files into {}:\n", r.rendered.size(), a.render_dir);
    for (const auto& path : r.rendered) std::cout << "  " << path.filename().string() << "\n";
  }
}

// The evaluation: the model and config, the environment, the policy, the episodes (logged with
// --episode-log or --render), the pictures drawn with --render, and the summary printed.
int RunEvaluation(EvalArgs& a) {
  EvalModel m;
  auto config = LoadModelAndConfig(a, &m);
  if (!config.ok()) return Fail(config.status().message());
  auto restricted = EvalEnv(a, *config, m);
  if (!restricted.ok()) return Fail(restricted.status().message());
  const locus::config::EnvConfig& env_config = *restricted;
  auto game = locus::env::Game::Create(env_config);
  if (!game.ok()) return Fail(game.status().message());

  std::ofstream episode_log;
  locus::learner::EvalOptions options;
  options.episodes = a.episodes;
  options.seed = a.seed.value_or(config->seed());
  if (!a.episode_log_path.empty()) {
    episode_log.open(a.episode_log_path);
    if (!episode_log) return Fail(fmt::format("cannot write episode log '{}'", a.episode_log_path));
    options.episode_log = &episode_log;
  }
  auto policy = MakePolicy(a, *config, m, **game, env_config, options.seed);
  if (!policy.ok()) return Fail(policy.status().message());
  EvalOutcome r{locus::learner::Evaluate(*game, **policy, options), options.seed, {}, {}};
  if (episode_log.is_open()) {
    episode_log.close();
    if (!episode_log)
      return Fail(fmt::format("writing episode log '{}' failed", a.episode_log_path));
  }
  if (!a.render_dir.empty()) {
    auto written = locus::learner::RenderLoggedEpisodes(a.episode_log_path, a.render_dir,
                                                        Selection(a.render_episodes), {});
    if (!written.ok()) return Fail(written.status().message());
    r.rendered = std::move(written).value();
  }
  r.where = Localization(a, m, **policy, env_config.cell_size_m());
  if (a.json_output) {
    std::cout << SummaryJson(a, m, **policy, r).dump(2) << std::endl;
    return 0;
  }
  PrintSummary(a, m, **policy, r);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locus-eval: evaluate a team policy on the radiation localization environment"};
  EvalArgs args;
  AddEvalOptions(app, args);
  CLI::App* render = AddRenderCommand(app, args);
  CLI::App* forward = AddForwardCommand(app, args);
  // The evaluation options are required only without a subcommand.
  app.require_subcommand(0, 1);
  CLI11_PARSE(app, argc, argv);
  args.policy_given = app.count("--policy") > 0;
  if (render->parsed()) return RunRender(args);
  // The top-level options parse beside model-forward too, so their checks come before it.
  if (locus::Status ready = PrepareRender(args); !ready.ok()) return Fail(ready.message());
  if (forward->parsed()) return RunModelForward(args);
  return RunEvaluation(args);
}
