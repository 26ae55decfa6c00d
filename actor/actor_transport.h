// The actor's role on DDS: it reads the weights (and so the run's config), and writes its
// trajectory chunks and heartbeats. Built on idl/dds.h with the profiles of
// deploy/dds/locus_profiles.xml.
#pragma once

#include <chrono>
#include <memory>
#include <optional>

#include "common/status.h"
#include "idl/dds.h"
#include "idl/locus.h"

namespace locus::actor {

class ActorTransport {
 public:
  static StatusOr<std::unique_ptr<ActorTransport>> Create(const dds::TransportOptions& options);

  // The newest weights sample that arrived since the last call, waiting up to `wait` for one.
  std::optional<idl::Weights> TakeWeights(std::chrono::milliseconds wait);
  bool HasNewWeights() const;
  // Writes a chunk once the learner's reader is matched (waiting up to `match_timeout`); false
  // when no learner is there or the write timed out (the learner fell behind).
  bool WriteChunk(idl::TrajectoryChunk& chunk, std::chrono::duration<double> match_timeout);
  void WriteHeartbeat(idl::ActorHeartbeat& heartbeat);
  // Without --run: joins the domain's only run once it is known (dds::Participant).
  StatusOr<bool> TryJoinTheOnlyRun() { return participant_->TryJoinTheOnlyRun(); }
  const std::string& run() const { return participant_->options().run; }

 private:
  ActorTransport() = default;
  std::unique_ptr<dds::Participant> participant_;
  dds::fdds::DataReader* weights_ = nullptr;
  dds::fdds::DataWriter* chunks_ = nullptr;
  dds::fdds::DataWriter* heartbeats_ = nullptr;
};

}  // namespace locus::actor
