// Generalized advantage estimation (Schulman et al. 2016) over a rollout of parallel streams.
//
// Arrays are time-major: entry t * streams + s is step t of stream s (a stream is one agent of
// one environment). For each step:
//   next_values[t, s]  the critic's value of the state after step t in the same episode:
//                      V(s_{t+1}) while the episode goes on, V(final state) when it timed out at
//                      t, the bootstrap V(s_T) at the rollout's last step; ignored if terminal;
//   terminal[t, s]     the episode ended in a terminal state at t (no bootstrap);
//   episode_end[t, s]  the episode ended at t, terminal or timed out (the trace is cut).
// Then delta_t = r_t + gamma * next_value_t * (1 - terminal_t) - V_t and
// A_t = delta_t + gamma * lambda * (1 - episode_end_t) * A_{t+1}; returns = A + V.
// A time-out is therefore bootstrapped from the critic, not treated as terminal.
#pragma once

#include <cstdint>
#include <span>

namespace locus::learner {

void ComputeGae(int steps, int streams, std::span<const float> rewards,
                std::span<const float> values, std::span<const float> next_values,
                std::span<const uint8_t> terminal, std::span<const uint8_t> episode_end,
                double gamma, double lambda, std::span<float> advantages, std::span<float> returns);

}  // namespace locus::learner
