// Tests of the generated DDS types (idl/locus.idl): CDR round trips, and the two QoS facts the
// design relies on, checked with the shipped XML profiles over real Fast DDS participants on
// shared memory (no network): a late-joining reader of the TRANSIENT_LOCAL, KEEP_LAST 1 weights
// topic gets the latest weights at once, and the keyed trajectory reader, with unlimited
// resource limits, hears from more actors than the default max_instances of 10 (and why it has
// no limits: on 2.9.1 a sample refused for them is lost and wedges its writer).
#include <unistd.h>

#include <chrono>
#include <memory>
#include <numeric>
#include <set>
#include <string>
#include <vector>

#include <fastdds/dds/core/status/SampleRejectedStatus.hpp>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <gtest/gtest.h>

#include "idl/dds.h"
#include "idl/locus.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "tests/test_domain.h"

namespace locus::idl {
namespace {

namespace dds = eprosima::fastdds::dds;
using eprosima::fastrtps::Duration_t;
using eprosima::fastrtps::rtps::SerializedPayload_t;

using locus::testing::TestDomain;

TrajectoryChunk MakeChunk(uint32_t actor, int steps, int streams) {
  TrajectoryChunk c;
  c.actor_id(actor);
  c.schema_version(kSchemaVersion);
  c.run_id("test-run");
  c.chunk_seq(42);
  c.policy_version(7);
  c.steps(steps);
  c.streams(streams);
  c.actor_obs_size(9 * 49);
  c.critic_obs_size(11 * 49);
  c.embedding_dim(128);
  c.actions(11);
  const size_t n = static_cast<size_t>(steps) * streams;
  c.actor_obs().resize(n * 9 * 49);
  std::iota(c.actor_obs().begin(), c.actor_obs().end(), 0.5f);
  c.critic_obs().assign(n * 11 * 49, 0.25f);
  c.embedding().assign(n * 128, -1.0f);
  c.masks().assign(n * 11, 1);
  c.taken().assign(n, 3);
  c.log_probs().assign(n, -2.4f);
  c.values().assign(n, 1.5f);
  c.rewards().assign(n, -1.0f);
  c.next_values().assign(n, 1.25f);
  c.terminal().assign(n, 0);
  c.episode_end().assign(n, 0);
  c.episode_end()[n - 1] = 1;
  return c;
}

template <typename PubSub, typename T>
T RoundTrip(const T& in) {
  PubSub type;
  SerializedPayload_t payload(type.getSerializedSizeProvider(const_cast<T*>(&in))());
  EXPECT_TRUE(type.serialize(const_cast<T*>(&in), &payload));
  T out;
  EXPECT_TRUE(type.deserialize(&payload, &out));
  return out;
}

TEST(IdlTest, TypesRoundTripThroughCdr) {
  const TrajectoryChunk chunk = MakeChunk(3, 8, 4);
  EXPECT_EQ(RoundTrip<TrajectoryChunkPubSubType>(chunk), chunk);
  Weights w;
  w.schema_version(kSchemaVersion);
  w.run_id("r");
  w.policy_version(12);
  w.model().assign(300000, 0xAB);
  EXPECT_EQ(RoundTrip<WeightsPubSubType>(w), w);
  v2::ActorHeartbeat hb;
  hb.actor_id(5);
  hb.env_steps(1234);
  hb.env_steps_per_s(987.5);
  hb.host("node-7");
  EXPECT_EQ(RoundTrip<v2::ActorHeartbeatPubSubType>(hb), hb);
  v2::LearnerStatus st;
  st.update(3);
  st.eval_success(0.75);
  st.eval_success_by_scenario({0.5, 1.0, -1.0});
  v2::ActorReport a;
  a.actor_id(2);
  a.last_reject("shape: actor_obs has 3 floats");
  st.actors({a, a});
  EXPECT_EQ(RoundTrip<v2::LearnerStatusPubSubType>(st), st);
  // The key is the actor id, so each actor is its own instance.
  EXPECT_TRUE(TrajectoryChunkPubSubType().m_isGetKeyDefined);
}

// The tests below use the shipped QoS profiles (deploy/dds/locus_profiles.xml) through
// dds::Participant, on shared memory only: nothing leaves the host.
std::unique_ptr<locus::dds::Participant> ShmParticipant() {
  locus::dds::TransportOptions opt;
  opt.domain = TestDomain();
  auto p = locus::dds::Participant::Create(opt);
  EXPECT_TRUE(p.ok()) << p.status().ToString();
  return p.ok() ? std::move(p).value() : nullptr;
}

// A claimed test domain cannot be claimed again while its holder runs (flock conflicts between
// two opens of the lock file even within one process, as between two processes).
TEST(IdlTest, TestDomainIsHeldForTheProcess) {
  const int mine = TestDomain();
  EXPECT_GE(mine, locus::testing::kFirstTestDomain);
  EXPECT_LT(mine, locus::testing::kFirstTestDomain + locus::testing::kTestDomains);
  EXPECT_EQ(TestDomain(), mine);
  const auto dir = locus::testing::TestDomainDir();
  EXPECT_FALSE(locus::testing::ClaimDomain(dir, mine));
  // A free one can be claimed once (its lock then stays with this process until it exits).
  using locus::testing::kFirstTestDomain, locus::testing::kTestDomains;
  int other = -1;
  for (int d = kFirstTestDomain; other < 0 && d < kFirstTestDomain + kTestDomains; ++d)
    if (d != mine && locus::testing::ClaimDomain(dir, d)) other = d;
  ASSERT_GT(other, 0) << "every test domain is held";
  EXPECT_FALSE(locus::testing::ClaimDomain(dir, other));
}

TEST(IdlTest, LateJoinerGetsTheLatestWeightsAtOnce) {
  auto learner = ShmParticipant(), agent = ShmParticipant();
  ASSERT_TRUE(learner && agent);
  auto writer =
      learner->WriterOn<WeightsPubSubType>(kWeightsTopic, locus::dds::kWeightsWriterProfile);
  ASSERT_TRUE(writer.ok()) << writer.status().ToString();
  for (int64_t version : {1, 2, 3}) {
    Weights w;
    w.schema_version(kSchemaVersion);
    w.policy_version(version);
    w.model().assign(1'500'000, static_cast<uint8_t>(version));  // the size of a real model file
    ASSERT_TRUE((*writer)->write(&w));
  }
  // The reader joins after every write.
  auto reader =
      agent->ReaderOn<WeightsPubSubType>(kWeightsTopic, locus::dds::kWeightsReaderProfile);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  ASSERT_TRUE((*reader)->wait_for_unread_message(Duration_t(20, 0))) << "no weights within 20 s";
  Weights got;
  dds::SampleInfo info;
  ASSERT_EQ((*reader)->take_next_sample(&got, &info), ReturnCode_t::RETCODE_OK);
  ASSERT_TRUE(info.valid_data);
  EXPECT_EQ(got.policy_version(), 3);  // only the latest version was kept for late joiners
  EXPECT_EQ(got.model().size(), 1'500'000u);
  EXPECT_EQ(got.model().front(), 3);
  EXPECT_NE((*reader)->take_next_sample(&got, &info), ReturnCode_t::RETCODE_OK);
}

// What deploy/fuzz.sh found (tests/fuzz/corpus/*/regression_*): fastddsgen 2.9's decoders catch
// only NotEnoughMemoryException, so a sample whose encapsulation byte is not 0, or whose boolean
// is neither 0 nor 1, threw out of DataReader::take and would have killed the learner or an
// agent. dds::SafeType, which every locus topic uses, refuses them instead.
TEST(IdlTest, MalformedSamplesAreRefusedByTheDecoderInsteadOfThrowing) {
  TrajectoryChunk chunk = MakeChunk(2, 4, 2);
  TrajectoryChunkPubSubType plain;
  locus::dds::SafeType<TrajectoryChunkPubSubType> safe;
  SerializedPayload_t payload(plain.getSerializedSizeProvider(&chunk)());
  ASSERT_TRUE(plain.serialize(&chunk, &payload));
  TrajectoryChunk back;
  ASSERT_TRUE(safe.deserialize(&payload, &back));
  EXPECT_EQ(back, chunk);
  payload.data[0] = 0xff;  // the encapsulation's first byte must be 0
  EXPECT_ANY_THROW(plain.deserialize(&payload, &back));
  EXPECT_FALSE(safe.deserialize(&payload, &back));

  AgentObservation obs;
  obs.obs().assign(9 * 25, 0.5f);
  obs.mask().assign(11, 1);
  obs.estimate_requested(true);
  AgentObservationPubSubType plain_obs;
  locus::dds::SafeType<AgentObservationPubSubType> safe_obs;
  SerializedPayload_t obs_payload(plain_obs.getSerializedSizeProvider(&obs)());
  ASSERT_TRUE(plain_obs.serialize(&obs, &obs_payload));
  // estimate_requested is the byte before sent_ns (8 bytes, 8-aligned) at the end.
  uint32_t flag = obs_payload.length - 9;
  while (obs_payload.data[flag] != 1) --flag;
  obs_payload.data[flag] = 2;
  AgentObservation obs_back;
  EXPECT_ANY_THROW(plain_obs.deserialize(&obs_payload, &obs_back));
  EXPECT_FALSE(safe_obs.deserialize(&obs_payload, &obs_back));
}

// The default max_instances is 10: a reader with it silently drops the 11th actor's chunks. The
// shipped trajectory reader profile lifts the limit.
TEST(IdlTest, KeyedChunksFromMoreActorsThanTheDefaultInstanceLimit) {
  auto learner = ShmParticipant(), actors = ShmParticipant();
  ASSERT_TRUE(learner && actors);
  auto reader = learner->ReaderOn<TrajectoryChunkPubSubType>(kTrajectoryTopic,
                                                             locus::dds::kTrajectoryReaderProfile);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  // One writer per actor, as in a run (the writer profile keeps the default instance limit; an
  // actor writes one instance, its own id).
  constexpr uint32_t kActors = 80;
  std::vector<eprosima::fastdds::dds::DataWriter*> writers;
  for (uint32_t a = 0; a < kActors; ++a) {
    auto writer = actors->WriterOn<TrajectoryChunkPubSubType>(kTrajectoryTopic,
                                                              locus::dds::kTrajectoryWriterProfile);
    ASSERT_TRUE(writer.ok()) << writer.status().ToString();
    writers.push_back(*writer);
  }
  // The trajectory topic is VOLATILE: write once the reader is matched.
  for (auto* w : writers)
    ASSERT_TRUE(locus::dds::WaitUntil([&] { return locus::dds::MatchedReaders(w) > 0; },
                                      std::chrono::seconds(20)));
  for (uint32_t a = 0; a < kActors; ++a) {
    TrajectoryChunk c = MakeChunk(a, 4, 2);
    ASSERT_TRUE(writers[a]->write(&c)) << "actor " << a;
  }
  std::set<uint32_t> seen;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (seen.size() < kActors && std::chrono::steady_clock::now() < deadline) {
    if (!(*reader)->wait_for_unread_message(Duration_t(1, 0))) continue;
    TrajectoryChunk c;
    dds::SampleInfo info;
    while ((*reader)->take_next_sample(&c, &info) == ReturnCode_t::RETCODE_OK)
      if (info.valid_data) {
        EXPECT_EQ(c, MakeChunk(c.actor_id(), 4, 2));
        seen.insert(c.actor_id());
      }
  }
  EXPECT_EQ(seen.size(), kActors);
}

// Why the trajectory reader has no resource limits (deploy/dds/locus_profiles.xml), as Fast DDS
// 2.9.1 behaves: a reader that holds one sample per instance refuses a second that arrives
// before the first was taken, and that sample stays unacknowledged (backpressure, so far). But
// when the first is taken a second later (an update's time), the refused one was not repaired
// within 3 s in 10 of 10 runs here, and a third sample of its writer waits behind it (taken at
// once instead, it came in 9 of 10). That part is printed, not asserted, as it varies. So limits
// there could wedge an honest actor; the learner bounds its memory itself.
TEST(IdlTest, AReaderAtItsResourceLimitsLeavesTheRefusedSampleUnacknowledged) {
  auto learner = ShmParticipant(), actors = ShmParticipant();
  ASSERT_TRUE(learner && actors);
  auto topic = learner->Topic<TrajectoryChunkPubSubType>(kTrajectoryTopic);
  ASSERT_TRUE(topic.ok());
  dds::Subscriber* subscriber = learner->get()->create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
  ASSERT_NE(subscriber, nullptr);
  dds::DataReaderQos qos;
  ASSERT_EQ(subscriber->get_datareader_qos_from_profile(locus::dds::kTrajectoryReaderProfile, qos),
            ReturnCode_t::RETCODE_OK);
  qos.resource_limits().max_samples = 4;
  qos.resource_limits().max_instances = 4;
  qos.resource_limits().max_samples_per_instance = 1;
  dds::DataReader* reader = subscriber->create_datareader(*topic, qos);
  ASSERT_NE(reader, nullptr);
  auto writer = actors->WriterOn<TrajectoryChunkPubSubType>(kTrajectoryTopic,
                                                            locus::dds::kTrajectoryWriterProfile);
  ASSERT_TRUE(writer.ok()) << writer.status().ToString();
  ASSERT_TRUE(locus::dds::WaitUntil([&] { return locus::dds::MatchedReaders(*writer) > 0; },
                                    std::chrono::seconds(20)));
  std::vector<TrajectoryChunk> chunks(3, MakeChunk(3, 4, 2));
  for (uint32_t i = 0; i < chunks.size(); ++i) chunks[i].chunk_seq(i + 1);
  ASSERT_TRUE((*writer)->write(&chunks[0]));
  EXPECT_EQ((*writer)->wait_for_acknowledgments(Duration_t(10, 0)), ReturnCode_t::RETCODE_OK);
  ASSERT_TRUE((*writer)->write(&chunks[1]));  // no room: refused
  ASSERT_TRUE(locus::dds::WaitUntil(
      [&] {
        dds::SampleRejectedStatus rejected;
        reader->get_sample_rejected_status(rejected);
        return rejected.total_count > 0;
      },
      std::chrono::seconds(10)));
  dds::SampleRejectedStatus rejected;
  reader->get_sample_rejected_status(rejected);
  EXPECT_EQ(rejected.last_reason, dds::REJECTED_BY_SAMPLES_PER_INSTANCE_LIMIT);
  // Refused, so not acknowledged: the writer (an actor waits for this) does not get past it.
  EXPECT_NE((*writer)->wait_for_acknowledgments(Duration_t(1, 0)), ReturnCode_t::RETCODE_OK);
  TrajectoryChunk got;
  dds::SampleInfo info;
  ASSERT_EQ(reader->take_next_sample(&got, &info), ReturnCode_t::RETCODE_OK);
  EXPECT_EQ(got.chunk_seq(), 1u);
  EXPECT_NE(reader->take_next_sample(&got, &info), ReturnCode_t::RETCODE_OK);
  ASSERT_TRUE((*writer)->write(&chunks[2]));
  // Room for both now; whether the writer's repairs (heartbeat period 50 ms) bring them varies.
  int delivered = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(3);
  while (delivered < 2 && std::chrono::steady_clock::now() < deadline)
    if (reader->wait_for_unread_message(Duration_t(0, 100000000)))
      while (reader->take_next_sample(&got, &info) == ReturnCode_t::RETCODE_OK)
        if (info.valid_data) ++delivered;
  std::cerr << "after the take, " << delivered << " of the 2 later samples arrived within 3 s\n";
}

}  // namespace
}  // namespace locus::idl
