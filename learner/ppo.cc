#include "learner/ppo.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "common/check.h"
#include "common/nn/threads.h"
#include "learner/gae.h"

namespace locus::learner {

double ExplainedVariance(const float* predictions, const float* targets, int64_t n) {
  if (n <= 0) return std::numeric_limits<double>::quiet_NaN();
  double mt = 0.0, md = 0.0;
  for (int64_t i = 0; i < n; ++i) {
    mt += targets[i];
    md += targets[i] - predictions[i];
  }
  mt /= n;
  md /= n;
  double vt = 0.0, vd = 0.0;
  for (int64_t i = 0; i < n; ++i) {
    vt += (targets[i] - mt) * (targets[i] - mt);
    const double d = targets[i] - predictions[i] - md;
    vd += d * d;
  }
  if (vt == 0.0) return std::numeric_limits<double>::quiet_NaN();
  return 1.0 - vd / vt;
}

namespace {
nn::AdamOptions AdamFor(const config::PpoConfig& c) {
  nn::AdamOptions o;
  o.learning_rate = c.learning_rate();
  o.epsilon = c.adam_epsilon();
  return o;
}
}  // namespace

PpoUpdater::PpoUpdater(const config::PpoConfig& config, nn::ModelBundle* model)
    : config_(config),
      model_(model),
      actor_opt_(model->actor->num_params(), AdamFor(config)),
      critic_opt_(model->critic->num_params(), AdamFor(config)) {}

actor::ValueScale PpoUpdater::value_scale() const {
  return actor::ValueScaleOf(config_, value_norm_);
}

namespace {
// Per-group count, sum and sum of squares of `values` (double), groups 0..kGroups-1.
template <int kGroups, typename GroupOf>
struct GroupMoments {
  std::array<double, kGroups> count{}, sum{}, sq{};
  GroupMoments(std::span<const float> values, GroupOf group_of) {
    for (size_t i = 0; i < values.size(); ++i) {
      const int g = group_of(i);
      if (g < 0) continue;
      count[g] += 1;
      sum[g] += values[i];
      sq[g] += static_cast<double>(values[i]) * values[i];
    }
  }
  double mean(int g) const { return count[g] > 0 ? sum[g] / count[g] : 0.0; }
  // Population (biased) and unbiased variances, >= 0.
  double variance(int g) const {
    return count[g] > 0 ? std::max(0.0, sq[g] / count[g] - mean(g) * mean(g)) : 0.0;
  }
  double unbiased_variance(int g) const {
    return count[g] > 1 ? std::max(0.0, sq[g] - count[g] * mean(g) * mean(g)) / (count[g] - 1)
                        : 0.0;
  }
};
}  // namespace

void PpoUpdater::ScenarioStatistics(const actor::RolloutBuffer& ro, PpoUpdateStats* st) const {
  if (ro.scenario.size() != advantages_.size()) return;
  const auto scenario_of = [&](size_t i) {
    return ro.scenario[i] < env::kNumScenarios ? static_cast<int>(ro.scenario[i]) : -1;
  };
  const GroupMoments<env::kNumScenarios, decltype(scenario_of)> adv(advantages_, scenario_of);
  const GroupMoments<env::kNumScenarios, decltype(scenario_of)> ret(returns_, scenario_of);
  for (int k = 0; k < env::kNumScenarios; ++k) {
    ScenarioSignal& s = st->scenarios[k];
    s.samples = static_cast<int64_t>(adv.count[k]);
    if (s.samples == 0) continue;
    s.advantage_mean = adv.mean(k);
    s.advantage_std = std::sqrt(adv.variance(k));
    s.return_mean = ret.mean(k);
  }
}

void NormalizeAdvantagesByScenario(std::span<const uint8_t> scenario, std::span<float> advantages) {
  // Groups: the scenarios, and one for samples whose scenario the buffer does not know.
  constexpr int kGroups = env::kNumScenarios + 1;
  const auto group = [&](size_t i) {
    const uint8_t k = i < scenario.size() ? scenario[i] : actor::RolloutBuffer::kUnknownScenario;
    return k < env::kNumScenarios ? static_cast<int>(k) : env::kNumScenarios;
  };
  const GroupMoments<kGroups, decltype(group)> m(advantages, group);
  std::array<double, kGroups> inv_std{};
  // Unbiased, as the per-minibatch normalisation (torch.std), plus its 1e-8.
  for (int g = 0; g < kGroups; ++g) inv_std[g] = 1.0 / (std::sqrt(m.unbiased_variance(g)) + 1e-8);
  for (size_t i = 0; i < advantages.size(); ++i) {
    const int g = group(i);
    advantages[i] = static_cast<float>((advantages[i] - m.mean(g)) * inv_std[g]);
  }
}

PpoUpdateStats PpoUpdater::Update(const actor::RolloutBuffer& ro, double lr, Rng& shuffle) {
  const int64_t n = ro.size();
  LOCUS_CHECK(n > 0);
  using Clock = std::chrono::steady_clock;
  const auto since = [](Clock::time_point t) {
    return std::chrono::duration<double>(Clock::now() - t).count();
  };
  const auto update_start = Clock::now();
  PpoUpdateStats st;
  st.samples = n;
  st.learning_rate = lr;
  advantages_.resize(n);
  returns_.resize(n);
  ComputeGae(ro.steps, ro.streams, ro.rewards, ro.values, ro.next_values, ro.terminal,
             ro.episode_end, config_.gamma(), config_.gae_lambda(), advantages_, returns_);
  st.explained_variance = ExplainedVariance(ro.values.data(), returns_.data(), n);
  double sa = 0, sr = 0, sv = 0;
  for (int64_t i = 0; i < n; ++i) {
    sa += advantages_[i];
    sr += returns_[i];
    sv += ro.values[i];
  }
  st.mean_advantage = sa / n;
  st.mean_return = sr / n;
  st.mean_value = sv / n;
  ScenarioStatistics(ro, &st);
  if (config_.normalize_advantages_by_scenario())
    NormalizeAdvantagesByScenario(ro.scenario, advantages_);

  // Value targets (and old values, for clipping) in the critic's output space.
  targets_.assign(returns_.begin(), returns_.end());
  old_values_.assign(ro.values.begin(), ro.values.end());
  if (config_.normalize_values()) {
    value_norm_.Update(returns_.data(), n);
    const double mean = value_norm_.mean(), inv = 1.0 / value_norm_.stddev();
    for (int64_t i = 0; i < n; ++i) {
      targets_[i] = static_cast<float>((returns_[i] - mean) * inv);
      old_values_[i] = static_cast<float>((ro.values[i] - mean) * inv);
    }
  }

  st.gae_s = since(update_start);
  const auto epochs_start = Clock::now();
  nn::PolicyNet<float>& actor = *model_->actor;
  nn::PolicyNet<float>& critic = *model_->critic;
  const int action_head = actor.head_index("action");
  const int value_head = critic.head_index("value");
  actor_opt_.set_learning_rate(lr);
  critic_opt_.set_learning_rate(lr);
  nn::PpoLossOptions loss_opts;
  loss_opts.clip = config_.clip();
  loss_opts.value_coef = config_.value_coef();
  loss_opts.entropy_coef = config_.entropy_coef();
  loss_opts.clip_value = config_.clip_value_loss();
  loss_opts.value_clip = config_.value_clip();
  // Advantages standardised per scenario over the rollout are not re-standardised per minibatch.
  loss_opts.normalize_advantages =
      config_.normalize_advantages() && !config_.normalize_advantages_by_scenario();
  loss_opts.advantage_clip = config_.advantage_clip();

  const int A = ro.actions, as = ro.actor_obs_size, cs = ro.critic_obs_size, d = ro.embedding_dim;
  const int mb_max = static_cast<int>(std::min<int64_t>(config_.minibatch_size(), n));
  mb_actor_.resize(static_cast<size_t>(mb_max) * as);
  mb_critic_.resize(static_cast<size_t>(mb_max) * cs);
  mb_emb_.resize(static_cast<size_t>(mb_max) * d);
  mb_masks_.resize(static_cast<size_t>(mb_max) * A);
  mb_taken_.resize(mb_max);
  mb_logp_.resize(mb_max);
  mb_adv_.resize(mb_max);
  mb_ret_.resize(mb_max);
  mb_oldv_.resize(mb_max);
  scratch_.resize(static_cast<size_t>(mb_max) * A);
  d_logits_.resize(static_cast<size_t>(mb_max) * A);
  d_values_.resize(mb_max);
  order_.resize(n);

  // Gradients flow into the action head and the value head only (the buffers above stay put).
  std::vector<const float*> da(actor.spec().heads.size(), nullptr);
  std::vector<const float*> dc(critic.spec().heads.size(), nullptr);
  da[action_head] = d_logits_.data();
  dc[value_head] = d_values_.data();

  double sum_kl_all = 0, sum_policy = 0, sum_value = 0, sum_entropy = 0, sum_clip = 0;
  double sum_gn_a = 0, sum_gn_c = 0;
  int counted = 0;
  for (int epoch = 0; epoch < config_.epochs(); ++epoch) {
    for (int64_t i = 0; i < n; ++i) order_[i] = i;
    for (int64_t i = n - 1; i > 0; --i) {
      const int64_t j = static_cast<int64_t>(shuffle.UniformInt(static_cast<uint64_t>(i) + 1));
      std::swap(order_[i], order_[j]);
    }
    double epoch_kl = 0, epoch_clip = 0;
    int epoch_batches = 0;
    for (int64_t start = 0; start < n; start += mb_max) {
      if (stop_ && stop_->load(std::memory_order_relaxed)) {
        st.cancelled = true;
        st.epochs_s = since(epochs_start);
        return st;
      }
      const int b = static_cast<int>(std::min<int64_t>(mb_max, n - start));
      // A tail much smaller than a minibatch would give a noisy step: fold it away.
      if (b < mb_max / 2 && start > 0) break;
      for (int k = 0; k < b; ++k) {
        const int64_t i = order_[start + k];
        std::copy_n(ro.actor_obs.begin() + i * as, as, mb_actor_.begin() + int64_t{k} * as);
        std::copy_n(ro.critic_obs.begin() + i * cs, cs, mb_critic_.begin() + int64_t{k} * cs);
        std::copy_n(ro.embedding.begin() + i * d, d, mb_emb_.begin() + int64_t{k} * d);
        std::copy_n(ro.masks.begin() + i * A, A, mb_masks_.begin() + int64_t{k} * A);
        mb_taken_[k] = ro.taken[i];
        mb_logp_[k] = ro.log_probs[i];
        mb_adv_[k] = advantages_[i];
        mb_ret_[k] = targets_[i];
        mb_oldv_[k] = old_values_[i];
      }
      nn::PpoMinibatch<float> mb;
      mb.size = b;
      st.sample_passes += b;
      mb.actions = A;
      mb.masks = mb_masks_.data();
      mb.taken = mb_taken_.data();
      mb.old_log_probs = mb_logp_.data();
      mb.advantages = mb_adv_.data();
      mb.returns = mb_ret_.data();
      mb.old_values = mb_oldv_.data();
      nn::RunConcurrently(
          [&] {
            actor.ZeroGrad();
            actor.Forward(mb_actor_.data(), mb_emb_.data(), b);
          },
          [&] {
            critic.ZeroGrad();
            critic.Forward(mb_critic_.data(), mb_emb_.data(), b);
          });
      const nn::PpoLossStats ls =
          nn::PpoLoss(mb, actor.head_output(action_head), critic.head_output(value_head), loss_opts,
                      scratch_.data(), d_logits_.data(), d_values_.data());
      if (!std::isfinite(ls.total)) {
        ++st.skipped;
        continue;
      }
      double gn_a = 0, gn_c = 0;
      nn::RunConcurrently(
          [&] {
            actor.Backward(da, b);
            gn_a = nn::ClipGradNorm(actor.grads(), config_.max_grad_norm());
          },
          [&] {
            critic.Backward(dc, b);
            gn_c = nn::ClipGradNorm(critic.grads(), config_.max_grad_norm());
          });
      if (!std::isfinite(gn_a) || !std::isfinite(gn_c)) {
        ++st.skipped;
        continue;
      }
      nn::RunConcurrently([&] { actor_opt_.Step(actor.params(), actor.grads()); },
                          [&] { critic_opt_.Step(critic.params(), critic.grads()); });
      ++st.minibatches;
      ++counted;
      ++epoch_batches;
      epoch_kl += ls.approx_kl;
      epoch_clip += ls.clip_fraction;
      sum_kl_all += ls.approx_kl;
      sum_policy += ls.policy_loss;
      sum_value += ls.value_loss;
      sum_entropy += ls.entropy;
      sum_clip += ls.clip_fraction;
      sum_gn_a += gn_a;
      sum_gn_c += gn_c;
    }
    st.epochs = epoch + 1;
    if (epoch_batches > 0) {
      st.epoch_kl.push_back(epoch_kl / epoch_batches);
      st.epoch_clip.push_back(epoch_clip / epoch_batches);
    }
    if (config_.target_kl() > 0 && epoch_batches > 0 &&
        epoch_kl / epoch_batches > config_.target_kl())
      break;
  }
  st.epochs_s = since(epochs_start);
  if (counted > 0) {
    st.approx_kl = sum_kl_all / counted;
    st.policy_loss = sum_policy / counted;
    st.value_loss = sum_value / counted;
    st.entropy = sum_entropy / counted;
    st.clip_fraction = sum_clip / counted;
    st.actor_grad_norm = sum_gn_a / counted;
    st.critic_grad_norm = sum_gn_c / counted;
  }
  return st;
}

}  // namespace locus::learner
