// Counts heap allocations made by the whole process (global operator new is replaced in
// alloc_counter.cc), so a benchmark can report allocations per step.
#pragma once

#include <cstdint>

namespace locus::bench {
int64_t AllocationCount();
}  // namespace locus::bench
