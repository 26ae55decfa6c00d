// locus-bench nn: parameter counts, multiply-adds, single-decision latency, batched actor+critic
// inference and PPO minibatch throughput of the SPEC networks, with 1 and 2 threads.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace locus::bench {

// `backend`: "eigen" or "onednn" (nn::SetBackend), or empty for the build's default.
StatusOr<nlohmann::json> BenchNn(double seconds, const std::vector<int>& threads,
                                 const std::string& backend);

}  // namespace locus::bench
