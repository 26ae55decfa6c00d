#include "common/stop_signal.h"

#include <pthread.h>
#include <unistd.h>

#include <csignal>
#include <mutex>
#include <thread>

namespace locus {
namespace {

std::atomic<bool> g_stop{false};

extern "C" void OnStopSignal(int sig) {
  g_stop.store(true);
  std::signal(sig, SIG_DFL);
}

}  // namespace

const std::atomic<bool>& InstallStopSignals() {
  static std::once_flag once;
  std::call_once(once, [] {
    std::signal(SIGINT, OnStopSignal);
    std::signal(SIGTERM, OnStopSignal);
    std::signal(SIGUSR1, OnStopSignal);
    sigset_t stops;
    sigemptyset(&stops);
    sigaddset(&stops, SIGINT);
    sigaddset(&stops, SIGTERM);
    sigaddset(&stops, SIGUSR1);
    // A thread of its own takes the signals; the caller, and every thread it starts from now on
    // (OpenMP workers, DDS threads), blocks them. A handler that ran on a thread in the middle
    // of a oneDNN kernel corrupted the heap: a serial learner stopped by SIGINT during its PPO
    // epochs died in free() ("corrupted size vs. prev_size") without its last checkpoint.
    std::thread([stops] {
      pthread_sigmask(SIG_UNBLOCK, &stops, nullptr);
      for (;;) ::pause();
    }).detach();
    pthread_sigmask(SIG_BLOCK, &stops, nullptr);
  });
  return g_stop;
}

}  // namespace locus
