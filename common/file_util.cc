#include "common/file_util.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <fmt/format.h>

namespace locus {

StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(fmt::format("cannot open '{}': {}", path, std::strerror(errno)));
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) return DataLoss(fmt::format("error reading '{}'", path));
  return buffer.str();
}

Status WriteFileAtomic(const std::string& path, std::string_view contents) {
  const std::filesystem::path target(path);
  const std::filesystem::path dir = target.has_parent_path() ? target.parent_path() : ".";
  std::string tmp = (dir / fmt::format(".{}.tmpXXXXXX", target.filename().string())).string();
  const int fd = ::mkstemp(tmp.data());
  if (fd < 0)
    return Internal(
        fmt::format("cannot create a temporary file next to '{}': {}", path, std::strerror(errno)));
  size_t written = 0;
  while (written < contents.size()) {
    const ssize_t n = ::write(fd, contents.data() + written, contents.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string err = std::strerror(errno);
      ::close(fd);
      ::unlink(tmp.c_str());
      return Internal(fmt::format("writing '{}' failed: {}", tmp, err));
    }
    written += static_cast<size_t>(n);
  }
  // mkstemp creates 0600; give the file the usual umask-based mode so other users can read it.
  const mode_t mask = ::umask(0);
  ::umask(mask);
  const bool chmod_ok = ::fchmod(fd, 0666 & ~mask) == 0;
  const bool synced = ::fsync(fd) == 0;
  const std::string sync_err = synced ? "" : std::strerror(errno);
  const bool closed = ::close(fd) == 0;  // always close, even when fsync failed
  if (!chmod_ok || !synced || !closed) {
    const std::string err = !synced ? sync_err : std::strerror(errno);
    ::unlink(tmp.c_str());
    return Internal(fmt::format("flushing '{}' failed: {}", tmp, err));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = std::strerror(errno);
    ::unlink(tmp.c_str());
    return Internal(fmt::format("renaming '{}' to '{}' failed: {}", tmp, path, err));
  }
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);  // best effort: the rename is durable once the directory is synced
    ::close(dir_fd);
  }
  return Status::Ok();
}

std::string HostName() {
  char host[256] = {};
  if (::gethostname(host, sizeof(host) - 1) != 0) return std::string();
  return host;
}

}  // namespace locus
