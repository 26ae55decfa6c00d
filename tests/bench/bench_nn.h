// locus-bench nn: parameter counts, multiply-adds, single-decision latency, batched actor+critic
// inference and PPO minibatch throughput of the SPEC networks, with 1 and 2 threads.
#pragma once

#include <nlohmann/json.hpp>

namespace locus::bench {
#include <vector>
nlohmann::json BenchNn(double seconds, const std::vector<int>& threads);
}  // namespace locus::bench
