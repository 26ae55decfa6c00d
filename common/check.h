// LOCUS_CHECK: aborting assertions for broken invariants (bugs), active in every build type.
// Recoverable failures (bad input, I/O) return a Status instead; see common/status.h.
#pragma once

#include <cstdio>
#include <cstdlib>

#define LOCUS_CHECK(cond)                                                           \
  do {                                                                              \
    if (!(cond)) [[unlikely]] {                                                     \
      std::fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                 \
    }                                                                               \
  } while (false)

#define LOCUS_CHECK_MSG(cond, msg)                                                            \
  do {                                                                                        \
    if (!(cond)) [[unlikely]] {                                                               \
      std::fprintf(stderr, "%s:%d: check failed: %s (%s)\n", __FILE__, __LINE__, #cond, msg); \
      std::abort();                                                                           \
    }                                                                                         \
  } while (false)
