// libFuzzer target: what locus-monitor takes off DDS (learner/monitor/run_book.h). The first
// byte chooses: even, the rest is a learner's status (CDR, locus/learner_status); odd, an actor's
// heartbeat (CDR, locus/actor_status). Each decoded sample goes into one RunBook that lives for
// the whole run (a flood of samples, as a monitor sees them), and every page and API answer is
// then rendered: a hostile sample must be refused or shown escaped, never crash, throw or grow
// the book past its bounds.
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "learner/monitor/page.h"
#include "learner/monitor/run_book.h"
#include "tests/fuzz/fuzz_cdr.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

locus::monitor::RunBook& Book() {
  static locus::monitor::RunBook* book = [] {
    locus::monitor::RunBook::Options o;
    o.max_runs = 4;
    o.max_points = 32;
    return new locus::monitor::RunBook(o);
  }();
  return *book;
}

locus::idl::v2::LearnerStatus SeedStatus() {
  locus::idl::v2::LearnerStatus s;
  s.schema_version(locus::idl::kStatusSchemaVersion);
  s.run_id("fuzz-id");
  s.run("fuzz-run");
  s.host("host");
  s.state("training");
  s.update(3);
  s.eval_success_by_scenario({0.5, 1, -1});
  s.eval_length_by_scenario({9, 1, -1});
  s.eval_return_by_scenario({-3, 1, -1});
  locus::idl::v2::ActorReport a;
  a.actor_id(1);
  a.host("actor-host");
  a.live(true);
  a.last_reject("shape: x");
  s.actors({a});
  return s;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  locus::idl::v2::LearnerStatus s = SeedStatus();
  locus::fuzz::WriteSeed(
      "status.cdr",
      std::string(1, '\0') + locus::fuzz::ToCdr<locus::idl::v2::LearnerStatusPubSubType>(s));
  locus::idl::v2::ActorHeartbeat hb;
  hb.schema_version(locus::idl::kStatusSchemaVersion);
  hb.actor_id(1);
  hb.run_id("fuzz-id");
  hb.host("actor-host");
  locus::fuzz::WriteSeed(
      "heartbeat.cdr",
      std::string(1, '\1') + locus::fuzz::ToCdr<locus::idl::v2::ActorHeartbeatPubSubType>(hb));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  namespace m = locus::monitor;
  m::RunBook& book = Book();
  const auto now = m::Clock::now();
  if (data[0] % 2 == 0) {
    locus::idl::v2::LearnerStatus s;
    if (!locus::fuzz::FromCdr<locus::idl::v2::LearnerStatusPubSubType>(data + 1, size - 1, &s))
      return 0;
    book.AddStatus(s, now);
  } else {
    locus::idl::v2::ActorHeartbeat hb;
    if (!locus::fuzz::FromCdr<locus::idl::v2::ActorHeartbeatPubSubType>(data + 1, size - 1, &hb))
      return 0;
    book.AddHeartbeat(hb, now);
  }
  const auto runs = book.Runs(now);
  if (runs.size() > book.options().max_runs) std::abort();
  m::PageContext context;
  (void)m::IndexPage(book, context, now);
  (void)m::Dump(m::RunsApi(book, now));
  for (const m::RunRow& r : runs) {
    if (book.Curve(r.name).size() > book.options().max_points) std::abort();
    (void)m::RunPage(book, r.name, context, now);
    (void)m::Dump(*m::RunApi(book, r.name, now));
    (void)m::Dump(*m::CurveApi(book, r.name));
  }
  return 0;
}
