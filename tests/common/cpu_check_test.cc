// The start-up check of the CPU's extensions against the build's -march (common/cpu_check.h).
#include "common/cpu_check.h"

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace locus {
namespace {

using ::testing::ElementsAre;
using ::testing::IsEmpty;

bool Contains(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

// This test is compiled with the same -march as the check, so the compiler's macros say what
// the check must require.
TEST(CpuCheckTest, RequiresExactlyTheExtensionsTheCompilerMayUse) {
  const std::vector<std::string> required = RequiredCpuFeatures();
#ifdef __AVX2__
  EXPECT_TRUE(Contains(required, "avx2"));
#else
  EXPECT_FALSE(Contains(required, "avx2"));
#endif
#ifdef __FMA__
  EXPECT_TRUE(Contains(required, "fma"));
#else
  EXPECT_FALSE(Contains(required, "fma"));
#endif
#ifdef __AVX512F__
  EXPECT_TRUE(Contains(required, "avx512f"));
#else
  EXPECT_FALSE(Contains(required, "avx512f"));
#endif
#ifdef __SSE4_2__
  EXPECT_TRUE(Contains(required, "sse4.2"));
#else
  EXPECT_FALSE(Contains(required, "sse4.2"));
#endif
  if (std::string(BuildArch()) == "x86-64") {
    EXPECT_THAT(required, IsEmpty());
  }
  if (std::string(BuildArch()) == "x86-64-v3") {
    for (const char* name : {"sse4.2", "popcnt", "avx", "avx2", "fma", "bmi", "bmi2"}) {
      EXPECT_TRUE(Contains(required, name)) << name;
    }
    EXPECT_FALSE(Contains(required, "avx512f"));
  }
}

TEST(CpuCheckTest, NamesTheExtensionsACpuLacks) {
  const std::vector<std::string> required = RequiredCpuFeatures();
  EXPECT_THAT(MissingCpuFeatures([](const char*) { return true; }), IsEmpty());
  EXPECT_EQ(MissingCpuFeatures([](const char*) { return false; }), required);
  const std::vector<std::string> missing =
      MissingCpuFeatures([](const char* name) { return std::string(name) != "avx2"; });
  if (Contains(required, "avx2")) {
    EXPECT_THAT(missing, ElementsAre("avx2"));
  } else {
    EXPECT_THAT(missing, IsEmpty());
  }
}

// The test runs, so this CPU passed the start-up check: it has every required extension.
TEST(CpuCheckTest, ThisCpuHasEveryExtensionTheBuildRequires) {
  EXPECT_THAT(MissingCpuFeatures(&CpuHas), IsEmpty());
  EXPECT_FALSE(CpuHas("not-an-extension"));
}

// A program built for x86-64-v4 (tests/CMakeLists.txt) runs where the CPU has AVX-512 and stops
// at once with the missing extensions named where it has not (this project's machine: AVX2).
TEST(CpuCheckTest, AProgramBuiltForMoreThanTheCpuHasStopsNamingWhatIsMissing) {
  __builtin_cpu_init();
  const bool has_v4 = __builtin_cpu_supports("x86-64-v4") != 0;
  FILE* pipe = popen(LOCUS_CPU_PROBE_BIN " 2>&1", "r");
  ASSERT_NE(pipe, nullptr);
  std::string output;
  std::array<char, 512> buffer{};
  while (std::fgets(buffer.data(), buffer.size(), pipe) != nullptr) output += buffer.data();
  const int status = pclose(pipe);
  ASSERT_TRUE(WIFEXITED(status)) << output;
  if (has_v4) {
    EXPECT_EQ(WEXITSTATUS(status), 0) << output;
    EXPECT_EQ(output, "started\n");
  } else {
    EXPECT_EQ(WEXITSTATUS(status), 1) << output;
    EXPECT_THAT(output, ::testing::HasSubstr("compiled for x86-64-v4"));
    EXPECT_THAT(output, ::testing::HasSubstr("avx512f"));
    EXPECT_THAT(output, ::testing::Not(::testing::HasSubstr("started")));
  }
}

}  // namespace
}  // namespace locus
