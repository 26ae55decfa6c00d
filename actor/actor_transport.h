// The actor's role on DDS: it reads the weights (and so the run's config), and writes its
// trajectory chunks and heartbeats. Built on idl/dds.h with the profiles of
// deploy/dds/locus_profiles.xml.
#pragma once

#include <chrono>
#include <memory>
#include <mutex>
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
  // Safe to call from another thread (the heartbeat's) than the rest.
  void WriteHeartbeat(idl::v2::ActorHeartbeat& heartbeat);
  // Without --run: joins the domain's only run once it is known (dds::Participant).
  StatusOr<bool> TryJoinTheOnlyRun() { return participant_->TryJoinTheOnlyRun(); }
  const std::string& run() const { return participant_->options().run; }
  // The link to the learner is up: both ways are matched (the weights reader to its writer, the
  // chunk writer to its reader) and the last chunk was delivered. A matched writer whose chunks
  // go unacknowledged is down: its learner has lost it (see Rejoin).
  bool LinkUp() const;
  // Deletes the DDS participant and makes a new one (a new GUID, discovered and authenticated
  // afresh), in the run it had joined. A participant that has lost its peer can stay unmatched
  // for good: on Fast DDS 2.9.1, a secured TCP actor stalled past the lease duration while it
  // was being authenticated never matched its learner again, and one stalled after its first
  // chunk got weights again but its chunks were never acknowledged, its writer still matched
  // (reproduced with SIGSTOP; an unsecured actor, or a secured one over SHM, was back within a
  // second).
  Status Rejoin();

 private:
  ActorTransport() = default;
  Status Join(const dds::TransportOptions& options);

  std::mutex mu_;  // the heartbeat's writes against Rejoin
  std::unique_ptr<dds::Participant> participant_;
  dds::fdds::DataReader* weights_ = nullptr;
  dds::fdds::DataWriter* chunks_ = nullptr;
  dds::fdds::DataWriter* heartbeats_ = nullptr;
  bool write_failed_ = false;  // the last WriteChunk
};

}  // namespace locus::actor
