// An LD_PRELOAD shim for the Slurm test: every fsync(2) waits LOCUS_SLOW_FSYNC_MS milliseconds
// (300 when unset) before it runs, the way a checkpoint behaves on a slow shared file system.
// Plain C ABI and no sanitizer, so that it loads into any of the project's programs.
#include <dlfcn.h>
#include <time.h>

#include <cstdlib>

extern "C" int fsync(int fd) {
  using Fsync = int (*)(int);
  static const Fsync real = reinterpret_cast<Fsync>(dlsym(RTLD_NEXT, "fsync"));
  static const long ms = [] {
    const char* text = std::getenv("LOCUS_SLOW_FSYNC_MS");
    return text != nullptr ? std::strtol(text, nullptr, 10) : 300L;
  }();
  timespec wait{ms / 1000, (ms % 1000) * 1000000L};
  while (nanosleep(&wait, &wait) != 0) {
  }
  return real(fd);
}
