// The monotonic clock that locus times itself with (phases, deadlines, rates), and the seconds
// since a point on it: one definition for every library.
#pragma once

#include <chrono>

namespace locus {

using SteadyClock = std::chrono::steady_clock;

// Seconds from `t` to `now` (default: the present), as a double.
inline double SecondsSince(SteadyClock::time_point t,
                           SteadyClock::time_point now = SteadyClock::now()) {
  return std::chrono::duration<double>(now - t).count();
}

}  // namespace locus
