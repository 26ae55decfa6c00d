// The parts of an actor's loop that stand alone (actor/actor_parts.h), without DDS: the heartbeat
// thread through an injected write, the quota of chunks per policy version, and the retry rule
// of a chunk's delivery.
#include "actor/actor_parts.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include "idl/topics.h"

namespace locus::actor {
namespace {

using namespace std::chrono_literals;

// The heartbeats a HeartbeatThread wrote, and a wait for one that meets a condition.
class Heartbeats {
 public:
  HeartbeatThread::WriteFn Writer() {
    return [this](idl::v2::ActorHeartbeat& hb) {
      {
        std::lock_guard lock(mu_);
        written_.push_back(hb);
      }
      cv_.notify_all();
    };
  }

  // The first heartbeat that meets `pred`; fails the test after 30 s without one.
  template <typename Pred>
  idl::v2::ActorHeartbeat WaitFor(Pred pred) {
    std::unique_lock lock(mu_);
    idl::v2::ActorHeartbeat found;
    const bool ok = cv_.wait_for(lock, 30s, [&] {
      for (const auto& hb : written_)
        if (pred(hb)) {
          found = hb;
          return true;
        }
      return false;
    });
    EXPECT_TRUE(ok) << "no such heartbeat among " << written_.size();
    return found;
  }

  size_t count() {
    std::lock_guard lock(mu_);
    return written_.size();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<idl::v2::ActorHeartbeat> written_;
};

TEST(HeartbeatThreadTest, WritesOneAtOnceWithNoRunAndStopsWithoutWaitingOutThePeriod) {
  Heartbeats heartbeats;
  {
    // An hour's period: the destructor must end the wait, or the test times out.
    HeartbeatThread thread(42, heartbeats.Writer(), 3600.0);
    const idl::v2::ActorHeartbeat hb = heartbeats.WaitFor([](const auto&) { return true; });
    EXPECT_EQ(hb.actor_id(), 42u);
    EXPECT_EQ(hb.schema_version(), idl::kStatusSchemaVersion);
    EXPECT_FALSE(hb.host().empty());
    EXPECT_EQ(hb.run_id(), "");
    EXPECT_EQ(hb.policy_version(), -1);
    EXPECT_EQ(hb.env_steps(), 0u);
    EXPECT_EQ(hb.env_steps_per_s(), 0.0);
    EXPECT_EQ(hb.chunks_sent(), 0u);
    EXPECT_EQ(hb.envs(), 0u);
    EXPECT_EQ(hb.pid(), ::getpid());
  }
  EXPECT_EQ(heartbeats.count(), 1u);
}

TEST(HeartbeatThreadTest, ReportsThePolicyAndProgressLastSet) {
  Heartbeats heartbeats;
  HeartbeatThread thread(7, heartbeats.Writer(), 0.001);
  thread.SetPolicy("run-a", 5, 12, 0.001);
  thread.SetProgress(480, 3, 250.5);
  // Set after the policy: a heartbeat with this progress carries that policy too.
  const idl::v2::ActorHeartbeat hb =
      heartbeats.WaitFor([](const idl::v2::ActorHeartbeat& h) { return h.chunks_sent() == 3; });
  EXPECT_EQ(hb.actor_id(), 7u);
  EXPECT_EQ(hb.run_id(), "run-a");
  EXPECT_EQ(hb.policy_version(), 5);
  EXPECT_EQ(hb.envs(), 12u);
  EXPECT_EQ(hb.env_steps(), 480u);
  EXPECT_EQ(hb.env_steps_per_s(), 250.5);
  EXPECT_EQ(hb.pid(), ::getpid());
}

config::DistConfig Dist(config::DistMode mode, int max_policy_lag) {
  config::DistConfig dist;
  dist.set_mode(mode);
  dist.set_max_policy_lag(max_policy_lag);
  return dist;
}

TEST(ChunkQuotaTest, SyncModeSendsOneChunkPerVersionWhateverTheLag) {
  ChunkQuota quota(Dist(config::SYNC, 3));
  EXPECT_EQ(quota.limit(), 1);
  EXPECT_FALSE(quota.spent());
  quota.Count();
  EXPECT_TRUE(quota.spent());
  quota.NewVersion();
  EXPECT_FALSE(quota.spent());
}

TEST(ChunkQuotaTest, AsyncModeSendsMaxPolicyLagPlusOnePerVersion) {
  ChunkQuota quota(Dist(config::ASYNC, 3));
  EXPECT_EQ(quota.limit(), 4);
  for (int i = 0; i < 4; ++i) {
    EXPECT_FALSE(quota.spent()) << i;
    quota.Count();
  }
  EXPECT_TRUE(quota.spent());
  quota.NewVersion();
  EXPECT_FALSE(quota.spent());
  EXPECT_EQ(ChunkQuota(Dist(config::ASYNC, 0)).limit(), 1);
}

// A link whose writes fail `failures` times and then succeed, and whose weights turn new after
// `fresh_checks` checks; it counts both.
struct FakeLink {
  int failures = 0;
  int fresh_checks = 1 << 30;
  int writes = 0, checks = 0;

  ChunkLink Link() {
    return {[this](idl::TrajectoryChunk&) { return ++writes > failures; },
            [this] { return ++checks > fresh_checks; },
            {}};
  }
};

idl::TrajectoryChunk Chunk() {
  idl::TrajectoryChunk chunk;
  chunk.actor_id(5);
  chunk.chunk_seq(9);
  chunk.policy_version(4);
  return chunk;
}

TEST(SendChunkTest, DeliversOnTheFirstTryWithoutAskingForWeights) {
  FakeLink fake;
  idl::TrajectoryChunk chunk = Chunk();
  EXPECT_TRUE(SendChunk(chunk, fake.Link(), nullptr));
  EXPECT_EQ(fake.writes, 1);
  EXPECT_EQ(fake.checks, 0);
}

TEST(SendChunkTest, RetriesUntilALearnerMatches) {
  FakeLink fake;
  fake.failures = 12;
  idl::TrajectoryChunk chunk = Chunk();
  EXPECT_TRUE(SendChunk(chunk, fake.Link(), nullptr));
  EXPECT_EQ(fake.writes, 13);
  EXPECT_EQ(fake.checks, 12);
}

TEST(SendChunkTest, DropsTheChunkOnceNewWeightsMakeItStale) {
  FakeLink fake;
  fake.failures = 100;
  fake.fresh_checks = 2;
  idl::TrajectoryChunk chunk = Chunk();
  EXPECT_FALSE(SendChunk(chunk, fake.Link(), nullptr));
  EXPECT_EQ(fake.writes, 3);
}

TEST(SendChunkTest, StopsWhenTheStopFlagIsRaisedEvenBeforeTheFirstTry) {
  std::atomic<bool> stop{true};
  FakeLink fake;
  idl::TrajectoryChunk chunk = Chunk();
  EXPECT_FALSE(SendChunk(chunk, fake.Link(), &stop));
  EXPECT_EQ(fake.writes, 0);

  stop = false;
  int writes = 0;
  const ChunkLink raising{[&](idl::TrajectoryChunk&) {
                            if (++writes == 2) stop = true;
                            return false;
                          },
                          [] { return false; },
                          {}};
  EXPECT_FALSE(SendChunk(chunk, raising, &stop));
  EXPECT_EQ(writes, 2);
}

TEST(SendChunkTest, WarnsOnTheFirstFailedTryAndEveryTenthAfter) {
  auto log = std::make_shared<std::ostringstream>();
  auto previous = spdlog::default_logger();
  spdlog::set_default_logger(std::make_shared<spdlog::logger>(
      "capture", std::make_shared<spdlog::sinks::ostream_sink_mt>(*log)));
  FakeLink fake;
  fake.failures = 100;
  fake.fresh_checks = 25;  // 26 failed tries: warnings after tries 1, 11 and 21
  idl::TrajectoryChunk chunk = Chunk();
  const bool sent = SendChunk(chunk, fake.Link(), nullptr);
  spdlog::set_default_logger(previous);
  EXPECT_FALSE(sent);
  EXPECT_EQ(fake.writes, 26);
  const std::string text = log->str();
  const std::string line = "actor 5: chunk 9 (policy v4) not delivered yet: no learner matched";
  size_t found = 0;
  for (size_t at = text.find(line); at != std::string::npos; at = text.find(line, at + 1)) ++found;
  EXPECT_EQ(found, 3u) << text;
}

TEST(SendChunkTest, GivesTheChunkUpOnceTheLinkIsLost) {
  FakeLink fake;
  fake.failures = 100;
  int looks = 0;
  ChunkLink link = fake.Link();
  link.lost = [&] { return ++looks == 4; };
  idl::TrajectoryChunk chunk = Chunk();
  EXPECT_FALSE(SendChunk(chunk, link, nullptr));
  EXPECT_EQ(fake.writes, 4);
  EXPECT_EQ(looks, 4);
  // Delivered on the first try: the link is not looked at.
  looks = 0;
  FakeLink ok;
  link = ok.Link();
  link.lost = [&] { return ++looks > 0; };
  EXPECT_TRUE(SendChunk(chunk, link, nullptr));
  EXPECT_EQ(looks, 0);
}

TEST(LearnerWatchTest, RunsOutAfterTheWaitWhichDoublesPerNewParticipantUntilTheLearnerIsMet) {
  const auto t0 = LearnerWatch::Clock::now();
  LearnerWatch watch(10.0, t0);
  EXPECT_FALSE(watch.Overdue(t0 + 10s));
  EXPECT_TRUE(watch.Overdue(t0 + 11s));
  EXPECT_DOUBLE_EQ(watch.Since(t0 + 11s), 11.0);
  // Each new participant that meets no learner waits twice as long, up to 80 s.
  auto t = t0 + 11s;
  for (double wait : {20.0, 40.0, 80.0, 80.0}) {
    watch.Rejoined(t);
    EXPECT_DOUBLE_EQ(watch.wait_s(), wait);
    watch.See(false, t + 1s);
    EXPECT_FALSE(watch.Overdue(t + std::chrono::duration_cast<LearnerWatch::Clock::duration>(
                                       std::chrono::duration<double>(wait))));
    EXPECT_TRUE(watch.Overdue(t + std::chrono::duration_cast<LearnerWatch::Clock::duration>(
                                      std::chrono::duration<double>(wait + 1))));
    t += std::chrono::seconds(static_cast<int>(wait) + 1);
  }
  // Meeting the learner starts the wait again, at its first length.
  watch.See(true, t);
  EXPECT_DOUBLE_EQ(watch.wait_s(), 10.0);
  EXPECT_FALSE(watch.Overdue(t + 10s));
  EXPECT_TRUE(watch.Overdue(t + 11s));
  // Not meeting it does not.
  watch.See(false, t + 5s);
  EXPECT_TRUE(watch.Overdue(t + 11s));
}

TEST(LearnerWatchTest, AWaitOfZeroNeverRunsOut) {
  const auto t0 = LearnerWatch::Clock::now();
  LearnerWatch watch(0.0, t0);
  EXPECT_FALSE(watch.Overdue(t0 + 1h));
  watch.Rejoined(t0);
  EXPECT_FALSE(watch.Overdue(t0 + 1h));
}

}  // namespace
}  // namespace locus::actor
