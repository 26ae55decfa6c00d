// locus-bench agent: decision latency of a live agent (a locus-agent process): observation
// published to action received, median and p99, over shared-memory DDS, with the SPEC networks
// (default config) and the estimate head; and the in-process decision time for comparison.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace locus::bench {

nlohmann::json BenchAgent(const std::string& config_path, int decisions, int domain);

}  // namespace locus::bench
