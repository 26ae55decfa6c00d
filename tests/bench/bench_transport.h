// locus-bench transport: trajectory ingest (chunks/s, MB/s) and weight broadcast latency to 1 and
// 4 reader processes at the real sample sizes of a config, over the one-host profile; and the
// end-to-end env steps per second of a distributed run with K spawned actors against the serial
// learner on the same cores.
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace locus::bench {

struct TransportBenchOptions {
  std::string config_path;   // default: deploy/configs/quick.textproto
  std::string self;          // this program (re-run as the peer processes)
  int chunks = 40;           // trajectory chunks to send
  int weight_versions = 30;  // weights samples per reader count
  int updates = 30;          // updates per end-to-end run (0: skip)
  std::vector<int> actors = {2};
  int domain = 210;
  // DDS Security directory (deploy/security/make-certs.sh): ingest and weights are measured
  // unsecured and then secured (reader/writer roles learner and actor), in one run.
  std::string security_dir;
};

nlohmann::json BenchTransport(const TransportBenchOptions& options);
// Starts args[0] with `args`, its stdout on /dev/null and its stderr in file `log`; the pid, or
// -1 when it could not be started (also used by `soak`).
pid_t SpawnProcess(const std::vector<std::string>& args, const std::string& log);
// The peer processes: "chunk-writer" (sends chunks) and "weights-reader" (prints receive times).
int TransportPeer(const std::string& role, const std::string& config_path, int count, int domain,
                  const std::string& out_path, const std::string& security_dir = "");

}  // namespace locus::bench
