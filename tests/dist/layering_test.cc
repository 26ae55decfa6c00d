// The layering rule (docs/ARCHITECTURE.md, "Libraries") as the binaries show it: the
// evaluation program loads no Fast DDS, and the acting side's programs carry no learner code.
// (The build itself checks the includes: target locus_layering.)
#include <cstdio>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace locus {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

// What `command` prints on stdout; empty when it cannot run.
std::string Output(const std::string& command) {
  std::string out;
  FILE* pipe = ::popen(command.c_str(), "r");
  if (pipe == nullptr) return out;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), pipe)) > 0) out.append(buf, n);
  ::pclose(pipe);
  return out;
}

bool Have(const std::string& tool) {
  return !Output("command -v " + tool + " 2>/dev/null").empty();
}

TEST(LayeringTest, EvalLoadsNoFastDdsAndTheLearnerDoes) {
  if (!Have("ldd")) GTEST_SKIP() << "ldd is not installed";
  const std::string eval = Output(std::string("ldd ") + LOCUS_EVAL_BIN);
  const std::string learner = Output(std::string("ldd ") + LOCUS_LEARNER_BIN);
  ASSERT_THAT(eval, HasSubstr("libc.so")) << "ldd printed nothing useful for " << LOCUS_EVAL_BIN;
  // The check can see Fast DDS where it is linked.
  EXPECT_THAT(learner, HasSubstr("libfastrtps"));
  EXPECT_THAT(eval, Not(HasSubstr("libfastrtps")));
  EXPECT_THAT(eval, Not(HasSubstr("libfastcdr")));
}

TEST(LayeringTest, ActorAndAgentCarryNoLearnerCode) {
  if (!Have("nm")) GTEST_SKIP() << "nm (binutils) is not installed";
  const std::string learner = Output(std::string("nm -C ") + LOCUS_LEARNER_BIN);
  ASSERT_THAT(learner, HasSubstr("locus::learner::"))
      << "nm shows no symbols: is the binary stripped?";
  for (const char* bin : {LOCUS_ACTOR_BIN, LOCUS_AGENT_BIN}) {
    const std::string symbols = Output(std::string("nm -C ") + bin);
    ASSERT_THAT(symbols, HasSubstr("locus::actor::")) << bin;
    EXPECT_THAT(symbols, Not(HasSubstr("locus::learner::"))) << bin << " links learner code";
  }
}

}  // namespace
}  // namespace locus
