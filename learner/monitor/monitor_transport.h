// MonitorTransport: locus-monitor's DDS role. One participant (with --security, authenticated
// as `monitor`, whose permissions let it subscribe to locus/learner_status and
// locus/actor_status and publish nothing), with a reader on each of the two status topics and
// no writer. It watches one run's partition (--run) or every run's (the partition wildcard
// "*"); a late monitor gets each learner's newest status at once (TRANSIENT_LOCAL, its own
// reader profile, locus_monitor_status_reader, deep enough for many runs).
#pragma once

#include <memory>
#include <string>

#include "common/status.h"
#include "idl/dds.h"
#include "learner/monitor/run_book.h"

namespace locus::monitor {

class MonitorTransport {
 public:
  // `options.run` empty: every run of the domain. security_role is set to "monitor".
  static StatusOr<std::unique_ptr<MonitorTransport>> Create(dds::TransportOptions options);
  // Takes every status sample and heartbeat that has arrived into `book` (at `now`); returns
  // how many were taken.
  int Poll(RunBook& book, Clock::time_point now);
  // Learners whose status writer this monitor has matched.
  int matched_learners() const;

 private:
  MonitorTransport() = default;
  std::unique_ptr<dds::Participant> participant_;
  dds::fdds::DataReader* status_ = nullptr;
  dds::fdds::DataReader* heartbeats_ = nullptr;
};

}  // namespace locus::monitor
