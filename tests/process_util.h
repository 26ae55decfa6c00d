// Helpers of the tests that run locus programs as real processes: spawn with captured output,
// wait with a deadline, and read what they wrote.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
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

inline Child Spawn(const std::vector<std::string>& args, const fs::path& dir,
                   const std::string& tag) {
  Child c;
  c.out = dir / (tag + ".out");
  c.err = dir / (tag + ".err");
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, c.out.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, c.err.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  EXPECT_EQ(posix_spawn(&c.pid, argv[0], &actions, nullptr, argv.data(), environ), 0) << args[0];
  posix_spawn_file_actions_destroy(&actions);
  return c;
}

// Polls `done` until it holds (true) or `timeout` passes (false).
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

}  // namespace locus::testing
