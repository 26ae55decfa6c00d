#include "common/nn/losses.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "common/check.h"

namespace locus::nn {

template <typename T>
T MseLoss(const T* pred, const T* target, int64_t n, T* d_pred) {
  double total = 0.0;
  const T scale = T(2) / static_cast<T>(n);
  for (int64_t i = 0; i < n; ++i) {
    const T diff = pred[i] - target[i];
    total += static_cast<double>(diff) * diff;
    d_pred[i] = scale * diff;
  }
  return static_cast<T>(total / n);
}

template <typename T>
T BceWithLogitsLoss(const T* logits, const T* target, int64_t n, T* d_logits) {
  double total = 0.0;
  const T inv_n = T(1) / static_cast<T>(n);
  for (int64_t i = 0; i < n; ++i) {
    const T z = logits[i];
    // max(z, 0) - z t + log(1 + exp(-|z|)): no overflow for any z.
    total += std::max(z, T(0)) - z * target[i] + std::log1p(std::exp(-std::fabs(z)));
    const T p = z >= 0 ? T(1) / (T(1) + std::exp(-z)) : std::exp(z) / (T(1) + std::exp(z));
    d_logits[i] = (p - target[i]) * inv_n;
  }
  return static_cast<T>(total / n);
}

template <typename T>
void MaskedLogSoftmax(const T* logits, const uint8_t* mask, int batch, int actions, T* log_probs) {
  const T neg_inf = -std::numeric_limits<T>::infinity();
  for (int b = 0; b < batch; ++b) {
    const T* z = logits + b * actions;
    const uint8_t* m = mask + b * actions;
    T* out = log_probs + b * actions;
    T max_z = neg_inf;
    for (int a = 0; a < actions; ++a)
      if (m[a]) max_z = std::max(max_z, z[a]);
    LOCUS_CHECK_MSG(max_z > neg_inf, "a row of the action mask has no legal action");
    T sum = 0;
    for (int a = 0; a < actions; ++a)
      if (m[a]) sum += std::exp(z[a] - max_z);
    const T log_sum = max_z + std::log(sum);
    for (int a = 0; a < actions; ++a) out[a] = m[a] ? z[a] - log_sum : neg_inf;
  }
}

template <typename T>
int SampleCategorical(const T* log_probs, int actions, Rng& rng) {
  double u = rng.Uniform();
  int last = -1;
  for (int a = 0; a < actions; ++a) {
    if (!(log_probs[a] > -std::numeric_limits<T>::infinity())) continue;
    const double p = std::exp(static_cast<double>(log_probs[a]));
    last = a;
    if (u < p) return a;
    u -= p;
  }
  LOCUS_CHECK(last >= 0);
  return last;  // rounding: the last legal action
}

template <typename T>
int MaskedArgmax(const T* logits, const uint8_t* mask, int actions) {
  int best = -1;
  for (int a = 0; a < actions; ++a)
    if (mask[a] && (best < 0 || logits[a] > logits[best])) best = a;
  LOCUS_CHECK(best >= 0);
  return best;
}

template <typename T>
T CategoricalEntropy(const T* log_probs, const uint8_t* mask, int actions) {
  T h = 0;
  for (int a = 0; a < actions; ++a)
    if (mask[a]) h -= std::exp(log_probs[a]) * log_probs[a];
  return h;
}

template <typename T>
PpoLossStats PpoLoss(const PpoMinibatch<T>& mb, const T* logits, const T* values,
                     const PpoLossOptions& o, T* logp, T* d_logits, T* d_values) {
  const int n = mb.size, k = mb.actions;
  LOCUS_CHECK(n > 0);
  MaskedLogSoftmax(logits, mb.masks, n, k, logp);
  double adv_mean = 0.0, adv_std = 1.0;
  if (o.external_advantage_stats) {
    adv_mean = o.advantage_mean;
    adv_std = o.advantage_std;
  } else if (o.normalize_advantages && n > 1) {
    for (int i = 0; i < n; ++i) adv_mean += mb.advantages[i];
    adv_mean /= n;
    double var = 0.0;
    for (int i = 0; i < n; ++i)
      var += (mb.advantages[i] - adv_mean) * (mb.advantages[i] - adv_mean);
    adv_std = std::sqrt(var / (n - 1)) + 1e-8;  // unbiased, as torch.std
  } else if (o.normalize_advantages) {
    adv_mean = 0.0;
  }
  const double inv_n = 1.0 / (o.batch_size > 0 ? o.batch_size : n);
  PpoLossStats s;
  for (int i = 0; i < n; ++i) {
    const T* lp = logp + i * k;
    const uint8_t* m = mb.masks + i * k;
    T* dz = d_logits + i * k;
    const int a = mb.taken[i];
    LOCUS_CHECK_MSG(a >= 0 && a < k && m[a], "PPO sample's action is out of range or masked");
    double adv = (mb.advantages[i] - adv_mean) / adv_std;
    if (o.advantage_clip > 0) adv = std::clamp(adv, -o.advantage_clip, o.advantage_clip);
    const double log_ratio = static_cast<double>(lp[a]) - mb.old_log_probs[i];
    const double ratio = std::exp(log_ratio);
    const double clipped = std::clamp(ratio, 1.0 - o.clip, 1.0 + o.clip);
    const double unclipped_term = ratio * adv, clipped_term = clipped * adv;
    s.policy_loss -= std::min(unclipped_term, clipped_term) * inv_n;
    s.approx_kl += ((ratio - 1.0) - log_ratio) * inv_n;
    s.clip_fraction += (std::fabs(ratio - 1.0) > o.clip ? 1.0 : 0.0) * inv_n;
    // d(policy loss)/d(log p_a): -A r / n where the unclipped term is the minimum, else 0.
    const double d_logp = unclipped_term <= clipped_term ? -adv * ratio * inv_n : 0.0;
    double entropy = 0.0;
    for (int j = 0; j < k; ++j)
      if (m[j]) entropy -= std::exp(static_cast<double>(lp[j])) * lp[j];
    s.entropy += entropy * inv_n;
    const int e = mb.expert != nullptr ? mb.expert[i] : -1;
    LOCUS_CHECK_MSG(e < k && (e < 0 || m[e]),
                    "PPO sample's expert label is out of range or masked");
    // Imitation: c (-log p_e) / n, d/dz_j = c (p_j - [j == e]) / n.
    const double c_im = e >= 0 ? o.imitation_coef * inv_n : 0.0;
    if (e >= 0) {
      s.imitation_loss -= lp[e] * inv_n;
      s.labelled += inv_n;
      int best = -1;
      for (int j = 0; j < k; ++j)
        if (m[j] && (best < 0 || lp[j] > lp[best])) best = j;
      if (best == e) s.expert_agreement += inv_n;
    }
    for (int j = 0; j < k; ++j) {
      if (!m[j]) {
        dz[j] = T(0);
        continue;
      }
      const double p = std::exp(static_cast<double>(lp[j]));
      // policy: d log p_a / d z_j = [j == a] - p_j; entropy bonus -c2 H: c2 p_j (log p_j + H) / n.
      const double d_policy = d_logp * ((j == a ? 1.0 : 0.0) - p);
      const double d_entropy = o.entropy_coef * p * (lp[j] + entropy) * inv_n;
      const double d_imitation = c_im * (p - (j == e ? 1.0 : 0.0));
      dz[j] = static_cast<T>(d_policy + d_entropy + d_imitation);
    }
    // Value.
    const double v = values[i], r = mb.returns[i];
    double err = v - r, grad = err;
    if (o.clip_value) {
      const double v_clip =
          mb.old_values[i] + std::clamp(v - mb.old_values[i], -o.value_clip, o.value_clip);
      const double err_clip = v_clip - r;
      if (err_clip * err_clip > err * err) {
        err = err_clip;
        grad = 0.0;  // the clipped branch is flat in v
      }
    }
    s.value_loss += 0.5 * err * err * inv_n;
    d_values[i] = static_cast<T>(o.value_coef * grad * inv_n);
  }
  s.total = s.policy_loss + o.value_coef * s.value_loss - o.entropy_coef * s.entropy +
            o.imitation_coef * s.imitation_loss;
  return s;
}

#define LOCUS_INSTANTIATE_LOSSES(T)                                            \
  template T MseLoss<T>(const T*, const T*, int64_t, T*);                      \
  template T BceWithLogitsLoss<T>(const T*, const T*, int64_t, T*);            \
  template void MaskedLogSoftmax<T>(const T*, const uint8_t*, int, int, T*);   \
  template int SampleCategorical<T>(const T*, int, Rng&);                      \
  template int MaskedArgmax<T>(const T*, const uint8_t*, int);                 \
  template T CategoricalEntropy<T>(const T*, const uint8_t*, int);             \
  template PpoLossStats PpoLoss<T>(const PpoMinibatch<T>&, const T*, const T*, \
                                   const PpoLossOptions&, T*, T*, T*);
LOCUS_INSTANTIATE_LOSSES(float)
LOCUS_INSTANTIATE_LOSSES(double)
#undef LOCUS_INSTANTIATE_LOSSES

}  // namespace locus::nn
