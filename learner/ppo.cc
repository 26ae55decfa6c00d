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
  // Every rank's moments together (ranks may be null: this rank's alone).
  void SumOver(Collective* ranks) {
    if (ranks == nullptr || ranks->size() == 1) return;
    std::array<double, 3 * kGroups> all;
    std::copy(count.begin(), count.end(), all.begin());
    std::copy(sum.begin(), sum.end(), all.begin() + kGroups);
    std::copy(sq.begin(), sq.end(), all.begin() + 2 * kGroups);
    ranks->Sum(all);
    std::copy_n(all.begin(), kGroups, count.begin());
    std::copy_n(all.begin() + kGroups, kGroups, sum.begin());
    std::copy_n(all.begin() + 2 * kGroups, kGroups, sq.begin());
  }
};

bool DataParallel(const Collective* ranks) { return ranks != nullptr && ranks->size() > 1; }
}  // namespace

void PpoUpdater::ScenarioStatistics(const actor::RolloutBuffer& ro, PpoUpdateStats* st) const {
  // (Every rank's rollout is collected alike: all have the tags or none has.)
  if (ro.scenario.size() != advantages_.size()) return;
  const auto scenario_of = [&](size_t i) {
    return ro.scenario[i] < env::kNumScenarios ? static_cast<int>(ro.scenario[i]) : -1;
  };
  GroupMoments<env::kNumScenarios, decltype(scenario_of)> adv(advantages_, scenario_of);
  GroupMoments<env::kNumScenarios, decltype(scenario_of)> ret(returns_, scenario_of);
  adv.SumOver(collective_);
  ret.SumOver(collective_);
  for (int k = 0; k < env::kNumScenarios; ++k) {
    ScenarioSignal& s = st->scenarios[k];
    s.samples = static_cast<int64_t>(adv.count[k]);
    if (s.samples == 0) continue;
    s.advantage_mean = adv.mean(k);
    s.advantage_std = std::sqrt(adv.variance(k));
    s.return_mean = ret.mean(k);
  }
}

void NormalizeAdvantagesByScenario(std::span<const uint8_t> scenario, std::span<float> advantages,
                                   Collective* ranks) {
  // Groups: the scenarios, and one for samples whose scenario the buffer does not know.
  constexpr int kGroups = env::kNumScenarios + 1;
  const auto group = [&](size_t i) {
    const uint8_t k = i < scenario.size() ? scenario[i] : actor::RolloutBuffer::kUnknownScenario;
    return k < env::kNumScenarios ? static_cast<int>(k) : env::kNumScenarios;
  };
  GroupMoments<kGroups, decltype(group)> m(advantages, group);
  m.SumOver(ranks);
  std::array<double, kGroups> inv_std{};
  // Unbiased, as the per-minibatch normalisation (torch.std), plus its 1e-8.
  for (int g = 0; g < kGroups; ++g) inv_std[g] = 1.0 / (std::sqrt(m.unbiased_variance(g)) + 1e-8);
  for (size_t i = 0; i < advantages.size(); ++i) {
    const int g = group(i);
    advantages[i] = static_cast<float>((advantages[i] - m.mean(g)) * inv_std[g]);
  }
}

actor::RolloutBuffer SliceStreams(const actor::RolloutBuffer& ro, int first, int count) {
  LOCUS_CHECK(first >= 0 && count >= 0 && first + count <= ro.streams);
  actor::RolloutBuffer out;
  out.Resize(ro.steps, count, ro.actor_obs_size, ro.critic_obs_size, ro.embedding_dim, ro.actions);
  const bool tagged = ro.scenario.size() == static_cast<size_t>(ro.size());
  if (!tagged) out.scenario.clear();
  for (int t = 0; t < ro.steps; ++t) {
    for (int k = 0; k < count; ++k) {
      const size_t i = static_cast<size_t>(t) * ro.streams + first + k;
      const size_t j = static_cast<size_t>(t) * count + k;
      const auto copy = [&](const auto& from, auto& to, size_t width) {
        std::copy_n(from.begin() + i * width, width, to.begin() + j * width);
      };
      copy(ro.actor_obs, out.actor_obs, ro.actor_obs_size);
      copy(ro.critic_obs, out.critic_obs, ro.critic_obs_size);
      copy(ro.embedding, out.embedding, ro.embedding_dim);
      copy(ro.masks, out.masks, ro.actions);
      copy(ro.taken, out.taken, 1);
      copy(ro.log_probs, out.log_probs, 1);
      copy(ro.values, out.values, 1);
      copy(ro.rewards, out.rewards, 1);
      copy(ro.next_values, out.next_values, 1);
      copy(ro.terminal, out.terminal, 1);
      copy(ro.episode_end, out.episode_end, 1);
      if (tagged) copy(ro.scenario, out.scenario, 1);
    }
  }
  return out;
}

PpoUpdateStats PpoUpdater::Update(const actor::RolloutBuffer& ro, double lr, Rng& shuffle) {
  const int64_t n = ro.size();
  LOCUS_CHECK(n > 0);
  using Clock = std::chrono::steady_clock;
  const auto since = [](Clock::time_point t) {
    return std::chrono::duration<double>(Clock::now() - t).count();
  };
  const auto update_start = Clock::now();
  // Data-parallel ranks: this rank holds streams [first_stream, first_stream + ro.streams) of
  // all_streams; global sample g = t * all_streams + s, as in one rank's time-major rollout.
  Collective* ranks = DataParallel(collective_) ? collective_ : nullptr;
  int64_t first_stream = 0, all_streams = ro.streams;
  if (ranks != nullptr) {
    const std::vector<int64_t> steps = ranks->AllGather(ro.steps);
    const std::vector<int64_t> streams = ranks->AllGather(ro.streams);
    all_streams = 0;
    for (int r = 0; r < ranks->size(); ++r) {
      LOCUS_CHECK_MSG(steps[r] == ro.steps, "the learner ranks' rollouts differ in steps");
      if (r < ranks->rank()) first_stream += streams[r];
      all_streams += streams[r];
    }
  }
  const int64_t total = int64_t{ro.steps} * all_streams;  // samples over every rank
  // The local index of global sample g, or -1 when another rank holds it.
  const auto local_index = [&](int64_t g) -> int64_t {
    if (ranks == nullptr) return g;
    const int64_t t = g / all_streams, s = g % all_streams - first_stream;
    return s >= 0 && s < ro.streams ? t * ro.streams + s : -1;
  };
  // Sums of `v` over every rank.
  const auto sum_over_ranks = [&](std::span<double> v) {
    if (ranks != nullptr) ranks->Sum(v);
  };

  PpoUpdateStats st;
  st.samples = total;
  st.learning_rate = lr;
  advantages_.resize(n);
  returns_.resize(n);
  ComputeGae(ro.steps, ro.streams, ro.rewards, ro.values, ro.next_values, ro.terminal,
             ro.episode_end, config_.gamma(), config_.gae_lambda(), advantages_, returns_);
  if (ranks == nullptr) {
    st.explained_variance = ExplainedVariance(ro.values.data(), returns_.data(), n);
  } else {
    // ExplainedVariance's two passes, each summed over the ranks.
    std::array<double, 2> m{};
    for (int64_t i = 0; i < n; ++i) {
      m[0] += returns_[i];
      m[1] += returns_[i] - ro.values[i];
    }
    sum_over_ranks(m);
    m[0] /= total;
    m[1] /= total;
    std::array<double, 2> v{};
    for (int64_t i = 0; i < n; ++i) {
      v[0] += (returns_[i] - m[0]) * (returns_[i] - m[0]);
      const double d = returns_[i] - ro.values[i] - m[1];
      v[1] += d * d;
    }
    sum_over_ranks(v);
    st.explained_variance =
        v[0] == 0.0 ? std::numeric_limits<double>::quiet_NaN() : 1.0 - v[1] / v[0];
  }
  std::array<double, 3> sums{};  // advantages, returns, values
  for (int64_t i = 0; i < n; ++i) {
    sums[0] += advantages_[i];
    sums[1] += returns_[i];
    sums[2] += ro.values[i];
  }
  sum_over_ranks(sums);
  st.mean_advantage = sums[0] / total;
  st.mean_return = sums[1] / total;
  st.mean_value = sums[2] / total;
  ScenarioStatistics(ro, &st);
  if (config_.normalize_advantages_by_scenario())
    NormalizeAdvantagesByScenario(ro.scenario, advantages_, ranks);

  // Value targets (and old values, for clipping) in the critic's output space.
  targets_.assign(returns_.begin(), returns_.end());
  old_values_.assign(ro.values.begin(), ro.values.end());
  if (config_.normalize_values()) {
    if (ranks == nullptr) {
      value_norm_.Update(returns_.data(), n);
    } else {
      // RunningMeanStd::Update's batch moments (two passes), over every rank's returns.
      std::array<double, 1> sq{};
      for (int64_t i = 0; i < n; ++i)
        sq[0] += (returns_[i] - st.mean_return) * (returns_[i] - st.mean_return);
      sum_over_ranks(sq);
      value_norm_.UpdateMoments(static_cast<double>(total), st.mean_return, sq[0] / total);
    }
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
  // Data-parallel: each rank's share is averaged over the whole minibatch, whose advantage
  // statistics are computed over every rank below (per epoch, for all its minibatches at once).
  const bool shared_adv_stats = ranks != nullptr && loss_opts.normalize_advantages;
  loss_opts.external_advantage_stats = ranks != nullptr;

  const int A = ro.actions, as = ro.actor_obs_size, cs = ro.critic_obs_size, d = ro.embedding_dim;
  const int mb_max = static_cast<int>(std::min<int64_t>(config_.minibatch_size(), total));
  const int64_t mb_local = std::min<int64_t>(mb_max, n);  // a rank's share is at most this
  mb_actor_.resize(static_cast<size_t>(mb_local) * as);
  mb_critic_.resize(static_cast<size_t>(mb_local) * cs);
  mb_emb_.resize(static_cast<size_t>(mb_local) * d);
  mb_masks_.resize(static_cast<size_t>(mb_local) * A);
  mb_taken_.resize(mb_local);
  mb_logp_.resize(mb_local);
  mb_adv_.resize(mb_local);
  mb_ret_.resize(mb_local);
  mb_oldv_.resize(mb_local);
  scratch_.resize(static_cast<size_t>(mb_local) * A);
  d_logits_.resize(static_cast<size_t>(mb_local) * A);
  d_values_.resize(mb_local);
  order_.resize(total);
  if (ranks != nullptr) grad_pack_.resize(actor.grads().size() + critic.grads().size());

  // Gradients flow into the action head and the value head only (the buffers above stay put).
  std::vector<const float*> da(actor.spec().heads.size(), nullptr);
  std::vector<const float*> dc(critic.spec().heads.size(), nullptr);
  da[action_head] = d_logits_.data();
  dc[value_head] = d_values_.data();

  double sum_kl_all = 0, sum_policy = 0, sum_value = 0, sum_entropy = 0, sum_clip = 0;
  double sum_gn_a = 0, sum_gn_c = 0;
  int counted = 0;
  const int64_t num_minibatches = (total + mb_max - 1) / mb_max;
  for (int epoch = 0; epoch < config_.epochs(); ++epoch) {
    for (int64_t i = 0; i < total; ++i) order_[i] = i;
    for (int64_t i = total - 1; i > 0; --i) {
      const int64_t j = static_cast<int64_t>(shuffle.UniformInt(static_cast<uint64_t>(i) + 1));
      std::swap(order_[i], order_[j]);
    }
    if (shared_adv_stats) {
      // PpoLoss's per-minibatch standardisation (mean, unbiased deviation + 1e-8), two passes.
      mb_sum_.assign(num_minibatches, 0.0);
      mb_sq_.assign(num_minibatches, 0.0);
      for (int64_t g = 0; g < total; ++g)
        if (const int64_t i = local_index(order_[g]); i >= 0) mb_sum_[g / mb_max] += advantages_[i];
      sum_over_ranks(mb_sum_);
      for (int64_t j = 0; j < num_minibatches; ++j)
        mb_sum_[j] /= static_cast<double>(std::min<int64_t>(mb_max, total - j * mb_max));
      for (int64_t g = 0; g < total; ++g) {
        if (const int64_t i = local_index(order_[g]); i >= 0) {
          const double dev = advantages_[i] - mb_sum_[g / mb_max];
          mb_sq_[g / mb_max] += dev * dev;
        }
      }
      sum_over_ranks(mb_sq_);
    }
    double epoch_kl = 0, epoch_clip = 0;
    int epoch_batches = 0;
    for (int64_t start = 0; start < total; start += mb_max) {
      const bool stop_asked = stop_ && stop_->load(std::memory_order_relaxed);
      if (ranks == nullptr && stop_asked) {
        st.cancelled = true;
        st.epochs_s = since(epochs_start);
        return st;
      }
      const int b = static_cast<int>(std::min<int64_t>(mb_max, total - start));
      // A tail much smaller than a minibatch would give a noisy step: fold it away.
      if (b < mb_max / 2 && start > 0) break;
      int bl = 0;  // this rank's share of the minibatch
      for (int k = 0; k < b; ++k) {
        const int64_t i = local_index(order_[start + k]);
        if (i < 0) continue;
        std::copy_n(ro.actor_obs.begin() + i * as, as, mb_actor_.begin() + int64_t{bl} * as);
        std::copy_n(ro.critic_obs.begin() + i * cs, cs, mb_critic_.begin() + int64_t{bl} * cs);
        std::copy_n(ro.embedding.begin() + i * d, d, mb_emb_.begin() + int64_t{bl} * d);
        std::copy_n(ro.masks.begin() + i * A, A, mb_masks_.begin() + int64_t{bl} * A);
        mb_taken_[bl] = ro.taken[i];
        mb_logp_[bl] = ro.log_probs[i];
        mb_adv_[bl] = advantages_[i];
        mb_ret_[bl] = targets_[i];
        mb_oldv_[bl] = old_values_[i];
        ++bl;
      }
      if (ranks != nullptr) {
        loss_opts.batch_size = b;
        const int64_t j = start / mb_max;
        loss_opts.advantage_mean = shared_adv_stats && b > 1 ? mb_sum_[j] : 0.0;
        loss_opts.advantage_std =
            shared_adv_stats && b > 1 ? std::sqrt(mb_sq_[j] / (b - 1)) + 1e-8 : 1.0;
      }
      nn::PpoMinibatch<float> mb;
      mb.size = bl;
      st.sample_passes += bl;
      mb.actions = A;
      mb.masks = mb_masks_.data();
      mb.taken = mb_taken_.data();
      mb.old_log_probs = mb_logp_.data();
      mb.advantages = mb_adv_.data();
      mb.returns = mb_ret_.data();
      mb.old_values = mb_oldv_.data();
      nn::PpoLossStats ls;
      if (bl > 0) {
        nn::RunConcurrently(
            [&] {
              actor.ZeroGrad();
              actor.Forward(mb_actor_.data(), mb_emb_.data(), bl);
            },
            [&] {
              critic.ZeroGrad();
              critic.Forward(mb_critic_.data(), mb_emb_.data(), bl);
            });
        ls = nn::PpoLoss(mb, actor.head_output(action_head), critic.head_output(value_head),
                         loss_opts, scratch_.data(), d_logits_.data(), d_values_.data());
      } else {
        actor.ZeroGrad();
        critic.ZeroGrad();
      }
      double gn_a = 0, gn_c = 0;
      if (ranks == nullptr) {
        if (!std::isfinite(ls.total)) {
          ++st.skipped;
          continue;
        }
        nn::RunConcurrently(
            [&] {
              actor.Backward(da, b);
              gn_a = nn::ClipGradNorm(actor.grads(), config_.max_grad_norm());
            },
            [&] {
              critic.Backward(dc, b);
              gn_c = nn::ClipGradNorm(critic.grads(), config_.max_grad_norm());
            });
      } else {
        // Every rank takes part in every sum, whatever its share: a non-finite loss or a stop
        // request is summed too, and every rank then skips or stops alike.
        const bool finite = std::isfinite(ls.total);
        if (bl > 0 && finite)
          nn::RunConcurrently([&] { actor.Backward(da, bl); }, [&] { critic.Backward(dc, bl); });
        if (!finite) {
          actor.ZeroGrad();
          critic.ZeroGrad();
        }
        const auto ga = actor.grads(), gc = critic.grads();
        std::copy(ga.begin(), ga.end(), grad_pack_.begin());
        std::copy(gc.begin(), gc.end(), grad_pack_.begin() + ga.size());
        ranks->Sum(grad_pack_);
        std::copy_n(grad_pack_.begin(), ga.size(), ga.begin());
        std::copy_n(grad_pack_.begin() + ga.size(), gc.size(), gc.begin());
        std::array<double, 7> parts{finite ? ls.policy_loss : 0.0,   finite ? ls.value_loss : 0.0,
                                    finite ? ls.entropy : 0.0,       finite ? ls.approx_kl : 0.0,
                                    finite ? ls.clip_fraction : 0.0, finite ? 0.0 : 1.0,
                                    stop_asked ? 1.0 : 0.0};
        ranks->Sum(parts);
        if (parts[6] > 0) {
          st.cancelled = true;
          st.epochs_s = since(epochs_start);
          return st;
        }
        if (parts[5] > 0) {
          ++st.skipped;
          continue;
        }
        ls.policy_loss = parts[0];
        ls.value_loss = parts[1];
        ls.entropy = parts[2];
        ls.approx_kl = parts[3];
        ls.clip_fraction = parts[4];
        nn::RunConcurrently(
            [&] { gn_a = nn::ClipGradNorm(actor.grads(), config_.max_grad_norm()); },
            [&] { gn_c = nn::ClipGradNorm(critic.grads(), config_.max_grad_norm()); });
      }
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
