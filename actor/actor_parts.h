// The parts of an actor's loop (actor.h) that stand alone: its heartbeat thread, the quota of
// chunks it sends with one policy version, the delivery of one chunk while no learner may be
// matched, and the watch on how long it has been without one. None of them needs DDS: the
// writes come in as functions.
#pragma once

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "common/proto/config.pb.h"
#include "idl/locus.h"

namespace locus::actor {

// Publishes an actor's progress (topic locus/actor_status) from a thread of its own: one
// heartbeat at once, then one every period, each with the fields last set. The destructor stops
// the thread and joins it without waiting out the period.
class HeartbeatThread {
 public:
  using WriteFn = std::function<void(idl::v2::ActorHeartbeat&)>;

  // The period holds until a run's config sets another (SetPolicy); until then the heartbeats
  // name no run and policy version -1.
  HeartbeatThread(uint32_t actor_id, WriteFn write, double period_s = 0.5);
  ~HeartbeatThread();
  HeartbeatThread(const HeartbeatThread&) = delete;
  HeartbeatThread& operator=(const HeartbeatThread&) = delete;

  // The policy the actor runs: its run, version, the actor's environments and the heartbeat
  // period of the run's config (from the next wait on: a wait under way keeps its period).
  void SetPolicy(const std::string& run_id, int64_t policy_version, int64_t envs, double period_s);
  // The totals so far and the speed of the last chunk.
  void SetProgress(int64_t env_steps, int64_t chunks_sent, double env_steps_per_s);

 private:
  void Loop();

  const uint32_t actor_id_;
  const WriteFn write_;
  const std::string host_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool done_ = false;
  std::string run_id_;
  int64_t policy_version_ = -1, env_steps_ = 0, chunks_sent_ = 0, envs_ = 0;
  double env_steps_per_s_ = 0.0, period_s_;
  std::thread thread_;  // started last, once the fields it reads are set
};

// The chunks an actor sends with one policy version, delivered or not. Sync mode sends one per
// version; async mode at most max_policy_lag + 1 (any more would be too old when they are used),
// which bounds the backlog an actor faster than the learner can build.
class ChunkQuota {
 public:
  explicit ChunkQuota(const config::DistConfig& dist)
      : limit_(dist.mode() == config::SYNC ? 1 : dist.max_policy_lag() + 1) {}

  int limit() const { return limit_; }
  bool spent() const { return sent_ >= limit_; }
  void Count() { ++sent_; }
  // A new policy version has the whole quota again.
  void NewVersion() { sent_ = 0; }

 private:
  int limit_;
  int sent_ = 0;
};

// How a chunk reaches the learner: one try (which waits a while for a learner to match; false
// when none did), and whether newer weights have arrived since the chunk was collected.
struct ChunkLink {
  std::function<bool(idl::TrajectoryChunk&)> write;
  std::function<bool()> has_new_weights;
  // The link is to be made anew (LearnerWatch::Overdue): the chunk is given up. Empty: never.
  std::function<bool()> lost;
};

// Sends one chunk. While no learner is matched it keeps the chunk and tries again as long as the
// chunk is of the newest policy (a learner that comes back publishes new weights, which make it
// stale) and the link is not lost, warning on failed tries 1, 11, 21, ... Returns whether the
// chunk was delivered; false also once `stop` (may be null) is raised, which is checked before
// every try.
bool SendChunk(idl::TrajectoryChunk& chunk, const ChunkLink& link, const std::atomic<bool>* stop);

// When an actor last met its learner, and whether it has been without one for too long: then it
// makes a new DDS participant (ActorTransport::Rejoin). The wait doubles with each new
// participant that meets none, up to 8 times the first, so that a discovery slower than the
// wait still completes; meeting the learner brings it back to the first. A wait of 0 never
// runs out.
class LearnerWatch {
 public:
  using Clock = std::chrono::steady_clock;

  LearnerWatch(double wait_s, Clock::time_point now)
      : first_s_(wait_s), wait_s_(wait_s), met_(now) {}
  // `met`: the actor holds its run's weights and its link to the learner is up
  // (ActorTransport::LinkUp).
  void See(bool met, Clock::time_point now) {
    if (!met) return;
    met_ = now;
    wait_s_ = first_s_;
  }
  bool Overdue(Clock::time_point now) const { return first_s_ > 0 && Since(now) > wait_s_; }
  // Seconds since the learner was last met (or the participant made).
  double Since(Clock::time_point now) const {
    return std::chrono::duration<double>(now - met_).count();
  }
  // A new participant was made at `now`.
  void Rejoined(Clock::time_point now) {
    met_ = now;
    wait_s_ = std::min(2 * wait_s_, 8 * first_s_);
  }
  double wait_s() const { return wait_s_; }

 private:
  double first_s_, wait_s_;
  Clock::time_point met_;
};

}  // namespace locus::actor
