// RunBook: what locus-monitor knows of the runs on its DDS domain, apart from any participant
// or HTTP server (docs/MONITOR.md). It takes the learners' status samples and the actors'
// heartbeats as they arrive (with the monitor's own time, passed in), keeps each run's newest
// status and a bounded history of curve points, and answers the page model: the runs' rows, one
// run's curves and its actors' table with stale and rejecting actors marked.
//
// Everything in a sample came off the wire and may be hostile where security is off: a sample
// of another schema, a run name that is not one (idl/dds.h CheckRunName), or sequences of the
// wrong length are refused and counted (rejected()); strings are cut to bounded lengths. Memory
// is bounded whatever arrives: at most Options::max_runs runs (the least recently heard one
// goes), Options::max_points points per run (when full, every second point is dropped, so the
// curve keeps its whole span at half the resolution), at most ChunkIngest::kMaxActorReports
// actors per run. With the defaults that is under 32 MiB (docs/MONITOR.md, "Memory").
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"
#include "env/types.h"
#include "idl/locus.h"

namespace locus::monitor {

using Clock = std::chrono::steady_clock;

// One point of a run's curves: an update's status (or a row of its CSVs).
struct CurvePoint {
  int64_t update = 0;
  int64_t env_steps = 0;
  double wall_s = 0;
  double env_steps_per_s = 0;
  double train_return = 0, train_length = 0, train_success = -1;
  double entropy = 0, approx_kl = 0, clip_fraction = 0;
  // The newest in-training evaluation as of this point (-1: none yet / no episode).
  int64_t eval_env_steps = -1;
  double eval_success = -1;
  std::array<double, env::kNumScenarios> eval_success_by_scenario{-1, -1, -1};
  std::array<double, env::kNumScenarios> eval_length_by_scenario{-1, -1, -1};
};

// One actor row of a run's page.
struct ActorRow {
  uint32_t id = 0;
  std::string host;
  int64_t pid = 0;
  uint32_t envs = 0;
  // "live"; "hung" (holds the current version, its env steps stopped); "silent" (the learner
  // counts it live but has not heard of it for Options::stale_actor_s); "lost" (not live).
  std::string state;
  int64_t policy_version = -1;
  int64_t policy_lag = 0;  // the run's version minus the actor's
  uint64_t env_steps = 0;
  double env_steps_per_s = 0;
  uint64_t chunks_sent = 0, chunks_used = 0, chunks_stale = 0, chunks_rejected = 0;
  std::string last_reject;
  double heard_s_ago = -1;  // as the learner last reported it
  bool stale = false;       // not live, hung or silent: the page marks it
  bool rejecting = false;   // its rejected chunks grew within the last Options::reject_window
};

// One run's row of the index page, and the head of its own page.
struct RunRow {
  std::string name, run_id, host, state;  // state: the learner's, or "silent" (no status lately)
  int64_t pid = 0, update = 0, policy_version = 0;
  uint64_t env_steps = 0, total_env_steps = 0;
  double percent = 0, env_steps_per_s = 0, eta_s = -1, wall_s = 0;
  double last_update_age_s = -1;  // since the newest status reached the monitor (-1: from CSVs)
  uint32_t live_actors = 0;
  uint64_t chunks_used = 0, chunks_stale = 0, chunks_rejected = 0;
  double eval_success = -1;
  std::array<double, env::kNumScenarios> eval_success_by_scenario{-1, -1, -1};
  size_t points = 0;  // curve points held
  bool from_run_dir = false;
};

class RunBook {
 public:
  struct Options {
    size_t max_runs = 32;
    size_t max_points = 2048;    // per run; even
    double stale_actor_s = 5.0;  // an actor not heard of for longer is marked
    double silent_run_s = 60.0;  // a training run without a status for longer is "silent"
    int64_t reject_window = 10;  // updates: an actor whose rejects grew within is rejecting
  };
  RunBook() : RunBook(Options{}) {}
  explicit RunBook(const Options& options);

  // A learner's status at the monitor's time `now`. Refused (false, counted in rejected()):
  // another schema version, a run name that is not one, eval_*_by_scenario not of 0 or 3
  // values. A status with an update the run's history already has updates the newest status
  // only (a learner that resumed replays none of its points).
  bool AddStatus(const idl::v2::LearnerStatus& status, Clock::time_point now);
  // An actor's heartbeat: refused when of another schema; otherwise the monitor's own "last
  // heard" of that actor, for the runs whose run_id it names.
  bool AddHeartbeat(const idl::v2::ActorHeartbeat& heartbeat, Clock::time_point now);
  // A run directory's eval.csv and train.csv (locus-learner's, finished or running): the run
  // named `name` gets their whole history (its statuses, if any, continue it). Errors name the
  // file and the line.
  Status LoadRunDir(const std::string& dir, const std::string& name);

  std::vector<RunRow> Runs(Clock::time_point now) const;  // by name
  std::optional<RunRow> Run(const std::string& name, Clock::time_point now) const;
  // The run's curve points, oldest first (empty for an unknown run).
  std::vector<CurvePoint> Curve(const std::string& name) const;
  std::vector<ActorRow> Actors(const std::string& name, Clock::time_point now) const;

  int64_t accepted() const { return accepted_; }
  int64_t rejected() const { return rejected_; }
  // Why the newest refused sample was refused ("" if none).
  const std::string& last_rejection() const { return last_rejection_; }
  const Options& options() const { return options_; }

 private:
  struct RunState {
    std::optional<idl::v2::LearnerStatus> status;  // the newest, bounded (Bound)
    Clock::time_point heard{};                     // when it came
    std::deque<CurvePoint> curve;
    std::map<uint32_t, Clock::time_point> actor_heard;              // by the monitor's heartbeats
    std::map<uint32_t, std::pair<uint64_t, int64_t>> rejects_seen;  // (count, since update)
    bool from_run_dir = false;
  };
  bool Refuse(std::string why);
  RunState& RunNamed(const std::string& name, Clock::time_point now);
  void AddPoint(RunState& run, const CurvePoint& point);

  Options options_;
  std::map<std::string, RunState> runs_;
  std::map<std::string, std::string> name_of_id_;  // run_id -> run name (heartbeats name ids)
  int64_t accepted_ = 0, rejected_ = 0;
  std::string last_rejection_;
};

// The JSON of the API (docs/MONITOR.md): a run's row, its curve points, its actors.
nlohmann::json ToJson(const RunRow& row);
nlohmann::json ToJson(const std::vector<CurvePoint>& curve);
nlohmann::json ToJson(const std::vector<ActorRow>& actors);

}  // namespace locus::monitor
