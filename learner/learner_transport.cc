#include "learner/learner_transport.h"

#include <sstream>

#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fmt/format.h>

#include "common/check.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"

namespace locus::learner {

using dds::fdds::SampleInfo;

StatusOr<std::unique_ptr<LearnerTransport>> LearnerTransport::Create(
    const dds::TransportOptions& options, bool experience) {
  std::unique_ptr<LearnerTransport> t(new LearnerTransport());
  auto p = dds::Participant::Create(options);
  if (!p.ok()) return p.status();
  t->participant_ = std::move(p).value();
  dds::Participant& part = *t->participant_;
  auto w = part.WriterOn<idl::WeightsPubSubType>(idl::kWeightsTopic, dds::kWeightsWriterProfile);
  auto s = part.WriterOn<idl::LearnerStatusPubSubType>(idl::kLearnerStatusTopic,
                                                       dds::kStatusWriterProfile);
  if (!w.ok()) return w.status();
  if (!s.ok()) return s.status();
  t->weights_ = *w;
  t->status_ = *s;
  if (!experience) return t;
  auto c = part.ReaderOn<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic,
                                                         dds::kTrajectoryReaderProfile);
  auto h = part.ReaderOn<idl::ActorHeartbeatPubSubType>(idl::kActorStatusTopic,
                                                        dds::kHeartbeatReaderProfile);
  if (!c.ok()) return c.status();
  if (!h.ok()) return h.status();
  t->chunks_ = *c;
  t->heartbeats_ = *h;
  return t;
}

Status LearnerTransport::PublishWeights(const std::string& run_id, int64_t version,
                                        std::string_view model_bytes) {
  idl::Weights w;
  w.schema_version(idl::kSchemaVersion);
  w.run_id(run_id);
  w.policy_version(version);
  w.model().assign(model_bytes.begin(), model_bytes.end());
  if (!weights_->write(&w))
    return Internal(
        fmt::format("DDS write of weights v{} ({} bytes) failed", version, model_bytes.size()));
  return Status::Ok();
}

void LearnerTransport::TakeChunks(std::chrono::milliseconds wait,
                                  std::vector<idl::TrajectoryChunk>* out,
                                  std::vector<std::string>* writers) {
  LOCUS_CHECK_MSG(chunks_ != nullptr, "TakeChunks on a transport without experience readers");
  if (chunks_->get_unread_count() == 0) {
    const double s = std::chrono::duration<double>(wait).count();
    chunks_->wait_for_unread_message(eprosima::fastrtps::Duration_t(s));
  }
  SampleInfo info;
  idl::TrajectoryChunk chunk;
  // A bounded batch, so that a stream faster than the learner cannot keep it here.
  for (int i = 0; i < 64 && chunks_->take_next_sample(&chunk, &info) == ReturnCode_t::RETCODE_OK;
       ++i)
    if (info.valid_data) {
      out->push_back(std::move(chunk));
      if (writers) {
        std::ostringstream guid;
        guid << info.sample_identity.writer_guid();
        writers->push_back(guid.str());
      }
    }
}

void LearnerTransport::TakeHeartbeats(std::vector<idl::ActorHeartbeat>* out) {
  LOCUS_CHECK_MSG(heartbeats_ != nullptr,
                  "TakeHeartbeats on a transport without experience readers");
  SampleInfo info;
  idl::ActorHeartbeat hb;
  while (heartbeats_->take_next_sample(&hb, &info) == ReturnCode_t::RETCODE_OK)
    if (info.valid_data) out->push_back(hb);
}

void LearnerTransport::PublishStatus(const idl::LearnerStatus& status) {
  idl::LearnerStatus copy = status;
  status_->write(&copy);
}

}  // namespace locus::learner
