// locus-actor: simulates episodes with the learner's latest policy and publishes trajectory
// chunks (actor/actor.h). It needs only the DDS domain (and, across hosts, the discovery
// server) to join a run: the run's config comes with the weights.
//   locus-actor [--domain D] [--envs E] [--actor-id I] [--profile locus_shm|locus_udp]
//               [--discovery-server IP:PORT] [--dds-profiles FILE] [--threads T] [--max-chunks N]
//               [--rejoin-after S]
#include <atomic>
#include <cstdio>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "actor/actor.h"
#include "common/stop_signal.h"

int main(int argc, char** argv) {
  CLI::App app{
      "locus-actor: runs environments with the learner's policy and publishes trajectories"};
  locus::actor::ActorOptions options;
  app.add_option("--domain", options.transport.domain, "DDS domain id of the run")
      ->check(CLI::Range(0, 232));
  app.add_option("--envs", options.envs, "Environments to run (default: the run's ppo.num_envs)")
      ->check(CLI::Range(1, 4096));
  app.add_option("--actor-id", options.actor_id, "Actor id (default: from the host name and pid)")
      ->check(CLI::Range(int64_t{0}, int64_t{4294967295}));
  app.add_option("--incarnation", options.incarnation,
                 "Seeds the environments with the actor id (default: random)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--profile", options.transport.participant_profile,
                 "DDS participant profile: locus_shm (one host), locus_udp or locus_tcp (several)");
  app.add_option("--tcp-peer", options.transport.tcp_peers,
                 "With --profile locus_tcp: IP:PORT of the learner's (or weight server's) TCP "
                 "listener (repeatable)");
  app.add_option("--shm-peer-port", options.transport.shm_peer_port,
                 "With --profile locus_shm: also announce this actor on the learner's own "
                 "discovery port (what the learner passes to the actors it spawns)")
      ->check(CLI::Range(1, 65535));
  app.add_option("--discovery-server", options.transport.discovery_server,
                 "IP:PORT of a Fast DDS discovery server (use with --profile locus_udp)");
  app.add_option(
         "--dds-profiles", options.transport.profiles_file,
         "Fast DDS XML profiles (default: $LOCUS_DDS_PROFILES or deploy/dds/locus_profiles.xml)")
      ->check(CLI::ExistingFile);
  app.add_option("--run", options.transport.run,
                 "The run to join (its learner's --run; default: the only run on the domain)");
  app.add_option("--threads", options.threads, "NN kernel threads")->check(CLI::Range(1, 64));
  app.add_option("--max-chunks", options.max_chunks, "Exit after sending this many chunks")
      ->check(CLI::PositiveNumber);
  app.add_option("--rejoin-after", options.rejoin_after_s,
                 "Seconds without a learner (no weights yet, or unmatched, or its chunks "
                 "unacknowledged) after which the actor makes a new DDS participant, doubled "
                 "each time none is met; 0: never (default: 10 with --security and --profile "
                 "locus_tcp, else never)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--security", options.transport.security_dir,
                 "DDS Security directory (deploy/security/make-certs.sh); role actor");
  int64_t shm_segment_mib = locus::dds::kActorShmSegmentBytes >> 20;
  app.add_option("--shm-segment-mib", shm_segment_mib,
                 "With --profile locus_shm: this process's shared-memory segment, MiB (a chunk in "
                 "flight, in fragments of at most a quarter of it, and heartbeats)")
      ->check(CLI::Range(1, 2048))
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  options.transport.shm_segment_bytes = shm_segment_mib << 20;
  options.transport.name = "locus-actor";
  options.transport.security_role = "actor";
  options.stop = &locus::InstallStopSignals();
  spdlog::set_default_logger(
      spdlog::stderr_color_mt("actor"));  // the log on stderr, like the learner's
  spdlog::set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] %v");
  auto result = locus::actor::RunActor(options);
  if (!result.ok()) {
    std::fprintf(stderr, "locus-actor: error: %s\n", result.status().message().c_str());
    return 2;
  }
  return 0;
}
