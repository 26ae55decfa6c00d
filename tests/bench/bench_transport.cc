#include "tests/bench/bench_transport.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fmt/format.h>

#include "actor/chunk_writer.h"
#include "actor/model_factory.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "env/game.h"
#include "idl/dds.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "learner/dist/chunk.h"
#include "learner/dist/distributed.h"
#include "learner/pretrain/cae_pretrain.h"
#include "learner/training/trainer.h"

extern char** environ;

namespace locus::bench {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch())
      .count();
}

config::LocusConfig LoadOrDie(const std::string& path) {
  auto c = LoadConfigFile(path);
  if (!c.ok()) {
    std::fprintf(stderr, "locus-bench: %s\n", c.status().message().c_str());
    std::exit(2);
  }
  return *c;
}

// A chunk of the config's real shapes: one actor with ppo.num_envs / 2 envs (the --spawn-actors 2
// split).
idl::TrajectoryChunk RealChunk(const config::LocusConfig& config) {
  auto game = env::Game::Create(config.env());
  actor::RolloutBuffer b;
  const int envs = std::max(1, config.ppo().num_envs() / 2);
  b.Resize(ChunkSteps(config), envs * config.env().num_agents(), (*game)->actor_obs_size(),
           (*game)->critic_obs_size(), config.model().autoencoder().embedding_dim(),
           env::kNumActions);
  std::fill(b.masks.begin(), b.masks.end(), 1);
  std::fill(b.log_probs.begin(), b.log_probs.end(), -2.0f);
  idl::TrajectoryChunk c;
  actor::ToChunk(b, {}, actor::ChunkMeta{1, "bench", 0, 0}, &c);
  return c;
}

std::string RealWeights(const config::LocusConfig& config) {
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = config;
  return nn::SerializeModelFile(file);
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
}

// The learner's side of ingest: one reader, a writer process sends `chunks` chunks.
// The peer's arguments for security (none without).
std::vector<std::string> SecurityArgs(const std::string& security) {
  if (security.empty()) return {};
  return {"--security", security};
}

json BenchIngest(const TransportBenchOptions& o, const config::LocusConfig& config,
                 const fs::path& dir, const std::string& security) {
  dds::TransportOptions t;
  t.domain = o.domain;
  t.security_dir = security;
  t.security_role = "learner";
  auto p = dds::Participant::Create(t);
  if (!p.ok()) return {{"error", p.status().message()}};
  auto topic = (*p)->Topic<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic);
  auto reader = (*p)->Reader(*topic, dds::kTrajectoryReaderProfile);
  if (!reader.ok()) return {{"error", reader.status().message()}};
  const idl::TrajectoryChunk sample = RealChunk(config);
  idl::TrajectoryChunkPubSubType type;
  const double bytes = type.getSerializedSizeProvider(const_cast<idl::TrajectoryChunk*>(&sample))();
  std::vector<std::string> args = {
      o.self,     "transport-peer",        "--role",  "chunk-writer",
      "--config", o.config_path,           "--count", std::to_string(o.chunks),
      "--domain", std::to_string(o.domain)};
  for (const std::string& a : SecurityArgs(security)) args.push_back(a);
  const pid_t writer = SpawnProcess(args, (dir / "writer.log").string());
  int got = 0;
  Clock::time_point first{}, last{};
  idl::TrajectoryChunk c;
  dds::fdds::SampleInfo info;
  const auto deadline = Clock::now() + std::chrono::seconds(120);
  while (got < o.chunks && Clock::now() < deadline) {
    (*reader)->wait_for_unread_message(eprosima::fastrtps::Duration_t(0.2));
    while ((*reader)->take_next_sample(&c, &info) == ReturnCode_t::RETCODE_OK)
      if (info.valid_data) {
        if (got == 0) first = Clock::now();
        last = Clock::now();
        ++got;
      }
  }
  waitpid(writer, nullptr, 0);
  // The first chunk only starts the clock (it also pays the segment's first touch).
  const double s = std::chrono::duration<double>(last - first).count();
  const int counted = got - 1;
  return {{"chunk_bytes", bytes},
          {"chunk_samples", sample.steps() * sample.streams()},
          {"chunks_sent", o.chunks},
          {"chunks_received", got},
          {"seconds", s},
          {"chunks_per_s", counted > 0 ? counted / s : 0.0},
          {"mb_per_s", counted > 0 ? counted * bytes / s / 1e6 : 0.0}};
}

// Weights to `readers` processes: one-way latency (write to received, CLOCK_MONOTONIC shared by
// the processes) of each version, waiting for every reader before the next.
json BenchWeights(const TransportBenchOptions& o, const config::LocusConfig& config, int readers,
                  const fs::path& dir, const std::string& security) {
  dds::TransportOptions t;
  t.domain = o.domain + readers;  // apart from the other cases
  t.security_dir = security;
  t.security_role = "learner";
  auto p = dds::Participant::Create(t);
  if (!p.ok()) return {{"error", p.status().message()}};
  auto topic = (*p)->Topic<idl::WeightsPubSubType>(idl::kWeightsTopic);
  auto writer = (*p)->Writer(*topic, dds::kWeightsWriterProfile);
  if (!writer.ok()) return {{"error", writer.status().message()}};
  const std::string model = RealWeights(config);
  std::vector<pid_t> pids;
  std::vector<fs::path> outs;
  for (int r = 0; r < readers; ++r) {
    outs.push_back(dir / fmt::format("reader{}_{}.txt", readers, r));
    fs::remove(outs.back());
    std::vector<std::string> args = {o.self,     "transport-peer",
                                     "--role",   "weights-reader",
                                     "--config", o.config_path,
                                     "--count",  std::to_string(o.weight_versions + 1),
                                     "--domain", std::to_string(t.domain),
                                     "--out",    outs.back().string()};
    for (const std::string& a : SecurityArgs(security)) args.push_back(a);
    pids.push_back(SpawnProcess(args, (dir / fmt::format("reader{}_{}.log", readers, r)).string()));
  }
  dds::WaitUntil([&] { return dds::MatchedReaders(*writer) >= readers; }, std::chrono::seconds(30));
  auto received = [&](int version) {
    std::vector<int64_t> times;
    for (const fs::path& f : outs) {
      std::ifstream in(f);
      int v = 0;
      int64_t ns = 0;
      int64_t at = -1;
      while (in >> v >> ns)
        if (v == version) at = ns;
      if (at < 0) return std::vector<int64_t>{};
      times.push_back(at);
    }
    return times;
  };
  std::vector<double> all_ms, last_ms;
  idl::Weights w;
  w.schema_version(idl::kSchemaVersion);
  w.run_id("bench");
  w.model().assign(model.begin(), model.end());
  for (int v = 0; v <= o.weight_versions; ++v) {
    w.policy_version(v);
    const int64_t sent = NowNs();
    (*writer)->write(&w);
    std::vector<int64_t> times;
    dds::WaitUntil(
        [&] {
          times = received(v);
          return !times.empty();
        },
        std::chrono::seconds(10));
    if (v == 0 || times.empty()) continue;  // version 0 warms the segment
    int64_t latest = 0;
    for (int64_t t_ns : times) {
      all_ms.push_back((t_ns - sent) / 1e6);
      latest = std::max(latest, t_ns);
    }
    last_ms.push_back((latest - sent) / 1e6);
  }
  for (pid_t pid : pids) {
    kill(pid, SIGTERM);
    waitpid(pid, nullptr, 0);
  }
  return {{"readers", readers},
          {"weights_bytes", model.size()},
          {"versions", last_ms.size()},
          {"latency_ms_p50", Percentile(all_ms, 0.5)},
          {"latency_ms_p99", Percentile(all_ms, 0.99)},
          {"all_readers_ms_p50", Percentile(last_ms, 0.5)},
          {"all_readers_ms_max", Percentile(last_ms, 1.0)}};
}

// Training env steps per second (collection + updates, from train.csv's elapsed training time),
// serial and distributed with K spawned actors, the same config and updates.
json BenchEndToEnd(const TransportBenchOptions& o, config::LocusConfig config,
                   const fs::path& dir) {
  auto game = env::Game::Create(config.env());
  auto cae = learner::PretrainAutoencoder(config, *game, nullptr);
  if (!cae.ok()) return {{"error", cae.status().message()}};
  model::ModelFile enc;
  *enc.add_networks() = nn::ExportNetwork("layout_encoder", *cae->encoder);
  *enc.mutable_config() = config;
  const std::string enc_path = (dir / "encoder.pb").string();
  if (!nn::WriteModelFile(enc_path, enc).ok()) return {{"error", "cannot write the encoder"}};
  config.mutable_train()->set_encoder_file(enc_path);
  config.mutable_train()->set_total_env_steps(1'000'000'000'000);
  config.mutable_eval()->set_interval_env_steps(1'000'000'000'000);  // no evaluations in the way
  auto sps_of = [&](const fs::path& run) -> double {
    std::ifstream in(run / "train.csv");
    std::string line, last;
    while (std::getline(in, line)) last = line;
    std::vector<std::string> cells;
    std::stringstream ls(last);
    for (std::string cell; std::getline(ls, cell, ',');) cells.push_back(cell);
    if (cells.size() < 5) return 0.0;
    return std::stod(cells[1]) / std::stod(cells[4]);  // env_steps / seconds
  };
  json out = {{"updates", o.updates}, {"threads", config.model().threads()}};
  {
    learner::TrainerOptions t;
    t.run_dir = (dir / "serial").string();
    t.stop_after_updates = o.updates;
    t.log_to_stderr = false;
    auto r = learner::TrainSerial(&config, t);
    if (!r.ok()) return {{"error", r.status().message()}};
    out["serial_env_steps_per_s"] = sps_of(t.run_dir);
  }
  for (int k : o.actors) {
    learner::TrainerOptions t;
    t.run_dir = (dir / fmt::format("dist{}", k)).string();
    t.stop_after_updates = o.updates;
    t.log_to_stderr = false;
    learner::DistributedOptions d;
    d.domain = o.domain + 10 + k;
    d.spawn_actors = k;
    d.actor_binary = LOCUS_ACTOR_BIN;
    d.run_dir = t.run_dir;
    auto source = learner::DistributedSource::Create(d);
    if (!source.ok()) return {{"error", source.status().message()}};
    t.source = source->get();
    auto r = learner::TrainSerial(&config, t);
    if (!r.ok()) return {{"error", r.status().message()}};
    const double sps = sps_of(t.run_dir);
    out[fmt::format("distributed_{}_actors_env_steps_per_s", k)] = sps;
    out[fmt::format("distributed_{}_actors_vs_serial", k)] =
        sps / out["serial_env_steps_per_s"].get<double>();
  }
  return out;
}

}  // namespace

pid_t SpawnProcess(const std::vector<std::string>& args, const std::string& log) {
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, log.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  return pid;
}

int TransportPeer(const std::string& role, const std::string& config_path, int count, int domain,
                  const std::string& out_path, const std::string& security_dir) {
  const config::LocusConfig config = LoadOrDie(config_path);
  dds::TransportOptions t;
  t.domain = domain;
  t.security_dir = security_dir;
  t.security_role = "actor";
  auto p = dds::Participant::Create(t);
  if (!p.ok()) return 2;
  if (role == "chunk-writer") {
    auto topic = (*p)->Topic<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic);
    auto writer = (*p)->Writer(*topic, dds::kTrajectoryWriterProfile);
    if (!writer.ok() ||
        !dds::WaitUntil([&] { return dds::MatchedReaders(*writer) > 0; }, std::chrono::seconds(30)))
      return 3;
    idl::TrajectoryChunk c = RealChunk(config);
    // As an actor writes: one chunk in flight (ActorTransport::WriteChunk).
    for (int i = 0; i < count; ++i) {
      c.chunk_seq(static_cast<uint64_t>(i));
      (*writer)->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(10, 0));
      (*writer)->write(&c);
    }
    // Until the reader has acknowledged everything.
    (*writer)->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(60, 0));
    return 0;
  }
  if (role == "weights-reader") {
    auto topic = (*p)->Topic<idl::WeightsPubSubType>(idl::kWeightsTopic);
    auto reader = (*p)->Reader(*topic, dds::kWeightsReaderProfile);
    if (!reader.ok()) return 3;
    std::ofstream out(out_path);
    idl::Weights w;
    dds::fdds::SampleInfo info;
    for (int got = 0; got < count;) {
      (*reader)->wait_for_unread_message(eprosima::fastrtps::Duration_t(1.0));
      while ((*reader)->take_next_sample(&w, &info) == ReturnCode_t::RETCODE_OK)
        if (info.valid_data) {
          out << w.policy_version() << " " << NowNs() << "\n" << std::flush;
          ++got;
        }
    }
    return 0;
  }
  return 2;
}

json BenchTransport(const TransportBenchOptions& o) {
  const config::LocusConfig config = LoadOrDie(o.config_path);
  const fs::path dir =
      fs::temp_directory_path() / fmt::format("locus_bench_transport_{}", ::getpid());
  fs::remove_all(dir);
  fs::create_directories(dir);
  json out = {{"benchmark", "transport"},
              {"config", o.config_path},
              {"profile", "locus_shm (one host, shared memory, 64 MiB segment)"},
              {"ingest", BenchIngest(o, config, dir, "")},
              {"weights", json::array({BenchWeights(o, config, 1, dir, ""),
                                       BenchWeights(o, config, 4, dir, "")})}};
  if (!o.security_dir.empty()) {
    // The same cases secured (the learner's side as `learner`, the peers as `actor`).
    json secured = {{"security_dir", o.security_dir},
                    {"ingest", BenchIngest(o, config, dir, o.security_dir)},
                    {"weights", json::array({BenchWeights(o, config, 1, dir, o.security_dir),
                                             BenchWeights(o, config, 4, dir, o.security_dir)})}};
    const auto ratio = [](const json& a, const json& b, const char* key) {
      return a.contains(key) && b.contains(key) && b[key].get<double>() > 0
                 ? a[key].get<double>() / b[key].get<double>()
                 : 0.0;
    };
    secured["ingest_mb_per_s_vs_unsecured"] = ratio(secured["ingest"], out["ingest"], "mb_per_s");
    out["secured"] = secured;
  }
  if (o.updates > 0) out["end_to_end"] = BenchEndToEnd(o, config, dir);
  fs::remove_all(dir);
  return out;
}

}  // namespace locus::bench
