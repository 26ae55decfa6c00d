// The libFuzzer targets of tests/fuzz, built with the project's compiler into one gtest binary
// (each entry point renamed, tests/CMakeLists.txt) so that every CI run replays them (in the
// sanitizer preset, under ASan + UBSan): every input of each target's corpus
// (tests/fuzz/corpus/TARGET, the seeds and the findings that became regression inputs), and
// deterministic mutations of each (bytes flipped, cut, repeated). Mutation-guided fuzzing with
// coverage stays in deploy/fuzz.sh (clang's libFuzzer). A crash or a sanitizer report fails the
// test; an input may be refused, never crash.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

extern "C" int LocusFuzzConfigOne(const uint8_t* data, size_t size);
extern "C" int LocusFuzzModelFileInit(int*, char***);
extern "C" int LocusFuzzModelFileOne(const uint8_t* data, size_t size);
extern "C" int LocusFuzzChunkInit(int*, char***);
extern "C" int LocusFuzzChunkOne(const uint8_t* data, size_t size);
extern "C" int LocusFuzzAgentInit(int*, char***);
extern "C" int LocusFuzzAgentOne(const uint8_t* data, size_t size);

namespace {

namespace fs = std::filesystem;
using OneInput = int (*)(const uint8_t*, size_t);

std::vector<std::string> Corpus(const std::string& target) {
  std::vector<std::string> inputs;
  const fs::path dir = fs::path(LOCUS_SOURCE_DIR) / "tests" / "fuzz" / "corpus" / target;
  for (const auto& entry : fs::directory_iterator(dir)) {
    std::ifstream in(entry.path(), std::ios::binary);
    std::ostringstream bytes;
    bytes << in.rdbuf();
    inputs.push_back(bytes.str());
  }
  return inputs;
}

// `mutations` variants of `input`: a few bytes set at random, a cut, a run of bytes repeated.
std::vector<std::string> Mutations(const std::string& input, int mutations, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<std::string> out;
  for (int m = 0; m < mutations && !input.empty(); ++m) {
    std::string s = input;
    auto at = [&] { return std::uniform_int_distribution<size_t>(0, s.size() - 1)(rng); };
    switch (m % 3) {
      case 0:
        for (int k = 0; k < 1 + m % 8; ++k) s[at()] = static_cast<char>(rng());
        break;
      case 1:
        s.resize(at());
        break;
      default: {
        const size_t from = at(), n = std::min<size_t>(s.size() - from, 1 + rng() % 64);
        s.insert(at(), s.substr(from, n));
      }
    }
    out.push_back(std::move(s));
  }
  return out;
}

void Replay(const std::string& target, OneInput one, int mutations) {
  const std::vector<std::string> corpus = Corpus(target);
  ASSERT_FALSE(corpus.empty()) << "no corpus for " << target;
  int runs = 0;
  for (size_t i = 0; i < corpus.size(); ++i) {
    const std::string& input = corpus[i];
    EXPECT_EQ(one(reinterpret_cast<const uint8_t*>(input.data()), input.size()), 0);
    ++runs;
    for (const std::string& m : Mutations(input, mutations, 1000 + i)) {
      EXPECT_EQ(one(reinterpret_cast<const uint8_t*>(m.data()), m.size()), 0);
      ++runs;
    }
  }
  EXPECT_GE(runs, static_cast<int>(corpus.size()) * (1 + mutations) / 2);
}

TEST(FuzzReplayTest, ConfigCorpusAndItsMutations) {
  Replay("fuzz_config", LocusFuzzConfigOne, 1000);
}

TEST(FuzzReplayTest, ModelFileCorpusAndItsMutations) {
  ASSERT_EQ(LocusFuzzModelFileInit(nullptr, nullptr), 0);
  Replay("fuzz_model_file", LocusFuzzModelFileOne, 1000);
}

TEST(FuzzReplayTest, ChunkCorpusAndItsMutations) {
  ASSERT_EQ(LocusFuzzChunkInit(nullptr, nullptr), 0);
  Replay("fuzz_chunk", LocusFuzzChunkOne, 1000);
}

TEST(FuzzReplayTest, AgentCorpusAndItsMutations) {
  ASSERT_EQ(LocusFuzzAgentInit(nullptr, nullptr), 0);
  Replay("fuzz_agent", LocusFuzzAgentOne, 1000);
}

}  // namespace
