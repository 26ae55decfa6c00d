// locus-monitor as users run it: its command-line errors, the monitor identity's permissions,
// and its pages in a real browser (Debian's headless Chromium) beside a secured training run
// with two spawned actors. Each test process has its own DDS domain.
#include <arpa/inet.h>
#include <httplib.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <regex>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/file_util.h"
#include "idl/dds.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

namespace locus::monitor {
namespace {

using namespace locus::testing;  // NOLINT: Child, Spawn, Wait, Slurp, WaitFor, MakeCerts
using namespace std::chrono_literals;
using ::testing::HasSubstr;

constexpr const char* kChromium = "/usr/bin/chromium";

class MonitorProcessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_monitor_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    domain_ = std::to_string(TestDomain());
  }
  void TearDown() override {
    for (Child& c : children_)
      if (c.pid > 0) {
        kill(c.pid, SIGKILL);
        Wait(c, 10s);
      }
    fs::remove_all(dir_);
  }
  Child& Start(const std::vector<std::string>& args, const std::string& tag) {
    children_.push_back(Spawn(args, dir_, tag));
    return children_.back();
  }
  // The port a monitor started with --http 127.0.0.1:0 prints, or 0.
  int PortOf(const Child& c) {
    int port = 0;
    WaitFor(
        [&] {
          std::smatch m;
          const std::string out = Slurp(c.out);
          if (!std::regex_search(out, m, std::regex("http://127\\.0\\.0\\.1:([0-9]+)/")))
            return false;
          port = std::stoi(m[1]);
          return true;
        },
        60s);
    return port;
  }

  fs::path dir_;
  std::string domain_;
  std::deque<Child> children_;  // references to its elements stay valid as it grows
};

TEST_F(MonitorProcessTest, BadArgumentsStopWithAMessageThatNamesThem) {
  struct Case {
    std::vector<std::string> args;
    std::string message;
  };
  const fs::path empty = dir_ / "empty";
  fs::create_directories(empty);
  const std::vector<Case> cases = {
      {{"--http", "nonsense"}, "--http 'nonsense': expected ADDR:PORT"},
      {{"--http", "127.0.0.1:99999"}, "the port '99999' is not a number in 0..65535"},
      {{"--http", "example.org:80"}, "'example.org' is not an IPv4 address"},
      {{"--run", "a b"}, "--run 'a b' is not a run name"},
      {{"--security", empty.string()}, "identity_ca.cert.pem"},
  };
  for (const Case& c : cases) {
    std::vector<std::string> args = {LOCUS_MONITOR_BIN, "--domain", domain_};
    args.insert(args.end(), c.args.begin(), c.args.end());
    Child m = Spawn(args, dir_, "bad");
    EXPECT_EQ(Wait(m, 60s), 2) << c.message;
    EXPECT_THAT(Slurp(m.err), HasSubstr(c.message));
  }
  // A port in use: another socket holds it.
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  ASSERT_EQ(::listen(fd, 1), 0);
  socklen_t len = sizeof(addr);
  ASSERT_EQ(::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len), 0);
  const std::string held = "127.0.0.1:" + std::to_string(ntohs(addr.sin_port));
  Child m = Spawn({LOCUS_MONITOR_BIN, "--domain", domain_, "--http", held}, dir_, "in_use");
  EXPECT_EQ(Wait(m, 60s), 2);
  EXPECT_THAT(Slurp(m.err), HasSubstr("--http " + held + ": cannot listen there"));
  ::close(fd);
}

TEST_F(MonitorProcessTest, AMonitorIdentityMayReadTheStatusAndPublishNothing) {
  if (std::system("command -v openssl >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "openssl is not installed";
  const fs::path sec = dir_ / "sec";
  ASSERT_TRUE(MakeCerts(sec));
  dds::TransportOptions as_monitor;
  as_monitor.domain = std::stoi(domain_);
  as_monitor.security_dir = sec.string();
  as_monitor.security_role = "monitor";
  as_monitor.run = "r";
  dds::TransportOptions as_learner = as_monitor;
  as_learner.security_role = "learner";
  auto monitor = dds::Participant::Create(as_monitor);
  auto learner = dds::Participant::Create(as_learner);
  ASSERT_TRUE(monitor.ok()) << monitor.status().ToString();
  ASSERT_TRUE(learner.ok()) << learner.status().ToString();
  // What the monitor role may do: read the learner's status.
  auto reader = (*monitor)->ReaderOn<idl::v2::LearnerStatusPubSubType>(
      idl::kLearnerStatusTopic, dds::kMonitorStatusReaderProfile);
  auto writer = (*learner)->WriterOn<idl::v2::LearnerStatusPubSubType>(idl::kLearnerStatusTopic,
                                                                       dds::kStatusWriterProfile);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  ASSERT_TRUE(writer.ok()) << writer.status().ToString();
  ASSERT_TRUE(dds::WaitUntil([&] { return dds::MatchedWriters(*reader) > 0; }, 30s));
  // What it may not: any writer (access control refuses to create it).
  auto status = (*monitor)->WriterOn<idl::v2::LearnerStatusPubSubType>(idl::kLearnerStatusTopic,
                                                                       dds::kStatusWriterProfile);
  auto weights =
      (*monitor)->WriterOn<idl::WeightsPubSubType>(idl::kWeightsTopic, dds::kWeightsWriterProfile);
  auto chunks = (*monitor)->WriterOn<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic,
                                                                     dds::kTrajectoryWriterProfile);
  EXPECT_FALSE(status.ok());
  EXPECT_FALSE(weights.ok());
  EXPECT_FALSE(chunks.ok());
}

// `chromium --headless` on `url`: the DOM after its scripts ran (and a screenshot, if given).
std::string Browse(const fs::path& dir, const std::string& url, const std::string& screenshot) {
  std::vector<std::string> args = {kChromium,
                                   "--headless",
                                   "--no-sandbox",
                                   "--disable-gpu",
                                   "--disable-dev-shm-usage",
                                   "--no-first-run",
                                   "--virtual-time-budget=3000",
                                   "--window-size=1300,1100"};
  args.push_back(screenshot.empty() ? "--dump-dom" : "--screenshot=" + screenshot);
  args.push_back(url);
  Child c = Spawn(args, dir, "chromium");
  EXPECT_EQ(Wait(c, 120s), 0) << Slurp(c.err);
  return Slurp(c.out);
}

int Attribute(const std::string& html, const std::string& name) {
  std::smatch m;
  if (!std::regex_search(html, m, std::regex(name + "=\"([0-9]+)\""))) return -1;
  return std::stoi(m[1]);
}

TEST_F(MonitorProcessTest, ASecuredRunsPagesInARealBrowser) {
  if (::access(kChromium, X_OK) != 0) {
    if (std::getenv("CI") != nullptr) FAIL() << kChromium << " is not installed (CI must run this)";
    GTEST_SKIP() << kChromium << " is not installed (Debian's chromium)";
  }
  const fs::path sec = dir_ / "sec";
  ASSERT_TRUE(MakeCerts(sec));
  const fs::path config = dir_ / "tiny.textproto";
  // The learner tests' tiny run, long enough to outlast the test (it is stopped at the end).
  config::LocusConfig tiny = learner::TinyConfig();
  tiny.mutable_train()->set_total_env_steps(100000000);
  tiny.mutable_train()->set_checkpoint_every_updates(1000);
  tiny.mutable_eval()->set_interval_env_steps(192);
  ASSERT_TRUE(WriteFileAtomic(config.string(), ConfigToText(tiny)).ok());
  const std::string run = "monitored-run";
  Child& learner =
      Start({LOCUS_LEARNER_BIN, "--config", config.string(), "--out", (dir_ / run).string(),
             "--domain", domain_, "--spawn-actors", "2", "--security", sec.string()},
            "learner");
  // The monitor reads DDS only (no --run-dir), secured, on any free port.
  Child& monitor = Start(
      {LOCUS_MONITOR_BIN, "--domain", domain_, "--security", sec.string(), "--http", "127.0.0.1:0"},
      "monitor");
  const int port = PortOf(monitor);
  ASSERT_GT(port, 0) << Slurp(monitor.err);
  httplib::Client http("127.0.0.1", port);
  // Wait until the monitor has the run with both actors live.
  ASSERT_TRUE(WaitFor(
      [&] {
        auto res = http.Get("/api/run/" + run);
        if (!res || res->status != 200) return false;
        const auto j = nlohmann::json::parse(res->body, nullptr, false);
        if (j.is_discarded() || j["actors"].size() != 2) return false;
        for (const auto& a : j["actors"])
          if (a["state"] != "live") return false;
        return j["points"].get<int>() >= 3;
      },
      180s))
      << Slurp(learner.err) << Slurp(monitor.err);
  const std::string base = "http://127.0.0.1:" + std::to_string(port);
  const std::string index = Browse(dir_, base + "/", "");
  EXPECT_THAT(index, HasSubstr("<a href=\"/run/" + run + "\">" + run + "</a>"));
  const std::string first = Browse(dir_, base + "/run/" + run, "");
  EXPECT_THAT(first, HasSubstr("<h1>run " + run));
  // Both actors live in the table, and the charts drawn by Chart.js in the browser.
  EXPECT_EQ(std::regex_search(first, std::regex("data-state=\"live\"[^]*data-state=\"live\"")),
            true)
      << first;
  const int plotted = Attribute(first, "data-rendered");
  ASSERT_GT(plotted, 0) << first;
  // The series grows while the run trains: a later load plots more points.
  ASSERT_TRUE(WaitFor(
      [&] {
        auto res = http.Get("/api/run/" + run + "/curve");
        return res && res->status == 200 &&
               nlohmann::json::parse(res->body)["points"].get<int>() > plotted + 2;
      },
      120s));
  const std::string second = Browse(dir_, base + "/run/" + run, "");
  EXPECT_GT(Attribute(second, "data-rendered"), plotted) << second;
  const fs::path shot = dir_ / "run.png";
  Browse(dir_, base + "/run/" + run, shot.string());
  ASSERT_TRUE(fs::exists(shot));
  EXPECT_GT(fs::file_size(shot), 20000u);
  // Durability: with the run stalled (both actors stopped, so no update and no new status), a
  // monitor that starts now still shows the run at once, at the update the first one shows.
  std::vector<pid_t> actors;
  const nlohmann::json now_seen = nlohmann::json::parse(http.Get("/api/run/" + run)->body);
  for (const auto& a : now_seen["actors"]) actors.push_back(a["pid"].get<pid_t>());
  ASSERT_EQ(actors.size(), 2u);
  for (pid_t pid : actors) ASSERT_EQ(kill(pid, SIGSTOP), 0);
  int64_t stalled = -1;
  ASSERT_TRUE(WaitFor(
      [&] {
        const auto j = nlohmann::json::parse(http.Get("/api/run/" + run)->body);
        for (const auto& a : j["actors"])
          if (a["state"] == "live") return false;  // silent once unheard of for 5 s
        stalled = j["update"].get<int64_t>();
        return true;
      },
      60s));
  Child& late = Start(
      {LOCUS_MONITOR_BIN, "--domain", domain_, "--security", sec.string(), "--http", "127.0.0.1:0"},
      "late_monitor");
  const int late_port = PortOf(late);
  ASSERT_GT(late_port, 0) << Slurp(late.err);
  httplib::Client late_http("127.0.0.1", late_port);
  nlohmann::json seen;
  ASSERT_TRUE(WaitFor(
      [&] {
        auto res = late_http.Get("/api/run/" + run);
        if (!res || res->status != 200) return false;
        seen = nlohmann::json::parse(res->body);
        return true;
      },
      60s))
      << Slurp(late.err);
  EXPECT_EQ(seen["update"].get<int64_t>(), stalled);
  EXPECT_EQ(seen["points"].get<int>(), 1);  // the history it has seen since it started
  for (pid_t pid : actors) kill(pid, SIGCONT);
  ASSERT_EQ(kill(late.pid, SIGTERM), 0);
  EXPECT_EQ(Wait(late, 60s), 0) << Slurp(late.err);
  // GET only.
  auto post = http.Post("/", "x", "text/plain");
  ASSERT_TRUE(post);
  EXPECT_EQ(post->status, 405);
  EXPECT_EQ(http.Get("/run/no-such-run")->status, 404);
  // Everything started here stops: the learner (and its actors) on SIGINT, the monitor on
  // SIGTERM, each with its own exit status.
  ASSERT_EQ(kill(learner.pid, SIGINT), 0);
  EXPECT_EQ(Wait(learner, 120s), 130) << Slurp(learner.err);
  ASSERT_EQ(kill(monitor.pid, SIGTERM), 0);
  EXPECT_EQ(Wait(monitor, 60s), 0) << Slurp(monitor.err);
}

}  // namespace
}  // namespace locus::monitor
