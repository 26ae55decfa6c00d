// locus-bench allreduce (see bench_allreduce.h).
#include "tests/bench/bench_allreduce.h"

#include <algorithm>
#include <chrono>
#include <vector>

#include "actor/model_factory.h"
#include "common/config.h"
#include "learner/mpi/mpi_collective.h"

namespace locus::bench {
namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

json Summary(std::vector<double> ms, double bytes) {
  std::sort(ms.begin(), ms.end());
  const double median = ms[ms.size() / 2];
  return {{"median_ms", median},
          {"p90_ms", ms[ms.size() * 9 / 10]},
          {"min_ms", ms.front()},
          {"gbytes_per_s_at_median", bytes / (median * 1e-3) / 1e9}};
}

}  // namespace

StatusOr<json> BenchAllReduce(const std::string& config_path, int iterations) {
  config::LocusConfig config;
  if (!config_path.empty()) {
    auto loaded = LoadConfigFile(config_path);
    if (!loaded.ok()) return loaded.status();
    config = *loaded;
  }
  LOCUS_RETURN_IF_ERROR(actor::ValidateModelConfig(config));
  if (!learner::LaunchedByMpi())
    return FailedPrecondition(
        "allreduce measures MPI ranks: run it as `mpirun -np 2 locus-bench allreduce --json`");
  auto ranks = learner::MpiCollective::Create(nullptr, nullptr);
  if (!ranks.ok()) return ranks.status();
  learner::MpiCollective& mpi = **ranks;
  const nn::ModelBundle model = actor::NewModelBundle(config, nullptr);
  const int64_t params = model.actor->num_params() + model.critic->num_params();
  std::vector<float> grads(static_cast<size_t>(params), 1.0f);
  const double bytes = static_cast<double>(params) * sizeof(float);
  const auto time = [&](auto&& op) {
    for (int i = 0; i < 10; ++i) op();
    std::vector<double> ms;
    for (int i = 0; i < iterations; ++i) {
      const auto t = Clock::now();
      op();
      ms.push_back(1e3 * std::chrono::duration<double>(Clock::now() - t).count());
    }
    // Every rank's time is the same operation's; rank 0's is reported.
    return ms;
  };
  const auto sum = time([&] { mpi.Sum(std::span<float>(grads)); });
  const auto allreduce = time([&] { mpi.AllReduceSum(std::span<float>(grads)); });
  json out = {{"benchmark", "allreduce"},
              {"mpi", mpi.Describe()},
              {"ranks", mpi.size()},
              {"gradient_floats", params},
              {"gradient_mbytes", bytes / 1e6},
              {"iterations", iterations},
              {"sum_reduce_broadcast", Summary(sum, bytes)},
              {"mpi_allreduce", Summary(allreduce, bytes)}};
  if (mpi.rank() != 0) out = json();  // rank 0 prints
  return out;
}

}  // namespace locus::bench
