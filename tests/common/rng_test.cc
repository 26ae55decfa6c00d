// Rng: determinism, stream derivation, and the distributions' statistics.
#include "common/rng.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <set>
#include <vector>

#include <gtest/gtest.h>

namespace locus {
namespace {

TEST(SplitMix64Test, KnownVector) {
  // The published SplitMix64 outputs for state 0.
  uint64_t state = 0;
  EXPECT_EQ(SplitMix64(state), 0xE220A8397B1DCDAFull);
  EXPECT_EQ(SplitMix64(state), 0x6E789E6AA1B965F4ull);
  EXPECT_EQ(SplitMix64(state), 0x06C45D188009454Full);
}

TEST(RngTest, MatchesReferenceXoshiro256StarStar) {
  // Independent transcription of xoshiro256** (Blackman & Vigna) seeded by SplitMix64.
  uint64_t sm = 12345;
  uint64_t s[4];
  for (auto& word : s) word = SplitMix64(sm);
  auto rotl = [](uint64_t x, int k) { return (x << k) | (x >> (64 - k)); };
  Rng rng(12345);
  for (int i = 0; i < 1000; ++i) {
    const uint64_t expected = rotl(s[1] * 5, 7) * 9;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    ASSERT_EQ(rng.Next(), expected) << "output " << i;
  }
}

TEST(RngTest, SameSeedSameStream) {
  Rng a(2024), b(2024);
  EXPECT_TRUE(a == b);
  for (int i = 0; i < 10000; ++i) ASSERT_EQ(a.Next(), b.Next());
  for (int i = 0; i < 1000; ++i) {
    ASSERT_EQ(a.Poisson(37.5), b.Poisson(37.5));
    ASSERT_EQ(a.Normal(), b.Normal());
    ASSERT_EQ(a.UniformInt(uint64_t{17}), b.UniformInt(uint64_t{17}));
  }
  EXPECT_TRUE(a == b);
}

TEST(RngTest, ReseedRestartsStream) {
  Rng a(99);
  std::vector<uint64_t> first;
  for (int i = 0; i < 100; ++i) first.push_back(a.Next());
  a.Seed(99);
  for (int i = 0; i < 100; ++i) ASSERT_EQ(a.Next(), first[i]);
}

TEST(RngTest, DifferentSeedsDiffer) {
  Rng a(1), b(2);
  EXPECT_FALSE(a == b);
  int equal = 0;
  for (int i = 0; i < 1000; ++i) equal += a.Next() == b.Next() ? 1 : 0;
  EXPECT_EQ(equal, 0);
}

TEST(DeriveSeedTest, IsConstexpr) {
  static_assert(DeriveSeed(1, {2}) != DeriveSeed(1, {3}));
  static_assert(DeriveSeed(1, {2, 3}) == DeriveSeed(1, {2, 3}));
  SUCCEED();
}

TEST(DeriveSeedTest, DistinctIdsGiveDistinctSeeds) {
  std::set<uint64_t> seen;
  seen.insert(DeriveSeed(7, {}));
  for (uint64_t i = 0; i < 10000; ++i) seen.insert(DeriveSeed(7, {i}));
  for (uint64_t i = 0; i < 100; ++i)
    for (uint64_t j = 0; j < 100; ++j) seen.insert(DeriveSeed(7, {i, j}));
  for (uint64_t i = 0; i < 10; ++i)
    for (uint64_t j = 0; j < 10; ++j)
      for (uint64_t k = 0; k < 10; ++k) seen.insert(DeriveSeed(7, {i, j, k}));
  EXPECT_EQ(seen.size(), 1u + 10000u + 10000u + 1000u);
}

TEST(DeriveSeedTest, OrderAndBaseSeedMatter) {
  EXPECT_NE(DeriveSeed(7, {1, 2}), DeriveSeed(7, {2, 1}));
  EXPECT_NE(DeriveSeed(7, {0}), DeriveSeed(7, {}));
  EXPECT_NE(DeriveSeed(7, {0, 0}), DeriveSeed(7, {0}));
  EXPECT_NE(DeriveSeed(7, {5}), DeriveSeed(8, {5}));
  EXPECT_EQ(DeriveSeed(7, {5, 6}), DeriveSeed(7, {5, 6}));
}

TEST(DeriveSeedTest, DerivedStreamsAreDistinctAndUncorrelated) {
  constexpr int kStreams = 64, kLen = 2000;
  std::vector<std::vector<uint64_t>> streams(kStreams);
  std::set<uint64_t> all;
  for (int s = 0; s < kStreams; ++s) {
    Rng rng(DeriveSeed(42, {static_cast<uint64_t>(s)}));
    for (int i = 0; i < kLen; ++i) {
      streams[s].push_back(rng.Next());
      all.insert(streams[s].back());
    }
  }
  // No stream is a shifted copy of another (no value shared at all).
  EXPECT_EQ(all.size(), static_cast<size_t>(kStreams) * kLen);
  // Neighbouring streams agree on about half of their bits at the same position.
  for (int s = 0; s + 1 < kStreams; ++s) {
    int64_t same_bits = 0;
    for (int i = 0; i < kLen; ++i)
      same_bits += 64 - __builtin_popcountll(streams[s][i] ^ streams[s + 1][i]);
    const double bits = 64.0 * kLen;
    const double frac = same_bits / bits;
    EXPECT_NEAR(frac, 0.5, 6.0 * 0.5 / std::sqrt(bits)) << "streams " << s << ", " << s + 1;
  }
}

TEST(RngTest, UniformInUnitInterval) {
  Rng rng(5);
  constexpr int kN = 200000;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < kN; ++i) {
    const double u = rng.Uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    sum += u;
    sum2 += u * u;
  }
  const double mean = sum / kN;
  EXPECT_NEAR(mean, 0.5, 6.0 * std::sqrt(1.0 / 12.0 / kN));
  EXPECT_NEAR(sum2 / kN - mean * mean, 1.0 / 12.0, 0.002);
  for (int i = 0; i < 1000; ++i) {
    const double v = rng.Uniform(-3.0, 5.0);
    ASSERT_GE(v, -3.0);
    ASSERT_LT(v, 5.0);
  }
}

TEST(RngTest, UniformIntInRange) {
  Rng rng(11);
  for (uint64_t n : {uint64_t{1}, uint64_t{2}, uint64_t{3}, uint64_t{7}, uint64_t{10},
                     uint64_t{1000}, uint64_t{1} << 40, (uint64_t{1} << 63) + 12345}) {
    for (int i = 0; i < 5000; ++i) ASSERT_LT(rng.UniformInt(n), n) << "n = " << n;
  }
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(rng.UniformInt(uint64_t{1}), 0u);
}

TEST(RngTest, UniformIntInclusiveRange) {
  Rng rng(12);
  bool saw_lo = false, saw_hi = false;
  for (int i = 0; i < 10000; ++i) {
    const int64_t v = rng.UniformInt(int64_t{-3}, int64_t{4});
    ASSERT_GE(v, -3);
    ASSERT_LE(v, 4);
    saw_lo |= v == -3;
    saw_hi |= v == 4;
  }
  EXPECT_TRUE(saw_lo);
  EXPECT_TRUE(saw_hi);
  for (int i = 0; i < 100; ++i) ASSERT_EQ(rng.UniformInt(int64_t{5}, int64_t{5}), 5);
}

// Chi-square statistic of counts against equal expectations.
double ChiSquareUniform(const std::vector<int64_t>& counts, int64_t total) {
  const double expected = static_cast<double>(total) / counts.size();
  double chi2 = 0.0;
  for (int64_t c : counts) chi2 += (c - expected) * (c - expected) / expected;
  return chi2;
}

TEST(RngTest, UniformIntIsRoughlyUniform) {
  Rng rng(13);
  for (uint64_t n : {uint64_t{2}, uint64_t{3}, uint64_t{10}, uint64_t{37}}) {
    constexpr int64_t kN = 200000;
    std::vector<int64_t> counts(n, 0);
    for (int64_t i = 0; i < kN; ++i) ++counts[rng.UniformInt(n)];
    const double df = static_cast<double>(n - 1);
    // Mean df, standard deviation sqrt(2 df): 8 standard deviations is far in the tail.
    EXPECT_LT(ChiSquareUniform(counts, kN), df + 8.0 * std::sqrt(2.0 * df) + 10.0) << "n = " << n;
  }
}

TEST(RngTest, UniformIntLargeNonPowerOfTwoIsUnbiased) {
  // n = 3 * 2^62: a broken 128-bit multiply or rejection would skew the thirds.
  Rng rng(14);
  const uint64_t third = uint64_t{1} << 62;
  const uint64_t n = 3 * third;
  constexpr int64_t kN = 300000;
  std::vector<int64_t> counts(3, 0);
  for (int64_t i = 0; i < kN; ++i) {
    const uint64_t v = rng.UniformInt(n);
    ASSERT_LT(v, n);
    ++counts[v / third];
  }
  EXPECT_LT(ChiSquareUniform(counts, kN), 2.0 + 8.0 * 2.0 + 10.0);
}

TEST(RngTest, NormalMeanAndVariance) {
  Rng rng(15);
  constexpr int kN = 200000;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < kN; ++i) {
    const double z = rng.Normal();
    ASSERT_TRUE(std::isfinite(z));
    sum += z;
    sum2 += z * z;
  }
  const double mean = sum / kN;
  const double var = sum2 / kN - mean * mean;
  EXPECT_NEAR(mean, 0.0, 6.0 / std::sqrt(kN));
  EXPECT_NEAR(var, 1.0, 6.0 * std::sqrt(2.0 / kN));
}

TEST(RngTest, BernoulliFrequency) {
  Rng rng(16);
  constexpr int kN = 100000;
  int hits = 0;
  for (int i = 0; i < kN; ++i) hits += rng.Bernoulli(0.3) ? 1 : 0;
  EXPECT_NEAR(hits / double(kN), 0.3, 6.0 * std::sqrt(0.3 * 0.7 / kN));
  for (int i = 0; i < 1000; ++i) {
    ASSERT_FALSE(rng.Bernoulli(0.0));
    ASSERT_TRUE(rng.Bernoulli(1.0));
  }
}

TEST(RngTest, CategoricalFrequencies) {
  Rng rng(17);
  const std::vector<double> weights = {1.0, 0.0, 3.0, 4.0};
  constexpr int kN = 160000;
  std::vector<int> counts(weights.size(), 0);
  for (int i = 0; i < kN; ++i) {
    const size_t k = rng.Categorical(weights);
    ASSERT_LT(k, weights.size());
    ++counts[k];
  }
  EXPECT_EQ(counts[1], 0);  // zero weight is never drawn
  for (size_t k : {size_t{0}, size_t{2}, size_t{3}}) {
    const double p = weights[k] / 8.0;
    EXPECT_NEAR(counts[k] / double(kN), p, 6.0 * std::sqrt(p * (1 - p) / kN)) << "k = " << k;
  }
  const std::vector<double> only_last = {0.0, 0.0, 2.0};
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(rng.Categorical(only_last), 2u);
}

TEST(PoissonTest, ZeroLambdaIsZero) {
  Rng rng(18);
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(rng.Poisson(0.0), 0);
}

class PoissonMomentsTest : public ::testing::TestWithParam<double> {};

TEST_P(PoissonMomentsTest, MeanAndVarianceMatchLambda) {
  const double lambda = GetParam();
  Rng rng(DeriveSeed(19, {static_cast<uint64_t>(lambda * 10)}));
  constexpr int kN = 200000;
  // Shifted sums for numerical stability at large lambda.
  double sum = 0, sum2 = 0;
  for (int i = 0; i < kN; ++i) {
    const int64_t k = rng.Poisson(lambda);
    ASSERT_GE(k, 0);
    const double x = static_cast<double>(k) - lambda;
    sum += x;
    sum2 += x * x;
  }
  const double mean = lambda + sum / kN;
  const double var = (sum2 - sum * sum / kN) / (kN - 1);
  EXPECT_NEAR(mean, lambda, 6.0 * std::sqrt(lambda / kN)) << "lambda = " << lambda;
  EXPECT_NEAR(var, lambda, 6.0 * std::sqrt((lambda + 2.0 * lambda * lambda) / kN))
      << "lambda = " << lambda;
}

INSTANTIATE_TEST_SUITE_P(Lambdas, PoissonMomentsTest,
                         ::testing::Values(0.5, 3.0, 9.9, 10.0, 50.0, 1000.0, 150000.0));

// The same check with 20x the samples in the PTRS range, where a small slip in the sampler's
// constants (a shifted rounding offset, a too-wide quick-accept box) biases the moments by a
// fraction of a standard error at 200k samples.
TEST(PoissonTest, PtrsMomentsHighPrecision) {
  for (double lambda : {10.0, 50.0, 1000.0}) {
    Rng rng(DeriveSeed(21, {static_cast<uint64_t>(lambda)}));
    constexpr int kN = 4000000;
    double sum = 0, sum2 = 0;
    for (int i = 0; i < kN; ++i) {
      const double x = static_cast<double>(rng.Poisson(lambda)) - lambda;
      sum += x;
      sum2 += x * x;
    }
    const double mean = lambda + sum / kN;
    const double var = (sum2 - sum * sum / kN) / (kN - 1);
    EXPECT_NEAR(mean, lambda, 6.0 * std::sqrt(lambda / kN)) << "lambda = " << lambda;
    EXPECT_NEAR(var, lambda, 6.0 * std::sqrt((lambda + 2.0 * lambda * lambda) / kN))
        << "lambda = " << lambda;
  }
}

class PoissonShapeTest : public ::testing::TestWithParam<double> {};

// Chi-square of the sampled histogram against the exact pmf, on both sides of the
// inversion / PTRS switch at lambda = 10. Catches errors that keep the first two moments.
TEST_P(PoissonShapeTest, HistogramMatchesPmf) {
  const double lambda = GetParam();
  Rng rng(DeriveSeed(20, {static_cast<uint64_t>(lambda * 10)}));
  constexpr int kN = 200000;
  const int kmax = static_cast<int>(lambda + 12.0 * std::sqrt(lambda) + 20.0);
  std::vector<int64_t> hist(kmax + 1, 0);
  for (int i = 0; i < kN; ++i) ++hist[std::min<int64_t>(rng.Poisson(lambda), kmax)];
  std::vector<double> pmf(kmax + 1);
  for (int k = 0; k <= kmax; ++k)
    pmf[k] = std::exp(k * std::log(lambda) - lambda - std::lgamma(k + 1.0));
  // Bins with expectation >= 20; the tails merged into the outermost bins.
  std::vector<double> expected;
  std::vector<int64_t> observed;
  double e_acc = 0;
  int64_t o_acc = 0;
  for (int k = 0; k <= kmax; ++k) {
    e_acc += pmf[k] * kN;
    o_acc += hist[k];
    if (e_acc >= 20.0) {
      expected.push_back(e_acc);
      observed.push_back(o_acc);
      e_acc = 0;
      o_acc = 0;
    }
  }
  ASSERT_GE(expected.size(), 2u);
  expected[expected.size() - 1] += e_acc;
  observed[observed.size() - 1] += o_acc;
  double chi2 = 0;
  for (size_t b = 0; b < expected.size(); ++b)
    chi2 += (observed[b] - expected[b]) * (observed[b] - expected[b]) / expected[b];
  const double df = static_cast<double>(expected.size() - 1);
  EXPECT_LT(chi2, df + 8.0 * std::sqrt(2.0 * df) + 10.0)
      << "lambda = " << lambda << ", bins = " << expected.size();
}

INSTANTIATE_TEST_SUITE_P(Lambdas, PoissonShapeTest,
                         ::testing::Values(0.5, 3.0, 9.9, 10.0, 50.0, 1000.0));

}  // namespace
}  // namespace locus
