#include "learner/dist/learner_transport.h"

#include <algorithm>
#include <sstream>
#include <type_traits>

#include <fastdds/dds/core/status/StatusMask.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fmt/format.h>

#include "common/check.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"

namespace locus::learner {

using dds::fdds::SampleInfo;

namespace {

// The memory a deserialized chunk holds: its sequences' elements.
int64_t ChunkBytes(const idl::TrajectoryChunk& c) {
  const auto n = [](const auto& v) {
    return static_cast<int64_t>(v.size() * sizeof(typename std::decay_t<decltype(v)>::value_type));
  };
  return n(c.actor_obs()) + n(c.critic_obs()) + n(c.embedding()) + n(c.masks()) + n(c.taken()) +
         n(c.log_probs()) + n(c.values()) + n(c.rewards()) + n(c.next_values()) + n(c.terminal()) +
         n(c.episode_end()) + n(c.episode_returns()) + n(c.episode_lengths()) +
         n(c.episode_costs()) + n(c.episode_success()) + n(c.episode_scenario()) +
         static_cast<int64_t>(c.run_id().size());
}

}  // namespace

// Takes every chunk as it arrives, on the DDS thread that received it: the reader's history
// never holds more than the chunk being delivered, whatever the learner's main thread is doing.
class LearnerTransport::ChunkListener : public dds::fdds::DataReaderListener {
 public:
  explicit ChunkListener(LearnerTransport* owner) : owner_(owner) {}
  void on_data_available(dds::fdds::DataReader* reader) override {
    SampleInfo info;
    idl::TrajectoryChunk chunk;
    while (reader->take_next_sample(&chunk, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      std::ostringstream guid;
      guid << info.sample_identity.writer_guid();
      owner_->Arrived(std::move(chunk), guid.str());
      chunk = idl::TrajectoryChunk();
    }
  }

 private:
  LearnerTransport* owner_;
};

LearnerTransport::~LearnerTransport() {
  if (chunks_ != nullptr) chunks_->set_listener(nullptr);
  // The last weights reach every matched reader (live agents above all: a transient-local
  // sample goes with its writer) before the participant goes, within a bound: a stopped
  // reader cannot hold the learner's exit.
  if (weights_ != nullptr) weights_->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2.0));
}

void LearnerTransport::Arrived(idl::TrajectoryChunk chunk, std::string writer) {
  const int64_t bytes = ChunkBytes(chunk);
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (max_queued_bytes_ > 0 && !queue_.empty() && queued_bytes_ + bytes > max_queued_bytes_) {
      ++dropped_chunks_;
      dropped_bytes_ += bytes;
      return;
    }
    queue_.push_back(Queued{std::move(chunk), std::move(writer), bytes});
    queued_bytes_ += bytes;
    peak_queued_bytes_ = std::max(peak_queued_bytes_, queued_bytes_);
  }
  arrived_.notify_one();
}

int64_t LearnerTransport::dropped_chunks() const {
  std::lock_guard<std::mutex> lock(mu_);
  return dropped_chunks_;
}

int64_t LearnerTransport::dropped_bytes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return dropped_bytes_;
}

int64_t LearnerTransport::peak_queued_bytes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return peak_queued_bytes_;
}

StatusOr<std::unique_ptr<LearnerTransport>> LearnerTransport::Create(
    const dds::TransportOptions& options, bool experience, int64_t max_queued_bytes) {
  std::unique_ptr<LearnerTransport> t(new LearnerTransport());
  t->max_queued_bytes_ = max_queued_bytes;
  auto p = dds::Participant::Create(options);
  if (!p.ok()) return p.status();
  t->participant_ = std::move(p).value();
  dds::Participant& part = *t->participant_;
  auto w = part.WriterOn<idl::WeightsPubSubType>(idl::kWeightsTopic, dds::kWeightsWriterProfile);
  auto s = part.WriterOn<idl::v2::LearnerStatusPubSubType>(idl::kLearnerStatusTopic,
                                                           dds::kStatusWriterProfile);
  if (!w.ok()) return w.status();
  if (!s.ok()) return s.status();
  t->weights_ = *w;
  t->status_ = *s;
  if (!experience) return t;
  auto c = part.ReaderOn<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic,
                                                         dds::kTrajectoryReaderProfile);
  auto h = part.ReaderOn<idl::v2::ActorHeartbeatPubSubType>(idl::kActorStatusTopic,
                                                            dds::kHeartbeatReaderProfile);
  if (!c.ok()) return c.status();
  if (!h.ok()) return h.status();
  t->chunks_ = *c;
  t->heartbeats_ = *h;
  // Chunks that came before the listener are taken with the first that comes after it.
  t->listener_ = std::make_unique<ChunkListener>(t.get());
  t->chunks_->set_listener(t->listener_.get(), dds::fdds::StatusMask::data_available());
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
  std::unique_lock<std::mutex> lock(mu_);
  if (queue_.empty()) arrived_.wait_for(lock, wait, [&] { return !queue_.empty(); });
  // A bounded batch, so that a stream faster than the learner cannot keep it here.
  for (int i = 0; i < 64 && !queue_.empty(); ++i) {
    Queued& q = queue_.front();
    queued_bytes_ -= q.bytes;
    out->push_back(std::move(q.chunk));
    if (writers) writers->push_back(std::move(q.writer));
    queue_.pop_front();
  }
}

void LearnerTransport::TakeHeartbeats(std::vector<idl::v2::ActorHeartbeat>* out) {
  LOCUS_CHECK_MSG(heartbeats_ != nullptr,
                  "TakeHeartbeats on a transport without experience readers");
  SampleInfo info;
  idl::v2::ActorHeartbeat hb;
  while (heartbeats_->take_next_sample(&hb, &info) == ReturnCode_t::RETCODE_OK)
    if (info.valid_data) out->push_back(hb);
}

void LearnerTransport::PublishStatus(const idl::v2::LearnerStatus& status) {
  idl::v2::LearnerStatus copy = status;
  status_->write(&copy);
}

int LearnerTransport::shm_discovery_port() const { return participant_->shm_discovery_port(); }

}  // namespace locus::learner
