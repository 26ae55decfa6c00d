#include "tests/bench/bench_train.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <thread>

#include <fmt/format.h>

#include "common/config.h"
#include "common/cpu_check.h"
#include "learner/training/trainer.h"

namespace locus::bench {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Raises `stop` after `seconds` unless it is destroyed first.
class Deadline {
 public:
  Deadline(std::atomic<bool>* stop, double seconds)
      : thread_([this, stop, seconds] {
          std::unique_lock lock(mu_);
          if (!cv_.wait_for(lock, std::chrono::duration<double>(seconds), [this] { return done_; }))
            stop->store(true);
        }) {}
  ~Deadline() {
    {
      std::lock_guard lock(mu_);
      done_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool done_ = false;
  std::thread thread_;
};

StatusOr<json> BenchOne(const std::string& path, const TrainBenchOptions& options, int index) {
  auto loaded = LoadConfigFile(path);
  if (!loaded.ok()) return loaded.status();
  config::LocusConfig config = *loaded;
  // Long enough never to end on its own; no checkpoint but the last.
  config.mutable_train()->set_total_env_steps(1'000'000'000'000);
  config.mutable_train()->set_checkpoint_every_updates(1'000'000);
  config.mutable_train()->set_average_policy_fraction(0);
  const bool small_encoder = config.train().encoder_file().empty();
  if (small_encoder) {
    config.mutable_model()->mutable_autoencoder()->set_train_layouts(2000);
    config.mutable_model()->mutable_autoencoder()->set_heldout_layouts(200);
  }
  if (options.threads > 0) config.mutable_model()->set_threads(options.threads);
  LOCUS_RETURN_IF_ERROR(ValidateConfig(config));

  const fs::path dir =
      fs::temp_directory_path() / fmt::format("locus_bench_train_{}_{}", ::getpid(), index);
  std::error_code ec;
  fs::remove_all(dir, ec);
  std::atomic<bool> stop{false};
  learner::TrainerOptions train;
  train.run_dir = dir.string();
  train.stop = &stop;
  train.log_to_stderr = false;
  StatusOr<learner::TrainResult> result = [&] {
    Deadline deadline(&stop, options.seconds);
    return learner::TrainSerial(&config, train);
  }();
  fs::remove_all(dir, ec);
  if (!result.ok()) return result.status();
  const learner::TimeSplit& t = result->time;
  if (t.updates == 0)
    return InvalidArgument(
        fmt::format("{}: no update finished in {} s; give --seconds more", path, options.seconds));
  const json split = {{"collect", t.collect_s},   {"gae", t.gae_s},
                      {"ppo_epochs", t.epochs_s}, {"transport", t.publish_s},
                      {"evaluation", t.eval_s},   {"other", t.other_s()}};
  json fraction;
  for (const auto& [name, value] : split.items()) fraction[name] = value.get<double>() / t.wall_s;
  const auto& ppo = config.ppo();
  return json{{"config", path},
              {"threads", config.model().threads()},
              {"epochs", ppo.epochs()},
              {"minibatch_size", ppo.minibatch_size()},
              {"horizon_env_steps", ppo.horizon_env_steps()},
              {"num_envs", ppo.num_envs()},
              {"encoder", small_encoder ? "pre-trained on 2000 layouts for the benchmark"
                                        : config.train().encoder_file()},
              {"updates", t.updates},
              {"env_steps", t.env_steps},
              {"seconds", t.wall_s},
              {"env_steps_per_s", static_cast<double>(t.env_steps) / t.wall_s},
              {"split_s", split},
              {"split_fraction", fraction},
              {"update_gflops", t.update_gflops()}};
}

}  // namespace

StatusOr<json> BenchTrain(const TrainBenchOptions& options) {
  json runs = json::array(), ratios = json::array();
  for (size_t i = 0; i < options.configs.size(); ++i) {
    auto run = BenchOne(options.configs[i], options, static_cast<int>(i));
    if (!run.ok()) return run.status();
    runs.push_back(*run);
    ratios.push_back((*run)["env_steps_per_s"].get<double>() /
                     runs[0]["env_steps_per_s"].get<double>());
  }
  return json{{"benchmark", "train"},
              {"what", "serial training loop (locus-learner --serial), whole-loop env steps/s"},
              {"arch", BuildArch()},
              {"runs", runs},
              {"ratio_to_first", ratios}};
}

}  // namespace locus::bench
