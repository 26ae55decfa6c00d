#include "learner/dist/chunk_ingest.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include <fmt/format.h>

#include "idl/topics.h"

namespace locus::learner {

ChunkIngest::ChunkIngest(spdlog::logger* log, const config::LocusConfig& config,
                         ChunkExpectation expect, int first_update_actors)
    : log_(log),
      dist_(config.dist()),
      expect_(std::move(expect)),
      first_update_actors_(first_update_actors),
      env_steps_per_update_(int64_t{expect_.steps} * config.ppo().num_envs()) {}

int64_t ChunkIngest::rejected() const {
  int64_t n = 0;
  for (int64_t r : rejects_) n += r;
  return n;
}

void ChunkIngest::BeginCollect(int64_t version, Clock::time_point now) {
  version_ = version;
  // What was kept from the last update may have become too old (sync: any older version, the
  // chunks beyond the last update's rollout's worth).
  const int64_t allowed = dist_.mode() == config::ASYNC ? dist_.max_policy_lag() : 0;
  std::erase_if(pending_, [&](const idl::TrajectoryChunk& c) {
    const bool too_old = version - c.policy_version() > allowed;
    if (too_old) CountStale(c.actor_id());
    return too_old;
  });
  first_chunk_ = pending_.empty() ? Clock::time_point::max() : now;
  collect_start_ = now;
  quorum_at_ = Clock::time_point::max();
}

int64_t ChunkIngest::PendingSteps(int64_t version) const {
  int64_t steps = 0;
  for (const auto& c : pending_)
    if (c.policy_version() == version) steps += ChunkEnvSteps(c, expect_.agents);
  return steps;
}

bool ChunkIngest::Delivered(uint32_t actor, int64_t version) const {
  return std::any_of(pending_.begin(), pending_.end(), [&](const idl::TrajectoryChunk& c) {
    return c.actor_id() == actor && c.policy_version() == version;
  });
}

void ChunkIngest::Reject(ChunkReject reason, const idl::TrajectoryChunk& chunk,
                         const std::string& message) {
  const int64_t n = ++rejects_[static_cast<int>(reason)];
  // Per actor only for actors already known: a flood of chunks that claim new ids grows nothing.
  if (auto p = progress_.find(chunk.actor_id()); p != progress_.end()) {
    ++p->second.rejected;
    p->second.last_reject = fmt::format("{}: {}", ChunkRejectName(reason), message.substr(0, 200));
  }
  if (n <= 5 || n % 100 == 0)
    log_->warn("rejected chunk from actor {} (seq {}, policy v{}): {}: {}{}", chunk.actor_id(),
               chunk.chunk_seq(), chunk.policy_version(), ChunkRejectName(reason), message,
               n > 5 ? fmt::format(" ({} of this kind so far)", n) : "");
}

void ChunkIngest::Accept(idl::TrajectoryChunk chunk, Clock::time_point now,
                         const std::string& writer) {
  if (auto err = ValidateChunk(chunk, expect_)) return Reject(err->reason, chunk, err->message);
  const uint32_t actor = chunk.actor_id();
  // Sequence numbers, per writer: 0 starts an actor's incarnation; anything else must follow
  // the last one.
  const std::string stream = writer.empty() ? fmt::format("actor {}", actor) : writer;
  if (auto it = last_seq_.find(stream); it != last_seq_.end() && chunk.chunk_seq() != 0) {
    // The same number again from the same writer: a retransmission (its acknowledgement was
    // lost, as when a link goes down and comes back), not an error. Dropped and counted.
    if (chunk.chunk_seq() == it->second) {
      if (++duplicates_ <= 5)
        log_->info("actor {}: chunk {} arrived again (a retransmission): dropped", actor,
                   chunk.chunk_seq());
      return;
    }
    if (chunk.chunk_seq() < it->second)
      return Reject(ChunkReject::kOutOfOrder, chunk,
                    fmt::format("chunk_seq {} after {}", chunk.chunk_seq(), it->second));
    if (chunk.chunk_seq() > it->second + 1) {
      lost_ += static_cast<int64_t>(chunk.chunk_seq() - it->second - 1);
      log_->warn("actor {}: chunks {}..{} never arrived", actor, it->second + 1,
                 chunk.chunk_seq() - 1);
    }
  }
  last_seq_[stream] = chunk.chunk_seq();
  live_[actor] = now;
  Progress& p = progress_[actor];
  p.advanced = now;  // a chunk is work done
  p.heard = now;
  p.hung = false;
  p.delivered = std::max(p.delivered, chunk.policy_version());
  if (chunk.policy_version() > version_)
    return Reject(ChunkReject::kFutureVersion, chunk,
                  fmt::format("policy v{} is newer than the learner's v{}", chunk.policy_version(),
                              version_));
  const int64_t lag = version_ - chunk.policy_version();
  const int64_t allowed = dist_.mode() == config::ASYNC ? dist_.max_policy_lag() : 0;
  if (lag > allowed) {
    CountStale(actor);
    return;
  }
  // Bounded memory, whatever the writers send: at most a rollout's worth per version an update
  // may use (sync: 1, async: max_policy_lag + 1) waits here. A chunk beyond that would not be
  // used before it went stale (sync), or only once the older ones were (async): it is stale now.
  int64_t held = 0;
  for (const idl::TrajectoryChunk& c : pending_) held += ChunkEnvSteps(c, expect_.agents);
  if (held >= (allowed + 1) * env_steps_per_update_) {
    CountStale(actor);
    if (++excess_ <= 5 || excess_ % 100 == 0)
      log_->warn(
          "actor {}: chunk {} dropped as stale: {} env steps already wait for the update, the "
          "most a run keeps ({} rollouts' worth; {} dropped so far)",
          actor, chunk.chunk_seq(), held, allowed + 1, excess_);
    return;
  }
  pending_.push_back(std::move(chunk));
}

void ChunkIngest::Heartbeat(const idl::v2::ActorHeartbeat& hb, Clock::time_point now) {
  if (hb.schema_version() != idl::kStatusSchemaVersion) return;
  // An actor that follows another learner's run (one sharing the domain) is not ours: counting
  // it would make every sync update wait for its chunks until the patience runs out. An actor
  // without weights yet (empty run id) is live once it reports this run (its first heartbeat
  // with the weights, or its first chunk): an empty id proves nothing.
  if (hb.run_id().empty()) return;
  if (hb.run_id() != expect_.run_id) {
    if (foreign_.insert(hb.actor_id()).second)
      log_->warn("ignoring actor {} (pid {}): it follows run '{}', not this run {}", hb.actor_id(),
                 hb.pid(), hb.run_id().substr(0, 64), expect_.run_id);
    if (live_.erase(hb.actor_id()) > 0) log_->warn("actor {} left this run", hb.actor_id());
    return;
  }
  foreign_.erase(hb.actor_id());
  Progress& p = progress_[hb.actor_id()];
  if (p.advanced == Clock::time_point() || hb.env_steps() != p.env_steps) {
    if (p.hung) log_->info("actor {} advances again", hb.actor_id());
    p.advanced = now;
    p.hung = false;
  }
  p.env_steps = hb.env_steps();
  p.holds = hb.policy_version();
  p.envs = hb.envs();
  p.host = hb.host().substr(0, 255);
  p.pid = hb.pid();
  p.chunks_sent = hb.chunks_sent();
  p.env_steps_per_s = hb.env_steps_per_s();
  p.heard = now;
  if (p.hung) return;  // beats, but does no work: not live until its env steps advance
  const bool is_new = !live_.count(hb.actor_id());
  live_[hb.actor_id()] = now;
  if (is_new) {
    log_->info("actor {} is live (pid {}, {} envs, policy v{})", hb.actor_id(), hb.pid(), hb.envs(),
               hb.policy_version());
    CheckFit();
  }
}

void ChunkIngest::CheckFit() {
  int64_t envs = 0;
  for (const auto& [id, seen] : live_)
    if (auto p = progress_.find(id); p != progress_.end()) envs += p->second.envs;
  const int64_t steps = envs * expect_.steps;
  if (steps == fitted_steps_ || envs == 0) return;
  fitted_steps_ = steps;
  if (steps > env_steps_per_update_ && dist_.mode() == config::SYNC)
    log_->warn(
        "the {} live actors run {} envs: {} env steps per version, more than a rollout's {} "
        "(ppo.horizon_env_steps): each sync update uses {} and the rest goes stale; give the "
        "actors fewer envs (about {} in all) or raise ppo.horizon_env_steps",
        live_actors(), envs, steps, env_steps_per_update_, env_steps_per_update_,
        env_steps_per_update_ / std::max(1, expect_.steps));
  else if (steps < env_steps_per_update_)
    log_->info(
        "the {} live actors run {} envs: {} env steps per version, less than a rollout's {}: "
        "updates are that much smaller until more actors join",
        live_actors(), envs, steps, env_steps_per_update_);
}

void ChunkIngest::ActorDied(uint32_t actor) {
  live_.erase(actor);
  progress_.erase(actor);
}

void ChunkIngest::ExpireActors(Clock::time_point now) {
  const auto timeout = std::chrono::duration<double>(dist_.actor_timeout_s());
  const auto hung_after = std::chrono::duration<double>(dist_.hung_actor_s());
  for (auto it = live_.begin(); it != live_.end();) {
    if (now - it->second > timeout) {
      log_->warn("actor {} lost: no heartbeat for {:.1f} s", it->first, Seconds(now - it->second));
      it = live_.erase(it);
      continue;
    }
    // Hung: it holds the current weights and owes this version's chunk, but its env steps
    // stand still (its heartbeat thread beats on).
    auto p = progress_.find(it->first);
    if (dist_.hung_actor_s() > 0 && p != progress_.end() && p->second.holds == version_ &&
        p->second.delivered < version_ && now - p->second.advanced > hung_after) {
      log_->warn(
          "actor {} hung: it holds policy v{} but its env steps have not advanced for "
          "{:.1f} s; not waiting for it",
          it->first, version_, Seconds(now - p->second.advanced));
      p->second.hung = true;
      it = live_.erase(it);
      continue;
    }
    ++it;
  }
}

bool ChunkIngest::Ready(Clock::time_point now) {
  if (pending_.empty()) return false;
  if (first_chunk_ == Clock::time_point::max()) first_chunk_ = now;
  // The first update waits for the spawned actors, or --min-actors (within the patience), so
  // that the run starts with the experience of every actor rather than the fastest one's.
  if (!all_spawned_live_) {
    if (live_actors() < first_update_actors_ &&
        Seconds(now - first_chunk_) < dist_.sync_patience_s())
      return false;
    all_spawned_live_ = true;
  }
  if (dist_.mode() == config::ASYNC) {
    int64_t steps = 0;
    for (const auto& c : pending_) steps += ChunkEnvSteps(c, expect_.agents);
    return steps >= env_steps_per_update_;
  }
  // Sync: a rollout's worth of this version, or one chunk of it from every live actor (or the
  // patience ran out), or the stragglers' grace after the quorum ran out.
  if (PendingSteps(version_) >= env_steps_per_update_) return true;
  if (Seconds(now - first_chunk_) > dist_.sync_patience_s()) return true;
  std::vector<uint32_t> owed;
  for (const auto& [id, seen] : live_)
    if (!Delivered(id, version_)) owed.push_back(id);
  if (owed.empty()) return true;
  const int live = live_actors();
  const int quorum = static_cast<int>(std::ceil(dist_.sync_quorum() * live - 1e-9));
  if (live - static_cast<int>(owed.size()) < quorum) return false;
  if (quorum_at_ == Clock::time_point::max()) quorum_at_ = now;
  const double grace = dist_.straggler_grace() * Seconds(quorum_at_ - collect_start_);
  if (Seconds(now - quorum_at_) < grace) return false;
  preempted_ += static_cast<int64_t>(owed.size());
  if (++preemptions_ <= 5 || preemptions_ % 100 == 0) {
    std::string ids;
    for (size_t i = 0; i < owed.size() && i < 8; ++i) ids += fmt::format(" {}", owed[i]);
    log_->info(
        "policy v{}: the update goes ahead without {} straggler(s) (actor{}{}): {} of {} live "
        "actors delivered in {:.2f} s, and the rest had {:.2f} s more (dist.sync_quorum {}, "
        "dist.straggler_grace {}){}",
        version_, owed.size(), ids, owed.size() > 8 ? " ..." : "", live - owed.size(), live,
        Seconds(quorum_at_ - collect_start_), Seconds(now - quorum_at_), dist_.sync_quorum(),
        dist_.straggler_grace(),
        preemptions_ > 5 ? fmt::format(" ({} updates so far)", preemptions_) : "");
  }
  return true;
}

void ChunkIngest::Take(actor::RolloutBuffer& out, ScenarioSummary& episodes, CollectStats& stats) {
  // The chunks to use: sync, all (one version); async, oldest first up to a rollout's worth.
  std::vector<const idl::TrajectoryChunk*> use;
  int64_t steps = 0;
  std::stable_sort(pending_.begin(), pending_.end(), [](const auto& a, const auto& b) {
    return a.policy_version() < b.policy_version();
  });
  for (const auto& c : pending_) {
    if (steps >= env_steps_per_update_) break;
    use.push_back(&c);
    steps += ChunkEnvSteps(c, expect_.agents);
  }
  CombineChunks(use, &out, &episodes);
  stats.env_steps = steps;
  stats.actors = live_actors();
  stats.chunks = static_cast<int>(use.size());
  double lag_sum = 0;
  const int64_t lag_allowed = dist_.mode() == config::ASYNC ? dist_.max_policy_lag() : 0;
  for (const auto* c : use) {
    const int lag = static_cast<int>(version_ - c->policy_version());
    lag_sum += lag;
    stats.lag_max = std::max(stats.lag_max, lag);
    const int64_t n = ++used_per_actor_[c->actor_id()];
    auto [last, first] = last_used_version_.try_emplace(c->actor_id(), c->policy_version());
    if (first) {
      log_->info("actor {}: first chunk used (policy v{}); {} actor(s) have had a chunk used",
                 c->actor_id(), c->policy_version(), used_per_actor_.size());
    } else if (c->policy_version() - last->second > 2 + lag_allowed) {
      log_->info("actor {}: a chunk used again (policy v{}), {} versions after its last ({} used)",
                 c->actor_id(), c->policy_version(), c->policy_version() - last->second, n);
    }
    last->second = c->policy_version();
  }
  stats.lag_mean = lag_sum / static_cast<double>(use.size());
  const int64_t total_rejected = rejected();
  stats.stale = stale_ - stale_reported_;
  stats.rejected = total_rejected - rejected_reported_;
  stale_reported_ = stale_;
  rejected_reported_ = total_rejected;
  used_ += static_cast<int64_t>(use.size());
  pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(use.size()));
}

std::string ChunkIngest::Summary() const {
  std::string used;
  for (const auto& [id, n] : used_per_actor_) used += fmt::format(" actor {}: {},", id, n);
  if (!used.empty()) used.pop_back();
  std::string rejects;
  for (int r = 0; r < kNumChunkRejects; ++r)
    if (rejects_[r] > 0)
      rejects += fmt::format(" {} {},", ChunkRejectName(static_cast<ChunkReject>(r)), rejects_[r]);
  if (!rejects.empty()) rejects.pop_back();
  return fmt::format("chunks used per actor:{}; stale {}; lost {};{}{} rejected:{}",
                     used.empty() ? " none" : used, stale_, lost_,
                     preempted_ > 0 ? fmt::format(" stragglers left behind {} (in {} updates);",
                                                  preempted_, preemptions_)
                                    : "",
                     duplicates_ > 0 ? fmt::format(" duplicates {};", duplicates_) : "",
                     rejects.empty() ? " none" : rejects);
}

void ChunkIngest::CountStale(uint32_t actor) {
  ++stale_;
  if (auto p = progress_.find(actor); p != progress_.end()) ++p->second.stale;
}

std::vector<idl::v2::ActorReport> ChunkIngest::ActorReports(Clock::time_point now) const {
  std::vector<idl::v2::ActorReport> out;
  for (const auto& [id, p] : progress_) {
    if (out.size() >= kMaxActorReports) break;
    idl::v2::ActorReport r;
    r.actor_id(id);
    r.host(p.host);
    r.pid(p.pid);
    r.envs(p.envs);
    r.live(live_.count(id) > 0);
    r.hung(p.hung);
    r.policy_version(p.holds);
    r.env_steps(p.env_steps);
    r.env_steps_per_s(p.env_steps_per_s);
    r.chunks_sent(p.chunks_sent);
    const auto used = used_per_actor_.find(id);
    r.chunks_used(static_cast<uint64_t>(used == used_per_actor_.end() ? 0 : used->second));
    r.chunks_stale(static_cast<uint64_t>(p.stale));
    r.chunks_rejected(static_cast<uint64_t>(p.rejected));
    r.last_reject(p.last_reject);
    r.heard_s_ago(p.heard == Clock::time_point() ? -1.0 : Seconds(now - p.heard));
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace locus::learner
