#include "learner/dist/distributed.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>

#include <spdlog/spdlog.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "env/game.h"
#include "idl/topics.h"

namespace locus::learner {
namespace {

using Clock = ChunkIngest::Clock;

// The locus-actor next to this program.
std::string DefaultActorBinary() {
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "locus-actor";
  // build/<preset>/learner/locus-learner -> build/<preset>/actor/locus-actor
  for (const auto& candidate : {self.parent_path() / "locus-actor",
                                self.parent_path().parent_path() / "actor" / "locus-actor"})
    if (std::filesystem::exists(candidate, ec)) return candidate.string();
  return "locus-actor";
}

}  // namespace

StatusOr<std::unique_ptr<DistributedSource>> DistributedSource::Create(
    const DistributedOptions& options) {
  LOCUS_RETURN_IF_ERROR(dds::CheckTransportOptions(options.transport));
  std::unique_ptr<DistributedSource> s(new DistributedSource());
  s->options_ = options;
  return s;
}

DistributedSource::~DistributedSource() {
  if (spawner_) spawner_->StopAll();
}

Status DistributedSource::Attach(spdlog::logger* log, const std::string& run_id,
                                 const config::LocusConfig& config) {
  log_ = log;
  run_id_ = run_id;
  host_ = HostName();
  config_ = config;
  auto game = env::Game::Create(config.env());
  if (!game.ok()) return game.status();
  ChunkExpectation expect;
  expect.run_id = run_id;
  expect.steps = ChunkSteps(config);
  expect.agents = config.env().num_agents();
  expect.actor_obs_size = (*game)->actor_obs_size();
  expect.critic_obs_size = (*game)->critic_obs_size();
  expect.embedding_dim = config.model().autoencoder().embedding_dim();
  expect.actions = env::kNumActions;
  // The first update waits for the actors this learner spawns (Collect starts them), or
  // --min-actors.
  // The learner's memory for experience (docs/DISTRIBUTED.md, "The learner's memory"): chunks
  // wait in the transport's queue (at most max_policy_lag + 2 rollouts' worth, and at least
  // 64 MiB) and then in the ingest's pending list (at most max_policy_lag + 1 rollouts' worth,
  // plus one chunk), whatever the writers send.
  const int64_t lag = config.dist().mode() == config::ASYNC ? config.dist().max_policy_lag() : 0;
  const int64_t rollout_bytes =
      ChunkBytesPerEnvStep(expect) * expect.steps * config.ppo().num_envs();
  const int64_t queue_bytes = std::max<int64_t>((lag + 2) * rollout_bytes, int64_t{64} << 20);
  log_->info(
      "experience memory bound: transport queue {:.0f} MiB + pending {:.0f} MiB (a rollout's "
      "worth of chunks is {:.1f} MiB)",
      queue_bytes / 1048576.0, (lag + 1) * rollout_bytes / 1048576.0, rollout_bytes / 1048576.0);
  ingest_ = ChunkIngest(log, config, std::move(expect),
                        std::max({0, options_.spawn_actors, options_.min_actors}));
  options_.transport.domain = options_.domain >= 0 ? options_.domain : config.dist().domain_id();
  log_->info("DDS profiles: {}", options_.transport.profiles_file.empty()
                                     ? dds::DefaultProfilesFile()
                                     : options_.transport.profiles_file);
  auto transport = LearnerTransport::Create(options_.transport, /*experience=*/true, queue_bytes);
  if (!transport.ok()) return transport.status();
  transport_ = std::move(transport).value();
  log_->info(
      "DDS domain {}, run '{}' (the partition of the run's topics: actors join it with "
      "--run {}, or on their own when it is the domain's only run)",
      options_.transport.domain, options_.transport.run, options_.transport.run);
  return Status::Ok();
}

Status DistributedSource::SpawnActors() {
  std::vector<std::string> args = {
      "--domain",
      std::to_string(options_.transport.domain),
      "--profile",
      options_.transport.participant_profile,
      "--dds-profiles",
      options_.transport.profiles_file.empty() ? dds::DefaultProfilesFile()
                                               : options_.transport.profiles_file,
      "--envs",
      std::to_string(std::max(1, config_.ppo().num_envs() / options_.spawn_actors)),
      "--run",
      options_.transport.run};
  if (const int port = transport_->shm_discovery_port(); port > 0) {
    // Shared memory: the actors also announce themselves on this learner's own discovery port.
    args.push_back("--shm-peer-port");
    args.push_back(std::to_string(port));
  }
  if (options_.transport.tcp_listen_port > 0) {  // the spawned actors connect to this learner
    args.push_back("--tcp-peer");
    args.push_back(fmt::format("127.0.0.1:{}", options_.transport.tcp_listen_port));
  }
  if (!options_.transport.discovery_server.empty()) {
    args.push_back("--discovery-server");
    args.push_back(options_.transport.discovery_server);
  }
  if (!options_.transport.security_dir.empty()) {  // the actors authenticate as `actor`
    args.push_back("--security");
    args.push_back(options_.transport.security_dir);
  }
  spawner_ = std::make_unique<ActorSpawner>(
      options_.actor_binary.empty() ? DefaultActorBinary() : options_.actor_binary, args,
      options_.spawn_actors, (std::filesystem::path(options_.run_dir) / "actors").string());
  LOCUS_RETURN_IF_ERROR(spawner_->Start());
  for (int i = 0; i < spawner_->count(); ++i)
    log_->info("actor {} started (pid {}), log {}/actors/actor-{}.log", i, spawner_->pid(i),
               options_.run_dir, i);
  return Status::Ok();
}

void DistributedSource::PollActors() {
  const auto now = Clock::now();
  if (spawner_)
    for (const ActorSpawner::Event& e : spawner_->Poll()) {
      if (e.new_pid == 0) {
        log_->warn("actor {} (pid {}) died: {}", e.actor_id, e.old_pid, e.how);
        ingest_.ActorDied(e.actor_id);
      } else {
        log_->info("actor {} started (pid {})", e.actor_id, e.new_pid);
      }
    }
  std::vector<idl::v2::ActorHeartbeat> beats;
  transport_->TakeHeartbeats(&beats);
  for (const idl::v2::ActorHeartbeat& hb : beats) ingest_.Heartbeat(hb, now);
  ingest_.ExpireActors(now);
}

StatusOr<bool> DistributedSource::Collect(const model::ModelFile& weights,
                                          actor::RolloutBuffer& out, ScenarioSummary& episodes,
                                          CollectStats& stats) {
  const int64_t version = weights.policy_version();
  LOCUS_RETURN_IF_ERROR(Publish(weights));
  if (!spawner_ && options_.spawn_actors > 0) LOCUS_RETURN_IF_ERROR(SpawnActors());
  const auto start = Clock::now();
  ingest_.BeginCollect(version, start);
  auto last_note = start;
  std::vector<idl::TrajectoryChunk> arrived;
  std::vector<std::string> writers;
  while (true) {
    if (options_.stop && options_.stop->load()) return false;
    PollActors();
    arrived.clear();
    writers.clear();
    transport_->TakeChunks(std::chrono::milliseconds(20), &arrived, &writers);
    for (size_t i = 0; i < arrived.size(); ++i)
      ingest_.Accept(std::move(arrived[i]), Clock::now(), writers[i]);
    if (ingest_.Ready(Clock::now())) break;
    if (Seconds(Clock::now() - last_note) > 10.0) {
      last_note = Clock::now();
      log_->info(
          "waiting for experience of policy v{}: {} live actor(s), {} chunk(s) in hand ({:.0f} s)",
          version, ingest_.live_actors(), ingest_.pending_chunks(), Seconds(last_note - start));
    }
  }
  ingest_.Take(out, episodes, stats);
  if (const int64_t dropped = transport_->dropped_chunks(); dropped > dropped_reported_) {
    log_->warn(
        "{} chunk(s) ({:.1f} MiB) arrived faster than the learner took them and were dropped "
        "at the transport's queue ({} in all): a writer sends more than its quota",
        dropped - dropped_reported_, transport_->dropped_bytes() / 1048576.0, dropped);
    dropped_reported_ = dropped;
  }
  return true;
}

Status DistributedSource::Publish(const model::ModelFile& weights) {
  if (weights.policy_version() == published_) return Status::Ok();
  LOCUS_RETURN_IF_ERROR(transport_->PublishWeights(run_id_, weights.policy_version(),
                                                   nn::SerializeModelFile(weights)));
  published_ = weights.policy_version();
  return Status::Ok();
}

void DistributedSource::Report(const LearnerProgress& p) {
  idl::v2::LearnerStatus st;
  st.schema_version(idl::kStatusSchemaVersion);
  st.run_id(run_id_);
  st.run(options_.transport.run);
  st.host(host_);
  st.pid(::getpid());
  st.state(p.state);
  st.update(p.update);
  st.policy_version(p.policy_version);
  st.env_steps(static_cast<uint64_t>(p.env_steps));
  st.total_env_steps(static_cast<uint64_t>(p.total_env_steps));
  st.env_steps_per_s(p.env_steps_per_s);
  st.eta_s(p.eta_s);
  st.wall_s(p.wall_s);
  st.sent_unix_ms(std::chrono::duration_cast<std::chrono::milliseconds>(
                      std::chrono::system_clock::now().time_since_epoch())
                      .count());
  st.policy_loss(p.policy_loss);
  st.value_loss(p.value_loss);
  st.entropy(p.entropy);
  st.approx_kl(p.approx_kl);
  st.clip_fraction(p.clip_fraction);
  st.train_return(p.train_return);
  st.train_length(p.train_length);
  st.train_success(p.train_success);
  st.eval_env_steps(p.eval_env_steps);
  st.eval_success(p.eval_success);
  st.eval_return(p.eval_return);
  st.eval_success_by_scenario().assign(p.eval_success_by_scenario.begin(),
                                       p.eval_success_by_scenario.end());
  st.eval_length_by_scenario().assign(p.eval_length_by_scenario.begin(),
                                      p.eval_length_by_scenario.end());
  st.eval_return_by_scenario().assign(p.eval_return_by_scenario.begin(),
                                      p.eval_return_by_scenario.end());
  st.actors(ingest_.ActorReports(Clock::now()));
  st.live_actors(static_cast<uint32_t>(ingest_.live_actors()));
  st.chunks_used(static_cast<uint64_t>(ingest_.used()));
  st.chunks_stale(static_cast<uint64_t>(ingest_.stale()));
  st.chunks_rejected(static_cast<uint64_t>(ingest_.rejected()));
  transport_->PublishStatus(st);
}

std::string DistributedSource::Summary() const { return ingest_.Summary(); }

}  // namespace locus::learner
