// A filled rollout buffer for the chunk tests: small shapes (6 actor, 7 critic, 3 embedding
// values), random observations, legal actions under a mask of the even actions, an episode end
// every 7 samples and one terminal state.
#pragma once

#include <cstdint>

#include "actor/rollout.h"
#include "common/rng.h"
#include "env/types.h"

namespace locus::testing {

inline actor::RolloutBuffer MakeBuffer(int steps, int streams, uint64_t seed) {
  actor::RolloutBuffer b;
  b.Resize(steps, streams, 6, 7, 3, env::kNumActions);
  Rng rng(seed);
  for (auto& x : b.actor_obs) x = static_cast<float>(rng.Uniform());
  for (auto& x : b.critic_obs) x = static_cast<float>(rng.Uniform());
  for (auto& x : b.embedding) x = static_cast<float>(rng.Uniform());
  for (size_t i = 0; i < b.taken.size(); ++i) {
    for (int a = 0; a < env::kNumActions; ++a)
      b.masks[i * env::kNumActions + a] = (a % 2 == 0) ? 1 : 0;
    b.taken[i] = 2 * static_cast<int32_t>(i % 5);
    b.log_probs[i] = -1.5f - static_cast<float>(i) * 0.01f;
    b.values[i] = static_cast<float>(i);
    b.rewards[i] = -1.0f;
    b.next_values[i] = static_cast<float>(i) + 0.5f;
    b.terminal[i] = 0;
    b.episode_end[i] = (i % 7 == 6) ? 1 : 0;
  }
  b.terminal[6] = 1;
  return b;
}

}  // namespace locus::testing
