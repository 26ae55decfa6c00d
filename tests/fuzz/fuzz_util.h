// Helpers of the libFuzzer targets (tests/fuzz, deploy/fuzz.sh): the seed files each target can
// write for its corpus.
#pragma once

#include <cstdlib>
#include <fstream>
#include <string>

namespace locus::fuzz {

// With $LOCUS_FUZZ_SEED_DIR set, writes `bytes` there as file `name` (deploy/fuzz.sh makes the
// seed corpus of tests/fuzz/corpus this way).
inline void WriteSeed(const std::string& name, const std::string& bytes) {
  const char* dir = std::getenv("LOCUS_FUZZ_SEED_DIR");
  if (dir == nullptr) return;
  std::ofstream(std::string(dir) + "/" + name, std::ios::binary) << bytes;
}

}  // namespace locus::fuzz
