// locus-bench soak: a distributed training run left going for M minutes while its actors are
// killed (SIGKILL) at random and restarted by the learner's spawner, with the resident memory of
// every process sampled throughout (issue 20: memory stays flat through faults).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace locus::bench {

struct SoakBenchOptions {
  std::string config_path;     // the run's config (train.total_env_steps is raised to last)
  double minutes = 30;         // how long the run goes on
  int actors = 2;              // spawned by the learner (--spawn-actors)
  double kill_every_s = 30;    // mean time between kills of a random actor (exponential)
  double sample_every_s = 10;  // RSS samples
  int domain = 231;
  uint64_t seed = 1;
};

// {"benchmark": "soak", "samples": [{"t_s", "learner_rss_mib", "actors_rss_mib": [...],
// "updates"}, ...], "kills", "actor_deaths_logged", "updates", "longest_stall_s" (the longest
// time, between samples after the first minute, in which no update was made), "learner": {first,
// last and max after the first minute (start-up), and the slope in MiB per minute over the second
// half}, "actors_max_rss_mib"}. The first kill comes after a minute.
StatusOr<nlohmann::json> BenchSoak(const SoakBenchOptions& options);

}  // namespace locus::bench
