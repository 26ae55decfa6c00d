// The distributed learner's experience source (SPEC section 4, docs/DISTRIBUTED.md): it
// publishes each policy version on locus/weights, takes trajectory chunks from any number of
// actors, validates every one (rejects are counted and logged by reason), and hands the PPO
// update the chunks its mode allows:
//   sync   one chunk of the current version from every live actor (strictly on-policy);
//   async  chunks at most dist.max_policy_lag versions old, until a rollout's worth of env steps.
// Actors are live while their heartbeats arrive (dist.actor_timeout_s); with --spawn-actors the
// learner also runs them as child processes and restarts any that die.
#pragma once

#include <atomic>
#include <chrono>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "common/proto/config.pb.h"
#include "idl/dds.h"
#include "learner/actor_spawner.h"
#include "learner/chunk.h"
#include "learner/learner_transport.h"
#include "learner/trainer.h"

namespace locus::learner {

struct DistributedOptions {
  dds::TransportOptions transport;
  int domain = -1;                 // < 0: the run's dist.domain_id (transport.domain is set from it)
  int spawn_actors = 0;            // local actor processes to run (0: actors join on their own)
  int min_actors = 0;              // the first update waits for this many live actors (and the spawned)
  std::string actor_binary;        // locus-actor (default: next to this program)
  std::string run_dir;             // for RUN_DIR/actors/*.log
  const std::atomic<bool>* stop = nullptr;
};

class DistributedSource : public ExperienceSource {
 public:
  // Checks the transport options at once; the participant is created in Attach, once the
  // run's config (and so its DDS domain) is known.
  static StatusOr<std::unique_ptr<DistributedSource>> Create(const DistributedOptions& options);
  ~DistributedSource() override;

  Status Attach(spdlog::logger* log, const std::string& run_id, const config::LocusConfig& config) override;
  StatusOr<bool> Collect(const model::ModelFile& weights, actor::RolloutBuffer& out, ScenarioSummary& episodes,
                         CollectStats& stats) override;
  Status Publish(const model::ModelFile& weights) override;
  void Report(const LearnerProgress& progress) override;
  std::string Summary() const override;

 private:
  DistributedSource() = default;
  using Clock = std::chrono::steady_clock;
  Status SpawnActors();
  void PollActors();
  void Accept(idl::TrajectoryChunk chunk, int64_t version);
  void Reject(ChunkReject reason, const idl::TrajectoryChunk& chunk, const std::string& message);
  bool Ready(Clock::time_point first_chunk);
  int64_t TotalRejected() const;

  config::LocusConfig config_;
  DistributedOptions options_;
  std::unique_ptr<LearnerTransport> transport_;
  std::unique_ptr<ActorSpawner> spawner_;
  spdlog::logger* log_ = nullptr;
  std::string run_id_;
  ChunkExpectation expect_;
  int64_t env_steps_per_update_ = 0;
  int64_t published_ = -1;
  bool all_spawned_live_ = false;
  std::map<uint32_t, Clock::time_point> live_;  // actor -> last heard of
  std::set<uint32_t> foreign_;  // actors heard of that follow another run (logged once each)
  std::map<uint32_t, uint64_t> last_seq_;
  std::vector<idl::TrajectoryChunk> pending_;
  std::map<uint32_t, int64_t> used_per_actor_;
  std::array<int64_t, kNumChunkRejects> rejects_{};
  int64_t stale_ = 0, lost_ = 0, stale_reported_ = 0, rejected_reported_ = 0, used_ = 0;
};

}  // namespace locus::learner
