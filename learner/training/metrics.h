// The metrics of a run: a row of train.csv per update and of eval.csv per evaluation
// (docs/TRAINING.md names the columns), and the log line of each. A CSV's header and its rows
// come from the same CsvRow calls, so that they cannot disagree.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "actor/rollout.h"
#include "learner/eval/evaluate.h"
#include "learner/training/ppo.h"
#include "learner/training/trainer.h"

namespace locus::learner {

// A CSV row built column by column: each call appends the column's name to the header and its
// value to the row.
class CsvRow {
 public:
  CsvRow& Int(std::string_view name, int64_t value);  // {}
  // `digits` significant digits: {:.6g} by default.
  CsvRow& Sig(std::string_view name, double value, int digits = 6);
  CsvRow& Fixed(std::string_view name, double value, int decimals);  // {:.Nf}

  const std::string& header() const { return header_; }
  const std::string& row() const { return row_; }

 private:
  void Name(std::string_view name);

  std::string header_, row_;
};

// What one update did and where the run stands after it.
struct UpdateRecord {
  int64_t update = 0, env_steps = 0, policy_version = 0;
  double seconds = 0;  // the run's training time so far (a resumed run's includes the earlier)
  double env_steps_per_s = 0, rollout_s = 0, update_s = 0;  // of this update
  double publish_s = 0;      // the part of update_s spent publishing weights (distributed)
  double eval_s = 0;         // the evaluation that followed the update (0: none)
  double update_flops = 0;   // of the PPO epochs: forward + backward, actor + critic
  double update_gflops = 0;  // update_flops / epochs_s / 1e9
  double done = 0;           // fraction of train.total_env_steps done
  double eta_s = -1;         // time left at the recent whole-loop rate (< 0: not known yet)
  PpoUpdateStats ppo;
  actor::ValueScale value_scale;  // after the update
  ScenarioSummary episodes;       // the training episodes that ended in the update's rollout
  CollectStats collect;
};

// train.csv: one row per update (its header is a row's).
CsvRow TrainRow(const UpdateRecord& r);
std::string TrainHeader();
// "1h02m", "3m05s" or "42s".
std::string FormatDuration(double seconds);
// The update's log line (with the run's progress and time left); `distributed` adds where the
// experience came from and the success of the latest evaluation (`last_eval_success` < 0: none
// yet).
std::string UpdateLogLine(const UpdateRecord& r, bool distributed, double last_eval_success);

// eval.csv: one row per evaluation, after update `update` at `env_steps` env steps.
CsvRow EvalRow(int64_t update, int64_t env_steps, const EvalSummary& e);
std::string EvalHeader();
// The evaluation's log line; it took `seconds`.
std::string EvalLogLine(int64_t env_steps, const EvalSummary& e, double seconds);

}  // namespace locus::learner
