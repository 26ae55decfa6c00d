#include "actor/actor_transport.h"

#include <fastdds/dds/subscriber/SampleInfo.hpp>

#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"

namespace locus::actor {

StatusOr<std::unique_ptr<ActorTransport>> ActorTransport::Create(
    const dds::TransportOptions& options) {
  std::unique_ptr<ActorTransport> t(new ActorTransport());
  LOCUS_RETURN_IF_ERROR(t->Join(options));
  return t;
}

Status ActorTransport::Join(const dds::TransportOptions& options) {
  auto p = dds::Participant::Create(options);
  if (!p.ok()) return p.status();
  dds::Participant& part = **p;
  auto w = part.ReaderOn<idl::WeightsPubSubType>(idl::kWeightsTopic, dds::kWeightsReaderProfile);
  auto c = part.WriterOn<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic,
                                                         dds::kTrajectoryWriterProfile);
  auto h = part.WriterOn<idl::v2::ActorHeartbeatPubSubType>(idl::kActorStatusTopic,
                                                            dds::kHeartbeatWriterProfile);
  if (!w.ok()) return w.status();
  if (!c.ok()) return c.status();
  if (!h.ok()) return h.status();
  participant_ = std::move(p).value();
  weights_ = *w;
  chunks_ = *c;
  heartbeats_ = *h;
  return Status::Ok();
}

Status ActorTransport::Rejoin() {
  std::lock_guard<std::mutex> lock(mu_);
  const dds::TransportOptions options = participant_->options();  // with the run it joined
  weights_ = nullptr;
  chunks_ = nullptr;
  heartbeats_ = nullptr;
  write_failed_ = false;
  participant_.reset();
  return Join(options);
}

bool ActorTransport::LinkUp() const {
  return !write_failed_ && dds::MatchedWriters(weights_) > 0 && dds::MatchedReaders(chunks_) > 0;
}

std::optional<idl::Weights> ActorTransport::TakeWeights(std::chrono::milliseconds wait) {
  if (weights_->get_unread_count() == 0 && wait.count() > 0)
    weights_->wait_for_unread_message(
        eprosima::fastrtps::Duration_t(std::chrono::duration<double>(wait).count()));
  std::optional<idl::Weights> newest;
  dds::fdds::SampleInfo info;
  idl::Weights w;
  while (weights_->take_next_sample(&w, &info) == ReturnCode_t::RETCODE_OK)
    if (info.valid_data) newest = std::move(w);
  return newest;
}

bool ActorTransport::HasNewWeights() const { return weights_->get_unread_count() > 0; }

bool ActorTransport::WriteChunk(idl::TrajectoryChunk& chunk,
                                std::chrono::duration<double> match_timeout) {
  write_failed_ = true;
  if (!dds::WaitUntil([&] { return dds::MatchedReaders(chunks_) > 0; }, match_timeout))
    return false;
  // One chunk in flight: the previous one must be acknowledged first, so the KEEP_LAST history
  // never overwrites a chunk the learner has not received (backpressure instead of loss).
  if (chunks_->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(
          std::chrono::duration<double>(match_timeout).count())) != ReturnCode_t::RETCODE_OK)
    return false;
  write_failed_ = !chunks_->write(&chunk);
  return !write_failed_;
}

void ActorTransport::WriteHeartbeat(idl::v2::ActorHeartbeat& heartbeat) {
  std::lock_guard<std::mutex> lock(mu_);
  if (heartbeats_ != nullptr) heartbeats_->write(&heartbeat);
}

}  // namespace locus::actor
