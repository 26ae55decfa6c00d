// The serial learner: rollouts and PPO updates in one process, no DDS (`locus-learner --serial`).
// It owns a run directory:
//   config.textproto     the run's full config (every field, defaults written out)
//   encoder.pb           the layout encoder, when the run pre-trained it
//   checkpoints/ckpt-UUUUUUUU.pb   training checkpoints (the newest train.keep_checkpoints)
//   train.csv, eval.csv  one row per update / per evaluation (docs/TRAINING.md)
//   learner.log          the log the terminal shows
//   policy.pb            the final policy (actor, critic, encoder; the model file format)
// A resumed run continues from the newest valid checkpoint and produces the same results as an
// uninterrupted run of the same seed.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/status.h"

namespace locus::learner {

struct TrainerOptions {
  std::string run_dir;
  bool resume = false;            // continue the run in run_dir from its newest valid checkpoint
  int64_t stop_after_updates = 0; // > 0: stop (with a checkpoint) after this many updates in total
  const std::atomic<bool>* stop = nullptr;  // set by a signal handler: checkpoint and stop
  bool log_to_stderr = true;
};

struct TrainResult {
  int64_t updates = 0;
  int64_t env_steps = 0;
  bool interrupted = false;   // stopped by `stop`
  std::string policy_path;
};

// Runs (or resumes) a serial training run. For a new run `config` is the run's config; for a
// resumed one it may be null (the checkpoint's config is used) or a config that differs from
// the checkpoint's only in its `train` section (to extend a run) and model.threads.
StatusOr<TrainResult> TrainSerial(const config::LocusConfig* config, const TrainerOptions& options);

// The newest checkpoint in run_dir that reads and validates, with the paths of newer ones that
// did not (and why) in `skipped`.
struct FoundCheckpoint {
  std::string path;
  model::ModelFile file;
  std::vector<std::string> skipped;
};
StatusOr<FoundCheckpoint> FindLatestCheckpoint(const std::string& run_dir);

}  // namespace locus::learner
