// idl/shm_housekeeping.h: the participant ids that avoid a dead predecessor's SHM ports, and the
// removal of dead processes' segments, on a directory of the test's own and on /dev/shm.
#include "idl/shm_housekeeping.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fmt/format.h>
#include <gtest/gtest.h>

#include "idl/dds.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "tests/test_domain.h"

namespace locus::dds {
namespace {

namespace fs = std::filesystem;
using locus::testing::TestDomain;

class ShmDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / fmt::format("locus_shm_{}", ::getpid());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  // A file of `bytes` bytes, last written `age` ago.
  fs::path Make(const std::string& name, size_t bytes = 0,
                std::chrono::seconds age = std::chrono::seconds(60)) {
    const fs::path path = dir_ / name;
    std::ofstream(path) << std::string(bytes, 'x');
    fs::last_write_time(path, fs::file_time_type::clock::now() - age);
    return path;
  }
  fs::path dir_;
};

TEST(ShmUnicastPortsTest, AreTheRtpsWellKnownUnicastPorts) {
  EXPECT_EQ(ShmUnicastPorts(0, 0), (std::array<int, 2>{7410, 7411}));
  EXPECT_EQ(ShmUnicastPorts(151, 2), (std::array<int, 2>{45164, 45165}));
}

TEST_F(ShmDirTest, TheFirstIdWhosePortsNoProcessUsedIsTaken) {
  EXPECT_EQ(UnusedShmParticipantId(151, dir_.string()), 0);
  Make("fastrtps_port45160");  // id 0's metatraffic port (a dead or live process's)
  EXPECT_EQ(UnusedShmParticipantId(151, dir_.string()), 1);
  Make("fastrtps_port45163");  // id 1's user-data port
  Make("fastrtps_port45150");  // the multicast port is no participant's
  EXPECT_EQ(UnusedShmParticipantId(151, dir_.string()), 2);
  // Another domain's ports do not count.
  EXPECT_EQ(UnusedShmParticipantId(150, dir_.string()), 0);
}

TEST_F(ShmDirTest, LivePeersAreTheDomainsDiscoveryPortsWhoseLockIsHeld) {
  // Domain 151: shared port 45150; participant ids 0, 1, 2 have metatraffic ports 45160, 45162,
  // 45164 (user data one above each).
  const std::vector<fs::path> held = {
      Make("fastrtps_port45164_el"),  // a live participant, id 2
      Make("fastrtps_port45160_el"),  // and id 0
      Make("fastrtps_port45161_el"),  // id 0's user-data port: not a discovery port
      Make("fastrtps_port45400_el"),  // domain 152's shared port
      Make("fastrtps_port45410_el"),  // a participant of domain 152
  };
  Make("fastrtps_port45162_el");  // dead: nobody holds its lock
  Make("fastrtps_port45166");     // closed cleanly: no lock file
  Make("fastrtps_port45150_sl");  // the shared port
  std::vector<int> fds;
  for (const fs::path& p : held) {
    fds.push_back(::open(p.c_str(), O_RDWR));
    ASSERT_GE(fds.back(), 0);
    ASSERT_EQ(::flock(fds.back(), LOCK_EX | LOCK_NB), 0);
  }
  EXPECT_EQ(LiveShmDiscoveryPorts(151, dir_.string()), (std::vector<int>{45160, 45164}));
  EXPECT_EQ(LiveShmDiscoveryPorts(152, dir_.string()), (std::vector<int>{45410}));
  for (int fd : fds) ::close(fd);
  EXPECT_TRUE(LiveShmDiscoveryPorts(151, dir_.string()).empty());
}

TEST_F(ShmDirTest, OnlyOldSegmentsWhoseLockNoProcessHoldsAreRemoved) {
  Make("fastrtps_00112233445566aa", 4096);  // dead: its lock is free and old
  Make("fastrtps_00112233445566aa_el");
  Make("fastrtps_00112233445566bb", 100);  // live: its owner holds the lock
  const fs::path held = Make("fastrtps_00112233445566bb_el");
  Make("fastrtps_00112233445566cc", 100);  // being made: the lock is too young to judge
  Make("fastrtps_00112233445566cc_el", 0, std::chrono::seconds(0));
  Make("fastrtps_port45160", 100);  // ports are left alone
  Make("fastrtps_port45160_el");
  Make("other_00112233445566dd_el");  // not Fast DDS's
  const int fd = ::open(held.c_str(), O_RDWR);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0);

  const ShmCleanup done = RemoveDeadShmSegments(dir_.string());
  ::close(fd);
  EXPECT_EQ(done.segments, 1);
  EXPECT_EQ(done.bytes, 4096u);
  EXPECT_FALSE(fs::exists(dir_ / "fastrtps_00112233445566aa"));
  EXPECT_FALSE(fs::exists(dir_ / "fastrtps_00112233445566aa_el"));
  for (const char* kept :
       {"fastrtps_00112233445566bb", "fastrtps_00112233445566bb_el", "fastrtps_00112233445566cc",
        "fastrtps_00112233445566cc_el", "fastrtps_port45160", "fastrtps_port45160_el",
        "other_00112233445566dd_el"})
    EXPECT_TRUE(fs::exists(dir_ / kept)) << kept;
  // The lock is free now, but the segment is kept until it is old enough.
  EXPECT_EQ(RemoveDeadShmSegments(dir_.string(), std::chrono::seconds(3600)).segments, 0);
}

// The SHM profile: a participant skips the ids whose ports a killed predecessor left in
// /dev/shm (here, files standing for them), and another participant of the same process takes
// the next id.
TEST(ShmParticipantTest, ParticipantsTakeIdsWhosePortsNoEarlierProcessUsed) {
  const int domain = TestDomain();
  const fs::path shm = kShmDir;
  const int first = UnusedShmParticipantId(domain);
  ASSERT_GE(first, 0);
  std::vector<fs::path> left;
  for (int port : ShmUnicastPorts(domain, first)) {
    left.push_back(shm / fmt::format("fastrtps_port{}", port));
    std::ofstream(left.back()) << "";
  }
  TransportOptions options;
  options.domain = domain;
  auto a = Participant::Create(options);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  auto b = Participant::Create(options);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  const int id_a = (*a)->get()->get_qos().wire_protocol().participant_id;
  const int id_b = (*b)->get()->get_qos().wire_protocol().participant_id;
  EXPECT_GT(id_a, first);
  EXPECT_GT(id_b, id_a);
  for (int port : ShmUnicastPorts(domain, id_a))
    EXPECT_TRUE(fs::exists(shm / fmt::format("fastrtps_port{}", port))) << port;
  for (const auto& f : left) fs::remove(f);
}

// The host id this project computes is the one Fast DDS writes into the SHM locators it
// announces (else a peer port given to an actor would be taken for another host's), and a
// participant's discovery port is the one its locators name.
TEST(ShmParticipantTest, HostIdAndDiscoveryPortAreThoseFastDdsAnnounces) {
  namespace fdds = eprosima::fastdds::dds;
  struct Seen : fdds::DomainParticipantListener {
    void on_participant_discovery(
        fdds::DomainParticipant*,
        eprosima::fastrtps::rtps::ParticipantDiscoveryInfo&& info) override {
      std::lock_guard<std::mutex> lock(mu);
      for (const auto& l : info.info.metatraffic_locators.unicast)
        if (l.kind == LOCATOR_KIND_SHM) shm.push_back(l);
    }
    std::mutex mu;
    std::vector<eprosima::fastrtps::rtps::Locator_t> shm;
  } seen;
  TransportOptions options;
  options.domain = TestDomain();
  auto announced = Participant::Create(options);
  ASSERT_TRUE(announced.ok()) << announced.status().ToString();
  ASSERT_GT((*announced)->shm_discovery_port(), 0);
  auto* factory = fdds::DomainParticipantFactory::get_instance();
  fdds::DomainParticipant* watcher = factory->create_participant_with_profile(
      options.domain, kShmProfile, &seen, fdds::StatusMask::none());
  ASSERT_NE(watcher, nullptr);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  bool found = false;
  while (!found && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));  // polling, with the deadline
    std::lock_guard<std::mutex> lock(seen.mu);
    found = !seen.shm.empty();
  }
  factory->delete_participant(watcher);
  ASSERT_TRUE(found) << "no SHM locator announced";
  std::lock_guard<std::mutex> lock(seen.mu);
  const uint16_t host = ShmHostId();
  bool port_seen = false;
  for (const auto& l : seen.shm) {
    EXPECT_EQ(l.address[0], 'U');
    EXPECT_EQ(l.address[1], host & 0xff);
    EXPECT_EQ(l.address[2], host >> 8);
    port_seen = port_seen || static_cast<int>(l.port) == (*announced)->shm_discovery_port();
  }
  EXPECT_TRUE(port_seen) << "port " << (*announced)->shm_discovery_port();
}

// A learner-side participant off the domain's shared discovery port: it listens
// for discovery on its own unicast port only and announces itself to nobody, and it offers
// weights (version 5, TRANSIENT_LOCAL). That is where locus-bench soak's learner ended up: it
// listened on a copy of the shared port that a newcomer had made anew, which no later process
// reached. (An earlier form of this test removed the port file under a running participant; on
// the CI machine, under load, Fast DDS sometimes joined the two copies again, likely by
// regenerating a port whose listener answered its health check late, and the split the test
// needs was gone. This one cannot heal.)
class OffSharedPortLearner {
 public:
  explicit OffSharedPortLearner(int domain) {
    namespace fdds = eprosima::fastdds::dds;
    TransportOptions options;
    options.domain = domain;
    const Status profiles = CheckTransportOptions(options);  // loads the project's profiles
    EXPECT_TRUE(profiles.ok()) << profiles.ToString();
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    fdds::DomainParticipantQos qos;
    EXPECT_EQ(factory->get_participant_qos_from_profile(kShmProfile, qos),
              ReturnCode_t::RETCODE_OK);
    const int id = UnusedShmParticipantId(domain);
    port_ = ShmUnicastPorts(domain, id)[0];
    auto& builtin = qos.wire_protocol().builtin;
    qos.wire_protocol().participant_id = id;
    builtin.metatrafficMulticastLocatorList.clear();
    builtin.metatrafficUnicastLocatorList.clear();
    builtin.metatrafficUnicastLocatorList.push_back(ShmPeerLocators(domain, port_)[1]);
    builtin.initialPeersList.clear();
    participant_ = factory->create_participant(domain, qos);
    EXPECT_NE(participant_, nullptr);
    if (participant_ == nullptr) return;
    fdds::TypeSupport type(new idl::WeightsPubSubType());
    EXPECT_EQ(type.register_type(participant_), ReturnCode_t::RETCODE_OK);
    fdds::Topic* topic = participant_->create_topic(idl::kWeightsTopic, type.get_type_name(),
                                                    fdds::TOPIC_QOS_DEFAULT);
    fdds::Publisher* publisher = participant_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
    EXPECT_TRUE(topic != nullptr && publisher != nullptr);
    if (topic == nullptr || publisher == nullptr) return;
    fdds::DataWriter* writer =
        publisher->create_datawriter_with_profile(topic, kWeightsWriterProfile);
    EXPECT_NE(writer, nullptr);
    if (writer == nullptr) return;
    idl::Weights w;
    w.schema_version(idl::kSchemaVersion);
    w.policy_version(5);
    w.model().assign(1000, 5);
    EXPECT_TRUE(writer->write(&w));
  }
  ~OffSharedPortLearner() {
    if (participant_ == nullptr) return;
    participant_->delete_contained_entities();
    eprosima::fastdds::dds::DomainParticipantFactory::get_instance()->delete_participant(
        participant_);
  }
  int discovery_port() const { return port_; }

 private:
  eprosima::fastdds::dds::DomainParticipant* participant_ = nullptr;
  int port_ = 0;
};

// An actor meets such a learner through the learner's own discovery port: found on its own (the
// port's lock is held, LiveShmDiscoveryPorts), as after a killed participant left the shared
// port to be regenerated, or given (--shm-peer-port).
TEST(ShmParticipantTest, AnActorMeetsALearnerOffTheSharedPortThroughItsOwnPort) {
  TransportOptions options;
  options.domain = TestDomain();
  OffSharedPortLearner learner(options.domain);
  ASSERT_FALSE(::testing::Test::HasFailure());
  const std::vector<int> live = LiveShmDiscoveryPorts(options.domain);
  EXPECT_NE(std::find(live.begin(), live.end(), learner.discovery_port()), live.end())
      << "the learner's discovery port " << learner.discovery_port() << " is not among the live";
  auto got_weights = [&](const TransportOptions& actor_options, int seconds) {
    auto actor = Participant::Create(actor_options);
    EXPECT_TRUE(actor.ok()) << actor.status().ToString();
    if (!actor.ok()) return false;
    auto reader =
        (*actor)->ReaderOn<idl::WeightsPubSubType>(idl::kWeightsTopic, kWeightsReaderProfile);
    EXPECT_TRUE(reader.ok()) << reader.status().ToString();
    return reader.ok() &&
           (*reader)->wait_for_unread_message(eprosima::fastrtps::Duration_t(seconds, 0));
  };
  EXPECT_TRUE(got_weights(options, 20)) << "no weights within 20 s through the live ports";
  TransportOptions peered = options;
  peered.shm_peer_port = learner.discovery_port();
  EXPECT_TRUE(got_weights(peered, 20))
      << "no weights within 20 s through port " << peered.shm_peer_port;
}

}  // namespace
}  // namespace locus::dds
