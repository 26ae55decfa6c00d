// locus-report: writes DIR/REPORT.md with PNG figures, the paper's comparisons (learner/report.h):
//   locus-report --out DIR --method method=models/default/policy.pb [--method NAME=MODEL]...
//                [--run LABEL=RUN_DIR]... [--train-config FILE --train-env-steps B]
//                [--estimator FIT.json] [--episodes N] [--seed S] [--config FILE]
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "common/config.h"
#include "common/stop_signal.h"
#include "learner/report/report.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "locus-report: error: %s\n", message.c_str());
  return 2;
}

// "NAME=VALUE" into its two parts; false when there is no '=' or either side is empty.
bool SplitPair(const std::string& arg, std::string* name, std::string* value) {
  const size_t eq = arg.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == arg.size()) return false;
  *name = arg.substr(0, eq);
  *value = arg.substr(eq + 1);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "locus-report: the paper's comparisons (benchmark, training curves, complexity, "
      "estimator) as DIR/REPORT.md with PNG figures"};
  locus::learner::ReportOptions options;
  std::string out, config_path, train_config_path, estimator;
  std::vector<std::string> methods, runs;
  app.add_option("--out", out, "Directory of REPORT.md, its figures and their data")->required();
  app.add_option("--method", methods,
                 "A learned method as NAME=MODEL_FILE (repeatable), played greedy; the uniform "
                 "lawnmower is always included");
  app.add_option("--config", config_path,
                 "The benchmark's problem (default: the first method's saved config)")
      ->check(CLI::ExistingFile);
  app.add_option("--episodes", options.episodes, "Episodes per method, strength and scenario")
      ->check(CLI::Range(1, 1000000));
  app.add_option("--seed", options.seed, "Evaluation seed");
  app.add_option("--strengths", options.strengths, "Source strengths S of the benchmark")
      ->delimiter(',')
      ->check(CLI::PositiveNumber);
  app.add_option("--run", runs, "A training run for the curves as LABEL=RUN_DIR (repeatable)");
  app.add_option("--train-config", train_config_path,
                 "With --train-env-steps: the config the report trains one run per team size "
                 "from (S = 1e9, env.num_agents N)")
      ->check(CLI::ExistingFile);
  app.add_option("--train-env-steps", options.train_env_steps,
                 "Train (or resume) one serial run per team size of --train-agents to this many "
                 "env steps, into DIR/train/nN, and draw their curves")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  app.add_option("--train-agents", options.train_agents, "Team sizes to train")
      ->delimiter(',')
      ->check(CLI::Range(1, 64));
  app.add_option("--target-success", options.target_success,
                 "The success whose env steps the curves' table gives")
      ->check(CLI::Range(0.01, 1.0));
  app.add_option("--team-sizes", options.team_sizes, "Team sizes N of the complexity table")
      ->delimiter(',')
      ->check(CLI::Range(1, 64));
  app.add_option("--timed-decisions", options.timed_decisions,
                 "Team decisions timed per method and team size")
      ->check(CLI::Range(int64_t{1}, int64_t{100000000}));
  app.add_option("--estimator", estimator,
                 "`locus-learner fit-estimator`'s JSON output (its curve CSV beside it)")
      ->check(CLI::ExistingFile);
  app.add_option("--gnuplot", options.gnuplot, "The gnuplot program");
  CLI11_PARSE(app, argc, argv);

  options.out = out;
  for (int i = 0; i < argc; ++i) options.command += (i ? " " : "") + std::string(argv[i]);
  for (const std::string& m : methods) {
    locus::learner::ReportMethod method;
    if (!SplitPair(m, &method.name, &method.model_path))
      return Fail(fmt::format("--method {}: give NAME=MODEL_FILE", m));
    options.methods.push_back(method);
  }
  for (const std::string& r : runs) {
    locus::learner::ReportRun run;
    std::string dir;
    if (!SplitPair(r, &run.label, &dir))
      return Fail(fmt::format("--run {}: give LABEL=RUN_DIR", r));
    run.dir = dir;
    options.runs.push_back(run);
  }
  if (!config_path.empty()) {
    auto config = locus::LoadConfigFile(config_path);
    if (!config.ok()) return Fail(config.status().message());
    options.config = *config;
    options.config_source = config_path;
  }
  if (options.train_env_steps > 0) {
    if (train_config_path.empty()) return Fail("--train-env-steps needs --train-config FILE");
    auto config = locus::LoadConfigFile(train_config_path);
    if (!config.ok()) return Fail(config.status().message());
    options.train_config = *config;
    options.train_config_source = train_config_path;
  } else if (!train_config_path.empty()) {
    return Fail("--train-config needs --train-env-steps B");
  }
  options.estimator_json = estimator;
  // First SIGINT/SIGTERM: a run being trained checkpoints and the report stops; a second kills.
  options.stop = &locus::InstallStopSignals();
  auto result = locus::learner::WriteReport(options);
  if (!result.ok()) return Fail(result.status().message());
  nlohmann::json files = nlohmann::json::array();
  for (const auto& f : result->files) files.push_back(f.string());
  std::cout << nlohmann::json({{"report", result->report.string()}, {"files", files}}).dump(2)
            << std::endl;
  return 0;
}
