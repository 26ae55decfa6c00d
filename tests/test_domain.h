// The DDS domain of a test process: one that no other running test process holds.
//
// ctest runs two test processes at a time (CMakePresets.json), and a second checkout's suite may
// run beside them; two DDS tests on one domain see each other's learners, actors and chunks. A
// domain is claimed with flock(2) on TMPDIR/locus-test-domains/D.lock and held for the life of the
// process; the kernel drops the lock when the process exits or crashes, so nothing is left to
// clean up. Spawned programs get the number on their command line (the lock's descriptor is
// close-on-exec, so a child that outlives the test does not keep the domain claimed).
#pragma once

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <string>
#include <system_error>

#include <gtest/gtest.h>

namespace locus::testing {

// Domains 1..199: below Fast DDS's UDP limit (232), apart from the default domain 0 that a
// user's own run (`bash deploy/quickstart.sh`) takes.
inline constexpr int kFirstTestDomain = 1, kTestDomains = 199;

// Tries domain `d`: true when this process now holds it.
inline bool ClaimDomain(const std::filesystem::path& dir, int d) {
  const std::string path = (dir / (std::to_string(d) + ".lock")).string();
  const int fd = ::open(path.c_str(), O_RDONLY | O_CREAT | O_CLOEXEC, 0666);
  if (fd < 0) return false;
  // On success fd stays open: the claim lasts as long as the process.
  if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return true;
  ::close(fd);
  return false;
}

// Where the lock files live (created on first use).
inline std::filesystem::path TestDomainDir() {
  std::error_code ec;
  const std::filesystem::path dir = std::filesystem::temp_directory_path(ec) / "locus-test-domains";
  std::filesystem::create_directories(dir, ec);
  // Shared by every user's tests on the host: anyone may add a lock file, none remove another's.
  ::chmod(dir.c_str(), 01777);
  return dir;
}

inline int TestDomain() {
  static const int domain = [] {
    const std::filesystem::path dir = TestDomainDir();
    const int start = static_cast<int>(::getpid() % kTestDomains);
    for (int i = 0; i < kTestDomains; ++i) {
      const int d = kFirstTestDomain + (start + i) % kTestDomains;
      if (ClaimDomain(dir, d)) return d;
    }
    ADD_FAILURE() << "no free DDS test domain in " << kFirstTestDomain << ".."
                  << kFirstTestDomain + kTestDomains - 1 << " (locks in " << dir.string() << ")";
    return kFirstTestDomain + start;
  }();
  return domain;
}

}  // namespace locus::testing
