#include "common/nn/optim.h"

#include <cmath>

#include "common/check.h"
#include "common/nn/tensor.h"

namespace locus::nn {

template <typename T>
Adam<T>::Adam(int64_t num_params, AdamOptions options)
    : options_(options), m_(num_params, T(0)), v_(num_params, T(0)) {}

template <typename T>
void Adam<T>::Step(std::span<T> params, std::span<const T> grads) {
  LOCUS_CHECK(params.size() == m_.size() && grads.size() == m_.size());
  ++steps_;
  const double b1 = options_.beta1, b2 = options_.beta2;
  const T step = static_cast<T>(options_.learning_rate / (1.0 - std::pow(b1, steps_)));
  const T inv_sqrt_c2 = static_cast<T>(1.0 / std::sqrt(1.0 - std::pow(b2, steps_)));
  const int64_t n = static_cast<int64_t>(m_.size());
  VecMap<T> p(params.data(), n), m(m_.data(), n), v(v_.data(), n);
  ConstVecMap<T> g(grads.data(), n);
  if (options_.weight_decay > 0.0)
    p *= static_cast<T>(1.0 - options_.learning_rate * options_.weight_decay);
  m = static_cast<T>(b1) * m + static_cast<T>(1.0 - b1) * g;
  v = static_cast<T>(b2) * v + static_cast<T>(1.0 - b2) * g.cwiseProduct(g);
  // Bias-corrected: lr * (m / c1) / (sqrt(v / c2) + eps).
  p.array() -=
      step * m.array() / (v.array().sqrt() * inv_sqrt_c2 + static_cast<T>(options_.epsilon));
}

template <typename T>
double ClipGradNorm(std::span<T> grads, double max_norm) {
  VecMap<T> g(grads.data(), static_cast<int64_t>(grads.size()));
  const double norm = std::sqrt(static_cast<double>(g.squaredNorm()));
  if (norm > max_norm && norm > 0.0) g *= static_cast<T>(max_norm / norm);
  return norm;
}

template class Adam<float>;
template class Adam<double>;
template double ClipGradNorm<float>(std::span<float>, double);
template double ClipGradNorm<double>(std::span<double>, double);

}  // namespace locus::nn
