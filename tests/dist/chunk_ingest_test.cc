// The learner's rules for the chunks and heartbeats it receives (ChunkIngest), without DDS: every
// reject reason, sequence numbers, policy lag in both modes, readiness with an injected clock,
// the choice of chunks and the per-update stats.
#include "learner/dist/chunk_ingest.h"

#include <chrono>
#include <limits>
#include <memory>
#include <sstream>
#include <string>

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>

#include "actor/chunk_writer.h"
#include "common/rng.h"
#include "idl/topics.h"
#include "tests/dist/test_buffers.h"
#include "tests/process_util.h"

namespace locus::learner {
namespace {

using Clock = ChunkIngest::Clock;

// Chunks of 4 steps x 2 streams of a 2-agent game: 4 env steps each; with ppo.num_envs 2 a
// rollout's worth is 8 env steps, two chunks.
constexpr int kSteps = 4, kStreams = 2;

idl::TrajectoryChunk MakeIngestChunk(uint32_t actor, uint64_t seq, int64_t version,
                                     const std::string& run_id = "run-a") {
  idl::TrajectoryChunk c;
  actor::ToChunk(locus::testing::MakeBuffer(kSteps, kStreams, actor * 1000 + seq), {},
                 actor::ChunkMeta{actor, run_id, seq, version}, &c);
  return c;
}

idl::v2::ActorHeartbeat MakeHeartbeat(uint32_t actor, const std::string& run_id = "run-a") {
  idl::v2::ActorHeartbeat hb;
  hb.actor_id(actor);
  hb.schema_version(idl::kStatusSchemaVersion);
  hb.run_id(run_id);
  hb.pid(100 + actor);
  hb.envs(2);
  return hb;
}

Clock::duration Secs(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

class ChunkIngestTest : public ::testing::Test {
 protected:
  // `num_envs` 2: a rollout's worth is two chunks; 4: four.
  ChunkIngest Make(config::DistMode mode, int first_update_actors = 0, int max_lag = 1,
                   int num_envs = 2, double sync_quorum = 0.75) {
    config::LocusConfig config;
    config.mutable_ppo()->set_num_envs(num_envs);
    config.mutable_dist()->set_sync_quorum(sync_quorum);
    config.mutable_dist()->set_mode(mode);
    config.mutable_dist()->set_max_policy_lag(max_lag);
    config.mutable_dist()->set_actor_timeout_s(3.0);
    config.mutable_dist()->set_sync_patience_s(60.0);
    ChunkExpectation e;
    e.run_id = "run-a";
    e.steps = kSteps;
    e.agents = 2;
    e.actor_obs_size = 6;
    e.critic_obs_size = 7;
    e.embedding_dim = 3;
    e.actions = env::kNumActions;
    return ChunkIngest(log_.get(), config, e, first_update_actors);
  }

  std::ostringstream logged_;
  std::shared_ptr<spdlog::logger> log_ = std::make_shared<spdlog::logger>(
      "ingest", std::make_shared<spdlog::sinks::ostream_sink_st>(logged_));
  const Clock::time_point t0_ = Clock::time_point() + std::chrono::hours(1);
  actor::RolloutBuffer out_;
  ScenarioSummary episodes_;
};

TEST_F(ChunkIngestTest, AnotherRunsChunkIsRejectedAsRunIdAndKeepsNoActorLive) {
  ChunkIngest ingest = Make(config::SYNC);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0, "run-b"), t0_);
  EXPECT_EQ(ingest.rejected(ChunkReject::kRunId), 1);
  EXPECT_EQ(ingest.rejected(), 1);
  EXPECT_EQ(ingest.pending_chunks(), 0);
  EXPECT_EQ(ingest.live_actors(), 0);
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(100)));
  EXPECT_EQ(locus::testing::CountOccurrences(
                logged_.str(), "rejected chunk from actor 1 (seq 0, policy v0): run_id:"),
            1);
}

TEST_F(ChunkIngestTest, MalformedChunksAreRejectedByReason) {
  ChunkIngest ingest = Make(config::SYNC);
  ingest.BeginCollect(0, t0_);
  idl::TrajectoryChunk nan = MakeIngestChunk(1, 0, 0);
  nan.rewards()[3] = std::numeric_limits<float>::quiet_NaN();
  ingest.Accept(nan, t0_);
  idl::TrajectoryChunk shape = MakeIngestChunk(1, 0, 0);
  shape.steps(kSteps + 1);
  ingest.Accept(shape, t0_);
  idl::TrajectoryChunk masked = MakeIngestChunk(1, 0, 0);
  masked.taken()[2] = 1;
  ingest.Accept(masked, t0_);
  EXPECT_EQ(ingest.rejected(ChunkReject::kNonFinite), 1);
  EXPECT_EQ(ingest.rejected(ChunkReject::kShape), 1);
  EXPECT_EQ(ingest.rejected(ChunkReject::kInvalidAction), 1);
  EXPECT_EQ(ingest.rejected(), 3);
  EXPECT_EQ(ingest.pending_chunks(), 0);
  // A rejected chunk does not take its actor's sequence number: seq 0 is still the first.
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_);
  EXPECT_EQ(ingest.pending_chunks(), 1);
  EXPECT_EQ(ingest.rejected(), 3);
}

TEST_F(ChunkIngestTest, RejectLogsAreRateLimitedPerReason) {
  ChunkIngest ingest = Make(config::SYNC);
  ingest.BeginCollect(0, t0_);
  for (int i = 0; i < 100; ++i) ingest.Accept(MakeIngestChunk(1, 0, 0, "run-b"), t0_);
  EXPECT_EQ(ingest.rejected(ChunkReject::kRunId), 100);
  // The first five, then every hundredth.
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "rejected chunk from actor 1"), 6);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "(100 of this kind so far)"), 1);
}

TEST_F(ChunkIngestTest, SequenceZeroRestartsAnActor) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 100);
  ingest.BeginCollect(0, t0_);
  for (uint64_t seq : {0, 1, 2, 0, 1}) ingest.Accept(MakeIngestChunk(1, seq, 0), t0_);
  EXPECT_EQ(ingest.pending_chunks(), 5);
  EXPECT_EQ(ingest.rejected(), 0);
  EXPECT_EQ(ingest.lost(), 0);
}

TEST_F(ChunkIngestTest, ALowerSequenceNumberIsRejectedOutOfOrderAndARepeatIsADuplicate) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 100);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_);
  ingest.Accept(MakeIngestChunk(1, 1, 0), t0_);
  ingest.Accept(MakeIngestChunk(1, 1, 0), t0_);  // repeated: a retransmission, dropped
  ingest.Accept(MakeIngestChunk(1, 2, 0), t0_);
  ingest.Accept(MakeIngestChunk(1, 1, 0), t0_);  // lower
  EXPECT_EQ(ingest.rejected(ChunkReject::kOutOfOrder), 1);
  EXPECT_EQ(ingest.duplicates(), 1);
  EXPECT_EQ(ingest.pending_chunks(), 3);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "out_of_order: chunk_seq 1 after 2"),
            1);
  EXPECT_EQ(
      locus::testing::CountOccurrences(logged_.str(), "chunk 1 arrived again (a retransmission)"),
      1);
  EXPECT_THAT(ingest.Summary(),
              ::testing::HasSubstr("lost 0; duplicates 1; rejected: out_of_order 1"));
  // Another actor's numbers are its own.
  ingest.Accept(MakeIngestChunk(2, 1, 0), t0_);
  EXPECT_EQ(ingest.rejected(), 1);
}

TEST_F(ChunkIngestTest, AWriterThatClaimsAnotherActorsIdCannotPutItsChunksOutOfOrder) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 100);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_, "writer-a");
  // A forger says it is actor 1 and jumps far ahead in its sequence numbers.
  ingest.Accept(MakeIngestChunk(1, 1000, 0), t0_, "writer-forged");
  // The real actor 1 goes on from its own numbers: nothing rejected, nothing lost.
  ingest.Accept(MakeIngestChunk(1, 1, 0), t0_, "writer-a");
  ingest.Accept(MakeIngestChunk(1, 2, 0), t0_, "writer-a");
  EXPECT_EQ(ingest.rejected(ChunkReject::kOutOfOrder), 0);
  EXPECT_EQ(ingest.lost(), 0);
  EXPECT_EQ(ingest.pending_chunks(), 4);
  // Keyed by actor id alone (no writer identity), the forger would have: 1 and 2 out of order.
  ChunkIngest by_id = Make(config::ASYNC, 0, 100);
  by_id.BeginCollect(0, t0_);
  for (uint64_t seq : {0, 1000, 1, 2}) by_id.Accept(MakeIngestChunk(1, seq, 0), t0_);
  EXPECT_EQ(by_id.rejected(ChunkReject::kOutOfOrder), 2);
}

TEST_F(ChunkIngestTest, SequenceGapCountsLostChunks) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 100);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_);
  ingest.Accept(MakeIngestChunk(1, 4, 0), t0_);
  ingest.Accept(MakeIngestChunk(1, 6, 0), t0_);
  EXPECT_EQ(ingest.lost(), 4);
  EXPECT_EQ(ingest.pending_chunks(), 3);  // the chunks after a gap are still good
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "actor 1: chunks 1..3 never arrived"),
            1);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "actor 1: chunks 5..5 never arrived"),
            1);
  EXPECT_NE(ingest.Summary().find("lost 4"), std::string::npos) << ingest.Summary();
}

TEST_F(ChunkIngestTest, FutureVersionIsRejectedButItsActorIsHeardOf) {
  ChunkIngest ingest = Make(config::ASYNC);
  ingest.BeginCollect(5, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 6), t0_);
  EXPECT_EQ(ingest.rejected(ChunkReject::kFutureVersion), 1);
  EXPECT_EQ(ingest.pending_chunks(), 0);
  EXPECT_EQ(ingest.live_actors(), 1);
  EXPECT_EQ(
      locus::testing::CountOccurrences(logged_.str(), "policy v6 is newer than the learner's v5"),
      1);
  // Its sequence number counted: the same number again is a duplicate, a lower one out of order.
  ingest.Accept(MakeIngestChunk(1, 2, 5), t0_);
  ingest.Accept(MakeIngestChunk(1, 2, 5), t0_);
  ingest.Accept(MakeIngestChunk(1, 1, 5), t0_);
  EXPECT_EQ(ingest.duplicates(), 1);
  EXPECT_EQ(ingest.rejected(ChunkReject::kOutOfOrder), 1);
}

TEST_F(ChunkIngestTest, SyncCountsAnOlderVersionAsStaleAndDoesNotUseIt) {
  ChunkIngest ingest = Make(config::SYNC);
  ingest.Heartbeat(MakeHeartbeat(1), t0_);
  ingest.BeginCollect(5, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 4), t0_);
  EXPECT_EQ(ingest.stale(), 1);
  EXPECT_EQ(ingest.rejected(), 0);
  EXPECT_EQ(ingest.pending_chunks(), 0);
  EXPECT_FALSE(ingest.Ready(t0_));
  ingest.Accept(MakeIngestChunk(1, 1, 5), t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 1);
  EXPECT_EQ(stats.stale, 1);
  EXPECT_EQ(stats.lag_max, 0);
}

TEST_F(ChunkIngestTest, AsyncCountsAVersionBeyondTheLagAsStaleAndUsesTheRest) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 1);
  ingest.BeginCollect(5, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 3), t0_);  // lag 2 > 1
  ingest.Accept(MakeIngestChunk(1, 1, 4), t0_);  // lag 1
  EXPECT_EQ(ingest.stale(), 1);
  EXPECT_EQ(ingest.pending_chunks(), 1);
  EXPECT_FALSE(ingest.Ready(t0_));  // 4 of 8 env steps
  ingest.Accept(MakeIngestChunk(2, 0, 5), t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 2);
  EXPECT_EQ(stats.env_steps, 8);
  EXPECT_EQ(stats.stale, 1);
  EXPECT_EQ(stats.lag_max, 1);
  EXPECT_DOUBLE_EQ(stats.lag_mean, 0.5);
  EXPECT_EQ(out_.steps, kSteps);
  EXPECT_EQ(out_.streams, 2 * kStreams);
}

TEST_F(ChunkIngestTest, AsyncDropsPendingChunksThatAgedPastTheLag) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 1);
  ingest.BeginCollect(5, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 4), t0_);
  ingest.Accept(MakeIngestChunk(1, 1, 5), t0_);
  ingest.Accept(MakeIngestChunk(1, 2, 5), t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 2);
  ASSERT_EQ(ingest.pending_chunks(), 1);  // a v5 chunk beyond the rollout's worth
  ingest.BeginCollect(6, t0_);            // lag 1: kept
  EXPECT_EQ(ingest.pending_chunks(), 1);
  EXPECT_EQ(ingest.stale(), 0);
  ingest.BeginCollect(7, t0_);  // lag 2: dropped as stale
  EXPECT_EQ(ingest.pending_chunks(), 0);
  EXPECT_EQ(ingest.stale(), 1);
  ingest.Accept(MakeIngestChunk(1, 3, 7), t0_);
  ingest.Accept(MakeIngestChunk(1, 4, 7), t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats next;
  ingest.Take(out_, episodes_, next);
  EXPECT_EQ(next.stale, 1);
}

TEST_F(ChunkIngestTest, SyncWaitsForEveryLiveActorThenGivesUpAfterThePatience) {
  // A rollout's worth is four chunks: three actors with one each deliver less.
  ChunkIngest ingest = Make(config::SYNC, 0, 1, /*num_envs=*/4);
  for (uint32_t id : {1, 2, 3}) ingest.Heartbeat(MakeHeartbeat(id), t0_);
  ingest.BeginCollect(0, t0_);
  EXPECT_FALSE(ingest.Ready(t0_));  // nothing in hand: the patience has not started
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_ + Secs(10));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(10)));  // the patience starts here
  ingest.Accept(MakeIngestChunk(2, 0, 0), t0_ + Secs(20));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(20)));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(69)));  // 59 s of 60: actor 3 is still awaited
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(71)));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 2);
  EXPECT_EQ(stats.actors, 3);

  // The next update: as soon as every live actor has delivered.
  ingest.BeginCollect(1, t0_ + Secs(80));
  ingest.Accept(MakeIngestChunk(1, 1, 1), t0_ + Secs(80));
  ingest.Accept(MakeIngestChunk(3, 0, 1), t0_ + Secs(80));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(80)));
  ingest.Accept(MakeIngestChunk(2, 1, 1), t0_ + Secs(81));
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(81)));
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 3);
  EXPECT_EQ(ingest.pending_chunks(), 0);
}

// The straggler policy (dist.sync_quorum 0.75, dist.straggler_grace 0.5, the defaults): eight
// live actors, a rollout's worth is all eight chunks. Once six have delivered (in 2 s), the
// other two get half as long again (1 s); then the update goes ahead without them. Their
// chunks, when they come, are stale; each actor's first chunk used is logged.
TEST_F(ChunkIngestTest, SyncGoesAheadWithoutStragglersOnceTheQuorumsGraceHasPassed) {
  ChunkIngest ingest = Make(config::SYNC, 0, 1, /*num_envs=*/8);
  for (uint32_t id = 1; id <= 8; ++id) ingest.Heartbeat(MakeHeartbeat(id), t0_);
  ingest.BeginCollect(0, t0_);
  for (uint32_t id = 1; id <= 5; ++id) ingest.Accept(MakeIngestChunk(id, 0, 0), t0_ + Secs(1));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(1.9)));  // 5 of 8: below the quorum of 6
  ingest.Accept(MakeIngestChunk(6, 0, 0), t0_ + Secs(2));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(2)));  // the quorum: its grace (1 s) starts
  ingest.Accept(MakeIngestChunk(7, 0, 0), t0_ + Secs(2.5));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(2.9)));  // the seventh came within it; 8 still owed
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(3.01)));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 7);
  EXPECT_EQ(ingest.preempted(), 1);
  EXPECT_EQ(ingest.preemptions(), 1);
  EXPECT_NE(logged_.str().find("the update goes ahead without 1 straggler(s) (actor 8)"),
            std::string::npos)
      << logged_.str();
  EXPECT_NE(logged_.str().find("actor 7: first chunk used (policy v0); 7 actor(s)"),
            std::string::npos);
  EXPECT_NE(ingest.Summary().find("stragglers left behind 1 (in 1 updates)"), std::string::npos)
      << ingest.Summary();
  // The straggler's chunk of v0 arrives during v1: stale, not used.
  ingest.BeginCollect(1, t0_ + Secs(3.1));
  ingest.Accept(MakeIngestChunk(8, 0, 0), t0_ + Secs(3.2));
  EXPECT_EQ(ingest.stale(), 1);
  // When everyone delivers, no grace is waited out: ready at once.
  for (uint32_t id = 1; id <= 7; ++id) ingest.Accept(MakeIngestChunk(id, 1, 1), t0_ + Secs(4));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(4)));
  ingest.Accept(MakeIngestChunk(8, 1, 1), t0_ + Secs(4.1));
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(4.1)));
}

// sync_quorum 1: the update waits for every live actor (within the patience), however long.
TEST_F(ChunkIngestTest, AQuorumOfOneWaitsForEveryLiveActor) {
  ChunkIngest ingest = Make(config::SYNC, 0, 1, /*num_envs=*/8, /*sync_quorum=*/1.0);
  for (uint32_t id = 1; id <= 8; ++id) ingest.Heartbeat(MakeHeartbeat(id), t0_);
  ingest.BeginCollect(0, t0_);
  for (uint32_t id = 1; id <= 7; ++id) ingest.Accept(MakeIngestChunk(id, 0, 0), t0_ + Secs(1));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(2.9)));  // heartbeats keep actor 8 live until 3 s
  ingest.Heartbeat(MakeHeartbeat(8), t0_ + Secs(2.9));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(30)));
  EXPECT_EQ(ingest.preempted(), 0);
}

TEST_F(ChunkIngestTest, SyncStartsOnARolloutsWorthWithoutWaitingForEveryLiveActor) {
  // A rollout's worth is two chunks; actor 3 only beats (a heartbeat-only fake, or a slow one).
  ChunkIngest ingest = Make(config::SYNC);
  for (uint32_t id : {1, 2, 3}) ingest.Heartbeat(MakeHeartbeat(id), t0_);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_);
  EXPECT_FALSE(ingest.Ready(t0_));
  ingest.Accept(MakeIngestChunk(2, 0, 0), t0_ + Secs(1));
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(1)));  // not waiting for actor 3
  // A third chunk before the update starts: a rollout's worth already waits, so it could not be
  // used before its version passed: stale at once (the bound on pending memory).
  ingest.Accept(MakeIngestChunk(1, 1, 0), t0_ + Secs(1));
  EXPECT_EQ(ingest.pending_chunks(), 2);
  EXPECT_EQ(ingest.stale(), 1);
  EXPECT_EQ(ingest.excess(), 1);
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 2);
  EXPECT_EQ(stats.env_steps, 8);
  EXPECT_EQ(ingest.used(), 2);
  EXPECT_EQ(ingest.pending_chunks(), 0);
  ingest.BeginCollect(1, t0_ + Secs(2));
  EXPECT_EQ(ingest.stale(), 1);
}

// However many chunks of usable versions arrive (a writer that ignores its quota, under many
// actor ids), at most a rollout's worth per usable version waits: async with lag 2, three
// rollouts' worth (six chunks of 4 env steps); the rest is counted stale and logged.
TEST_F(ChunkIngestTest, PendingChunksNeverExceedARolloutsWorthPerUsableVersion) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 2);
  ingest.BeginCollect(5, t0_);
  for (uint32_t actor = 1; actor <= 40; ++actor)
    ingest.Accept(MakeIngestChunk(actor, 0, 3 + actor % 3), t0_);
  EXPECT_EQ(ingest.pending_chunks(), 6);
  EXPECT_EQ(ingest.stale(), 34);
  EXPECT_EQ(ingest.excess(), 34);
  EXPECT_EQ(ingest.rejected(), 0);
  // Taking a rollout's worth makes room for as much again.
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 2);
  for (uint32_t actor = 41; actor <= 45; ++actor) ingest.Accept(MakeIngestChunk(actor, 0, 5), t0_);
  EXPECT_EQ(ingest.pending_chunks(), 6);
  EXPECT_EQ(ingest.excess(), 37);
}

TEST_F(ChunkIngestTest, AHungActorIsNotWaitedForUntilItAdvancesAgain) {
  ChunkIngest ingest = Make(config::SYNC, 0, 1, /*num_envs=*/4);
  idl::v2::ActorHeartbeat one = MakeHeartbeat(1), two = MakeHeartbeat(2);
  one.policy_version(0);
  two.policy_version(0);
  two.env_steps(500);
  ingest.Heartbeat(one, t0_);
  ingest.Heartbeat(two, t0_);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_ + Secs(1));
  // Actor 2 holds v0, owes its chunk, and its heartbeats show the same env steps.
  for (double t = 1; t <= 59; t += 1) {
    ingest.Heartbeat(one, t0_ + Secs(t));
    ingest.Heartbeat(two, t0_ + Secs(t));
    ingest.ExpireActors(t0_ + Secs(t));
  }
  EXPECT_EQ(ingest.live_actors(), 2);
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(59)));
  ingest.Heartbeat(two, t0_ + Secs(60.5));
  ingest.ExpireActors(t0_ + Secs(60.5));  // 60.5 s of standing still, dist.hung_actor_s = 60
  EXPECT_EQ(ingest.live_actors(), 1);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "actor 2 hung: it holds policy v0"), 1);
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(60.5)));  // every live actor has delivered
  // Its heartbeats alone do not make it live again; advancing env steps do.
  ingest.Heartbeat(two, t0_ + Secs(61));
  EXPECT_EQ(ingest.live_actors(), 1);
  two.env_steps(600);
  ingest.Heartbeat(two, t0_ + Secs(62));
  EXPECT_EQ(ingest.live_actors(), 2);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "actor 2 advances again"), 1);
  // Actor 1 delivered v0: standing still since then, it is not hung.
  ingest.Heartbeat(one, t0_ + Secs(62));
  ingest.ExpireActors(t0_ + Secs(62.1));
  EXPECT_EQ(ingest.live_actors(), 2);
}

TEST_F(ChunkIngestTest, ActorsWhoseEnvsDoNotFitARolloutAreReported) {
  // A rollout's worth is 8 env steps: chunks of 4 steps per env, so 2 envs in all fit.
  ChunkIngest ingest = Make(config::SYNC);
  idl::v2::ActorHeartbeat hb = MakeHeartbeat(1);
  hb.envs(1);
  ingest.Heartbeat(hb, t0_);  // 4 env steps per version
  EXPECT_EQ(locus::testing::CountOccurrences(
                logged_.str(),
                "the 1 live actors run 1 envs: 4 env steps per version, less "
                "than a rollout's 8"),
            1);
  hb = MakeHeartbeat(2);
  hb.envs(1);
  ingest.Heartbeat(hb, t0_);  // 8: fits, nothing said
  hb = MakeHeartbeat(3);
  hb.envs(2);
  ingest.Heartbeat(hb, t0_);  // 16
  EXPECT_EQ(locus::testing::CountOccurrences(
                logged_.str(),
                "the 3 live actors run 4 envs: 16 env steps per version, more "
                "than a rollout's 8 (ppo.horizon_env_steps): each sync update "
                "uses 8 and the rest goes stale; give the actors fewer envs "
                "(about 2 in all)"),
            1);
  ingest.Heartbeat(hb, t0_);  // no change, no new line
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "live actors run"), 2);
}

TEST_F(ChunkIngestTest, SyncDoesNotWaitForADeadActor) {
  ChunkIngest ingest = Make(config::SYNC);
  for (uint32_t id : {1, 2}) ingest.Heartbeat(MakeHeartbeat(id), t0_);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_);
  EXPECT_FALSE(ingest.Ready(t0_));
  ingest.ActorDied(2);
  EXPECT_EQ(ingest.live_actors(), 1);
  EXPECT_TRUE(ingest.Ready(t0_));
}

TEST_F(ChunkIngestTest, FirstUpdateWaitsForTheSpawnedActorsOnly) {
  ChunkIngest ingest = Make(config::ASYNC, /*first_update_actors=*/2);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_);
  ingest.Accept(MakeIngestChunk(1, 1, 0), t0_);
  EXPECT_EQ(ingest.live_actors(), 1);
  EXPECT_FALSE(ingest.Ready(t0_));  // a rollout's worth, but only one of two actors
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(30)));
  ingest.Heartbeat(MakeHeartbeat(2), t0_ + Secs(31));
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(31)));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  // Later updates do not wait for the count again.
  ingest.ActorDied(2);
  ingest.BeginCollect(1, t0_ + Secs(40));
  ingest.Accept(MakeIngestChunk(1, 2, 1), t0_ + Secs(40));
  ingest.Accept(MakeIngestChunk(1, 3, 1), t0_ + Secs(40));
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(40)));
}

TEST_F(ChunkIngestTest, FirstUpdateStopsWaitingForMinActorsAfterThePatience) {
  ChunkIngest ingest = Make(config::SYNC, /*first_update_actors=*/3);
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 0), t0_);
  EXPECT_FALSE(ingest.Ready(t0_));
  EXPECT_FALSE(ingest.Ready(t0_ + Secs(59)));
  // The one live actor has delivered: once the patience is over the update goes ahead.
  EXPECT_TRUE(ingest.Ready(t0_ + Secs(60)));
}

TEST_F(ChunkIngestTest, AsyncTakesTheOldestVersionsFirstUpToARolloutsWorth) {
  ChunkIngest ingest = Make(config::ASYNC, 0, 2);
  ingest.BeginCollect(5, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 5), t0_);
  ingest.Accept(MakeIngestChunk(2, 0, 3), t0_);
  ingest.Accept(MakeIngestChunk(3, 0, 4), t0_);
  ingest.Accept(MakeIngestChunk(4, 0, 5), t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.chunks, 2);
  EXPECT_EQ(stats.env_steps, 8);
  EXPECT_EQ(stats.lag_max, 2);
  EXPECT_DOUBLE_EQ(stats.lag_mean, 1.5);
  EXPECT_EQ(ingest.pending_chunks(), 2);
  EXPECT_EQ(ingest.used(), 2);
  EXPECT_EQ(ingest.Summary(),
            "chunks used per actor: actor 2: 1, actor 3: 1; stale 0; lost 0; rejected: none");
  // The v3 chunk came first, then v4: their streams, side by side.
  const actor::RolloutBuffer v3 = locus::testing::MakeBuffer(kSteps, kStreams, 2 * 1000),
                             v4 = locus::testing::MakeBuffer(kSteps, kStreams, 3 * 1000);
  ASSERT_EQ(out_.streams, 2 * kStreams);
  EXPECT_EQ(out_.actor_obs[0], v3.actor_obs[0]);
  EXPECT_EQ(out_.actor_obs[kStreams * 6], v4.actor_obs[0]);
  // The next update takes the two v5 chunks.
  ingest.BeginCollect(5, t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats next;
  ingest.Take(out_, episodes_, next);
  EXPECT_EQ(next.chunks, 2);
  EXPECT_EQ(next.lag_max, 0);
  EXPECT_EQ(ingest.Summary(),
            "chunks used per actor: actor 1: 1, actor 2: 1, actor 3: 1, actor 4: 1; stale 0; lost "
            "0; rejected: none");
}

TEST_F(ChunkIngestTest, HeartbeatsOfAnotherRunAreIgnored) {
  ChunkIngest ingest = Make(config::SYNC);
  ingest.Heartbeat(MakeHeartbeat(1, "run-b"), t0_);
  ingest.Heartbeat(MakeHeartbeat(1, "run-b"), t0_);
  EXPECT_EQ(ingest.live_actors(), 0);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(),
                                             "ignoring actor 1 (pid 101): it follows run 'run-b'"),
            1);
  // An actor without weights yet (an empty run id proves nothing) is not live until it reports
  // this run; one that moves to another run leaves it.
  ingest.Heartbeat(MakeHeartbeat(2, ""), t0_);
  EXPECT_EQ(ingest.live_actors(), 0);
  ingest.Heartbeat(MakeHeartbeat(2), t0_);
  EXPECT_EQ(ingest.live_actors(), 1);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(),
                                             "actor 2 is live (pid 102, 2 envs, policy v0)"),
            1);
  ingest.Heartbeat(MakeHeartbeat(2, "run-b"), t0_);
  EXPECT_EQ(ingest.live_actors(), 0);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "actor 2 left this run"), 1);
  // An unknown schema counts for nothing.
  idl::v2::ActorHeartbeat other_schema = MakeHeartbeat(3);
  other_schema.schema_version(idl::kStatusSchemaVersion + 1);
  ingest.Heartbeat(other_schema, t0_);
  EXPECT_EQ(ingest.live_actors(), 0);
  other_schema.schema_version(1);  // the status topics' schema before v2
  ingest.Heartbeat(other_schema, t0_);
  EXPECT_EQ(ingest.live_actors(), 0);
}

TEST_F(ChunkIngestTest, ActorIsLostAfterTheTimeoutWithoutHeartbeatOrChunk) {
  ChunkIngest ingest = Make(config::SYNC);
  ingest.Heartbeat(MakeHeartbeat(1), t0_);
  ingest.Heartbeat(MakeHeartbeat(2), t0_);
  ingest.ExpireActors(t0_ + Secs(2.9));
  EXPECT_EQ(ingest.live_actors(), 2);
  ingest.Heartbeat(MakeHeartbeat(1), t0_ + Secs(2));
  ingest.BeginCollect(0, t0_);
  ingest.Accept(MakeIngestChunk(2, 0, 0), t0_ + Secs(2.5));  // an accepted chunk is news too
  ingest.ExpireActors(t0_ + Secs(4.9));
  EXPECT_EQ(ingest.live_actors(), 2);
  ingest.Heartbeat(MakeHeartbeat(2), t0_ + Secs(5));
  ingest.ExpireActors(t0_ + Secs(5.1));
  EXPECT_EQ(ingest.live_actors(), 1);
  EXPECT_EQ(locus::testing::CountOccurrences(logged_.str(), "actor 1 lost: no heartbeat for 3.1 s"),
            1);
  // Heard of again: live again.
  ingest.Heartbeat(MakeHeartbeat(1), t0_ + Secs(6));
  EXPECT_EQ(ingest.live_actors(), 2);
}

TEST_F(ChunkIngestTest, StatsCountSinceTheLastUpdate) {
  ChunkIngest ingest = Make(config::SYNC);
  ingest.Heartbeat(MakeHeartbeat(1), t0_);
  ingest.BeginCollect(3, t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 3, "run-b"), t0_);
  ingest.Accept(MakeIngestChunk(1, 0, 9), t0_);  // future
  ingest.Accept(MakeIngestChunk(1, 1, 2), t0_);  // stale
  ingest.Accept(MakeIngestChunk(1, 2, 3), t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats stats;
  ingest.Take(out_, episodes_, stats);
  EXPECT_EQ(stats.rejected, 2);
  EXPECT_EQ(stats.stale, 1);
  EXPECT_EQ(stats.chunks, 1);
  EXPECT_EQ(stats.env_steps, 4);
  EXPECT_EQ(stats.actors, 1);
  EXPECT_EQ(stats.lag_max, 0);
  EXPECT_DOUBLE_EQ(stats.lag_mean, 0.0);

  ingest.BeginCollect(4, t0_);
  ingest.Accept(MakeIngestChunk(1, 3, 3), t0_);  // stale
  ingest.Accept(MakeIngestChunk(1, 4, 4), t0_);
  ASSERT_TRUE(ingest.Ready(t0_));
  CollectStats next;
  ingest.Take(out_, episodes_, next);
  EXPECT_EQ(next.rejected, 0);
  EXPECT_EQ(next.stale, 1);
  EXPECT_EQ(ingest.rejected(), 2);
  EXPECT_EQ(ingest.stale(), 2);
  EXPECT_EQ(ingest.used(), 2);
  EXPECT_EQ(ingest.Summary(),
            "chunks used per actor: actor 1: 2; stale 2; lost 0; rejected: run_id 1, "
            "future_version 1");
}

TEST(ChunkIngestDefaultTest, SummaryOfAnIngestThatSawNothing) {
  EXPECT_EQ(ChunkIngest().Summary(),
            "chunks used per actor: none; stale 0; lost 0; rejected: none");
}

}  // namespace
}  // namespace locus::learner
