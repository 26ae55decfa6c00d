// locus-report: the paper's comparisons in one document, DIR/REPORT.md with PNG figures
// (docs/REPORT.md has the sections and how each number is made):
//   - the benchmark: greedy success, mean episode length and cost of each method against the
//     source strength S, overall and per scenario, on the same boards for every method;
//   - training curves (return, length, cost) of the runs it is given or trains, and the env
//     steps each needed to reach a stated success;
//   - the complexity table: parameters, MFLOPs per team decision and measured decision time
//     per team size N, next to the paper's figures;
//   - the estimator: its training and validation loss curves and localization error, from
//     `locus-learner fit-estimator`'s output.
// The figures are drawn by gnuplot (pngcairo) from the CSV files the report writes beside them.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "common/proto/config.pb.h"
#include "common/status.h"

namespace locus::learner {

// A learned method of the benchmark: a model file whose actor plays greedy (masked argmax).
// The `uniform` lawnmower is always part of the benchmark and needs no entry.
struct ReportMethod {
  std::string name;
  std::string model_path;
};

// A training run whose curves the report draws: RUN_DIR/eval.csv (docs/TRAINING.md).
struct ReportRun {
  std::string label;
  std::filesystem::path dir;
};

// One in-training evaluation of a run: the overall columns of eval.csv.
struct CurvePoint {
  int64_t env_steps = 0;
  double ret = 0, length = 0, cost = 0, success = 0;
  int64_t update = -1;  // eval.csv's `update` column, -1 without one
  double hours = -1;    // training wall time at the evaluation (AddTrainingHours), -1 unknown
};
// RUN_DIR/eval.csv's rows; an error naming the file and the line when it does not parse.
StatusOr<std::vector<CurvePoint>> ReadEvalCurve(const std::filesystem::path& eval_csv);
// Sets each point's `hours` from RUN_DIR/train.csv: the `seconds` of training (summed over
// the run's legs) at the point's update, 0 at update 0. An error naming the file and line when
// train.csv does not parse; points whose update it lacks keep -1.
Status AddTrainingHours(const std::filesystem::path& train_csv, std::vector<CurvePoint>* curve);
// The env steps of the first evaluation whose success is >= target; nullopt when none is.
std::optional<int64_t> EnvStepsToReach(const std::vector<CurvePoint>& curve, double target);

struct ReportOptions {
  std::filesystem::path out;  // DIR: REPORT.md, the figures and their data
  std::vector<ReportMethod> methods;
  // The benchmark's problem: this config when set, otherwise the first method's saved config.
  std::optional<config::LocusConfig> config;
  std::string config_source;  // where `config` came from, for the report's text
  std::vector<double> strengths = {1e8, 5e8, 1e9};
  int64_t episodes = 200;  // per method, strength and scenario
  uint64_t seed = 20261217;
  // Training curves: these runs, and with train_env_steps > 0 one run per team size of
  // train_agents trained (or resumed) into DIR/train/nN, from train_config with env.num_agents
  // N, every source S = 1e9 and train.total_env_steps train_env_steps.
  std::vector<ReportRun> runs;
  std::optional<config::LocusConfig> train_config;
  std::string train_config_source;
  std::vector<int> train_agents = {2, 3, 4, 5};
  int64_t train_env_steps = 0;
  double target_success = 0.9;  // for "env steps to reach"
  // Complexity: team sizes, and the team decisions timed per method and size.
  std::vector<int> team_sizes = {2, 3, 4, 5};
  int64_t timed_decisions = 2000;
  // The estimator: `locus-learner fit-estimator`'s JSON output (its curve_csv beside it).
  std::filesystem::path estimator_json;
  std::string gnuplot = "gnuplot";
  std::string command;       // the command line, quoted in the report when set
  bool log_progress = true;  // a line per step on stderr
  // Set by a signal handler: a run being trained checkpoints where it is and the report stops
  // with an error that says so (the same command resumes it); nothing else is written.
  const std::atomic<bool>* stop = nullptr;
};

struct ReportResult {
  std::filesystem::path report;              // DIR/REPORT.md
  std::vector<std::filesystem::path> files;  // every figure and data file written
};

// Writes the report. Checks every input (the methods' model files, the runs' eval.csv, the
// estimator's JSON, gnuplot) before the first evaluation, and stops with an error naming the
// first that is wrong.
StatusOr<ReportResult> WriteReport(const ReportOptions& options);

}  // namespace locus::learner
