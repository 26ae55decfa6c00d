// Rng: the project's explicit, portable random number generator.
//
// xoshiro256** seeded through SplitMix64. Every stream is derived from (run seed, stream ids...)
// with DeriveSeed, never from a clock or a global, so any run, actor or environment can be
// replayed bit for bit. The distributions are implemented here (not <random>'s, whose output is
// implementation-defined) so results do not depend on the standard library.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <span>

namespace locus {

// SplitMix64 step: a good 64-bit mixer, used to expand seeds.
constexpr uint64_t SplitMix64(uint64_t& state) {
  uint64_t z = (state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// A seed for the stream named by `ids` under `seed`, e.g. DeriveSeed(run_seed, {actor_id, env_id}).
// Distinct id lists give statistically independent streams.
constexpr uint64_t DeriveSeed(uint64_t seed, std::span<const uint64_t> ids) {
  uint64_t state = seed;
  uint64_t out = SplitMix64(state);
  for (uint64_t id : ids) {
    state = out ^ (id + 0x632BE59BD9B4E019ull);
    out = SplitMix64(state);
  }
  return out;
}
constexpr uint64_t DeriveSeed(uint64_t seed, std::initializer_list<uint64_t> ids) {
  return DeriveSeed(seed, std::span<const uint64_t>(ids.begin(), ids.size()));
}

class Rng {
 public:
  explicit Rng(uint64_t seed = 0) { Seed(seed); }

  void Seed(uint64_t seed) {
    uint64_t sm = seed;
    for (auto& word : s_) word = SplitMix64(sm);
  }

  // Uniform 64 random bits.
  uint64_t Next() {
    const uint64_t result = Rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }

  // Uniform double in [0, 1) with 53 random bits.
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }

  // Uniform integer in [0, n). Precondition: n > 0. Lemire's nearly-divisionless method.
  uint64_t UniformInt(uint64_t n);
  // Uniform integer in [lo, hi] (inclusive). Precondition: lo <= hi.
  int64_t UniformInt(int64_t lo, int64_t hi) {
    return lo + static_cast<int64_t>(UniformInt(static_cast<uint64_t>(hi - lo) + 1));
  }
  bool Bernoulli(double p) { return Uniform() < p; }

  // Standard normal (Marsaglia polar method, no cached spare so the stream stays simple).
  double Normal();

  // Poisson(lambda) for lambda >= 0: inversion by multiplication for lambda < 10, Hormann's
  // PTRS transformed rejection (1993) above. Exact in distribution for every lambda.
  int64_t Poisson(double lambda);

  // Index drawn with probability weights[i] / sum(weights). Precondition: some weight > 0.
  template <typename Container>
  size_t Categorical(const Container& weights) {
    double total = 0.0;
    for (double w : weights) total += w;
    double u = Uniform() * total;
    size_t i = 0, last_positive = 0;
    for (double w : weights) {
      if (w > 0) last_positive = i;
      if (u < w) return i;
      u -= w;
      ++i;
    }
    return last_positive;  // rounding at the top end
  }

  // The raw generator state, for checkpoints. set_state rejects the all-zero state (the one
  // xoshiro cannot leave) by returning false and leaving the generator unchanged.
  std::array<uint64_t, 4> state() const { return {s_[0], s_[1], s_[2], s_[3]}; }
  bool set_state(const std::array<uint64_t, 4>& state) {
    if ((state[0] | state[1] | state[2] | state[3]) == 0) return false;
    for (int i = 0; i < 4; ++i) s_[i] = state[i];
    return true;
  }

  bool operator==(const Rng& other) const {
    for (int i = 0; i < 4; ++i)
      if (s_[i] != other.s_[i]) return false;
    return true;
  }

 private:
  static constexpr uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  uint64_t s_[4];
};

}  // namespace locus
