#include "learner/training/gae.h"

#include "common/check.h"

namespace locus::learner {

void ComputeGae(int steps, int streams, std::span<const float> rewards,
                std::span<const float> values, std::span<const float> next_values,
                std::span<const uint8_t> terminal, std::span<const uint8_t> episode_end,
                double gamma, double lambda, std::span<float> advantages,
                std::span<float> returns) {
  const size_t n = static_cast<size_t>(steps) * streams;
  LOCUS_CHECK(rewards.size() == n && values.size() == n && next_values.size() == n &&
              terminal.size() == n && episode_end.size() == n && advantages.size() == n &&
              returns.size() == n);
  for (int s = 0; s < streams; ++s) {
    double next_advantage = 0.0;
    for (int t = steps - 1; t >= 0; --t) {
      const size_t i = static_cast<size_t>(t) * streams + s;
      const double bootstrap = terminal[i] ? 0.0 : gamma * next_values[i];
      const double delta = rewards[i] + bootstrap - values[i];
      const double carry = episode_end[i] ? 0.0 : gamma * lambda * next_advantage;
      const double advantage = delta + carry;
      advantages[i] = static_cast<float>(advantage);
      returns[i] = static_cast<float>(advantage + values[i]);
      next_advantage = advantage;
    }
  }
}

}  // namespace locus::learner
