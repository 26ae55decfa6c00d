#include "learner/distributed.h"

#include <unistd.h>

#include <algorithm>
#include <filesystem>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "common/config.h"
#include "common/nn/model_io.h"
#include "env/game.h"
#include "idl/topics.h"

namespace locus::learner {
namespace {

double Seconds(std::chrono::steady_clock::duration d) { return std::chrono::duration<double>(d).count(); }

// The locus-actor next to this program.
std::string DefaultActorBinary() {
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "locus-actor";
  // build/<preset>/learner/locus-learner -> build/<preset>/actor/locus-actor
  for (const auto& candidate : {self.parent_path() / "locus-actor", self.parent_path().parent_path() / "actor" / "locus-actor"})
    if (std::filesystem::exists(candidate, ec)) return candidate.string();
  return "locus-actor";
}

}  // namespace

StatusOr<std::unique_ptr<DistributedSource>> DistributedSource::Create(const DistributedOptions& options) {
  LOCUS_RETURN_IF_ERROR(dds::CheckTransportOptions(options.transport));
  std::unique_ptr<DistributedSource> s(new DistributedSource());
  s->options_ = options;
  return s;
}

DistributedSource::~DistributedSource() {
  if (spawner_) spawner_->StopAll();
}

Status DistributedSource::Attach(spdlog::logger* log, const std::string& run_id, const config::LocusConfig& config) {
  log_ = log;
  run_id_ = run_id;
  config_ = config;
  auto game = env::Game::Create(config.env());
  if (!game.ok()) return game.status();
  expect_.run_id = run_id;
  expect_.steps = ChunkSteps(config);
  expect_.agents = config.env().num_agents();
  expect_.actor_obs_size = (*game)->actor_obs_size();
  expect_.critic_obs_size = (*game)->critic_obs_size();
  expect_.embedding_dim = config.model().autoencoder().embedding_dim();
  expect_.actions = env::kNumActions;
  env_steps_per_update_ = int64_t{expect_.steps} * config.ppo().num_envs();
  options_.transport.domain = options_.domain >= 0 ? options_.domain : config.dist().domain_id();
  auto transport = LearnerTransport::Create(options_.transport);
  if (!transport.ok()) return transport.status();
  transport_ = std::move(transport).value();
  return Status::Ok();
}

int64_t DistributedSource::TotalRejected() const {
  int64_t n = 0;
  for (int64_t r : rejects_) n += r;
  return n;
}

Status DistributedSource::SpawnActors() {
  std::vector<std::string> args = {"--domain", std::to_string(options_.transport.domain),
                                   "--profile", options_.transport.participant_profile,
                                   "--dds-profiles", options_.transport.profiles_file.empty()
                                                         ? dds::DefaultProfilesFile()
                                                         : options_.transport.profiles_file,
                                   "--envs", std::to_string(std::max(1, config_.ppo().num_envs() / options_.spawn_actors))};
  if (!options_.transport.discovery_server.empty()) {
    args.push_back("--discovery-server");
    args.push_back(options_.transport.discovery_server);
  }
  spawner_ = std::make_unique<ActorSpawner>(options_.actor_binary.empty() ? DefaultActorBinary() : options_.actor_binary,
                                            args, options_.spawn_actors,
                                            (std::filesystem::path(options_.run_dir) / "actors").string());
  LOCUS_RETURN_IF_ERROR(spawner_->Start());
  for (int i = 0; i < spawner_->count(); ++i)
    log_->info("actor {} started (pid {}), log {}/actors/actor-{}.log", i, spawner_->pid(i), options_.run_dir, i);
  return Status::Ok();
}

void DistributedSource::Reject(ChunkReject reason, const idl::TrajectoryChunk& chunk, const std::string& message) {
  const int64_t n = ++rejects_[static_cast<int>(reason)];
  if (n <= 5 || n % 100 == 0)
    log_->warn("rejected chunk from actor {} (seq {}, policy v{}): {}: {}{}", chunk.actor_id(), chunk.chunk_seq(),
               chunk.policy_version(), ChunkRejectName(reason), message,
               n > 5 ? fmt::format(" ({} of this kind so far)", n) : "");
}

void DistributedSource::Accept(idl::TrajectoryChunk chunk, int64_t version) {
  if (auto err = ValidateChunk(chunk, expect_)) return Reject(err->reason, chunk, err->message);
  const uint32_t actor = chunk.actor_id();
  // Sequence numbers: 0 starts an actor's incarnation; anything else must follow the last one.
  if (auto it = last_seq_.find(actor); it != last_seq_.end() && chunk.chunk_seq() != 0) {
    if (chunk.chunk_seq() <= it->second)
      return Reject(ChunkReject::kOutOfOrder, chunk,
                    fmt::format("chunk_seq {} after {}", chunk.chunk_seq(), it->second));
    if (chunk.chunk_seq() > it->second + 1) {
      lost_ += static_cast<int64_t>(chunk.chunk_seq() - it->second - 1);
      log_->warn("actor {}: chunks {}..{} never arrived", actor, it->second + 1, chunk.chunk_seq() - 1);
    }
  }
  last_seq_[actor] = chunk.chunk_seq();
  live_[actor] = Clock::now();
  if (chunk.policy_version() > version)
    return Reject(ChunkReject::kFutureVersion, chunk,
                  fmt::format("policy v{} is newer than the learner's v{}", chunk.policy_version(), version));
  const int64_t lag = version - chunk.policy_version();
  const int64_t allowed = config_.dist().mode() == config::ASYNC ? config_.dist().max_policy_lag() : 0;
  if (lag > allowed) {
    ++stale_;
    return;
  }
  pending_.push_back(std::move(chunk));
}

void DistributedSource::PollActors() {
  const auto now = Clock::now();
  if (spawner_)
    for (const ActorSpawner::Event& e : spawner_->Poll()) {
      if (e.new_pid == 0) {
        log_->warn("actor {} (pid {}) died: {}", e.actor_id, e.old_pid, e.how);
        live_.erase(e.actor_id);
      } else {
        log_->info("actor {} started (pid {})", e.actor_id, e.new_pid);
      }
    }
  std::vector<idl::ActorHeartbeat> beats;
  transport_->TakeHeartbeats(&beats);
  for (const idl::ActorHeartbeat& hb : beats) {
    if (hb.schema_version() != idl::kSchemaVersion) continue;
    // An actor that follows another learner's run (one sharing the domain) is not ours: counting
    // it would make every sync update wait for its chunks until the patience runs out. An actor
    // without weights yet (empty run id) is about to join this run.
    if (!hb.run_id().empty() && hb.run_id() != run_id_) {
      if (foreign_.insert(hb.actor_id()).second)
        log_->warn("ignoring actor {} (pid {}): it follows run '{}', not this run {}", hb.actor_id(), hb.pid(),
                   hb.run_id().substr(0, 64), run_id_);
      if (live_.erase(hb.actor_id()) > 0) log_->warn("actor {} left this run", hb.actor_id());
      continue;
    }
    foreign_.erase(hb.actor_id());
    const bool is_new = !live_.count(hb.actor_id());
    live_[hb.actor_id()] = now;
    if (is_new)
      log_->info("actor {} is live (pid {}, {} envs, policy v{})", hb.actor_id(), hb.pid(), hb.envs(),
                 hb.policy_version());
  }
  const auto timeout = std::chrono::duration<double>(config_.dist().actor_timeout_s());
  for (auto it = live_.begin(); it != live_.end();) {
    if (now - it->second > timeout) {
      log_->warn("actor {} lost: no heartbeat for {:.1f} s", it->first, Seconds(now - it->second));
      it = live_.erase(it);
    } else {
      ++it;
    }
  }
}

bool DistributedSource::Ready(Clock::time_point first_chunk) {
  if (pending_.empty()) return false;
  // The first update waits for the spawned actors, or --min-actors (within the patience), so
  // that the run starts with the experience of every actor rather than the fastest one's.
  const int need = std::max(spawner_ ? spawner_->count() : 0, options_.min_actors);
  if (!all_spawned_live_) {
    if (static_cast<int>(live_.size()) < need &&
        Seconds(Clock::now() - first_chunk) < config_.dist().sync_patience_s())
      return false;
    all_spawned_live_ = true;
  }
  if (config_.dist().mode() == config::ASYNC) {
    int64_t steps = 0;
    for (const auto& c : pending_) steps += ChunkEnvSteps(c, expect_.agents);
    return steps >= env_steps_per_update_;
  }
  // Sync: one chunk of this version from every live actor (or the patience ran out).
  if (Seconds(Clock::now() - first_chunk) > config_.dist().sync_patience_s()) return true;
  for (const auto& [id, seen] : live_) {
    const bool delivered = std::any_of(pending_.begin(), pending_.end(),
                                       [&](const idl::TrajectoryChunk& c) { return c.actor_id() == id; });
    if (!delivered) return false;
  }
  return true;
}

StatusOr<bool> DistributedSource::Collect(const model::ModelFile& weights, actor::RolloutBuffer& out,
                                          ScenarioSummary& episodes, CollectStats& stats) {
  const int64_t version = weights.policy_version();
  LOCUS_RETURN_IF_ERROR(Publish(weights));
  if (!spawner_ && options_.spawn_actors > 0) LOCUS_RETURN_IF_ERROR(SpawnActors());
  // Async: what was kept from the last update may have become too old.
  if (config_.dist().mode() == config::ASYNC) {
    const auto old = pending_.size();
    std::erase_if(pending_, [&](const idl::TrajectoryChunk& c) {
      return version - c.policy_version() > config_.dist().max_policy_lag();
    });
    stale_ += static_cast<int64_t>(old - pending_.size());
  }
  const auto start = Clock::now();
  auto first_chunk = pending_.empty() ? Clock::time_point::max() : start;
  auto last_note = start;
  std::vector<idl::TrajectoryChunk> arrived;
  while (true) {
    if (options_.stop && options_.stop->load()) return false;
    PollActors();
    arrived.clear();
    transport_->TakeChunks(std::chrono::milliseconds(20), &arrived);
    for (auto& c : arrived) Accept(std::move(c), version);
    if (!pending_.empty() && first_chunk == Clock::time_point::max()) first_chunk = Clock::now();
    if (Ready(first_chunk)) break;
    if (Seconds(Clock::now() - last_note) > 10.0) {
      last_note = Clock::now();
      log_->info("waiting for experience of policy v{}: {} live actor(s), {} chunk(s) in hand ({:.0f} s)", version,
                 live_.size(), pending_.size(), Seconds(last_note - start));
    }
  }
  // The chunks to use: sync, all (one version); async, oldest first up to a rollout's worth.
  std::vector<const idl::TrajectoryChunk*> use;
  int64_t steps = 0;
  std::stable_sort(pending_.begin(), pending_.end(), [](const auto& a, const auto& b) {
    return a.policy_version() < b.policy_version();
  });
  for (const auto& c : pending_) {
    use.push_back(&c);
    steps += ChunkEnvSteps(c, expect_.agents);
    if (config_.dist().mode() == config::ASYNC && steps >= env_steps_per_update_) break;
  }
  CombineChunks(use, &out, &episodes);
  stats.env_steps = steps;
  stats.actors = static_cast<int>(live_.size());
  stats.chunks = static_cast<int>(use.size());
  double lag_sum = 0;
  for (const auto* c : use) {
    const int lag = static_cast<int>(version - c->policy_version());
    lag_sum += lag;
    stats.lag_max = std::max(stats.lag_max, lag);
    ++used_per_actor_[c->actor_id()];
  }
  stats.lag_mean = lag_sum / static_cast<double>(use.size());
  const int64_t rejected = TotalRejected();
  stats.stale = stale_ - stale_reported_;
  stats.rejected = rejected - rejected_reported_;
  stale_reported_ = stale_;
  rejected_reported_ = rejected;
  used_ += static_cast<int64_t>(use.size());
  pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(use.size()));
  return true;
}

Status DistributedSource::Publish(const model::ModelFile& weights) {
  if (weights.policy_version() == published_) return Status::Ok();
  LOCUS_RETURN_IF_ERROR(transport_->PublishWeights(run_id_, weights.policy_version(), nn::SerializeModelFile(weights)));
  published_ = weights.policy_version();
  return Status::Ok();
}

void DistributedSource::Report(const LearnerProgress& p) {
  idl::LearnerStatus st;
  st.schema_version(idl::kSchemaVersion);
  st.run_id(run_id_);
  st.update(p.update);
  st.policy_version(p.policy_version);
  st.env_steps(static_cast<uint64_t>(p.env_steps));
  st.env_steps_per_s(p.env_steps_per_s);
  st.policy_loss(p.policy_loss);
  st.value_loss(p.value_loss);
  st.entropy(p.entropy);
  st.approx_kl(p.approx_kl);
  st.eval_success(p.eval_success);
  st.eval_return(p.eval_return);
  st.live_actors(static_cast<uint32_t>(live_.size()));
  st.chunks_used(static_cast<uint64_t>(used_));
  st.chunks_stale(static_cast<uint64_t>(stale_));
  st.chunks_rejected(static_cast<uint64_t>(TotalRejected()));
  transport_->PublishStatus(st);
}

std::string DistributedSource::Summary() const {
  std::string used;
  for (const auto& [id, n] : used_per_actor_) used += fmt::format(" actor {}: {},", id, n);
  if (!used.empty()) used.pop_back();
  std::string rejected;
  for (int r = 0; r < kNumChunkRejects; ++r)
    if (rejects_[r] > 0) rejected += fmt::format(" {} {},", ChunkRejectName(static_cast<ChunkReject>(r)), rejects_[r]);
  if (!rejected.empty()) rejected.pop_back();
  return fmt::format("chunks used per actor:{}; stale {}; lost {}; rejected:{}", used.empty() ? " none" : used,
                     stale_, lost_, rejected.empty() ? " none" : rejected);
}

}  // namespace locus::learner
