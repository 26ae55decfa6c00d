// The learner's role on DDS: it writes the weights (the only writer of locus/weights) and the
// learner status, and reads trajectory chunks and actor heartbeats. Built on idl/dds.h with the
// QoS profiles of deploy/dds/locus_profiles.xml.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "common/status.h"
#include "idl/dds.h"
#include "idl/locus.h"

namespace locus::learner {

class LearnerTransport {
 public:
  // `experience`: the trajectory and heartbeat readers of a training learner. Without them
  // (serve-weights) the process publishes weights and status only, and no writer of chunks or
  // heartbeats matches it (a reader that nobody takes from would keep every sample).
  // `max_queued_bytes` bounds the chunks held between their arrival and TakeChunks: the
  // trajectory reader's listener takes each chunk as it arrives (so the DDS history stays
  // empty) and drops, and counts, one that would take the queue past it (one chunk is always
  // let in, however large). 0: unbounded.
  static StatusOr<std::unique_ptr<LearnerTransport>> Create(const dds::TransportOptions& options,
                                                            bool experience = true,
                                                            int64_t max_queued_bytes = 0);
  ~LearnerTransport();

  // Publishes one policy version (the serialized model file); late joiners get the newest.
  Status PublishWeights(const std::string& run_id, int64_t version, std::string_view model_bytes);
  // Appends the chunks that have arrived (at most 64), waiting up to `wait` for one when none has,
  // and to `writers` (when given) the GUID of the writer of each. Both Take calls need the
  // experience readers.
  void TakeChunks(std::chrono::milliseconds wait, std::vector<idl::TrajectoryChunk>* out,
                  std::vector<std::string>* writers = nullptr);
  void TakeHeartbeats(std::vector<idl::v2::ActorHeartbeat>* out);
  void PublishStatus(const idl::v2::LearnerStatus& status);

  // dds::Participant::shm_discovery_port of this process's participant (0 without SHM).
  int shm_discovery_port() const;

  // The chunks the queue had no room for, and their bytes, since the start.
  int64_t dropped_chunks() const;
  int64_t dropped_bytes() const;
  // The most bytes the queue has held at once.
  int64_t peak_queued_bytes() const;

 private:
  class ChunkListener;
  struct Queued {
    idl::TrajectoryChunk chunk;
    std::string writer;
    int64_t bytes = 0;
  };
  LearnerTransport() = default;
  // Called by the listener, on the DDS thread that delivered the chunk.
  void Arrived(idl::TrajectoryChunk chunk, std::string writer);

  mutable std::mutex mu_;
  std::condition_variable arrived_;
  std::deque<Queued> queue_;
  int64_t max_queued_bytes_ = 0, queued_bytes_ = 0, peak_queued_bytes_ = 0;
  int64_t dropped_chunks_ = 0, dropped_bytes_ = 0;
  // Destroyed after the participant (which deletes the reader that calls it).
  std::unique_ptr<ChunkListener> listener_;
  std::unique_ptr<dds::Participant> participant_;
  dds::fdds::DataWriter* weights_ = nullptr;
  dds::fdds::DataWriter* status_ = nullptr;
  dds::fdds::DataReader* chunks_ = nullptr;
  dds::fdds::DataReader* heartbeats_ = nullptr;
};

}  // namespace locus::learner
