// locus-agent: the policy on a deployed team member (actor/agent.h, docs/AGENT.md).
//   locus-agent --agent-id A [--team T] [--domain D] [--profile P] [--discovery-server IP:PORT]
//               [--policy bayes --config FILE]
#include <atomic>
#include <cstdio>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "actor/agent.h"
#include "common/config.h"
#include "common/stop_signal.h"

int main(int argc, char** argv) {
  CLI::App app{"locus-agent: greedy decisions (and source estimates) for one deployed team member"};
  locus::actor::AgentOptions options;
  app.add_option("--agent-id", options.agent_id, "This agent's id in its team")->required();
  app.add_option("--team", options.team_id, "Team id");
  app.add_option("--domain", options.transport.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--profile", options.transport.participant_profile,
                 "DDS participant profile (locus_shm, locus_udp)");
  app.add_option("--tcp-peer", options.transport.tcp_peers,
                 "With --profile locus_tcp: IP:PORT of the learner's (or weight server's) TCP "
                 "listener (repeatable)");
  app.add_option("--discovery-server", options.transport.discovery_server,
                 "IP:PORT of a Fast DDS discovery server");
  app.add_option("--dds-profiles", options.transport.profiles_file, "Fast DDS XML profiles")
      ->check(CLI::ExistingFile);
  app.add_option("--run", options.transport.run,
                 "The run whose weights to serve (default: the only run on the domain)");
  app.add_option("--threads", options.threads, "NN kernel threads")->check(CLI::Range(1, 64));
  app.add_option("--max-decisions", options.max_decisions, "Exit after this many decisions")
      ->check(CLI::PositiveNumber);
  app.add_option("--security", options.transport.security_dir,
                 "DDS Security directory (deploy/security/make-certs.sh); role agent");
  int64_t shm_segment_mib = locus::dds::kAgentShmSegmentBytes >> 20;
  app.add_option(
         "--shm-segment-mib", shm_segment_mib,
         "With --profile locus_shm: this process's shared-memory segment, MiB (its actions)")
      ->check(CLI::Range(1, 2048))
      ->capture_default_str();
  std::string policy = "model", config_path;
  app.add_option("--policy", policy,
                 "model: the policy of the weights on locus/weights; bayes: the Bayesian searcher "
                 "(env/bayes_search.h) on team observations, no weights (needs --config)")
      ->check(CLI::IsMember({"model", "bayes"}))
      ->capture_default_str();
  app.add_option("--config", config_path,
                 "With --policy bayes: the problem's config (area, team, physics and priors)")
      ->check(CLI::ExistingFile);
  CLI11_PARSE(app, argc, argv);
  if (policy == "bayes") {
    if (config_path.empty()) {
      std::fprintf(stderr, "locus-agent: error: --policy bayes needs --config FILE\n");
      return 2;
    }
    auto config = locus::LoadConfigFile(config_path);
    if (!config.ok()) {
      std::fprintf(stderr, "locus-agent: error: %s\n", config.status().message().c_str());
      return 2;
    }
    options.bayes = *std::move(config);
  } else if (!config_path.empty()) {
    std::fprintf(stderr,
                 "locus-agent: error: --config is for --policy bayes (a model's config "
                 "comes with its weights)\n");
    return 2;
  }
  options.transport.shm_segment_bytes = shm_segment_mib << 20;
  options.transport.name = "locus-agent";
  options.transport.security_role = "agent";
  options.stop = &locus::InstallStopSignals();
  spdlog::set_default_logger(spdlog::stderr_color_mt("agent"));
  spdlog::set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] %v");
  auto result = locus::actor::RunAgent(options);
  if (!result.ok()) {
    std::fprintf(stderr, "locus-agent: error: %s\n", result.status().message().c_str());
    return 2;
  }
  return 0;
}
