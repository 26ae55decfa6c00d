// deploy/security/make-certs.sh and the material it makes, end to end on Fast DDS 2.9's builtin
// security plugins (PKI-DH, Access-Permissions, AES-GCM-GMAC): certificates and signed documents
// verify, a re-run keeps the keys, and secured participants behave as the permissions say (the
// learner's weights reach a secured actor, not an unsecured participant; an actor's identity
// may not publish weights). Needs bash and openssl; skipped, with the reason, without them.
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <gtest/gtest.h>

#include "idl/dds.h"
#include "idl/locus.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "tests/test_domain.h"

namespace locus::idl {
namespace {

namespace fs = std::filesystem;
namespace fdds = eprosima::fastdds::dds;
using namespace std::chrono_literals;
using locus::testing::TestDomain;

std::string ReadAll(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

int Sh(const std::string& command) { return std::system(command.c_str()); }

class SecurityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_sec_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
  }
  void TearDown() override {
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    for (fdds::DomainParticipant* p : participants_) {
      p->delete_contained_entities();
      factory->delete_participant(p);
    }
    fs::remove_all(dir_);
  }
  std::string Missing() const {
    if (Sh("command -v bash >/dev/null 2>&1") != 0) return "bash is not installed";
    if (Sh("command -v openssl >/dev/null 2>&1") != 0) return "openssl is not installed";
    return "";
  }
  int MakeCerts(const std::string& extra = "") {
    return Sh("bash " + std::string(LOCUS_SOURCE_DIR) + "/deploy/security/make-certs.sh " +
              dir_.string() + " " + extra + " >" + (dir_.string() + ".log") + " 2>&1");
  }
  // A participant with `role`'s identity (empty: no security at all).
  fdds::DomainParticipant* Join(const std::string& role) {
    fdds::DomainParticipantQos qos = fdds::PARTICIPANT_QOS_DEFAULT;
    if (!role.empty()) {
      auto file = [&](const std::string& name) { return "file://" + (dir_ / name).string(); };
      auto& props = qos.properties().properties();
      props.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
      props.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_ca", file("identity_ca.cert.pem"));
      props.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_certificate",
                         file(role + ".cert.pem"));
      props.emplace_back("dds.sec.auth.builtin.PKI-DH.private_key", file(role + ".key.pem"));
      props.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
      props.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions_ca",
                         file("permissions_ca.cert.pem"));
      props.emplace_back("dds.sec.access.builtin.Access-Permissions.governance",
                         file("governance.p7s"));
      props.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions",
                         file("permissions.p7s"));
      props.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
    }
    qos.name(role.empty() ? "unsecured" : role);
    fdds::DomainParticipant* p =
        fdds::DomainParticipantFactory::get_instance()->create_participant(TestDomain(), qos);
    if (p) participants_.push_back(p);
    return p;
  }
  // The participant's weights topic (made once).
  fdds::Topic* WeightsTopic(fdds::DomainParticipant* p) {
    if (auto it = topics_.find(p); it != topics_.end()) return it->second;
    fdds::TypeSupport type(new WeightsPubSubType());
    type.register_type(p);
    fdds::Topic* t = p->create_topic(kWeightsTopic, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
    EXPECT_NE(t, nullptr);
    topics_[p] = t;
    return t;
  }
  static fdds::DataWriterQos WriterQos() {
    fdds::DataWriterQos q = fdds::DATAWRITER_QOS_DEFAULT;
    q.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    q.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
    return q;
  }
  static fdds::DataReaderQos ReaderQos() {
    fdds::DataReaderQos q = fdds::DATAREADER_QOS_DEFAULT;
    q.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    q.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
    return q;
  }
  fdds::DataReader* WeightsReader(fdds::DomainParticipant* p) {
    fdds::Subscriber* s = p->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
    return s ? s->create_datareader(WeightsTopic(p), ReaderQos()) : nullptr;
  }
  static bool Received(fdds::DataReader* r, Weights* out) {
    fdds::SampleInfo info;
    return r->take_next_sample(out, &info) == ReturnCode_t::RETCODE_OK && info.valid_data;
  }

  fs::path dir_;
  std::vector<fdds::DomainParticipant*> participants_;
  std::map<fdds::DomainParticipant*, fdds::Topic*> topics_;
};

TEST_F(SecurityTest, MakeCertsMakesVerifiableMaterialAndKeepsKeysOnARerun) {
  if (const std::string why = Missing(); !why.empty()) GTEST_SKIP() << why;
  ASSERT_EQ(MakeCerts(), 0) << ReadAll(dir_.string() + ".log");
  const std::vector<std::string> roles = {"learner",    "actor",         "agent",
                                          "controller", "weight_server", "monitor"};
  const std::string d = dir_.string();
  for (const std::string& role : roles) {
    ASSERT_TRUE(fs::exists(dir_ / (role + ".cert.pem"))) << role;
    EXPECT_EQ(Sh("openssl verify -CAfile " + d + "/identity_ca.cert.pem " + d + "/" + role +
                 ".cert.pem >/dev/null 2>&1"),
              0)
        << role;
    struct stat st {};
    ASSERT_EQ(::stat((dir_ / (role + ".key.pem")).c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0600u) << role << ": a private key must be owner-only";
    // The permissions name the certificate's subject.
    EXPECT_NE(ReadAll(dir_ / "permissions.xml")
                  .find("<subject_name>CN=" + role + ",O=locus,C=ES</subject_name>"),
              std::string::npos)
        << role;
  }
  for (const char* doc : {"governance", "permissions"})
    EXPECT_EQ(Sh("openssl smime -verify -in " + d + "/" + doc + ".p7s -CAfile " + d +
                 "/permissions_ca.cert.pem -out /dev/null >/dev/null 2>&1"),
              0)
        << doc;
  // A re-run keeps every key; --force replaces them.
  const std::string ca_key = ReadAll(dir_ / "identity_ca.key.pem"),
                    actor_key = ReadAll(dir_ / "actor.key.pem");
  ASSERT_EQ(MakeCerts(), 0);
  EXPECT_EQ(ReadAll(dir_ / "identity_ca.key.pem"), ca_key);
  EXPECT_EQ(ReadAll(dir_ / "actor.key.pem"), actor_key);
  ASSERT_EQ(MakeCerts("--force"), 0);
  EXPECT_NE(ReadAll(dir_ / "identity_ca.key.pem"), ca_key);
  EXPECT_NE(ReadAll(dir_ / "actor.key.pem"), actor_key);
  // Bad arguments are named.
  EXPECT_NE(MakeCerts("--days zero"), 0);
  EXPECT_NE(ReadAll(dir_.string() + ".log").find("--days must be a positive integer"),
            std::string::npos);
}

TEST_F(SecurityTest, SecuredParticipantsFollowThePermissions) {
  if (const std::string why = Missing(); !why.empty()) GTEST_SKIP() << why;
  ASSERT_EQ(MakeCerts(), 0) << ReadAll(dir_.string() + ".log");
  fdds::DomainParticipant* learner = Join("learner");
  ASSERT_NE(learner, nullptr) << "a participant with the learner's identity could not be made";
  fdds::Publisher* pub = learner->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  ASSERT_NE(pub, nullptr);
  fdds::DataWriter* writer = pub->create_datawriter(WeightsTopic(learner), WriterQos());
  ASSERT_NE(writer, nullptr) << "the learner may publish locus/weights";
  Weights w;
  w.schema_version(kSchemaVersion);
  w.run_id("secured");
  w.policy_version(5);
  w.model().assign(1000, 7);
  ASSERT_TRUE(writer->write(&w));

  // A secured actor gets the weights (TRANSIENT_LOCAL: the sample written before it joined).
  fdds::DomainParticipant* actor = Join("actor");
  ASSERT_NE(actor, nullptr);
  fdds::DataReader* actor_reader = WeightsReader(actor);
  ASSERT_NE(actor_reader, nullptr) << "an actor may subscribe to locus/weights";
  Weights got;
  ASSERT_TRUE(locus::dds::WaitUntil([&] { return Received(actor_reader, &got); }, 30s))
      << "the secured actor never got the weights";
  EXPECT_EQ(got.policy_version(), 5);
  EXPECT_EQ(got.model().size(), 1000u);

  // An unsecured participant matches nothing of the secured ones and gets nothing.
  fdds::DomainParticipant* outsider = Join("");
  ASSERT_NE(outsider, nullptr);
  fdds::DataReader* outsider_reader = WeightsReader(outsider);
  ASSERT_NE(outsider_reader, nullptr);
  Weights stolen;
  EXPECT_FALSE(locus::dds::WaitUntil([&] { return Received(outsider_reader, &stolen); }, 3s));
  EXPECT_EQ(locus::dds::MatchedWriters(outsider_reader), 0);

  // The actor's identity may not publish weights: access control refuses the writer.
  fdds::Publisher* actor_pub = actor->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  ASSERT_NE(actor_pub, nullptr);
  fdds::Topic* actor_topic = WeightsTopic(actor);
  ASSERT_NE(actor_topic, nullptr);
  EXPECT_EQ(actor_pub->create_datawriter(actor_topic, WriterQos()), nullptr)
      << "an actor's identity must not publish locus/weights";
}

}  // namespace
}  // namespace locus::idl
