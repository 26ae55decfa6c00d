// locus-bench allreduce: what the data-parallel learner ranks pay per minibatch to sum the
// gradients of the config's actor and critic (learner/mpi_collective.h), measured over MPI on
// this host. Run it as ranks: `mpirun -np 2 locus-bench allreduce --json`; rank 0 prints.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace locus::bench {

// `iterations` timed sums of each kind (after 10 untimed ones).
StatusOr<nlohmann::json> BenchAllReduce(const std::string& config_path, int iterations);

}  // namespace locus::bench
