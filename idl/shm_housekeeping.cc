#include "idl/shm_housekeeping.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <system_error>

#include <fastrtps/utils/IPFinder.h>
#include <fastrtps/utils/md5.h>
#include <fmt/format.h>

namespace locus::dds {
namespace fs = std::filesystem;
namespace {

// "fastrtps_" then 16 lower-case hex digits then "_el": a data segment's lock file.
bool IsSegmentLockName(const std::string& name) {
  constexpr std::string_view kPrefix = "fastrtps_", kSuffix = "_el";
  if (name.size() != kPrefix.size() + 16 + kSuffix.size()) return false;
  if (name.compare(0, kPrefix.size(), kPrefix) != 0) return false;
  if (name.compare(name.size() - kSuffix.size(), kSuffix.size(), kSuffix) != 0) return false;
  for (size_t i = kPrefix.size(); i < kPrefix.size() + 16; ++i)
    if (!std::isxdigit(static_cast<unsigned char>(name[i]))) return false;
  return true;
}

// True when no process holds `path` locked: this process takes the lock (on a descriptor of its
// own, so its own locks count as held too) and lets it go.
bool Unlocked(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (fd < 0) return false;
  const bool free = ::flock(fd, LOCK_EX | LOCK_NB) == 0;
  ::close(fd);  // releases the lock
  return free;
}

}  // namespace

std::array<int, 2> ShmUnicastPorts(int domain, int participant_id) {
  const int metatraffic = 7400 + 250 * domain + 10 + 2 * participant_id;
  return {metatraffic, metatraffic + 1};
}

int ShmDiscoveryPort(int domain) { return 7400 + 250 * domain; }

uint16_t ShmHostId() {
  eprosima::fastrtps::rtps::LocatorList_t addresses;
  eprosima::fastrtps::rtps::IPFinder::getIP4Address(&addresses);
  uint16_t id = 0;
  if (addresses.empty()) {
    reinterpret_cast<uint8_t*>(&id)[0] = 127;
    reinterpret_cast<uint8_t*>(&id)[1] = 1;
    return id;
  }
  MD5 md5;
  for (const auto& a : addresses) md5.update(a.address, sizeof(a.address));
  md5.finalize();
  for (size_t i = 0; i < sizeof(md5.digest); i += 2)
    id ^= static_cast<uint16_t>((static_cast<uint16_t>(md5.digest[i]) << 8) | md5.digest[i + 1]);
  return id;
}

std::array<eprosima::fastrtps::rtps::Locator_t, 2> ShmPeerLocators(int domain, int peer_port) {
  using eprosima::fastrtps::rtps::octet;
  const uint16_t host = ShmHostId();
  auto locator = [&](int port, char kind) {
    eprosima::fastrtps::rtps::Locator_t l(LOCATOR_KIND_SHM, static_cast<uint32_t>(port));
    l.address[0] = static_cast<octet>(kind);
    l.address[1] = static_cast<octet>(host & 0xff);
    l.address[2] = static_cast<octet>(host >> 8);
    return l;
  };
  return {locator(ShmDiscoveryPort(domain), 'M'), locator(peer_port, 'U')};
}

std::vector<int> LiveShmDiscoveryPorts(int domain, const std::string& shm_dir) {
  const int first = ShmUnicastPorts(domain, 0)[0];
  constexpr std::string_view kPrefix = "fastrtps_port", kSuffix = "_el";
  std::vector<int> ports;
  std::error_code ec;
  for (fs::directory_iterator it(shm_dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= kPrefix.size() + kSuffix.size() ||
        name.compare(0, kPrefix.size(), kPrefix) ||
        name.compare(name.size() - kSuffix.size(), kSuffix.size(), kSuffix))
      continue;
    const std::string digits =
        name.substr(kPrefix.size(), name.size() - kPrefix.size() - kSuffix.size());
    if (digits.empty() || digits.size() > 5 ||
        !std::all_of(digits.begin(), digits.end(), [](char ch) { return std::isdigit(ch); }))
      continue;
    const int port = std::stoi(digits);
    // The domain's metatraffic unicast ports: first, first + 2, ... (user data is the odd one).
    if (port < first || port > 65535 || (port - first) % 2 != 0 ||
        port >= ShmDiscoveryPort(domain + 1))
      continue;
    if (!Unlocked(it->path())) ports.push_back(port);
  }
  std::sort(ports.begin(), ports.end());
  return ports;
}

int UnusedShmParticipantId(int domain, const std::string& shm_dir) {
  std::error_code ec;
  for (int id = 0; ShmUnicastPorts(domain, id)[1] <= 65535; ++id) {
    bool used = false;
    for (int port : ShmUnicastPorts(domain, id))
      used = used || fs::exists(fs::path(shm_dir) / fmt::format("fastrtps_port{}", port), ec);
    if (!used) return id;
  }
  return -1;
}

ShmCleanup RemoveDeadShmSegments(const std::string& shm_dir, std::chrono::seconds min_age) {
  ShmCleanup done;
  std::error_code ec;
  const auto now = fs::file_time_type::clock::now();
  for (fs::directory_iterator it(shm_dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (!IsSegmentLockName(name)) continue;
    const fs::path lock = it->path();
    const fs::path segment = lock.parent_path() / name.substr(0, name.size() - 3);
    std::error_code time_ec;
    const auto written = fs::last_write_time(lock, time_ec);
    if (time_ec || now - written < min_age) continue;
    if (!Unlocked(lock)) continue;
    std::error_code size_ec;
    const uintmax_t size = fs::file_size(segment, size_ec);
    std::error_code rm_ec;
    if (fs::remove(segment, rm_ec)) {
      ++done.segments;
      if (!size_ec) done.bytes += size;
    }
    fs::remove(lock, rm_ec);
  }
  return done;
}

}  // namespace locus::dds
