// Helpers of the tests that run locus programs as real processes: spawn with captured output,
// wait with a deadline, and read what they wrote.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "common/file_util.h"

extern char** environ;

namespace locus::testing {

namespace fs = std::filesystem;

struct Child {
  pid_t pid = -1;
  fs::path out, err;
};

// Starts `args` with its stdout and stderr in DIR/TAG.out and DIR/TAG.err. The child gets
// SIGKILL when the test process dies, so that a test that crashes (and never reaches its
// TearDown) leaves no learner or actor running; call it from the test's own thread (the
// signal follows the thread that forked).
inline Child Spawn(const std::vector<std::string>& args, const fs::path& dir,
                   const std::string& tag) {
  Child c;
  c.out = dir / (tag + ".out");
  c.err = dir / (tag + ".err");
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const std::string out = c.out.string(), err = c.err.string();
  const pid_t parent = ::getpid();
  c.pid = ::fork();
  EXPECT_GE(c.pid, 0) << "fork for " << args[0];
  if (c.pid == 0) {
    // The child: only async-signal-safe calls until exec.
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(127);
    const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (o >= 0) ::dup2(o, STDOUT_FILENO);
    if (e >= 0) ::dup2(e, STDERR_FILENO);
    if (o > STDERR_FILENO) ::close(o);
    if (e > STDERR_FILENO) ::close(e);
    ::execve(argv[0], argv.data(), environ);
    ::_exit(127);
  }
  return c;
}

// Polls `done` until it holds (true) or `timeout` passes (false).
// How often `what` occurs in `text` (overlaps counted).
inline int CountOccurrences(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

inline bool WaitFor(const std::function<bool()>& done, std::chrono::duration<double> timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(
        std::chrono::milliseconds(20));  // polling a condition, deadline above
  }
  return true;
}

// Waits for the child to exit (deadline `timeout`); returns its exit status (128 + signal when
// killed), or -1 after killing it at the deadline.
inline int Wait(Child& c, std::chrono::duration<double> timeout = std::chrono::seconds(120)) {
  int code = -1;
  const bool exited = WaitFor(
      [&] {
        int status = 0;
        if (waitpid(c.pid, &status, WNOHANG) != c.pid) return false;
        code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
        return true;
      },
      timeout);
  if (!exited) {
    kill(c.pid, SIGKILL);
    waitpid(c.pid, nullptr, 0);
  }
  c.pid = -1;
  return code;
}

inline int64_t CsvRows(const fs::path& path) {
  std::ifstream in(path);
  int64_t lines = 0;
  std::string line;
  while (std::getline(in, line)) ++lines;
  return lines > 0 ? lines - 1 : 0;
}

inline std::string Slurp(const fs::path& path) {
  auto text = ReadFile(path.string());
  return text.ok() ? *text : std::string();
}

// `mpirun` starting `ranks` ranks on this host only (shared memory and the loopback), as root
// too, with no leak detection in the ranks under the sanitizer build (Open MPI's unloaded
// plugins: tests/CMakeLists.txt); the program and its arguments follow.
inline std::vector<std::string> MpirunArgs(const std::string& mpirun, int ranks) {
  return {mpirun,
          "--allow-run-as-root",
          "--oversubscribe",
          "-np",
          std::to_string(ranks),
          "--mca",
          "btl",
          "self,vader",
          "--mca",
          "oob_tcp_if_include",
          "lo",
          "-x",
          "ASAN_OPTIONS=detect_leaks=0:new_delete_type_mismatch=0"};
}

#ifdef LOCUS_SOURCE_DIR
// The security material of deploy/security/make-certs.sh in `dir`; false when the script failed.
inline bool MakeCerts(const fs::path& dir) {
  return std::system(("bash " + std::string(LOCUS_SOURCE_DIR) + "/deploy/security/make-certs.sh " +
                      dir.string() + " >/dev/null 2>&1")
                         .c_str()) == 0;
}
#endif

}  // namespace locus::testing
