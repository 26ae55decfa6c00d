// Many actors and agents (issue 41), as `locus-bench scale` runs them: 16 locus-actor processes
// on 2 network-namespace hosts (UDP, a discovery server), 16 locus-agent processes on the
// run's weights, and one actor stopped (SIGSTOP) for some updates and then continued. Every
// actor's chunks are used, none lost or rejected, every agent holds the newest version, the run
// keeps updating without the stopped actor (the straggler policy) and takes it back once it
// continues. Then nothing the bench started is left: no process, no namespace, no /dev/shm
// file, also when the bench fails. Needs root (CAP_NET_ADMIN) and iproute2; skipped, with the
// reason, without them.
#include <unistd.h>

#include <filesystem>
#include <sstream>
#include <string>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "common/file_util.h"
#include "tests/bench/bench_scale.h"
#include "tests/test_domain.h"

namespace locus::bench {
namespace {

namespace fs = std::filesystem;

ScaleBenchOptions Options(int actors, int hosts, int agents) {
  ScaleBenchOptions o;
  o.config_path = fmt::format("{}/deploy/configs/quick.textproto", LOCUS_SOURCE_DIR);
  o.learner_bin = LOCUS_LEARNER_BIN;
  o.actor_bin = LOCUS_ACTOR_BIN;
  o.agent_bin = LOCUS_AGENT_BIN;
  o.actors = actors;
  o.hosts = hosts;
  o.agents = agents;
  o.updates = 4;
  o.timeout_s = 150;
  o.domain = testing::TestDomain();
  return o;
}

// The processes whose command line names this test's run (every process the bench starts
// has --run scale<pid>) or its discovery server's address.
std::vector<std::string> LeftProcesses() {
  const std::string run = fmt::format("scale{}", ::getpid());
  const std::string server = fmt::format("10.215.{}.1", ::getpid() % 250);
  std::vector<std::string> left;
  for (const auto& entry : fs::directory_iterator("/proc")) {
    const std::string name = entry.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    StatusOr<std::string> read = ReadFile((entry.path() / "cmdline").string());
    if (!read.ok()) continue;
    std::string cmd = *std::move(read);
    for (char& c : cmd)
      if (c == '\0') c = ' ';
    if (cmd.find(run) != std::string::npos || cmd.find(server) != std::string::npos)
      left.push_back(name + ": " + cmd.substr(0, 200));
  }
  return left;
}

std::vector<std::string> LeftNamespaces() {
  const std::string prefix = fmt::format("locus_scale{}_", ::getpid());
  std::vector<std::string> left;
  std::error_code ec;
  for (auto it = fs::directory_iterator("/run/netns", ec); !ec && it != fs::directory_iterator();
       it.increment(ec))
    if (it->path().filename().string().rfind(prefix, 0) == 0)
      left.push_back(it->path().filename().string());
  return left;
}

void ExpectNothingLeft() {
  for (const std::string& p : LeftProcesses()) ADD_FAILURE() << "process left: " << p;
  for (const std::string& ns : LeftNamespaces()) ADD_FAILURE() << "namespace left: " << ns;
}

bool Unavailable(const Status& s) {
  return s.code() == StatusCode::kFailedPrecondition && s.message().rfind("unavailable: ", 0) == 0;
}

// Under the sanitizers every process runs several times slower: the same checks at 4 actors
// and 4 agents there (the release build runs the 16).
#if defined(__SANITIZE_ADDRESS__)
constexpr int kFleet = 4;
#else
constexpr int kFleet = 16;
#endif

TEST(ScaleTest, SixteenActorsOnTwoHostsAndSixteenAgentsWithAStoppedActor) {
  ScaleBenchOptions o = Options(kFleet, 2, kFleet);
  o.stop_actors = 1;
  auto out = BenchScale(o);
  if (!out.ok() && Unavailable(out.status())) GTEST_SKIP() << out.status().message();
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  const nlohmann::json& j = *out;
  std::printf("%s\n", j.dump().c_str());
  EXPECT_EQ(j["actors_matched"], kFleet);
  EXPECT_EQ(j["chunks_lost"], 0);
  EXPECT_EQ(j["chunks_rejected"], 0);
  EXPECT_GE(j["updates"].get<int>(), 8);
  EXPECT_EQ(j["agents_with_latest"], kFleet) << "newest version v" << j["latest_version"];
  EXPECT_GT(j["weights_versions_timed"].get<int>(), 0);
  // The straggler policy: the run went on while actor 0 was stopped, and took it back.
  EXPECT_GT(j["updates_per_min_with_stragglers"].get<double>(), 0.0);
  EXPECT_EQ(j["stopped_actors_rejoined"], 1);
  EXPECT_EQ(j["shm_files_left"], 0);
  ExpectNothingLeft();
}

TEST(ScaleTest, ABenchThatFailsLeavesNoProcessNamespaceOrSharedMemoryBehind) {
  // Actors that never start: the learner, the discovery server and the agents are up and wait
  // until the bench's deadline fails it.
  ScaleBenchOptions o = Options(4, 2, 2);
  o.actor_bin = "/nonexistent/locus-actor";
  o.timeout_s = 5;
  auto out = BenchScale(o);
  if (!out.ok() && Unavailable(out.status())) GTEST_SKIP() << out.status().message();
  ASSERT_FALSE(out.ok());
  EXPECT_NE(out.status().message().find("no result within 5 s: still waiting for every actor"),
            std::string::npos)
      << out.status().message();
  ExpectNothingLeft();
}

TEST(ScaleTest, OneHostOnSharedMemoryLeavesNoSegmentBehind) {
  ScaleBenchOptions o = Options(4, 1, 2);
  auto out = BenchScale(o);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  EXPECT_EQ((*out)["actors_matched"], 4);
  EXPECT_EQ((*out)["agents_with_latest"], 2);
  // The files its processes mapped (segments, ports, their locks) that were still there once
  // every process had ended (the bench then removes them).
  EXPECT_GT((*out)["shm_files_peak"].get<int>(), 0);
  // Every segment is memory held (Fast DDS fills it): the learner's 64 MiB, 16 MiB per actor
  // and 2 MiB per agent, 132 MiB here (at 64 MiB each it was 384).
  EXPECT_LT((*out)["shm_held_peak_mib"].get<double>(), 64 + 4 * 16 + 2 * 2 + 24);
  EXPECT_EQ((*out)["shm_files_left"], 0) << "the run's processes left files in /dev/shm";
  ExpectNothingLeft();
}

}  // namespace
}  // namespace locus::bench
