// locus-bench scale: a learner fed by K real locus-actor processes spread over H hosts, with A
// real locus-agent processes subscribed to the run's weights (issue 41, docs/DISTRIBUTED.md
// "Scale"). H = 1: every process on this host's shared memory; H > 1: H network namespaces
// joined by a bridge (addresses of the bench's own), UDP only, and a Fast DDS discovery server
// beside the learner on the first. Each actor runs few envs and delivers 1/K of the rollout an
// update uses (dist.chunk_steps), so that the update's size stays the same whatever K and what
// grows with K is the transport's cost. Optionally some actors are stopped (SIGSTOP) or slowed
// by the operating system (a SIGSTOP / SIGCONT duty cycle) mid-run, to measure the straggler
// policy. Every process the bench starts is ended, and its namespaces and /dev/shm files
// removed, also when it fails.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace locus::bench {

struct ScaleBenchOptions {
  std::string config_path;  // the run's problem and networks (the bench sets dist and budget)
  std::string learner_bin, actor_bin, agent_bin;
  int actors = 8;          // K
  int hosts = 1;           // H
  int agents = 0;          // A
  int envs_per_actor = 1;  // each actor's environments
  // H = 1: UDP on the loopback with a discovery server on 127.0.0.1 instead of shared memory
  // with SIMPLE discovery (H > 1 always has one).
  bool discovery_server = false;
  // H = 1: the data on shared memory, discovery through a server on 127.0.0.1 (the
  // locus_shm_ds profile) instead of simple discovery.
  bool shm_discovery_server = false;
  bool async = false;  // dist.mode ASYNC (else SYNC)
  // Updates measured once every actor has had a chunk used (and as many again with the
  // stragglers, if any).
  int updates = 8;
  int stop_actors = 0;         // stopped (SIGSTOP) for the straggler phase, then continued
  int slow_actors = 0;         // slowed for the straggler phase (a duty cycle of the OS)
  double slow_fraction = 0.1;  // of the time a slowed actor may run
  double slow_period_s = 1.0;  // of its duty cycle
  int domain = -1;             // DDS domain (-1: 100 + pid % 100)
  double timeout_s = 900;      // the whole run's deadline
  std::string keep_dir;        // keep every process's log here (default: removed)
};

// One JSON object: the keys of issue 41 (actors, actors_matched, seconds_to_all_matched,
// updates, chunks_used, chunks_rejected, chunks_lost, agents, agents_with_latest,
// weights_to_all_p50_ms, weights_to_all_p99_ms, learner_peak_rss_mib, learner_open_fds,
// shm_files_left) and what explains them (see BenchScale's definition). A run that does not
// reach its updates within the deadline is an error naming what it waited for. H > 1 without
// root or iproute2: FailedPrecondition, the message starting "unavailable: ".
StatusOr<nlohmann::json> BenchScale(const ScaleBenchOptions& options);

}  // namespace locus::bench
