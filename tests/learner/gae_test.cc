// GAE on hand-computed sequences: an uninterrupted rollout, a terminal state, a time-out
// (bootstrapped from the critic) inside the rollout, and several streams.
#include "learner/training/gae.h"

#include <vector>

#include <gtest/gtest.h>

namespace locus::learner {
namespace {

constexpr double kGamma = 0.9, kLambda = 0.5;

struct Sequence {
  std::vector<float> rewards, values, next_values;
  std::vector<uint8_t> terminal, end;
};

void RunGae(const Sequence& q, int streams, std::vector<float>& adv, std::vector<float>& ret) {
  const int steps = static_cast<int>(q.rewards.size()) / streams;
  adv.assign(q.rewards.size(), -99.0f);
  ret.assign(q.rewards.size(), -99.0f);
  ComputeGae(steps, streams, q.rewards, q.values, q.next_values, q.terminal, q.end, kGamma, kLambda,
             adv, ret);
}

TEST(GaeTest, UninterruptedRolloutBootstrapsTheLastStep) {
  // r = 1, 2, 3; V = 0.5, 1, 1.5; bootstrap V(s_3) = 2.
  Sequence q{{1, 2, 3}, {0.5f, 1, 1.5f}, {1, 1.5f, 2}, {0, 0, 0}, {0, 0, 0}};
  std::vector<float> adv, ret;
  RunGae(q, 1, adv, ret);
  const double d2 = 3 + 0.9 * 2 - 1.5;  // 3.3
  const double d1 = 2 + 0.9 * 1.5 - 1;  // 2.35
  const double d0 = 1 + 0.9 * 1 - 0.5;  // 1.4
  const double a2 = d2, a1 = d1 + 0.45 * a2, a0 = d0 + 0.45 * a1;
  EXPECT_NEAR(adv[2], a2, 1e-6);
  EXPECT_NEAR(adv[1], a1, 1e-6);
  EXPECT_NEAR(adv[0], a0, 1e-6);
  EXPECT_NEAR(ret[0], a0 + 0.5, 1e-6);
}

TEST(GaeTest, TerminalStateHasNoBootstrapAndCutsTheTrace) {
  // Episode ends terminally at t = 1; a new one starts at t = 2.
  Sequence q{{1, -5, 2}, {0.5f, 1, 3}, {1, 123, 4}, {0, 1, 0}, {0, 1, 0}};
  std::vector<float> adv, ret;
  RunGae(q, 1, adv, ret);
  const double a2 = 2 + 0.9 * 4 - 3;  // 2.6: its own episode
  const double a1 = -5 - 1;           // terminal: no bootstrap (123 ignored), no carry
  const double a0 = (1 + 0.9 * 1 - 0.5) + 0.45 * a1;
  EXPECT_NEAR(adv[2], a2, 1e-6);
  EXPECT_NEAR(adv[1], a1, 1e-6);
  EXPECT_NEAR(adv[0], a0, 1e-6);
}

TEST(GaeTest, TimeOutIsBootstrappedFromTheFinalStateValue) {
  // Episode times out at t = 1 (final state value 7); the next episode starts at t = 2 with
  // V = 3, which must not leak into step 1.
  Sequence q{{1, -1, 2}, {0.5f, 1, 3}, {1, 7, 4}, {0, 0, 0}, {0, 1, 0}};
  std::vector<float> adv, ret;
  RunGae(q, 1, adv, ret);
  const double a1 = -1 + 0.9 * 7 - 1;  // 4.3: bootstrapped, trace cut
  const double a0 = (1 + 0.9 * 1 - 0.5) + 0.45 * a1;
  EXPECT_NEAR(adv[1], a1, 1e-6);
  EXPECT_NEAR(adv[0], a0, 1e-6);
  EXPECT_NEAR(adv[2], 2 + 0.9 * 4 - 3, 1e-6);
}

TEST(GaeTest, StreamsAreIndependent) {
  // Two streams, time-major: stream 0 ends terminally at t = 0, stream 1 runs on.
  Sequence q{{1, 10, 2, 20}, {0, 0, 0, 0}, {5, 0, 5, 1}, {1, 0, 0, 0}, {1, 0, 0, 0}};
  std::vector<float> adv, ret;
  RunGae(q, 2, adv, ret);
  EXPECT_NEAR(adv[0], 1.0, 1e-6);          // terminal, nothing after it
  EXPECT_NEAR(adv[2], 2 + 0.9 * 5, 1e-6);  // stream 0, t = 1
  const double s1_t1 = 20 + 0.9 * 1;
  EXPECT_NEAR(adv[3], s1_t1, 1e-6);
  EXPECT_NEAR(adv[1], 10 + 0.45 * s1_t1, 1e-6);  // stream 1, t = 0 (next value 0)
}

}  // namespace
}  // namespace locus::learner
