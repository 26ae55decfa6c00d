// The package of this build where it lands: `cpack -G DEB` makes the .deb, apt installs it into a
// fresh Debian 12 root (debootstrap --variant=minbase bookworm, the Debian mirror) and so resolves
// the Depends that dpkg-shlibdeps derived from the binaries, and every program it ships runs
// there: each program's --help, locus-eval on the shipped team, a short distributed training with
// spawned actors, and serve-weights publishing the shipped team to a locus-agent.
//
// The root is made once per process (SetUpTestSuite) and removed at the end (TearDownTestSuite).
// Its mounts (/proc, a tmpfs on /dev/shm for the shared-memory DDS transport) are made in a
// private mount namespace of this process, so that none of them outlives it, even when it
// crashes. Skips with the reason where it cannot run (not root, no debootstrap, no mirror);
// under CI (CI set in the environment) it fails instead. The Depends check needs no root.
#include <sched.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/file_util.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

namespace locus::install {
namespace {

using namespace locus::testing;  // NOLINT: Child, Spawn, Wait, WaitFor, Slurp, CsvRows
using ::testing::HasSubstr;
using ::testing::Not;
using Clock = std::chrono::steady_clock;
using std::chrono::seconds;

// The tiny training run of the learner tests (tests/learner/tiny_config.h): two updates take a
// second or two.
constexpr const char* kTinyConfig = locus::learner::kTinyConfigText;

// The programs the install rules put in bin/ (CMakeLists.txt, install(TARGETS ...)); the package
// must ship at least these, and each program it ships runs its --help.
const std::set<std::string> kPrograms = {"locus-actor",   "locus-agent",   "locus-eval",
                                         "locus-learner", "locus-monitor", "locus-report"};
constexpr const char* kShippedTeam = "/usr/share/locus/models/default/policy.pb";

std::string EnvOr(const char* name, const char* fallback) {
  const char* v = std::getenv(name);
  return v != nullptr && *v != '\0' ? v : fallback;
}

double Since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Whether `c` has exited (it stays waitable: Wait still reaps it).
bool Exited(const Child& c) {
  siginfo_t info{};
  return ::waitid(P_PID, c.pid, &info, WEXITED | WNOHANG | WNOWAIT) == 0 && info.si_pid == c.pid;
}

// Waits until `c` has written `text` to its stderr (true), or has exited or `timeout` passed.
bool WaitForStderr(const Child& c, const std::string& text, seconds timeout) {
  bool said = false;
  WaitFor(
      [&] {
        said = Slurp(c.err).find(text) != std::string::npos;
        return said || Exited(c);
      },
      timeout);
  return said;
}

// The last `n` lines of `text`.
std::string Tail(const std::string& text, int n = 15) {
  size_t at = text.size();
  for (int i = 0; i < n && at != std::string::npos && at > 0; ++i) at = text.rfind('\n', at - 1);
  return at == std::string::npos ? text : text.substr(at + 1);
}

// Skips (or, under CI, fails) a test that needs the root where it cannot be made.
#define LOCUS_NEEDS_ROOT()                                                                    \
  do {                                                                                        \
    if (!unavailable_.empty()) {                                                              \
      if (std::getenv("CI") != nullptr) FAIL() << unavailable_ << " (CI must run this test)"; \
      GTEST_SKIP() << unavailable_;                                                           \
    }                                                                                         \
  } while (0)

class CleanRootTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::path(::testing::TempDir()) / ("locus_cleanroot_" + std::to_string(::getpid()));
    RemoveStaleRoots();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    setup_error_ = MakePackage();
    if (!setup_error_.empty()) return;
    unavailable_ = Unavailable();
    if (!unavailable_.empty()) return;
    setup_error_ = MakeRoot();
  }

  static void TearDownTestSuite() {
    if (!root_.empty()) {
      KillProcessesInRoot();
      bool unmounted = true;
      for (const char* m : {"dev/shm", "proc"}) {
        const fs::path target = root_ / m;
        if (IsMounted(target) && ::umount2(target.c_str(), MNT_DETACH) != 0) {
          std::fprintf(stderr, "CleanRootTest: umount %s: %s\n", target.c_str(),
                       std::strerror(errno));
          unmounted = false;
        }
      }
      // Never remove a tree with something still mounted in it.
      if (!unmounted) {
        std::fprintf(stderr, "CleanRootTest: left %s in place (a mount remains)\n", dir_.c_str());
        return;
      }
    }
    std::error_code ec;
    fs::remove_all(dir_, ec);
    if (ec)
      std::fprintf(stderr, "CleanRootTest: removing %s: %s\n", dir_.c_str(), ec.message().c_str());
  }

  void SetUp() override { ASSERT_TRUE(setup_error_.empty()) << setup_error_; }

  // `args` run inside the root, as root, with a clean environment.
  static std::vector<std::string> InRoot(const std::vector<std::string>& args) {
    std::vector<std::string> v = {
        "/usr/sbin/chroot",
        root_.string(),
        "/usr/bin/env",
        "-i",
        "PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
        "HOME=/root",
        "LANG=C.UTF-8",
        "DEBIAN_FRONTEND=noninteractive"};
    v.insert(v.end(), args.begin(), args.end());
    return v;
  }

  // Runs `args` (outside the root) to completion; the exit status, -1 past `timeout`.
  static int Run(const std::vector<std::string>& args, const std::string& tag, seconds timeout) {
    Child c = Spawn(args, dir_, tag);
    return Wait(c, timeout);
  }
  static std::string Out(const std::string& tag) { return Slurp(dir_ / (tag + ".out")); }
  static std::string Err(const std::string& tag) { return Slurp(dir_ / (tag + ".err")); }

  static std::string MakePackage() {
    const auto start = Clock::now();
    const fs::path out = dir_ / "package";
    const int rc = Run({LOCUS_CPACK, "-G", "DEB", "--config",
                        std::string(LOCUS_BINARY_DIR) + "/CPackConfig.cmake", "-B", out.string()},
                       "cpack", seconds(600));
    if (rc != 0)
      return "cpack -G DEB failed (" + std::to_string(rc) + "): " + Tail(Out("cpack")) +
             Tail(Err("cpack"));
    for (const auto& e : fs::directory_iterator(out))
      if (e.path().extension() == ".deb") deb_ = e.path();
    if (deb_.empty()) return "cpack made no .deb in " + out.string();
    std::printf("[ timing   ] cpack: %.1f s (%s, %.1f MB)\n", Since(start), deb_.filename().c_str(),
                static_cast<double>(fs::file_size(deb_)) / 1e6);
    return "";
  }

  // Why the root cannot be made here, or empty.
  static std::string Unavailable() {
    if (::geteuid() != 0) return "not root: debootstrap, chroot and mount need root";
    if (::access("/usr/sbin/debootstrap", X_OK) != 0)
      return "debootstrap is not installed (the test command, deploy/test.sh, installs it)";
    // A mount namespace of this process's own: what it mounts goes with it.
    if (::unshare(CLONE_NEWNS) != 0)
      return std::string("unshare(CLONE_NEWNS): ") + std::strerror(errno);
    if (::mount(nullptr, "/", nullptr, MS_REC | MS_PRIVATE, nullptr) != 0)
      return std::string("making / private in the new mount namespace: ") + std::strerror(errno);
    return "";
  }

  static std::string MakeRoot() {
    const std::string mirror = EnvOr("LOCUS_DEBIAN_MIRROR", "http://deb.debian.org/debian");
    const std::string security =
        EnvOr("LOCUS_DEBIAN_SECURITY_MIRROR", "http://deb.debian.org/debian-security");
    root_ = dir_ / "root";
    auto start = Clock::now();
    const int rc =
        Run({"/usr/sbin/debootstrap", "--variant=minbase", "bookworm", root_.string(), mirror},
            "debootstrap", seconds(900));
    if (rc != 0) {
      const std::string log = Out("debootstrap") + Err("debootstrap");
      for (const char* offline :
           {"Failed getting release file", "Couldn't download", "Temporary failure resolving",
            "Could not resolve", "Connection refused", "Network is unreachable"})
        if (log.find(offline) != std::string::npos) {
          unavailable_ = "the Debian mirror " + mirror + " is not reachable: " + Tail(log, 3);
          return "";
        }
      return "debootstrap --variant=minbase bookworm failed (" + std::to_string(rc) +
             "): " + Tail(log);
    }
    std::printf("[ timing   ] debootstrap --variant=minbase bookworm: %.1f s\n", Since(start));
    // A fresh Debian 12 as its installer sets it up (with the updates and security suites); dpkg
    // without fsync (a throwaway root).
    if (!WriteFileAtomic((root_ / "etc/apt/sources.list").string(),
                         "deb " + mirror + " bookworm main\ndeb " + mirror +
                             " bookworm-updates main\ndeb " + security +
                             " bookworm-security main\n")
             .ok() ||
        !WriteFileAtomic((root_ / "etc/dpkg/dpkg.cfg.d/locus-test").string(), "force-unsafe-io\n")
             .ok() ||
        !WriteFileAtomic((root_ / "etc/apt/apt.conf.d/99locus-test").string(),
                         "Acquire::Languages \"none\";\n")
             .ok())
      return "writing the root's apt and dpkg settings failed";
    if (::mount("proc", (root_ / "proc").c_str(), "proc", 0, nullptr) != 0)
      return std::string("mounting /proc in the root: ") + std::strerror(errno);
    if (::mount("tmpfs", (root_ / "dev/shm").c_str(), "tmpfs", MS_NOSUID | MS_NODEV, "mode=1777") !=
        0)
      return std::string("mounting a tmpfs on the root's /dev/shm: ") + std::strerror(errno);
    struct stat null_dev {};
    if (::stat((root_ / "dev/null").c_str(), &null_dev) != 0 || !S_ISCHR(null_dev.st_mode))
      return "debootstrap made no /dev/null device in the root";

    const fs::path in_root = root_ / "tmp" / deb_.filename();
    std::error_code ec;
    fs::copy_file(deb_, in_root, ec);
    if (ec) return "copying the package into the root: " + ec.message();
    fs::permissions(in_root, fs::perms(0644), ec);
    const int before = InstalledPackages();
    start = Clock::now();
    if (Run(InRoot({"apt-get", "update", "-q"}), "apt_update", seconds(300)) != 0) {
      const std::string log = Out("apt_update") + Err("apt_update");
      unavailable_ = "apt-get update in the root failed (mirror not reachable?): " + Tail(log, 4);
      return "";
    }
    if (Run(InRoot({"apt-get", "install", "-y", "-q", "--no-install-recommends",
                    "/tmp/" + deb_.filename().string()}),
            "apt_install", seconds(900)) != 0)
      return "apt-get install ./" + deb_.filename().string() +
             " in the fresh root failed: " + Tail(Out("apt_install") + Err("apt_install"));
    std::printf(
        "[ timing   ] apt-get update + install of the package: %.1f s (%d packages on the "
        "minbase root, %d after)\n",
        Since(start), before, InstalledPackages());
    return "";
  }

  static int InstalledPackages() {
    if (Run(InRoot({"dpkg-query", "-W", "-f", "${db:Status-Abbrev}\\n"}), "dpkg_count",
            seconds(60)) != 0)
      return -1;
    std::istringstream in(Out("dpkg_count"));
    int n = 0;
    for (std::string line; std::getline(in, line);) n += line.rfind("ii", 0) == 0;
    return n;
  }

  // Roots of earlier runs whose process is gone (killed before its TearDown): their mounts went
  // with that process's mount namespace, so what is left is plain files.
  static void RemoveStaleRoots() {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(::testing::TempDir(), ec)) {
      const std::string name = e.path().filename().string();
      const std::string prefix = "locus_cleanroot_";
      if (name.rfind(prefix, 0) != 0) continue;
      const pid_t pid = static_cast<pid_t>(std::atoi(name.c_str() + prefix.size()));
      if (pid <= 0 || pid == ::getpid() || ::kill(pid, 0) == 0 || errno != ESRCH) continue;
      fs::remove_all(e.path(), ec);
    }
  }

  static bool IsMounted(const fs::path& target) {
    const std::string mounts = Slurp("/proc/self/mounts");
    std::string field(1, ' ');  // a mount point, as the second field of a line
    field.append(target.string()).push_back(' ');
    return mounts.find(field) != std::string::npos;
  }

  // Ends what still runs inside the root (the programs the tests started there, and theirs).
  static void KillProcessesInRoot() {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator("/proc", ec)) {
      const std::string name = e.path().filename().string();
      if (name.find_first_not_of("0123456789") != std::string::npos) continue;
      std::error_code rec;
      const fs::path r = fs::read_symlink(e.path() / "root", rec);
      if (!rec && r == root_) ::kill(std::atoi(name.c_str()), SIGKILL);
    }
  }

  static fs::path dir_, root_, deb_;
  static std::string setup_error_, unavailable_;
};

fs::path CleanRootTest::dir_, CleanRootTest::root_, CleanRootTest::deb_;
std::string CleanRootTest::setup_error_, CleanRootTest::unavailable_;

TEST_F(CleanRootTest, DependsComeFromTheBinariesAndTheProgramsAreShipped) {
  ASSERT_EQ(Run({"/usr/bin/dpkg-deb", "-f", deb_.string(), "Depends"}, "depends", seconds(60)), 0)
      << Err("depends");
  const std::string depends = Out("depends");
  // dpkg-shlibdeps' form: the library packages with minimal versions.
  EXPECT_THAT(depends, HasSubstr("libc6 (>="));
  EXPECT_THAT(depends, HasSubstr("libfastrtps2.9"));
  EXPECT_THAT(depends, HasSubstr("libprotobuf32"));
  if (LOCUS_TEST_MPI) {
    EXPECT_THAT(depends, HasSubstr("libopenmpi3"));  // locus-learner's libmpi
  }
  ASSERT_EQ(Run({"/usr/bin/dpkg-deb", "-c", deb_.string()}, "contents", seconds(60)), 0)
      << Err("contents");
  std::set<std::string> shipped;
  std::istringstream in(Out("contents"));
  for (std::string line; std::getline(in, line);) {
    const size_t at = line.find("./usr/bin/");
    if (at != std::string::npos && line.size() > at + 10) shipped.insert(line.substr(at + 10));
  }
  for (const std::string& p : kPrograms) EXPECT_TRUE(shipped.count(p)) << p << " is not shipped";
}

TEST_F(CleanRootTest, EveryShippedProgramPrintsItsHelp) {
  LOCUS_NEEDS_ROOT();
  ASSERT_EQ(Run(InRoot({"dpkg-query", "-L", "locus"}), "files", seconds(60)), 0) << Err("files");
  std::vector<std::string> programs;
  std::istringstream in(Out("files"));
  for (std::string line; std::getline(in, line);)
    if (line.rfind("/usr/bin/", 0) == 0 && line.size() > 9) programs.push_back(line);
  ASSERT_GE(programs.size(), kPrograms.size());
  for (const std::string& p : programs) {
    SCOPED_TRACE(p);
    const std::string tag = "help_" + fs::path(p).filename().string();
    EXPECT_EQ(Run(InRoot({p, "--help"}), tag, seconds(60)), 0) << Err(tag);
    EXPECT_THAT(Out(tag), HasSubstr("Usage"));
    EXPECT_THAT(Err(tag), Not(HasSubstr("error while loading shared libraries")));
  }
}

TEST_F(CleanRootTest, EvalPlaysTheShippedTeam) {
  LOCUS_NEEDS_ROOT();
  ASSERT_EQ(Run(InRoot({"/usr/bin/locus-eval", "--model", kShippedTeam, "--episodes", "30",
                        "--seed", "5", "--json"}),
                "eval", seconds(300)),
            0)
      << Err("eval");
  const nlohmann::json j = nlohmann::json::parse(Out("eval"), nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << Out("eval");
  EXPECT_EQ(j["episodes"].get<int>(), 30);
  // The shipped team succeeds on 98-100% of each scenario (models/default/README.md).
  EXPECT_GE(j["overall"]["success_rate"].get<double>(), 0.8) << j.dump(2);
}

TEST_F(CleanRootTest, DistributedTrainingWithSpawnedActors) {
  LOCUS_NEEDS_ROOT();
  ASSERT_TRUE(WriteFileAtomic((root_ / "tmp/tiny.textproto").string(), kTinyConfig).ok());
  ASSERT_EQ(Run(InRoot({"/usr/bin/locus-learner", "--config", "/tmp/tiny.textproto", "--out",
                        "/tmp/dist", "--domain", std::to_string(TestDomain()), "--spawn-actors",
                        "2", "--stop-after-updates", "2"}),
                "dist", seconds(300)),
            0)
      << Err("dist");
  const fs::path run = root_ / "tmp/dist";
  EXPECT_EQ(CsvRows(run / "train.csv"), 2);
  EXPECT_THAT(Slurp(run / "learner.log"),
              HasSubstr("DDS profiles: /usr/share/locus/dds/locus_profiles.xml"));
  for (const char* actor : {"actor-0.log", "actor-1.log"})
    EXPECT_THAT(Slurp(run / "actors" / actor), HasSubstr("got weights")) << actor;
}

TEST_F(CleanRootTest, ServeWeightsReachesAnAgent) {
  LOCUS_NEEDS_ROOT();
  const std::string domain = std::to_string(TestDomain());
  Child server = Spawn(InRoot({"/usr/bin/locus-learner", "serve-weights", "--model", kShippedTeam,
                               "--domain", domain}),
                       dir_, "serve");
  ASSERT_TRUE(WaitForStderr(server, "on locus/weights", seconds(60))) << Slurp(server.err);
  Child agent =
      Spawn(InRoot({"/usr/bin/locus-agent", "--agent-id", "0", "--domain", domain}), dir_, "agent");
  // The agent's log names the policy version it got from the weights topic.
  EXPECT_TRUE(WaitForStderr(agent, "policy v", seconds(60))) << Slurp(agent.err);
  ::kill(agent.pid, SIGTERM);
  EXPECT_EQ(Wait(agent, seconds(30)), 0) << Slurp(agent.err);
  ::kill(server.pid, SIGTERM);
  EXPECT_EQ(Wait(server, seconds(30)), 0) << Slurp(server.err);
}

}  // namespace
}  // namespace locus::install

// ctest's SKIP_RETURN_CODE (tests/CMakeLists.txt): a run whose tests passed or skipped, some
// skipped, is reported as skipped rather than passed.
int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  const int rc = RUN_ALL_TESTS();
  if (rc == 0 && ::testing::UnitTest::GetInstance()->skipped_test_count() > 0) return 77;
  return rc;
}
