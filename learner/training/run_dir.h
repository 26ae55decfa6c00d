// The run directory of a training run, PPO's or the DDQN baseline's (what it holds:
// learner/training/trainer.h): the guard rails of a
// new and a resumed run, the files the run writes, and its checkpoints and their retention.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/status.h"

namespace spdlog {
class logger;
}

namespace locus::learner {

// The log of a run: RUN_DIR/learner.log (appended), and stderr when `to_stderr`.
std::shared_ptr<spdlog::logger> MakeRunLogger(const std::string& run_dir, bool to_stderr);

// The file name of update `update`'s checkpoint: ckpt-UUUUUUUU.pb.
std::string CheckpointName(int64_t update);
// The checkpoint paths of run_dir (by name), newest first.
std::vector<std::filesystem::path> ListCheckpoints(const std::string& run_dir);
// Rewrites the CSV at `path` as `header` and the rows whose first column (the update) is
// <= `update`: a resumed run rewrites what the interrupted one logged after its checkpoint.
// A row that does not start with a number, the torn last line of a killed run, is dropped.
Status TruncateCsv(const std::filesystem::path& path, const std::string& header, int64_t update);

// An exclusive lock on a run directory (flock on RUN_DIR/lock, which holds the holder's pid and
// host), held for the RunDirectory's lifetime and released when its process ends, however it
// ends.
class RunLock {
 public:
  static StatusOr<RunLock> Acquire(const std::filesystem::path& dir);
  RunLock(RunLock&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}
  RunLock& operator=(RunLock&& other) noexcept;
  RunLock(const RunLock&) = delete;
  RunLock& operator=(const RunLock&) = delete;
  ~RunLock();

 private:
  RunLock() = default;
  int fd_ = -1;
};

class RunDirectory {
 public:
  // A new run creates `path` (and checkpoints/) and refuses one that holds checkpoints; a
  // resumed run needs a checkpoint there. Either way the directory is locked (RunLock): a second
  // learner on it is refused, with the holder's pid and host. The log goes to learner.log
  // (appended to) and, with `log_to_stderr`, to the terminal.
  static StatusOr<RunDirectory> Open(const std::string& path, bool resume, bool log_to_stderr);
  // A data-parallel learner rank other than 0 (learner/collective.h): it reads the run directory
  // (its encoder and checkpoints) and writes nothing there; rank 0 holds the lock and writes.
  // Its log shows warnings and errors on the terminal, prefixed with the rank.
  static RunDirectory Follower(const std::string& path, int rank);
  bool follower() const { return follower_; }

  // Starts the run's files once its config and the update it starts from are known: writes
  // config.textproto, cuts train.csv and eval.csv back to `update` (-1 for a new run: just their
  // headers, whatever an aborted start left), and reads run_id or creates it. train.csv's
  // columns are PPO's (metrics.h) unless `train_header` names others (the DDQN baseline's);
  // the first column is the update either way.
  Status Begin(const config::LocusConfig& config, int64_t update,
               const std::string& train_header = "");

  const std::filesystem::path& path() const { return path_; }
  spdlog::logger& log() const { return *log_; }
  // The id that tells this run's trajectory chunks from any other's; it survives restarts.
  const std::string& run_id() const { return run_id_; }
  std::vector<std::filesystem::path> Checkpoints() const { return ListCheckpoints(path_.string()); }

  // Appends a row (without its newline) and flushes it.
  void AppendTrain(const std::string& row);
  void AppendEval(const std::string& row);

  std::string CheckpointPath(int64_t update) const;
  // Writes `checkpoint` under its update's name and keeps the newest train.keep_checkpoints.
  Status WriteCheckpoint(const model::ModelFile& checkpoint);
  std::string PolicyPath() const;
  Status WritePolicy(const model::ModelFile& policy) const;

  // The distributed learner's published versions, RUN_DIR/versions.csv (policy_version, a hash
  // of the actor's and critic's weights): a row is appended and flushed before its version is
  // published, so a learner that resumes after its predecessor was killed knows every version
  // the dead one may have put on the wire (Begin reads them).
  Status RecordVersion(int64_t version, uint64_t weights_hash);
  // The highest version in versions.csv when the run began (-1: none). A torn last row (a
  // learner killed while writing it) is ignored.
  int64_t last_recorded_version() const { return last_recorded_version_; }

 private:
  std::filesystem::path path_;
  std::optional<RunLock> lock_;
  std::shared_ptr<spdlog::logger> log_;
  std::string run_id_;
  int64_t keep_checkpoints_ = 0;
  std::ofstream train_csv_, eval_csv_, versions_csv_;
  int64_t last_recorded_version_ = -1;
  bool follower_ = false;
};

}  // namespace locus::learner
