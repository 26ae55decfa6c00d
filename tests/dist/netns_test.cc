// Across hosts: the learner and a discovery server in one network namespace, two actors in
// another, joined by a veth link with addresses of the test's own (10.213.N.1 / .2), UDP only
// (the locus_udp profile: no shared memory, which would bridge namespaces on one host) and
// Fast DDS discovery-server discovery. The run trains a few updates and every actor's data is
// used. Needs root (CAP_NET_ADMIN) and iproute2; skipped, with the reason, without them.
#include <signal.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/file_util.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

namespace locus::learner {
namespace {

using namespace locus::testing;  // NOLINT
using ::testing::HasSubstr;
using namespace std::chrono_literals;

std::string Which(const std::string& name) {
  std::stringstream path(std::getenv("PATH") ? std::getenv("PATH") : "");
  for (std::string dir; std::getline(path, dir, ':');)
    if (::access((fs::path(dir) / name).c_str(), X_OK) == 0) return (fs::path(dir) / name).string();
  for (const char* dir : {"/usr/sbin", "/sbin", "/usr/bin", "/bin"})
    if (::access((fs::path(dir) / name).c_str(), X_OK) == 0) return (fs::path(dir) / name).string();
  return "";
}

class NetnsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_netns_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    ip_ = Which("ip");
    const int n = static_cast<int>(::getpid() % 250);
    suffix_ = std::to_string(::getpid());
    learner_ns_ = "locus_l" + suffix_;
    actor_ns_ = "locus_a" + suffix_;
    learner_ip_ = "10.213." + std::to_string(n) + ".1";
    actor_ip_ = "10.213." + std::to_string(n) + ".2";
  }
  void TearDown() override {
    for (Child& c : children_)
      if (c.pid > 0) {
        kill(c.pid, SIGKILL);
        Wait(c, 10s);
      }
    if (made_) {
      // What the children left behind in the namespaces goes too: `fastdds discovery` is a
      // wrapper whose fast-discovery-server outlives it, and would keep the namespace alive.
      for (const std::string& ns : {learner_ns_, actor_ns_}) {
        KillEverythingIn(ns);
        Run({ip_, "netns", "del", ns});
      }
    }
    fs::remove_all(dir_);
  }
  // The pids `ip netns pids` lists for `ns` (none if it does not exist).
  std::vector<pid_t> PidsIn(const std::string& ns) {
    std::string out;
    Run({ip_, "netns", "pids", ns}, &out);
    std::vector<pid_t> pids;
    std::stringstream in(out);
    for (long pid = 0; in >> pid;)
      if (pid > 0) pids.push_back(static_cast<pid_t>(pid));
    return pids;
  }
  void KillEverythingIn(const std::string& ns) {
    const std::vector<pid_t> pids = PidsIn(ns);
    for (pid_t pid : pids) kill(pid, SIGKILL);
    // Not our children (reparented): wait until they are gone, with a deadline.
    const bool gone = WaitFor([&] { return PidsIn(ns).empty(); }, 10s);
    EXPECT_TRUE(gone) << "processes left in network namespace " << ns;
  }
  // Runs a command to completion; returns its exit status, and what it printed on stdout in
  // *out if given. Its stderr is kept in last_err_.
  int Run(const std::vector<std::string>& args, std::string* out = nullptr) {
    Child c = Spawn(args, dir_, "cmd" + std::to_string(commands_++));
    const int rc = Wait(c, 30s);
    last_err_ = Slurp(c.err);
    if (out != nullptr) *out = Slurp(c.out);
    return rc;
  }
  // Sets up the two namespaces and the link; false (with the reason in skip_) if not permitted.
  bool MakeNamespaces() {
    if (ip_.empty()) return skip_ = "iproute2's `ip` is not installed", false;
    if (::geteuid() != 0) return skip_ = "network namespaces need root", false;
    if (Run({ip_, "netns", "add", learner_ns_}) != 0)
      return skip_ = "ip netns add failed: " + last_err_, false;
    made_ = true;
    const std::string veth_l = "lvl" + suffix_, veth_a = "lva" + suffix_;
    const std::vector<std::vector<std::string>> steps = {
        {ip_, "netns", "add", actor_ns_},
        {ip_, "link", "add", veth_l, "type", "veth", "peer", "name", veth_a},
        {ip_, "link", "set", veth_l, "netns", learner_ns_},
        {ip_, "link", "set", veth_a, "netns", actor_ns_},
        {ip_, "-n", learner_ns_, "addr", "add", learner_ip_ + "/24", "dev", veth_l},
        {ip_, "-n", actor_ns_, "addr", "add", actor_ip_ + "/24", "dev", veth_a},
        {ip_, "-n", learner_ns_, "link", "set", veth_l, "up"},
        {ip_, "-n", actor_ns_, "link", "set", veth_a, "up"},
        {ip_, "-n", learner_ns_, "link", "set", "lo", "up"},
        {ip_, "-n", actor_ns_, "link", "set", "lo", "up"},
    };
    for (const auto& s : steps)
      if (Run(s) != 0) {
        ADD_FAILURE() << "network setup step failed: " << s[1] << " " << s[2] << ": " << last_err_;
        return false;
      }
    return true;
  }
  std::vector<std::string> In(const std::string& ns, std::vector<std::string> cmd) {
    std::vector<std::string> a = {ip_, "netns", "exec", ns};
    a.insert(a.end(), cmd.begin(), cmd.end());
    return a;
  }
  Child& Start(const std::vector<std::string>& args, const std::string& tag) {
    children_.push_back(Spawn(args, dir_, tag));
    return children_.back();
  }

  // The UDP layout: a discovery server and the learner in one namespace, two actors (ids 0
  // and 1, 2 envs each) in the other; the learner stops after `updates` updates.
  void StartRun(int updates) {
    run_ = dir_ / "run";
    std::string text = kTinyConfigText;
    text.replace(text.find("total_env_steps: 192"), 20, "total_env_steps: 100000000");
    const std::string config = (dir_ / "tiny.textproto").string();
    ASSERT_TRUE(WriteFileAtomic(config, text).ok());
    const std::string fastdds = Which("fastdds");
    ASSERT_FALSE(fastdds.empty()) << "fastdds (fastdds-tools) is not installed";
    const std::string server = learner_ip_ + ":11811";
    const std::string domain = std::to_string(TestDomain());
    children_.reserve(8);
    Start(In(learner_ns_, {fastdds, "discovery", "-i", "0", "-l", learner_ip_, "-p", "11811"}),
          "server");
    for (int i = 0; i < 2; ++i)
      actors_.push_back(&Start(In(actor_ns_, {LOCUS_ACTOR_BIN, "--domain", domain, "--profile",
                                              "locus_udp", "--discovery-server", server,
                                              "--actor-id", std::to_string(i), "--envs", "2"}),
                               "actor" + std::to_string(i)));
    learner_ = &Start(
        In(learner_ns_, {LOCUS_LEARNER_BIN, "--config", config, "--out", run_.string(), "--domain",
                         domain, "--profile", "locus_udp", "--discovery-server", server,
                         "--min-actors", "2", "--stop-after-updates", std::to_string(updates)}),
        "learner");
  }
  fs::path run_;
  Child* learner_ = nullptr;
  std::vector<Child*> actors_;
  fs::path dir_;
  std::string ip_, suffix_, learner_ns_, actor_ns_, learner_ip_, actor_ip_, skip_, last_err_;
  bool made_ = false;
  int commands_ = 0;
  std::vector<Child> children_;
};

TEST_F(NetnsTest, LearnerAndActorsInSeparateNamespacesTrainOverUdpWithADiscoveryServer) {
  if (!MakeNamespaces()) {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
    return;
  }
  StartRun(4);
  if (HasFatalFailure()) return;
  const fs::path& run = run_;
  ASSERT_EQ(Wait(*learner_, 120s), 0) << Slurp(learner_->err) << Slurp(dir_ / "actor0.err");
  EXPECT_EQ(CsvRows(run / "train.csv"), 4);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr("chunks used per actor: actor 0: 4, actor 1: 4;"));
  EXPECT_THAT(log, HasSubstr("rejected: none"));
  EXPECT_THAT(Slurp(dir_ / "actor0.err"), HasSubstr("got weights"));
}

// The TCP profile (SPEC section 4 names TCP): the learner listens on a TCP port in its
// namespace, the actors connect to it across the veth link; discovery runs over the same
// connections (no discovery server, no multicast).
TEST_F(NetnsTest, LearnerAndActorsInSeparateNamespacesTrainOverTcp) {
  if (!MakeNamespaces()) {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
    return;
  }
  std::string text = kTinyConfigText;
  text.replace(text.find("total_env_steps: 192"), 20, "total_env_steps: 100000000");
  const std::string config = (dir_ / "tiny.textproto").string();
  ASSERT_TRUE(WriteFileAtomic(config, text).ok());
  const std::string domain = std::to_string(TestDomain());
  const fs::path run = dir_ / "run";
  // The actors first: they keep trying to connect until the learner listens.
  for (int i = 0; i < 2; ++i)
    Start(
        In(actor_ns_, {LOCUS_ACTOR_BIN, "--domain", domain, "--profile", "locus_tcp", "--tcp-peer",
                       learner_ip_ + ":7600", "--actor-id", std::to_string(i), "--envs", "2"}),
        "actor" + std::to_string(i));
  Child& learner =
      Start(In(learner_ns_, {LOCUS_LEARNER_BIN, "--config", config, "--out", run.string(),
                             "--domain", domain, "--profile", "locus_tcp", "--tcp-listen", "7600",
                             "--min-actors", "2", "--stop-after-updates", "4"}),
            "learner");
  ASSERT_EQ(Wait(learner, 120s), 0) << Slurp(learner.err) << Slurp(dir_ / "actor0.err");
  EXPECT_EQ(CsvRows(run / "train.csv"), 4);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr("chunks used per actor: actor 0: 4, actor 1: 4;"));
  EXPECT_THAT(log, HasSubstr("rejected: none"));
  EXPECT_THAT(Slurp(dir_ / "actor1.err"), HasSubstr("got weights"));
}

// Faults on the link between the namespaces (UDP, discovery server): the learner, the server
// and two actors start; `fault` runs once training is under way; training must go on to
// `updates` updates without any process restarting.
class NetnsFaultTest : public NetnsTest {
 protected:
  // Still running (not exited, so not restarted).
  static bool Running(const Child& c) {
    int status = 0;
    return c.pid > 0 && waitpid(c.pid, &status, WNOHANG) == 0;
  }
  std::string VethL() const { return "lvl" + suffix_; }
  std::string VethA() const { return "lva" + suffix_; }
};

TEST_F(NetnsFaultTest, ALinkCutOf20sStallsTrainingWhichGoesOnOnceItHealsWithoutARestart) {
  if (!MakeNamespaces()) {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
    return;
  }
  StartRun(8);
  if (HasFatalFailure()) return;
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run_ / "train.csv") >= 2; }, 60s))
      << Slurp(learner_->err);
  ASSERT_EQ(Run({ip_, "-n", learner_ns_, "link", "set", VethL(), "down"}), 0) << last_err_;
  const int64_t at_cut = CsvRows(run_ / "train.csv");
  // The cut lasts 20 s. No chunk crosses it, so at most the update under way completes: the
  // wait below runs out (the 20 s of the fault) unless training wrongly goes on.
  const bool trained_through =
      WaitFor([&] { return CsvRows(run_ / "train.csv") > at_cut + 1; }, 20s);
  ASSERT_EQ(Run({ip_, "-n", learner_ns_, "link", "set", VethL(), "up"}), 0) << last_err_;
  EXPECT_FALSE(trained_through) << "updates went on while the link was down";
  // Healed: the same processes find each other again and the run trains to its end.
  EXPECT_EQ(Wait(*learner_, 120s), 0) << Slurp(learner_->err) << Slurp(dir_ / "actor0.err");
  EXPECT_EQ(CsvRows(run_ / "train.csv"), 8);
  for (const Child* a : actors_) EXPECT_TRUE(Running(*a)) << "an actor exited: " << Slurp(a->err);
  // Nothing rejected. A chunk sent as the link went down may come again once it is back (its
  // acknowledgement was lost): the learner drops the repeat as a duplicate.
  EXPECT_THAT(Slurp(run_ / "learner.log"), HasSubstr("rejected: none"));
}

// 10% packet loss each way for the whole run: the reliable topics repair it. The loss is
// netem's (`tc qdisc ... netem loss 10%`) where the kernel has it, else an nftables rule that
// drops one packet in ten leaving each end of the link (`numgen random mod 10 0 drop`), which
// is the same fault at the same place (egress). Either way the test checks that packets were
// dropped.
TEST_F(NetnsFaultTest, TenPercentPacketLossEachWayDoesNotStopTraining) {
  if (!MakeNamespaces()) {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
    return;
  }
  const std::string tc = Which("tc"), nft = Which("nft");
  const std::vector<std::pair<std::string, std::string>> ends = {{learner_ns_, VethL()},
                                                                 {actor_ns_, VethA()}};
  bool netem = !tc.empty() && Run(In(learner_ns_, {tc, "qdisc", "add", "dev", VethL(), "root",
                                                   "netem", "loss", "10%"})) == 0;
  const std::string netem_err = tc.empty() ? "tc (iproute2) is not installed" : last_err_;
  if (netem) {
    ASSERT_EQ(
        Run(In(actor_ns_, {tc, "qdisc", "add", "dev", VethA(), "root", "netem", "loss", "10%"})), 0)
        << last_err_;
  } else {
    if (nft.empty())
      GTEST_SKIP() << "no way to drop packets: netem failed (" << netem_err
                   << ") and nft (nftables) is not installed";
    for (const auto& [ns, dev] : ends)
      if (Run(In(ns, {nft,
                      "add table inet locus_loss; add chain inet locus_loss out { type "
                      "filter hook output priority 0; }; add rule inet locus_loss out "
                      "oifname \"" +
                          dev + "\" counter; add rule inet locus_loss out oifname \"" + dev +
                          "\" numgen random mod 10 0 counter drop"})) != 0)
        GTEST_SKIP() << "no way to drop packets: netem failed (" << netem_err
                     << ") and nftables refused its rule (" << last_err_ << ")";
  }
  StartRun(4);
  if (HasFatalFailure()) return;
  EXPECT_EQ(Wait(*learner_, 180s), 0) << Slurp(learner_->err) << Slurp(dir_ / "actor0.err");
  EXPECT_EQ(CsvRows(run_ / "train.csv"), 4);
  for (const Child* a : actors_) EXPECT_TRUE(Running(*a)) << Slurp(a->err);
  // The fault happened: each end dropped packets ("dropped N" in netem's statistics; in
  // nftables', the second rule's counter, the first counting every packet that left).
  for (const auto& [ns, dev] : ends) {
    std::string stats;
    ASSERT_EQ(netem ? Run(In(ns, {tc, "-s", "qdisc", "show", "dev", dev}), &stats)
                    : Run(In(ns, {nft, "list", "chain", "inet", "locus_loss", "out"}), &stats),
              0)
        << last_err_;
    const std::string key = netem ? "dropped " : "counter packets ";
    size_t at = stats.find(key);
    ASSERT_NE(at, std::string::npos) << stats;
    long sent = -1;
    if (!netem) {
      sent = std::atol(stats.c_str() + at + key.size());
      at = stats.find(key, at + 1);
      ASSERT_NE(at, std::string::npos) << stats;
    }
    const long dropped = std::atol(stats.c_str() + at + key.size());
    EXPECT_GT(dropped, 0) << "no packet was dropped leaving " << dev << ": " << stats;
    std::printf("%s dropped %ld of %ld packets leaving %s\n", netem ? "netem" : "nftables", dropped,
                sent, dev.c_str());
  }
}

}  // namespace
}  // namespace locus::learner
