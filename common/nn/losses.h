// Losses with their gradients, and the masked categorical distribution of the action head.
//
// Every loss returns its value and writes d(loss)/d(input) for the whole batch; reductions are
// means. Masked entries (mask 0) have probability 0: they are never sampled or chosen, carry no
// gradient, and do not count in the entropy.
#pragma once

#include <cstdint>

#include "common/rng.h"

namespace locus::nn {

// mean((pred - target)^2) over n elements; d_pred = 2 (pred - target) / n.
template <typename T>
T MseLoss(const T* pred, const T* target, int64_t n, T* d_pred);

// Binary cross-entropy of sigmoid(logits) against targets in [0, 1], mean over n elements,
// computed stably from the logits; d_logits = (sigmoid(logits) - target) / n.
template <typename T>
T BceWithLogitsLoss(const T* logits, const T* target, int64_t n, T* d_logits);

// Row-wise log-softmax over the legal entries of [batch, actions]; masked entries get -inf.
// Precondition: every row has a legal entry.
template <typename T>
void MaskedLogSoftmax(const T* logits, const uint8_t* mask, int batch, int actions, T* log_probs);
// Samples from one row of log-probabilities (masked entries have probability 0).
template <typename T>
int SampleCategorical(const T* log_probs, int actions, Rng& rng);
// The legal action with the largest logit (lowest index on ties).
template <typename T>
int MaskedArgmax(const T* logits, const uint8_t* mask, int actions);
// Entropy -sum p log p of one row (over legal entries).
template <typename T>
T CategoricalEntropy(const T* log_probs, const uint8_t* mask, int actions);

// PPO (clipped surrogate + value loss + entropy bonus) on one minibatch.
struct PpoLossOptions {
  double clip = 0.2;           // epsilon of the clipped surrogate
  double value_coef = 0.5;     // c1
  double entropy_coef = 0.01;  // c2
  bool clip_value = false;     // PPO2-style value clipping around old values
  double value_clip = 0.2;
  bool normalize_advantages = true;  // per minibatch: (A - mean) / (std + 1e-8)
  double advantage_clip = 0.0;       // > 0: the (normalised) advantages clipped to [-c, c]
  // Data-parallel learner ranks, each with its share of a minibatch: the loss (and its
  // gradients and statistics) is averaged over `batch_size` samples rather than this share's,
  // and with `external_advantage_stats` the advantages are standardised with the whole
  // minibatch's mean and deviation (over every rank) instead of the share's. Summing the ranks'
  // results then gives the whole minibatch's.
  int batch_size = 0;  // 0: the minibatch's own size
  bool external_advantage_stats = false;
  double advantage_mean = 0.0, advantage_std = 1.0;
  // Imitation (train.imitation): with a minibatch's expert labels, the loss adds
  // imitation_coef x mean(-log pi(expert)) over the samples (those labelled -1 add nothing).
  double imitation_coef = 0.0;
};

template <typename T>
struct PpoMinibatch {
  int size = 0;
  int actions = 11;
  const uint8_t* masks = nullptr;    // [size, actions]
  const int32_t* taken = nullptr;    // [size] actions taken
  const T* old_log_probs = nullptr;  // [size] behaviour log-probs
  const T* advantages = nullptr;     // [size] (raw; normalised here if asked)
  const T* returns = nullptr;        // [size] value targets
  const T* old_values = nullptr;     // [size] values at collection (for value clipping)
  const int32_t* expert = nullptr;   // [size] an expert's legal actions, -1: none (may be null)
};

struct PpoLossStats {
  double total = 0.0;          // policy + c1 value - c2 entropy (+ imitation_coef imitation_loss)
  double policy_loss = 0.0;    // -mean(min(r A, clip(r) A))
  double value_loss = 0.0;     // 0.5 mean((V - R)^2) (or its clipped form)
  double entropy = 0.0;        // mean entropy
  double approx_kl = 0.0;      // mean((r - 1) - log r)
  double clip_fraction = 0.0;  // fraction with |r - 1| > clip
  // With expert labels (each a mean over the minibatch's samples, unlabelled ones counting 0):
  double imitation_loss = 0.0;    // -log pi(expert) (the loss adds imitation_coef times it)
  double labelled = 0.0;          // fraction of samples with a label
  double expert_agreement = 0.0;  // fraction of samples whose greedy action is the label
};

// logits [size, actions] and values [size] of the current networks. Writes d_logits (policy and
// entropy terms) and d_values (c1 times the value term); log_probs_scratch has size*actions room.
template <typename T>
PpoLossStats PpoLoss(const PpoMinibatch<T>& batch, const T* logits, const T* values,
                     const PpoLossOptions& options, T* log_probs_scratch, T* d_logits, T* d_values);

}  // namespace locus::nn
