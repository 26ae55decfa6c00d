#include "actor/actor_parts.h"

#include <unistd.h>

#include <chrono>
#include <utility>

#include <spdlog/spdlog.h>

#include "common/file_util.h"
#include "idl/topics.h"

namespace locus::actor {

HeartbeatThread::HeartbeatThread(uint32_t actor_id, WriteFn write, double period_s)
    : actor_id_(actor_id), write_(std::move(write)), host_(HostName()), period_s_(period_s) {
  thread_ = std::thread([this] { Loop(); });
}

HeartbeatThread::~HeartbeatThread() {
  {
    std::lock_guard lock(mu_);
    done_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void HeartbeatThread::SetPolicy(const std::string& run_id, int64_t policy_version, int64_t envs,
                                double period_s) {
  std::lock_guard lock(mu_);
  run_id_ = run_id;
  policy_version_ = policy_version;
  envs_ = envs;
  period_s_ = period_s;
}

void HeartbeatThread::SetProgress(int64_t env_steps, int64_t chunks_sent, double env_steps_per_s) {
  std::lock_guard lock(mu_);
  env_steps_ = env_steps;
  chunks_sent_ = chunks_sent;
  env_steps_per_s_ = env_steps_per_s;
}

void HeartbeatThread::Loop() {
  std::unique_lock lock(mu_);
  while (!done_) {
    idl::v2::ActorHeartbeat hb;
    hb.actor_id(actor_id_);
    hb.schema_version(idl::kStatusSchemaVersion);
    hb.run_id(run_id_);
    hb.policy_version(policy_version_);
    hb.env_steps(static_cast<uint64_t>(env_steps_));
    hb.env_steps_per_s(env_steps_per_s_);
    hb.chunks_sent(static_cast<uint64_t>(chunks_sent_));
    hb.envs(static_cast<uint32_t>(envs_));
    hb.pid(::getpid());
    hb.host(host_);
    // The write may block on DDS; the actor's updates must not wait for it.
    lock.unlock();
    write_(hb);
    lock.lock();
    cv_.wait_for(lock, std::chrono::duration<double>(period_s_), [this] { return done_; });
  }
}

bool SendChunk(idl::TrajectoryChunk& chunk, const ChunkLink& link, const std::atomic<bool>* stop) {
  for (int attempt = 0; !(stop && stop->load()); ++attempt) {
    if (link.write(chunk)) return true;
    if (attempt % 10 == 0)
      spdlog::warn("actor {}: chunk {} (policy v{}) not delivered yet: no learner matched",
                   chunk.actor_id(), chunk.chunk_seq(), chunk.policy_version());
    if (link.has_new_weights()) break;
    if (link.lost && link.lost()) break;
  }
  return false;
}

}  // namespace locus::actor
