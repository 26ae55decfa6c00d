// locus-bench train: the serial training loop's throughput on one or more configs, measured one
// after the other in one run: env steps per second of the whole loop (collection, GAE, the PPO
// epochs, evaluations, checkpoints), where its time goes, and the PPO epochs' GFLOP/s.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace locus::bench {

struct TrainBenchOptions {
  std::vector<std::string> configs;  // measured in this order
  double seconds = 120;              // per config (the update in progress then is dropped)
  int threads = 0;                   // > 0: overrides model.threads
};

// {"benchmark": "train", "runs": [{config, threads, updates, env_steps, seconds,
// env_steps_per_s, split_s {...}, split_fraction {...}, update_gflops, ...}, ...],
// "ratio_to_first": [...]}. A config without train.encoder_file pre-trains its encoder on a
// few layouts first (training speed does not depend on the encoder's quality).
StatusOr<nlohmann::json> BenchTrain(const TrainBenchOptions& options);

}  // namespace locus::bench
