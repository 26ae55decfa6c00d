// InstallStopSignals: the first stop signal sets the flag, taken by a thread of its own, while
// the caller and the threads it starts afterwards block the signals.
#include "common/stop_signal.h"

#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include <gtest/gtest.h>

namespace locus {
namespace {

bool Blocks(int sig) {
  sigset_t mask;
  pthread_sigmask(SIG_BLOCK, nullptr, &mask);
  return sigismember(&mask, sig) == 1;
}

TEST(StopSignalTest, ASignalSetsTheFlagOnAThreadOfItsOwnWhileTheCallerBlocksIt) {
  const std::atomic<bool>& stop = InstallStopSignals();
  EXPECT_EQ(&stop, &InstallStopSignals());
  // The caller blocks the three signals, and so does a thread it starts now (a compute thread).
  for (int sig : {SIGINT, SIGTERM, SIGUSR1}) EXPECT_TRUE(Blocks(sig)) << sig;
  bool inherited = false;
  std::thread([&] { inherited = Blocks(SIGUSR1) && Blocks(SIGINT); }).join();
  EXPECT_TRUE(inherited);
  ASSERT_FALSE(stop.load());
  // A signal to the process reaches the flag all the same: the signal thread takes it.
  ASSERT_EQ(::kill(::getpid(), SIGUSR1), 0);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (!stop.load() && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_TRUE(stop.load());
  sigset_t pending;
  sigpending(&pending);
  EXPECT_FALSE(sigismember(&pending, SIGUSR1)) << "the signal waits on a thread that blocks it";
}

}  // namespace
}  // namespace locus
