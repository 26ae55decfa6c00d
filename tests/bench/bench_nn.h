// locus-bench nn: parameter counts, multiply-adds, single-decision latency, batched actor+critic
// inference and PPO minibatch throughput of the SPEC networks, with 1 and 2 threads.
#pragma once

#include <vector>

#include <nlohmann/json.hpp>

namespace locus::bench {

nlohmann::json BenchNn(double seconds, const std::vector<int>& threads);

}  // namespace locus::bench
