#include "learner/dist/actor_spawner.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>

#include <fmt/format.h>

#include "idl/dds.h"

namespace locus::learner {

using SteadyClock = std::chrono::steady_clock;

ActorSpawner::ActorSpawner(std::string binary, std::vector<std::string> args, int count,
                           std::string log_dir)
    : binary_(std::move(binary)),
      log_dir_(std::move(log_dir)),
      args_(std::move(args)),
      slots_(count) {}

ActorSpawner::~ActorSpawner() { StopAll(); }

StatusOr<pid_t> ActorSpawner::Spawn(int i) {
  Slot& slot = slots_[i];
  std::vector<std::string> argv_s = {binary_};
  argv_s.insert(argv_s.end(), args_.begin(), args_.end());
  for (const std::string& a : {std::string("--actor-id"), std::to_string(i),
                               std::string("--incarnation"), std::to_string(slot.incarnation)})
    argv_s.push_back(a);
  std::vector<char*> argv;
  for (std::string& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  const std::string log_path = fmt::format("{}/actor-{}.log", log_dir_, i);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) return Internal(fmt::format("fork for actor {}: {}", i, std::strerror(errno)));
  if (pid == 0) {
    // The child: only async-signal-safe calls until exec. It inherits this thread's signal
    // mask, which blocks the stop signals (InstallStopSignals): the actor must take them.
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(127);
    const int fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd >= 0) {
      ::dup2(fd, STDOUT_FILENO);
      ::dup2(fd, STDERR_FILENO);
      ::close(fd);
    }
    ::execv(binary_.c_str(), argv.data());
    ::_exit(127);
  }
  slot.pid = pid;
  slot.started = SteadyClock::now();
  ++slot.incarnation;
  return pid;
}

Status ActorSpawner::Start() {
  std::error_code ec;
  std::filesystem::create_directories(log_dir_, ec);
  if (ec) return InvalidArgument(fmt::format("cannot create {}: {}", log_dir_, ec.message()));
  if (::access(binary_.c_str(), X_OK) != 0)
    return NotFound(fmt::format("actor program {} is not executable (build locus-actor)", binary_));
  for (int i = 0; i < count(); ++i) {
    auto pid = Spawn(i);
    if (!pid.ok()) return pid.status();
  }
  return Status::Ok();
}

std::vector<ActorSpawner::Event> ActorSpawner::Poll() {
  std::vector<Event> events;
  const auto now = SteadyClock::now();
  for (int i = 0; i < count(); ++i) {
    Slot& slot = slots_[i];
    if (slot.pid > 0) {
      int status = 0;
      const pid_t r = ::waitpid(slot.pid, &status, WNOHANG);
      if (r != slot.pid) continue;
      Event e{static_cast<uint32_t>(i), slot.pid, 0,
              WIFSIGNALED(status) ? fmt::format("signal {}", WTERMSIG(status))
                                  : fmt::format("exit status {}", WEXITSTATUS(status))};
      // Quick deaths back off (up to 10 s) so that a broken actor does not spin.
      const double lived = std::chrono::duration<double>(now - slot.started).count();
      slot.backoff_s = lived < 5.0 ? std::min(10.0, std::max(0.5, 2 * slot.backoff_s)) : 0.0;
      slot.restart_at = now + std::chrono::duration_cast<SteadyClock::duration>(
                                  std::chrono::duration<double>(slot.backoff_s));
      slot.pid = 0;
      events.push_back(e);
    }
    if (slot.pid == 0 && now >= slot.restart_at) {
      auto pid = Spawn(i);
      if (pid.ok()) events.push_back(Event{static_cast<uint32_t>(i), 0, *pid, "restarted"});
    }
  }
  return events;
}

void ActorSpawner::StopAll() {
  for (Slot& s : slots_)
    if (s.pid > 0) ::kill(s.pid, SIGTERM);
  dds::WaitUntil(
      [&] {
        bool all = true;
        for (Slot& s : slots_) {
          if (s.pid <= 0) continue;
          if (::waitpid(s.pid, nullptr, WNOHANG) == s.pid)
            s.pid = 0;
          else
            all = false;
        }
        return all;
      },
      std::chrono::seconds(10));
  for (Slot& s : slots_)
    if (s.pid > 0) {
      ::kill(s.pid, SIGKILL);
      ::waitpid(s.pid, nullptr, 0);
      s.pid = 0;
    }
}

}  // namespace locus::learner
