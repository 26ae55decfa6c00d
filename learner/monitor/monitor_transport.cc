#include "learner/monitor/monitor_transport.h"

#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"

namespace locus::monitor {

using eprosima::fastrtps::types::ReturnCode_t;

StatusOr<std::unique_ptr<MonitorTransport>> MonitorTransport::Create(
    dds::TransportOptions options) {
  if (!options.security_dir.empty()) options.security_role = "monitor";
  if (options.name == "locus") options.name = "locus-monitor";
  const bool all_runs = options.run.empty();
  std::unique_ptr<MonitorTransport> t(new MonitorTransport());
  auto p = dds::Participant::Create(options);
  if (!p.ok()) return p.status();
  t->participant_ = std::move(p).value();
  if (all_runs) LOCUS_RETURN_IF_ERROR(t->participant_->WatchAllRuns());
  auto s = t->participant_->ReaderOn<idl::v2::LearnerStatusPubSubType>(
      idl::kLearnerStatusTopic, dds::kMonitorStatusReaderProfile);
  if (!s.ok()) return s.status();
  auto h = t->participant_->ReaderOn<idl::v2::ActorHeartbeatPubSubType>(
      idl::kActorStatusTopic, dds::kHeartbeatReaderProfile);
  if (!h.ok()) return h.status();
  t->status_ = *s;
  t->heartbeats_ = *h;
  return t;
}

int MonitorTransport::Poll(RunBook& book, Clock::time_point now) {
  int taken = 0;
  dds::fdds::SampleInfo info;
  idl::v2::LearnerStatus status;
  // Bounded per call, so that a flood cannot keep the monitor from serving its pages.
  for (int i = 0; i < 4096 && status_->take_next_sample(&status, &info) == ReturnCode_t::RETCODE_OK;
       ++i)
    if (info.valid_data) {
      book.AddStatus(status, now);
      ++taken;
    }
  idl::v2::ActorHeartbeat hb;
  for (int i = 0; i < 4096 && heartbeats_->take_next_sample(&hb, &info) == ReturnCode_t::RETCODE_OK;
       ++i)
    if (info.valid_data) {
      book.AddHeartbeat(hb, now);
      ++taken;
    }
  return taken;
}

int MonitorTransport::matched_learners() const { return dds::MatchedWriters(status_); }

}  // namespace locus::monitor
