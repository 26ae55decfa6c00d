// locus-bench: performance figures as JSON.
//   locus-bench transport [--config FILE] [--chunks N] [--versions N] [--updates N] [--actors K...]
//   [--json]
//     Trajectory ingest and weight broadcast latency over shared-memory DDS at the config's real
//     sample sizes, and distributed vs serial training env steps/s (bench_transport.h).
//   locus-bench agent [--config FILE] [--decisions N] [--json]
//     A live agent's decision latency: observation published to action received (bench_agent.h).
//   locus-bench train --config FILE [--config FILE ...] [--seconds S] [--threads T] [--json]
//     The serial training loop's env steps per second, where its time goes and the PPO epochs'
//     GFLOP/s, for each config in turn (bench_train.h).
//   locus-bench nn [--seconds S] [--threads T...] [--backend eigen|onednn] [--json]
//     The SPEC actor's and critic's decision latency, batched inference and PPO minibatch speed,
//     on the build's default backend or the one named (bench_nn.h).
//   locus-bench scale [--config FILE] [--actors K] [--hosts H] [--agents A] [--envs E] [--updates
//   N]
//   [--mode sync|async] [--stop-actors S] [--slow-actors W] [--json]
//     A learner fed by K locus-actor processes over H hosts (H > 1: network namespaces, UDP and
//     a discovery server), A locus-agent processes on its weights: matching, chunks, weights
//     fan-out, the learner's memory and file descriptors, stragglers (bench_scale.h).
//   locus-bench soak [--config FILE] [--minutes M] [--actors K] [--kill-every S] [--json]
//     A distributed run whose actors are killed at random and restarted, with every process's
//     resident memory over time (bench_soak.h).
//   locus-bench isolation [--config FILE] [--updates N] [--json]
//     A sync run's updates per minute alone and with another run's learner and actor on the same
//     DDS domain, each run pinned to a core of its own (bench_isolation.h).
//   locus-bench env [--config FILE] [--seconds S] [--json]
//     Single-thread env steps per second with every agent's actor and critic observations and
//     masks built each step (N = 4, 20 x 20 by default), and heap allocations per step.
//   mpirun -np R locus-bench allreduce [--config FILE] [--iterations N] [--json]
//     The data-parallel learner ranks' gradient sum for the config's actor and critic, and the
//     MPI library's own all-reduce, on this host (bench_allreduce.h; built with LOCUS_MPI).
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "common/config.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/state.h"
#include "env/vector_env.h"
#include "tests/bench/alloc_counter.h"
#if LOCUS_MPI
#include "tests/bench/bench_allreduce.h"
#endif
#include "tests/bench/bench_agent.h"
#include "tests/bench/bench_isolation.h"
#include "tests/bench/bench_nn.h"
#include "tests/bench/bench_scale.h"
#include "tests/bench/bench_soak.h"
#include "tests/bench/bench_train.h"
#include "tests/bench/bench_transport.h"

namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// Picks a uniformly random legal action per row of `masks`.
void RandomLegalActions(locus::Rng& rng, const uint8_t* masks, int rows, int* actions) {
  for (int r = 0; r < rows; ++r) {
    const uint8_t* m = masks + r * locus::env::kNumActions;
    int legal[locus::env::kNumActions];
    int count = 0;
    for (int k = 0; k < locus::env::kNumActions; ++k)
      if (m[k]) legal[count++] = k;
    actions[r] = legal[rng.UniformInt(static_cast<uint64_t>(count))];
  }
}

// One State stepped with random legal actions; all observations written every step.
json BenchState(std::shared_ptr<const locus::env::Game> game, double min_seconds) {
  const int n = game->num_agents();
  locus::env::State state(game);
  locus::Rng rng(7);
  std::vector<float> actor(static_cast<size_t>(n) * game->actor_obs_size());
  std::vector<float> critic(static_cast<size_t>(n) * game->critic_obs_size());
  std::vector<uint8_t> masks(static_cast<size_t>(n) * locus::env::kNumActions);
  std::vector<int> actions(n);
  uint64_t episode = 0;
  int64_t episodes = 0;
  auto write_obs = [&] {
    for (int a = 0; a < n; ++a) {
      state.ObservationTensor(
          a, std::span<float>(actor).subspan(a * game->actor_obs_size(), game->actor_obs_size()));
      state.CriticObservationTensor(a, std::span<float>(critic).subspan(a * game->critic_obs_size(),
                                                                        game->critic_obs_size()));
      state.LegalActionMask(a, std::span<uint8_t>(masks).subspan(a * locus::env::kNumActions,
                                                                 locus::env::kNumActions));
    }
  };
  auto run = [&](int64_t steps) {
    for (int64_t i = 0; i < steps; ++i) {
      if (state.done()) {
        state.Reset(++episode);
        ++episodes;
      }
      write_obs();
      RandomLegalActions(rng, masks.data(), n, actions.data());
      state.ApplyActions(actions);
    }
  };
  run(20000);  // warm-up: grows every reused buffer to its working size
  int64_t steps = 0;
  episodes = 0;
  const int64_t allocs_before = locus::bench::AllocationCount();
  const auto start = Clock::now();
  auto now = start;
  while (Seconds(start, now) < min_seconds) {
    run(10000);
    steps += 10000;
    now = Clock::now();
  }
  const int64_t allocs = locus::bench::AllocationCount() - allocs_before;
  const double seconds = Seconds(start, now);
  return {{"env_steps", steps},
          {"episodes", episodes},
          {"seconds", seconds},
          {"env_steps_per_sec", steps / seconds},
          {"agent_steps_per_sec", steps * n / seconds},
          {"ns_per_env_step", 1e9 * seconds / steps},
          {"allocations", allocs},
          {"allocations_per_step", static_cast<double>(allocs) / steps}};
}

// A VectorEnv of `num_envs` environments (the actor's unit), same measurement.
json BenchVectorEnv(std::shared_ptr<const locus::env::Game> game, int num_envs,
                    double min_seconds) {
  locus::env::VectorEnv envs(game, num_envs, 1, 0);
  locus::Rng rng(11);
  std::vector<int> actions(envs.rows());
  envs.Reset();
  auto run = [&](int64_t iterations) {
    for (int64_t i = 0; i < iterations; ++i) {
      RandomLegalActions(rng, envs.masks().data(), envs.rows(), actions.data());
      envs.Step(actions);
    }
  };
  run(20000 / num_envs);
  int64_t iterations = 0;
  const int64_t allocs_before = locus::bench::AllocationCount();
  const auto start = Clock::now();
  auto now = start;
  const int64_t chunk = std::max<int64_t>(1, 10000 / num_envs);
  while (Seconds(start, now) < min_seconds) {
    run(chunk);
    iterations += chunk;
    now = Clock::now();
  }
  const int64_t allocs = locus::bench::AllocationCount() - allocs_before;
  const double seconds = Seconds(start, now);
  const int64_t steps = iterations * num_envs;
  return {{"num_envs", num_envs},
          {"env_steps", steps},
          {"seconds", seconds},
          {"env_steps_per_sec", steps / seconds},
          {"allocations_per_step", static_cast<double>(allocs) / steps}};
}

int Fail(const std::string& message) {
  std::fprintf(stderr, "locus-bench: error: %s\n", message.c_str());
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locus-bench: performance measurements printed as JSON"};
  app.require_subcommand(1);
  auto* env_cmd = app.add_subcommand("env", "environment steps per second, one thread");
  std::string config_path;
  double seconds = 3.0;
  bool json_output = false;
  env_cmd->add_option("--config", config_path, "Run config (default: the SPEC defaults)")
      ->check(CLI::ExistingFile);
  env_cmd->add_option("--seconds", seconds, "Minimum measuring time per case")
      ->check(CLI::Range(0.1, 600.0));
  std::vector<int> env_num_envs = {16};
  env_cmd->add_option("--num-envs", env_num_envs, "VectorEnv sizes to measure (first: vector_env)")
      ->check(CLI::Range(1, 65536));
  env_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* nn_cmd = app.add_subcommand("nn", "actor/critic inference and PPO update speed");
  double nn_seconds = 2.0;
  nn_cmd->add_option("--seconds", nn_seconds, "Measuring time per case")
      ->check(CLI::Range(0.1, 600.0));
  std::vector<int> nn_threads = {1, 2};
  nn_cmd->add_option("--threads", nn_threads, "Thread counts to measure")->check(CLI::Range(1, 64));
  std::string nn_backend;
  nn_cmd
      ->add_option("--backend", nn_backend,
                   "Kernels of the float conv and linear layers (default: onednn where built)")
      ->check(CLI::IsMember({"eigen", "onednn"}));
  nn_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* tr_cmd = app.add_subcommand("transport",
                                    "DDS trajectory ingest, weight latency, distributed vs serial");
  locus::bench::TransportBenchOptions tr;
  tr.config_path = std::string(LOCUS_SOURCE_DIR) + "/deploy/configs/quick.textproto";
  tr_cmd->add_option("--config", tr.config_path, "Config whose sample sizes are used")
      ->check(CLI::ExistingFile);
  tr_cmd->add_option("--chunks", tr.chunks, "Trajectory chunks to send")
      ->check(CLI::Range(2, 100000));
  tr_cmd->add_option("--versions", tr.weight_versions, "Weights versions per reader count")
      ->check(CLI::Range(1, 10000));
  tr_cmd->add_option("--updates", tr.updates, "Updates per end-to-end run (0: skip it)")
      ->check(CLI::Range(0, 100000));
  tr_cmd->add_option("--actors", tr.actors, "Actor counts of the end-to-end runs")
      ->check(CLI::Range(1, 64));
  tr_cmd->add_option("--domain", tr.domain, "First DDS domain id to use")
      ->check(CLI::Range(0, 200));
  tr_cmd
      ->add_option("--security", tr.security_dir,
                   "Also measure secured (deploy/security/make-certs.sh DIR), in the same run")
      ->check(CLI::ExistingDirectory);
  tr_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* agent_cmd =
      app.add_subcommand("agent", "live agent decision latency over DDS (and in process)");
  std::string agent_config;
  int agent_decisions = 1000, agent_domain = 230;
  agent_cmd
      ->add_option("--config", agent_config, "Config of the model (default: the SPEC defaults)")
      ->check(CLI::ExistingFile);
  agent_cmd->add_option("--decisions", agent_decisions, "Decisions to time")
      ->check(CLI::Range(10, 1000000));
  agent_cmd->add_option("--domain", agent_domain, "DDS domain id")->check(CLI::Range(0, 232));
  agent_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* train_cmd =
      app.add_subcommand("train", "serial training loop env steps/s and its time split");
  locus::bench::TrainBenchOptions train;
  train_cmd->add_option("--config", train.configs, "Run configs, measured in this order")
      ->required()
      ->check(CLI::ExistingFile);
  train_cmd->add_option("--seconds", train.seconds, "Training time per config")
      ->check(CLI::Range(1.0, 36000.0));
  train_cmd->add_option("--threads", train.threads, "Overrides model.threads (0: the config's)")
      ->check(CLI::Range(0, 64));
  train_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* scale_cmd = app.add_subcommand(
      "scale", "a learner, K actors over H hosts and A live agents: what grows with K");
  locus::bench::ScaleBenchOptions scale;
  scale.config_path = std::string(LOCUS_SOURCE_DIR) + "/deploy/configs/quick.textproto";
  scale.learner_bin = LOCUS_LEARNER_BIN;
  scale.actor_bin = LOCUS_ACTOR_BIN;
  scale.agent_bin = LOCUS_AGENT_BIN;
  scale_cmd->add_option("--config", scale.config_path, "The run's problem and networks")
      ->check(CLI::ExistingFile);
  scale_cmd->add_option("--actors", scale.actors, "Actor processes (K)")
      ->check(CLI::Range(1, 1024));
  scale_cmd
      ->add_option("--hosts", scale.hosts,
                   "Hosts (H): 1, shared memory; more, network namespaces over UDP (root)")
      ->check(CLI::Range(1, 64));
  scale_cmd->add_option("--agents", scale.agents, "Live-agent processes on the weights (A)")
      ->check(CLI::Range(0, 1024));
  scale_cmd->add_flag("--discovery-server", scale.discovery_server,
                      "With --hosts 1: UDP on the loopback and a discovery server, not shared "
                      "memory with simple discovery");
  scale_cmd->add_flag("--shm-discovery-server", scale.shm_discovery_server,
                      "With --hosts 1: shared memory for the data and a discovery server on "
                      "127.0.0.1 (profile locus_shm_ds), not simple discovery");
  scale_cmd->add_option("--envs", scale.envs_per_actor, "Environments per actor")
      ->check(CLI::Range(1, 64));
  scale_cmd
      ->add_option("--updates", scale.updates,
                   "Updates measured once every actor is used (and again with stragglers)")
      ->check(CLI::Range(1, 100000));
  auto* mode_opt = scale_cmd->add_option("--mode", "sync (default) or async")
                       ->check(CLI::IsMember({"sync", "async"}));
  scale_cmd
      ->add_option("--stop-actors", scale.stop_actors,
                   "Actors stopped (SIGSTOP) for the straggler phase, then continued")
      ->check(CLI::Range(0, 1024));
  scale_cmd
      ->add_option("--slow-actors", scale.slow_actors,
                   "Actors slowed by a SIGSTOP/SIGCONT duty cycle for the straggler phase")
      ->check(CLI::Range(0, 1024));
  scale_cmd
      ->add_option("--slow-fraction", scale.slow_fraction,
                   "The share of the time a slowed actor may run")
      ->check(CLI::Range(0.01, 1.0));
  scale_cmd
      ->add_option("--slow-period", scale.slow_period_s,
                   "Seconds of a slowed actor's duty cycle (it runs --slow-fraction of it)")
      ->check(CLI::Range(0.05, 60.0));
  scale_cmd->add_option("--domain", scale.domain, "DDS domain id (default 100 + pid % 100)")
      ->check(CLI::Range(0, 232));
  scale_cmd->add_option("--timeout", scale.timeout_s, "Deadline of the whole run, seconds")
      ->check(CLI::PositiveNumber);
  scale_cmd->add_option("--keep", scale.keep_dir, "Keep every process's log in this directory");
  scale_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* soak_cmd = app.add_subcommand(
      "soak", "a distributed run with actors killed at random: every process's memory over time");
  locus::bench::SoakBenchOptions soak;
  soak.config_path = std::string(LOCUS_SOURCE_DIR) + "/deploy/configs/quick.textproto";
  soak_cmd->add_option("--config", soak.config_path, "The run's config")->check(CLI::ExistingFile);
  soak_cmd->add_option("--minutes", soak.minutes, "How long the run goes on")
      ->check(CLI::Range(0.5, 1440.0));
  soak_cmd->add_option("--actors", soak.actors, "Actors the learner spawns")
      ->check(CLI::Range(1, 16));
  soak_cmd->add_option("--kill-every", soak.kill_every_s, "Mean seconds between actor kills")
      ->check(CLI::Range(1.0, 3600.0));
  soak_cmd->add_option("--sample-every", soak.sample_every_s, "Seconds between memory samples")
      ->check(CLI::Range(0.5, 600.0));
  soak_cmd->add_option("--domain", soak.domain, "DDS domain id")->check(CLI::Range(0, 232));
  soak_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* iso_cmd = app.add_subcommand(
      "isolation", "a sync run's pace alone and with another run on the same DDS domain");
  locus::bench::IsolationBenchOptions iso;
  iso.config_path = std::string(LOCUS_SOURCE_DIR) + "/deploy/configs/quick.textproto";
  iso_cmd->add_option("--config", iso.config_path, "Both runs' config")->check(CLI::ExistingFile);
  iso_cmd->add_option("--updates", iso.updates, "Updates of each timed run (2 untimed)")
      ->check(CLI::Range(4, 10000));
  iso_cmd->add_option("--domain", iso.domain, "DDS domain id")->check(CLI::Range(0, 232));
  iso_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  auto* peer_cmd = app.add_subcommand("transport-peer", "(internal) a peer process of `transport`");
  peer_cmd->group("");
  std::string peer_role, peer_out;
  int peer_count = 0, peer_domain = 0;
  peer_cmd->add_option("--role", peer_role)->required();
  peer_cmd->add_option("--config", config_path)->required();
  peer_cmd->add_option("--count", peer_count)->required();
  peer_cmd->add_option("--domain", peer_domain)->required();
  peer_cmd->add_option("--out", peer_out);
  std::string peer_security;
  peer_cmd->add_option("--security", peer_security);
  auto* ar_cmd = app.add_subcommand(
      "allreduce", "learner ranks' gradient sum over MPI (run under mpirun -np R)");
  std::string ar_config;
  int ar_iterations = 200;
  ar_cmd->add_option("--config", ar_config, "Config of the model (default: the SPEC defaults)")
      ->check(CLI::ExistingFile);
  ar_cmd->add_option("--iterations", ar_iterations, "Timed sums of each kind")
      ->check(CLI::Range(10, 100000));
  ar_cmd->add_flag("--json", json_output, "Print JSON (the only output format)");
  CLI11_PARSE(app, argc, argv);
  if (ar_cmd->parsed()) {
#if LOCUS_MPI
    auto out = locus::bench::BenchAllReduce(ar_config, ar_iterations);
    if (!out.ok()) return Fail(out.status().message());
    if (!out->is_null()) std::cout << out->dump(2) << std::endl;
    return 0;
#else
    return Fail("allreduce needs a build with MPI (LOCUS_MPI=ON)");
#endif
  }
  if (agent_cmd->parsed()) {
    std::cout << locus::bench::BenchAgent(agent_config, agent_decisions, agent_domain).dump(2)
              << std::endl;
    return 0;
  }
  if (peer_cmd->parsed())
    return locus::bench::TransportPeer(peer_role, config_path, peer_count, peer_domain, peer_out,
                                       peer_security);
  if (tr_cmd->parsed()) {
    tr.self = "/proc/self/exe";
    char buf[4096];
    const ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
    if (n > 0) tr.self.assign(buf, static_cast<size_t>(n));
    std::cout << locus::bench::BenchTransport(tr).dump(2) << std::endl;
    return 0;
  }
  if (iso_cmd->parsed()) {
    if (sysconf(_SC_NPROCESSORS_ONLN) < 2)
      return Fail("isolation pins each run to a core of its own: it needs 2 cores");
    auto out = locus::bench::BenchIsolation(iso);
    if (!out.ok()) return Fail(out.status().message());
    std::cout << out->dump(2) << std::endl;
    return 0;
  }
  if (scale_cmd->parsed()) {
    scale.async = mode_opt->count() > 0 && mode_opt->as<std::string>() == "async";
    auto out = locus::bench::BenchScale(scale);
    if (!out.ok()) return Fail(out.status().message());
    std::cout << out->dump(2) << std::endl;
    return 0;
  }
  if (soak_cmd->parsed()) {
    auto out = locus::bench::BenchSoak(soak);
    if (!out.ok()) return Fail(out.status().message());
    std::cout << out->dump(2) << std::endl;
    return 0;
  }
  if (train_cmd->parsed()) {
    auto out = locus::bench::BenchTrain(train);
    if (!out.ok()) return Fail(out.status().message());
    std::cout << out->dump(2) << std::endl;
    return 0;
  }
  if (nn_cmd->parsed()) {
    auto out = locus::bench::BenchNn(nn_seconds, nn_threads, nn_backend);
    if (!out.ok()) return Fail(out.status().message());
    std::cout << out->dump(2) << std::endl;
    return 0;
  }

  locus::config::LocusConfig config;
  if (!config_path.empty()) {
    auto loaded = locus::LoadConfigFile(config_path);
    if (!loaded.ok()) return Fail(loaded.status().message());
    config = *loaded;
  }
  auto game = locus::env::Game::Create(config.env());
  if (!game.ok()) return Fail(game.status().message());
  json out = {{"benchmark", "env"},
              {"threads", 1},
              {"grid", {(*game)->height(), (*game)->width()}},
              {"num_agents", (*game)->num_agents()},
              {"window", (*game)->window()},
              {"observations", "actor 9 n n + critic 11 n n + mask, every agent, every step"},
              {"state", BenchState(*game, seconds)},
              {"vector_env", BenchVectorEnv(*game, env_num_envs.front(), seconds)}};
  if (env_num_envs.size() > 1) {
    json all = json::array({out["vector_env"]});
    for (size_t i = 1; i < env_num_envs.size(); ++i)
      all.push_back(BenchVectorEnv(*game, env_num_envs[i], seconds));
    out["vector_envs"] = all;
  }
  std::cout << out.dump(2) << std::endl;
  return 0;
}
