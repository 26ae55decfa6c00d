// The distributed learner's rules for the experience it receives (docs/DISTRIBUTED.md), apart
// from any DDS participant: every trajectory chunk is validated (learner/chunk.h), checked
// against its actor's sequence numbers and the learner's policy version, and then pending, stale
// or rejected (rejects counted and logged by reason); heartbeats of this run keep actors live;
// Ready says when an update may start and Take hands it the chunks its mode allows, never more
// than a rollout's worth of env steps (H), whatever the number of actors:
//   sync   chunks of the current version only (strictly on-policy): a rollout's worth, or one
//          from every live actor when together they deliver less;
//   async  chunks at most dist.max_policy_lag versions old, until a rollout's worth of env steps.
// An actor is live once it reports this run's id (in a heartbeat or a chunk) and while it is
// heard of; one that holds the current version but whose env steps stop advancing is hung
// (dist.hung_actor_s) and is not waited for.
// Every decision that depends on time takes `now`, so that the patience and the heartbeat
// time-out can be tested without waiting. DistributedSource (learner/distributed.h) feeds it
// from the transport.
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <spdlog/logger.h>

#include "actor/rollout.h"
#include "common/proto/config.pb.h"
#include "idl/locus.h"
#include "learner/dist/chunk.h"
#include "learner/eval/evaluate.h"
#include "learner/training/trainer.h"

namespace locus::learner {

// A steady-clock duration in seconds (the ingest's and the distributed learner's timers).
inline double Seconds(std::chrono::steady_clock::duration d) {
  return std::chrono::duration<double>(d).count();
}

class ChunkIngest {
 public:
  using Clock = std::chrono::steady_clock;

  // Counts nothing and takes nothing; only a placeholder until the run is known.
  ChunkIngest() = default;
  // `expect` is what every chunk of the run must be (its run id included); the first update
  // waits for `first_update_actors` live actors (within dist.sync_patience_s); a rollout's worth
  // is expect.steps x ppo.num_envs env steps. Logs go to `log`, which must outlive this.
  ChunkIngest(spdlog::logger* log, const config::LocusConfig& config, ChunkExpectation expect,
              int first_update_actors);

  // Starts collecting for the update of policy `version`: async drops (and counts as stale) the
  // pending chunks that have become too old for it.
  void BeginCollect(int64_t version, Clock::time_point now);
  // One chunk as it arrived: pending, stale or rejected. An accepted sequence number (even of a
  // chunk that turns out stale or from the future) keeps its actor live. `writer` is the DDS
  // identity (GUID) of the writer it came from: sequence numbers are followed per writer, so
  // that a writer that claims another actor's id cannot make that actor's chunks look out of
  // order. Empty: per actor id.
  void Accept(idl::TrajectoryChunk chunk, Clock::time_point now, const std::string& writer = {});
  // One heartbeat: an actor of this run is live as of `now` (unless hung and still not
  // advancing); one without weights yet (empty run id) is not live yet; one of another run is
  // ignored and leaves the live set.
  void Heartbeat(const idl::v2::ActorHeartbeat& heartbeat, Clock::time_point now);
  // The actor's process is gone (the spawner saw it die).
  void ActorDied(uint32_t actor);
  // Drops the actors not heard of for dist.actor_timeout_s, and the hung ones: those that hold
  // the current version, have not delivered a chunk of it, and whose env steps have not
  // advanced for dist.hung_actor_s.
  void ExpireActors(Clock::time_point now);
  // Whether the update may start. The patience counts from the first call that finds a chunk
  // in hand.
  bool Ready(Clock::time_point now);
  // The chunks the update uses, oldest versions first (sync: all of the current one) and in
  // the order they arrived, up to a rollout's worth; combined into `out`, with their finished
  // episodes and the stats since the last Take; the rest stays pending (sync: and goes stale
  // with the next version). Only after Ready.
  void Take(actor::RolloutBuffer& out, ScenarioSummary& episodes, CollectStats& stats);

  int live_actors() const { return static_cast<int>(live_.size()); }
  int pending_chunks() const { return static_cast<int>(pending_.size()); }
  int64_t used() const { return used_; }
  int64_t stale() const { return stale_; }
  // Of those, the chunks dropped because a rollout's worth per usable version already waited
  // (the bound on the learner's pending memory).
  int64_t excess() const { return excess_; }
  int64_t lost() const { return lost_; }  // chunks that never arrived (sequence gaps)
  // Sync: live actors an update went ahead without (dist.sync_quorum, straggler_grace), and
  // the updates that did.
  int64_t preempted() const { return preempted_; }
  int64_t preemptions() const { return preemptions_; }
  int64_t duplicates() const { return duplicates_; }  // retransmissions dropped
  int64_t rejected() const;
  int64_t rejected(ChunkReject reason) const { return rejects_[static_cast<int>(reason)]; }
  // Chunks used per actor, stale, lost and rejects by reason, for the end of the run.
  std::string Summary() const;
  // Every actor of this run heard of (by a heartbeat of this run or an accepted chunk), by id:
  // its host, pid, envs, whether it is live or hung, the version and env steps of its last
  // heartbeat, its chunks sent, used, stale and rejected (with the newest reason), and how long
  // ago it was last heard of at `now`. At most kMaxActorReports, the lowest ids.
  static constexpr size_t kMaxActorReports = 1024;
  std::vector<idl::v2::ActorReport> ActorReports(Clock::time_point now) const;

 private:
  void Reject(ChunkReject reason, const idl::TrajectoryChunk& chunk, const std::string& message);

  spdlog::logger* log_ = nullptr;
  config::DistConfig dist_;
  ChunkExpectation expect_;
  int first_update_actors_ = 0;
  int64_t env_steps_per_update_ = 0;
  int64_t version_ = 0;
  Clock::time_point first_chunk_ = Clock::time_point::max();
  bool all_spawned_live_ = false;
  // What the learner knows of an actor's work: the env steps of its last heartbeat, when they
  // last advanced (or a chunk came), the version it holds and the newest it delivered.
  struct Progress {
    uint64_t env_steps = 0;
    Clock::time_point advanced;
    int64_t holds = -1, delivered = -1;
    uint32_t envs = 0;
    bool hung = false;
    // For the status's actor reports.
    std::string host;
    int64_t pid = 0;
    uint64_t chunks_sent = 0;
    double env_steps_per_s = 0.0;
    int64_t stale = 0, rejected = 0;
    std::string last_reject;
    Clock::time_point heard;
  };
  // Counts a stale chunk of `actor` (in stale_ and, for a known actor, its own count).
  void CountStale(uint32_t actor);
  // Logs, when the live actors' environments change, how their chunks per version compare with
  // a rollout's worth (more: the rest goes stale in sync mode; fewer: updates are smaller).
  void CheckFit();
  int64_t fitted_steps_ = -1;  // the live actors' env steps per version when last logged
  // The steps of the pending chunks of `version`, and whether `actor` delivered one of them.
  int64_t PendingSteps(int64_t version) const;
  bool Delivered(uint32_t actor, int64_t version) const;

  std::map<uint32_t, Clock::time_point> live_;  // actor -> last heard of
  // This collection's start, and when the sync quorum was first met in it.
  Clock::time_point collect_start_ = Clock::time_point::min();
  Clock::time_point quorum_at_ = Clock::time_point::max();
  int64_t preempted_ = 0, preemptions_ = 0;
  std::map<uint32_t, int64_t> last_used_version_;  // actor -> policy version of its last used chunk
  std::map<uint32_t, Progress> progress_;
  std::set<uint32_t> foreign_;  // actors heard of that follow another run (logged once each)
  std::map<std::string, uint64_t> last_seq_;  // writer (or "actor N") -> last chunk_seq
  std::vector<idl::TrajectoryChunk> pending_;
  std::map<uint32_t, int64_t> used_per_actor_;
  std::array<int64_t, kNumChunkRejects> rejects_{};
  int64_t stale_ = 0, lost_ = 0, stale_reported_ = 0, rejected_reported_ = 0, used_ = 0;
  int64_t duplicates_ = 0;
  int64_t excess_ = 0;  // chunks dropped (as stale) because pending held its most
};

}  // namespace locus::learner
