// locus-bench isolation: a sync run's pace alone and with another run (its learner and actor)
// on the same DDS domain (issue 19: run isolation). The two runs' processes are pinned to cores
// of their own (sched_setaffinity, inherited by their actors), so that what the other run may
// cost this one is its traffic on the domain rather than its CPU.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace locus::bench {

struct IsolationBenchOptions {
  std::string config_path;  // default: deploy/configs/quick.textproto
  int updates = 20;         // updates of each timed run (the first 2 are not timed)
  int domain = 206;
  int this_core = 0, other_core = 1;
};

StatusOr<nlohmann::json> BenchIsolation(const IsolationBenchOptions& options);

}  // namespace locus::bench
