// The distributed learner's experience source (SPEC section 4, docs/DISTRIBUTED.md): it
// publishes each policy version on locus/weights, takes trajectory chunks from any number of
// actors, validates every one (rejects are counted and logged by reason), and hands the PPO
// update the chunks its mode allows:
//   sync   one chunk of the current version from every live actor (strictly on-policy);
//   async  chunks at most dist.max_policy_lag versions old, until a rollout's worth of env steps.
// Actors are live while their heartbeats arrive (dist.actor_timeout_s); with --spawn-actors the
// learner also runs them as child processes and restarts any that die. The rules for every
// chunk and heartbeat are ChunkIngest's (learner/chunk_ingest.h); this class is their transport.
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "common/proto/config.pb.h"
#include "idl/dds.h"
#include "learner/dist/actor_spawner.h"
#include "learner/dist/chunk_ingest.h"
#include "learner/dist/learner_transport.h"
#include "learner/training/trainer.h"

namespace locus::learner {

struct DistributedOptions {
  dds::TransportOptions transport;
  int domain = -1;           // < 0: the run's dist.domain_id (transport.domain is set from it)
  int spawn_actors = 0;      // local actor processes to run (0: actors join on their own)
  int min_actors = 0;        // the first update waits for this many live actors (and the spawned)
  std::string actor_binary;  // locus-actor (default: next to this program)
  std::string run_dir;       // for RUN_DIR/actors/*.log
  const std::atomic<bool>* stop = nullptr;
};

class DistributedSource : public ExperienceSource {
 public:
  // Checks the transport options at once; the participant is created in Attach, once the
  // run's config (and so its DDS domain) is known.
  static StatusOr<std::unique_ptr<DistributedSource>> Create(const DistributedOptions& options);
  ~DistributedSource() override;

  Status Attach(spdlog::logger* log, const std::string& run_id,
                const config::LocusConfig& config) override;
  StatusOr<bool> Collect(const model::ModelFile& weights, actor::RolloutBuffer& out,
                         ScenarioSummary& episodes, CollectStats& stats) override;
  Status Publish(const model::ModelFile& weights) override;
  void Report(const LearnerProgress& progress) override;
  std::string Summary() const override;

 private:
  DistributedSource() = default;
  Status SpawnActors();
  void PollActors();

  config::LocusConfig config_;
  DistributedOptions options_;
  std::unique_ptr<LearnerTransport> transport_;
  int64_t dropped_reported_ = 0;  // transport drops already logged
  std::unique_ptr<ActorSpawner> spawner_;
  spdlog::logger* log_ = nullptr;
  std::string run_id_;
  std::string host_;  // this learner's, in its status
  int64_t published_ = -1;
  ChunkIngest ingest_;  // every chunk and heartbeat decision: the live set, pending, rejects
};

}  // namespace locus::learner
