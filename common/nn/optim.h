// Adam (with bias correction and optional decoupled weight decay) over a network's flat
// parameter buffer, and global gradient-norm clipping.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/nn/tensor.h"

namespace locus::nn {

struct AdamOptions {
  double learning_rate = 3e-4;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double epsilon = 1e-5;      // CleanRL's / MAPPO's PPO value (PyTorch's default is 1e-8)
  double weight_decay = 0.0;  // decoupled (AdamW): p -= lr * wd * p
};

template <typename T>
class Adam {
 public:
  Adam(int64_t num_params, AdamOptions options);
  // p -= lr * m_hat / (sqrt(v_hat) + eps) (+ decoupled decay). Sizes must match num_params.
  void Step(std::span<T> params, std::span<const T> grads);
  void set_learning_rate(double lr) { options_.learning_rate = lr; }
  const AdamOptions& options() const { return options_; }
  int64_t steps() const { return steps_; }
  // Moment estimates, for checkpoints.
  std::span<T> first_moment() { return m_; }
  std::span<T> second_moment() { return v_; }
  void set_steps(int64_t steps) { steps_ = steps; }

 private:
  AdamOptions options_;
  AlignedVector<T> m_, v_;
  int64_t steps_ = 0;
};

// Scales `grads` so their global L2 norm is at most max_norm; returns the norm before clipping.
template <typename T>
double ClipGradNorm(std::span<T> grads, double max_norm);

}  // namespace locus::nn
