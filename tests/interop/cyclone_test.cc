// Another DDS implementation speaks locus's topics: a Cyclone DDS 0.10 controller drives
// locus-agent (observation in, action out) and a Cyclone monitor reads locus/learner_status of a
// training learner, both with types that Cyclone's own idlc generated from idl/locus.idl. The
// locus programs are the Fast DDS ones, on the UDP profile. Everything runs in a network
// namespace of this test process alone (unshare: only its loopback, multicast on), so no packet
// leaves it and nothing is left behind. Skipped, with the reason, without Cyclone DDS at
// configure time or without the rights to make the namespace.
#include <sched.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/file_util.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

#ifdef LOCUS_HAVE_CYCLONE
#include <dds/dds.h>

#include "locus.h"  // Cyclone's idlc output for idl/locus.idl (C types and descriptors)
#endif

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using namespace locus::testing;  // NOLINT: Child, Spawn, Wait, WaitFor, Slurp
using namespace std::chrono_literals;

class CycloneTest : public ::testing::Test {
 protected:
  void SetUp() override {
#ifndef LOCUS_HAVE_CYCLONE
    GTEST_SKIP() << "Cyclone DDS was not found at configure time (apt-get install cyclonedds-dev)";
#else
    if (geteuid() != 0) GTEST_SKIP() << "needs root for a network namespace of its own";
    if (unshare(CLONE_NEWNET) != 0)
      GTEST_SKIP() << "cannot make a network namespace (unshare: " << std::strerror(errno)
                   << "): a container without CAP_SYS_ADMIN?";
    for (const char* command :
         {"ip link set lo up", "ip link set lo multicast on", "ip route add 224.0.0.0/4 dev lo"}) {
      const std::string quiet = std::string(command) + " 2>/dev/null";
      if (std::system(quiet.c_str()) != 0) GTEST_SKIP() << "`" << command << "` failed";
    }
    dir_ = fs::path(::testing::TempDir()) / ("locus_cyclone_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    // Cyclone on the namespace's loopback, with multicast discovery as Fast DDS does it.
    setenv("CYCLONEDDS_URI",
           "<CycloneDDS><Domain Id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\" "
           "multicast=\"true\"/></Interfaces><AllowMulticast>true</AllowMulticast></General>"
           "</Domain></CycloneDDS>",
           1);
    domain_ = TestDomain();
#endif
  }
  void TearDown() override {
    for (Child& c : children_)
      if (c.pid > 0) {
        kill(c.pid, SIGTERM);
        Wait(c, 30s);  // SIGKILL at the deadline
      }
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  Child& Start(const std::vector<std::string>& args, const std::string& tag) {
    children_.push_back(Spawn(args, dir_, tag));
    return children_.back();
  }
  std::string Logs() {
    std::string all;
    for (const Child& c : children_) all += c.err.filename().string() + ":\n" + Slurp(c.err);
    return all;
  }
  fs::path dir_;
  int domain_ = 0;
  std::vector<Child> children_;
};

#ifdef LOCUS_HAVE_CYCLONE
// The Cyclone side: a participant with a reader or writer per topic, deleted with it.
struct Cyclone {
  dds_entity_t participant = 0;
  explicit Cyclone(int domain) { participant = dds_create_participant(domain, nullptr, nullptr); }
  ~Cyclone() {
    if (participant > 0) dds_delete(participant);
  }
  dds_entity_t Topic(const dds_topic_descriptor_t* type, const char* name) {
    return dds_create_topic(participant, type, name, nullptr, nullptr);
  }
};

dds_qos_t* Qos(bool transient_local, int depth) {
  dds_qos_t* qos = dds_create_qos();
  dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
  dds_qset_durability(qos,
                      transient_local ? DDS_DURABILITY_TRANSIENT_LOCAL : DDS_DURABILITY_VOLATILE);
  dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, depth);
  return qos;
}

TEST_F(CycloneTest, ACycloneControllerDrivesLocusAgentAndACycloneMonitorReadsTheLearnerStatus) {
  std::string text = kTinyConfigText;
  text.replace(text.find("total_env_steps: 192"), 20, "total_env_steps: 100000000");
  const fs::path config = dir_ / "tiny.textproto";
  ASSERT_TRUE(WriteFileAtomic(config.string(), text).ok());
  const std::string domain = std::to_string(domain_);
  // A training learner (with one actor it spawns) publishes weights and its status; the agent
  // takes the weights. All of them Fast DDS over UDP.
  Start({LOCUS_LEARNER_BIN, "--config", config.string(), "--out", (dir_ / "run").string(),
         "--domain", domain, "--profile", "locus_udp", "--spawn-actors", "1"},
        "learner");
  Start({LOCUS_AGENT_BIN, "--agent-id", "3", "--team", "7", "--domain", domain, "--profile",
         "locus_udp"},
        "agent");

  Cyclone cyclone(domain_);
  ASSERT_GT(cyclone.participant, 0) << dds_strretcode(cyclone.participant);
  // The monitor: locus/learner_status, as its writer offers it (RELIABLE, TRANSIENT_LOCAL), in
  // the run's partition (the run directory's name).
  const dds_entity_t status_topic =
      cyclone.Topic(&locus_idl_v2_LearnerStatus_desc, "locus/learner_status");
  ASSERT_GT(status_topic, 0) << dds_strretcode(status_topic);
  dds_qos_t* partition = dds_create_qos();
  dds_qset_partition1(partition, "run");
  const dds_entity_t subscriber = dds_create_subscriber(cyclone.participant, partition, nullptr);
  dds_delete_qos(partition);
  ASSERT_GT(subscriber, 0);
  dds_qos_t* status_qos = Qos(true, 1);
  const dds_entity_t status_reader =
      dds_create_reader(subscriber, status_topic, status_qos, nullptr);
  dds_delete_qos(status_qos);
  ASSERT_GT(status_reader, 0);
  // Samples are taken on loan (Cyclone's memory, returned at once) and copied.
  uint32_t schema = 0;
  std::string run_id;
  int64_t update = 0;
  uint64_t env_steps = 0;
  uint32_t actors = 0;
  std::string host;
  ASSERT_TRUE(WaitFor(
      [&] {
        void* samples[1] = {nullptr};
        dds_sample_info_t info[1];
        const dds_return_t n = dds_take(status_reader, samples, info, 1, 1);
        if (n <= 0) return false;
        const auto* s = static_cast<const locus_idl_v2_LearnerStatus*>(samples[0]);
        if (info[0].valid_data) {
          schema = s->schema_version;
          run_id = s->run_id ? s->run_id : "";
          update = s->update;
          env_steps = s->env_steps;
          actors = s->actors._length;
          host = s->host ? s->host : "";
        }
        dds_return_loan(status_reader, samples, n);
        return update >= 1;
      },
      120s))
      << "no learner status reached the Cyclone monitor\n"
      << Logs();
  EXPECT_EQ(schema, 2u);  // the status topics' schema (idl/topics.h kStatusSchemaVersion)
  EXPECT_GT(run_id.size(), 0u);
  EXPECT_GT(host.size(), 0u);
  EXPECT_EQ(actors, 1u);
  EXPECT_GE(env_steps, 48u);

  // The controller: an observation for agent (7, 3), and the action that answers it.
  const dds_entity_t obs_topic =
      cyclone.Topic(&locus_idl_AgentObservation_desc, "locus/agent/observation");
  const dds_entity_t action_topic =
      cyclone.Topic(&locus_idl_AgentAction_desc, "locus/agent/action");
  ASSERT_GT(obs_topic, 0);
  ASSERT_GT(action_topic, 0);
  dds_qos_t* agent_qos = Qos(false, 4);
  const dds_entity_t writer = dds_create_writer(cyclone.participant, obs_topic, agent_qos, nullptr);
  const dds_entity_t reader =
      dds_create_reader(cyclone.participant, action_topic, agent_qos, nullptr);
  dds_delete_qos(agent_qos);
  ASSERT_GT(writer, 0);
  ASSERT_GT(reader, 0);
  ASSERT_TRUE(WaitFor(
      [&] {
        dds_publication_matched_status_t pub{};
        dds_subscription_matched_status_t sub{};
        dds_get_publication_matched_status(writer, &pub);
        dds_get_subscription_matched_status(reader, &sub);
        return pub.current_count >= 1 && sub.current_count >= 1;
      },
      60s))
      << "the Cyclone controller did not match locus-agent\n"
      << Logs();

  // The tiny config: 9 channels of 5 x 5, a 10 x 10 layout without obstacles, every action legal.
  std::vector<float> obs(9 * 5 * 5, 0.0f), layout(10 * 10, 0.0f);
  obs[12] = 1.0f;  // loc_local: the agent at the window's centre
  std::vector<uint8_t> mask(11, 1);
  locus_idl_AgentObservation o{};
  o.team_id = 7;
  o.agent_id = 3;
  o.schema_version = 1;
  o.window = 5;
  o.obs = {static_cast<uint32_t>(obs.size()), static_cast<uint32_t>(obs.size()), obs.data(), false};
  o.height = 10;
  o.width = 10;
  o.layout = {static_cast<uint32_t>(layout.size()), static_cast<uint32_t>(layout.size()),
              layout.data(), false};
  o.mask = {11, 11, mask.data(), false};
  // The agent may not hold weights yet when the first observation arrives (it answers -1 with
  // the reason); the controller asks again until a decision comes back.
  struct Decision {
    uint32_t team = 0, agent = 0;
    uint64_t id = 0;
    int32_t action = -1;
    int64_t policy_version = -1;
    std::string error;
  } got;
  bool decided = false;
  std::string last_error;
  uint64_t decision = 0;
  ASSERT_TRUE(WaitFor(
      [&] {
        o.decision_id = ++decision;
        if (dds_write(writer, &o) != DDS_RETCODE_OK) return false;
        for (int i = 0; i < 50 && !decided; ++i) {
          void* samples[1] = {nullptr};
          dds_sample_info_t info[1];
          const dds_return_t n = dds_take(reader, samples, info, 1, 1);
          if (n <= 0) {
            std::this_thread::sleep_for(10ms);  // polling the reader, deadline above
            continue;
          }
          const auto* a = static_cast<const locus_idl_AgentAction*>(samples[0]);
          if (info[0].valid_data) {
            got = {a->team_id, a->agent_id,       a->decision_id,
                   a->action,  a->policy_version, a->error ? a->error : ""};
            if (got.id == decision && got.action >= 0) decided = true;
            if (got.action < 0) last_error = got.error;
          }
          dds_return_loan(reader, samples, n);
        }
        return decided;
      },
      60s))
      << "no decision from locus-agent; its last refusal: " << last_error << "\n"
      << Logs();
  EXPECT_EQ(got.team, 7u);
  EXPECT_EQ(got.agent, 3u);
  EXPECT_LE(got.action, 10);
  EXPECT_GE(got.policy_version, 0);
  EXPECT_EQ(got.error, "");
}
#else
TEST_F(CycloneTest, ACycloneControllerDrivesLocusAgentAndACycloneMonitorReadsTheLearnerStatus) {}
#endif

}  // namespace
}  // namespace locus::learner
