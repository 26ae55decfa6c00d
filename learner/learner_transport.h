// The learner's role on DDS: it writes the weights (the only writer of locus/weights) and the
// learner status, and reads trajectory chunks and actor heartbeats. Built on idl/dds.h with the
// QoS profiles of deploy/dds/locus_profiles.xml.
#pragma once

#include <chrono>
#include <memory>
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
  static StatusOr<std::unique_ptr<LearnerTransport>> Create(const dds::TransportOptions& options,
                                                            bool experience = true);

  // Publishes one policy version (the serialized model file); late joiners get the newest.
  Status PublishWeights(const std::string& run_id, int64_t version, std::string_view model_bytes);
  // Appends the chunks that have arrived (at most 64), waiting up to `wait` for one when none has,
  // and to `writers` (when given) the GUID of the writer of each. Both Take calls need the
  // experience readers.
  void TakeChunks(std::chrono::milliseconds wait, std::vector<idl::TrajectoryChunk>* out,
                  std::vector<std::string>* writers = nullptr);
  void TakeHeartbeats(std::vector<idl::ActorHeartbeat>* out);
  void PublishStatus(const idl::LearnerStatus& status);

 private:
  LearnerTransport() = default;
  std::unique_ptr<dds::Participant> participant_;
  dds::fdds::DataWriter* weights_ = nullptr;
  dds::fdds::DataWriter* status_ = nullptr;
  dds::fdds::DataReader* chunks_ = nullptr;
  dds::fdds::DataReader* heartbeats_ = nullptr;
};

}  // namespace locus::learner
