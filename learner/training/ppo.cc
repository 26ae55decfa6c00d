#include "learner/training/ppo.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "common/check.h"
#include "common/clock.h"
#include "common/nn/threads.h"
#include "learner/training/gae.h"

namespace locus::learner {

namespace {
// ExplainedVariance's two passes, each summed over `ranks` (`total` samples over every rank).
double ExplainedVarianceOver(const float* predictions, const float* targets, int64_t n,
                             int64_t total, Collective& ranks) {
  if (total <= 0) return std::numeric_limits<double>::quiet_NaN();
  std::array<double, 2> m{};  // targets, targets - predictions
  for (int64_t i = 0; i < n; ++i) {
    m[0] += targets[i];
    m[1] += targets[i] - predictions[i];
  }
  ranks.Sum(m);
  m[0] /= total;
  m[1] /= total;
  std::array<double, 2> v{};
  for (int64_t i = 0; i < n; ++i) {
    v[0] += (targets[i] - m[0]) * (targets[i] - m[0]);
    const double d = targets[i] - predictions[i] - m[1];
    v[1] += d * d;
  }
  ranks.Sum(v);
  if (v[0] == 0.0) return std::numeric_limits<double>::quiet_NaN();
  return 1.0 - v[1] / v[0];
}
}  // namespace

double ExplainedVariance(const float* predictions, const float* targets, int64_t n) {
  SoloCollective solo;
  return ExplainedVarianceOver(predictions, targets, n, n, solo);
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
  const bool labelled = ro.expert.size() == static_cast<size_t>(ro.size());
  if (!labelled) out.expert.clear();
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
      if (labelled) copy(ro.expert, out.expert, 1);
    }
  }
  return out;
}

PpoUpdater::Layout PpoUpdater::LayoutOf(const actor::RolloutBuffer& ro, Collective& ranks) {
  Layout at;
  at.streams = ro.streams;
  const std::vector<int64_t> steps = ranks.AllGather(ro.steps);
  const std::vector<int64_t> streams = ranks.AllGather(ro.streams);
  for (int r = 0; r < ranks.size(); ++r) {
    LOCUS_CHECK_MSG(steps[r] == ro.steps, "the learner ranks' rollouts differ in steps");
    if (r < ranks.rank()) at.first_stream += streams[r];
    at.all_streams += streams[r];
  }
  at.total = int64_t{ro.steps} * at.all_streams;
  return at;
}

void PpoUpdater::PrepareTargets(const actor::RolloutBuffer& ro, const Layout& at, Collective& ranks,
                                PpoUpdateStats* st) {
  const int64_t n = ro.size(), total = at.total;
  advantages_.resize(n);
  returns_.resize(n);
  ComputeGae(ro.steps, ro.streams, ro.rewards, ro.values, ro.next_values, ro.terminal,
             ro.episode_end, config_.gamma(), config_.gae_lambda(), advantages_, returns_);
  st->explained_variance =
      ExplainedVarianceOver(ro.values.data(), returns_.data(), n, total, ranks);
  std::array<double, 3> sums{};  // advantages, returns, values
  for (int64_t i = 0; i < n; ++i) {
    sums[0] += advantages_[i];
    sums[1] += returns_[i];
    sums[2] += ro.values[i];
  }
  ranks.Sum(sums);
  st->mean_advantage = sums[0] / total;
  st->mean_return = sums[1] / total;
  st->mean_value = sums[2] / total;
  ScenarioStatistics(ro, st);
  if (config_.normalize_advantages_by_scenario())
    NormalizeAdvantagesByScenario(ro.scenario, advantages_, &ranks);

  // Value targets (and old values, for clipping) in the critic's output space.
  targets_.assign(returns_.begin(), returns_.end());
  old_values_.assign(ro.values.begin(), ro.values.end());
  if (!config_.normalize_values()) return;
  // RunningMeanStd::Update's batch moments (two passes), over every rank's returns.
  std::array<double, 1> sq{};
  for (int64_t i = 0; i < n; ++i)
    sq[0] += (returns_[i] - st->mean_return) * (returns_[i] - st->mean_return);
  ranks.Sum(sq);
  value_norm_.UpdateMoments(static_cast<double>(total), st->mean_return, sq[0] / total);
  const double mean = value_norm_.mean(), inv = 1.0 / value_norm_.stddev();
  for (int64_t i = 0; i < n; ++i) {
    targets_[i] = static_cast<float>((returns_[i] - mean) * inv);
    old_values_[i] = static_cast<float>((ro.values[i] - mean) * inv);
  }
}

nn::PpoLossOptions PpoUpdater::LossOptions() const {
  nn::PpoLossOptions o;
  o.clip = config_.clip();
  o.value_coef = config_.value_coef();
  o.entropy_coef = config_.entropy_coef();
  o.clip_value = config_.clip_value_loss();
  o.value_clip = config_.value_clip();
  // Advantages standardised per scenario over the rollout are not re-standardised per minibatch.
  o.normalize_advantages =
      config_.normalize_advantages() && !config_.normalize_advantages_by_scenario();
  o.advantage_clip = config_.advantage_clip();
  // Each rank's share is averaged over the whole minibatch, whose advantage statistics are
  // computed over every rank (MinibatchAdvantageStats, per epoch, for all its minibatches).
  o.external_advantage_stats = true;
  return o;
}

void PpoUpdater::ResizeBuffers(const actor::RolloutBuffer& ro, int64_t mb_local, int64_t total) {
  const int64_t A = ro.actions;
  mb_actor_.resize(mb_local * ro.actor_obs_size);
  mb_critic_.resize(mb_local * ro.critic_obs_size);
  mb_emb_.resize(mb_local * ro.embedding_dim);
  mb_masks_.resize(mb_local * A);
  mb_taken_.resize(mb_local);
  mb_expert_.resize(mb_local);
  mb_logp_.resize(mb_local);
  mb_adv_.resize(mb_local);
  mb_ret_.resize(mb_local);
  mb_oldv_.resize(mb_local);
  scratch_.resize(mb_local * A);
  d_logits_.resize(mb_local * A);
  d_values_.resize(mb_local);
  order_.resize(total);
  grad_pack_.resize(model_->actor->grads().size() + model_->critic->grads().size());
}

void PpoUpdater::MinibatchAdvantageStats(const Layout& at, int64_t mb_max, Collective& ranks) {
  // PpoLoss's per-minibatch standardisation (mean, unbiased deviation + 1e-8), two passes.
  const int64_t total = at.total, num_minibatches = (total + mb_max - 1) / mb_max;
  mb_sum_.assign(num_minibatches, 0.0);
  mb_sq_.assign(num_minibatches, 0.0);
  for (int64_t g = 0; g < total; ++g)
    if (const int64_t i = at.local(order_[g]); i >= 0) mb_sum_[g / mb_max] += advantages_[i];
  ranks.Sum(mb_sum_);
  for (int64_t j = 0; j < num_minibatches; ++j)
    mb_sum_[j] /= static_cast<double>(std::min<int64_t>(mb_max, total - j * mb_max));
  for (int64_t g = 0; g < total; ++g) {
    if (const int64_t i = at.local(order_[g]); i >= 0) {
      const double dev = advantages_[i] - mb_sum_[g / mb_max];
      mb_sq_[g / mb_max] += dev * dev;
    }
  }
  ranks.Sum(mb_sq_);
}

int PpoUpdater::Gather(const actor::RolloutBuffer& ro, const Layout& at, int64_t start, int b) {
  const int A = ro.actions, as = ro.actor_obs_size, cs = ro.critic_obs_size, d = ro.embedding_dim;
  int bl = 0;  // this rank's share of the minibatch
  for (int k = 0; k < b; ++k) {
    const int64_t i = at.local(order_[start + k]);
    if (i < 0) continue;
    std::copy_n(ro.actor_obs.begin() + i * as, as, mb_actor_.begin() + int64_t{bl} * as);
    std::copy_n(ro.critic_obs.begin() + i * cs, cs, mb_critic_.begin() + int64_t{bl} * cs);
    std::copy_n(ro.embedding.begin() + i * d, d, mb_emb_.begin() + int64_t{bl} * d);
    std::copy_n(ro.masks.begin() + i * A, A, mb_masks_.begin() + int64_t{bl} * A);
    mb_taken_[bl] = ro.taken[i];
    mb_expert_[bl] = ro.expert.empty() ? -1 : ro.expert[i];
    mb_logp_[bl] = ro.log_probs[i];
    mb_adv_[bl] = advantages_[i];
    mb_ret_[bl] = targets_[i];
    mb_oldv_[bl] = old_values_[i];
    ++bl;
  }
  return bl;
}

PpoUpdater::StepResult PpoUpdater::Step(int bl, int actions, nn::PpoLossOptions& loss_opts,
                                        Collective& ranks, nn::PpoLossStats* ls, double* gn_a,
                                        double* gn_c) {
  nn::PolicyNet<float>& actor = *model_->actor;
  nn::PolicyNet<float>& critic = *model_->critic;
  const int action_head = actor.head_index("action");
  const int value_head = critic.head_index("value");
  nn::PpoMinibatch<float> mb;
  mb.size = bl;
  mb.actions = actions;
  mb.masks = mb_masks_.data();
  mb.taken = mb_taken_.data();
  mb.old_log_probs = mb_logp_.data();
  mb.advantages = mb_adv_.data();
  mb.returns = mb_ret_.data();
  mb.old_values = mb_oldv_.data();
  mb.expert = mb_expert_.data();
  actor.ZeroGrad();
  critic.ZeroGrad();
  if (bl > 0) {
    nn::RunConcurrently([&] { actor.Forward(mb_actor_.data(), mb_emb_.data(), bl); },
                        [&] { critic.Forward(mb_critic_.data(), mb_emb_.data(), bl); });
    *ls = nn::PpoLoss(mb, actor.head_output(action_head), critic.head_output(value_head), loss_opts,
                      scratch_.data(), d_logits_.data(), d_values_.data());
  }
  // Gradients flow into the action head and the value head only.
  std::vector<const float*> da(actor.spec().heads.size(), nullptr);
  std::vector<const float*> dc(critic.spec().heads.size(), nullptr);
  da[action_head] = d_logits_.data();
  dc[value_head] = d_values_.data();
  // Every rank takes part in every sum, whatever its share: a non-finite loss or a stop
  // request is summed too, and every rank then skips or stops alike.
  const bool finite = std::isfinite(ls->total);
  if (bl > 0 && finite)
    nn::RunConcurrently([&] { actor.Backward(da, bl); }, [&] { critic.Backward(dc, bl); });
  if (!finite) {
    actor.ZeroGrad();
    critic.ZeroGrad();
  }
  if (ranks.size() > 1) {  // (one rank's sum is the identity: no copies)
    const auto ga = actor.grads(), gc = critic.grads();
    std::copy(ga.begin(), ga.end(), grad_pack_.begin());
    std::copy(gc.begin(), gc.end(), grad_pack_.begin() + ga.size());
    ranks.Sum(grad_pack_);
    std::copy_n(grad_pack_.begin(), ga.size(), ga.begin());
    std::copy_n(grad_pack_.begin() + ga.size(), gc.size(), gc.begin());
  }
  const bool stop_asked = stop_ && stop_->load(std::memory_order_relaxed);
  const auto part = [&](double v) { return finite ? v : 0.0; };
  std::array<double, 10> parts{part(ls->policy_loss),   part(ls->value_loss),
                               part(ls->entropy),       part(ls->approx_kl),
                               part(ls->clip_fraction), finite ? 0.0 : 1.0,
                               stop_asked ? 1.0 : 0.0,  part(ls->imitation_loss),
                               part(ls->labelled),      part(ls->expert_agreement)};
  ranks.Sum(parts);
  if (parts[6] > 0) return StepResult::kStopped;
  if (parts[5] > 0) return StepResult::kSkipped;
  ls->policy_loss = parts[0];
  ls->value_loss = parts[1];
  ls->entropy = parts[2];
  ls->approx_kl = parts[3];
  ls->clip_fraction = parts[4];
  ls->imitation_loss = parts[7];
  ls->labelled = parts[8];
  ls->expert_agreement = parts[9];
  nn::RunConcurrently([&] { *gn_a = nn::ClipGradNorm(actor.grads(), config_.max_grad_norm()); },
                      [&] { *gn_c = nn::ClipGradNorm(critic.grads(), config_.max_grad_norm()); });
  if (!std::isfinite(*gn_a) || !std::isfinite(*gn_c)) return StepResult::kSkipped;
  nn::RunConcurrently([&] { actor_opt_.Step(actor.params(), actor.grads()); },
                      [&] { critic_opt_.Step(critic.params(), critic.grads()); });
  return StepResult::kStepped;
}

namespace {
// The minibatch statistics of an update, summed over its Adam steps.
struct StepSums {
  double kl = 0, policy = 0, value = 0, entropy = 0, clip = 0, gn_a = 0, gn_c = 0;
  double imitation = 0, labelled = 0, agreement = 0;
  int count = 0;
  void Add(const nn::PpoLossStats& ls, double gn_a_in, double gn_c_in) {
    ++count;
    imitation += ls.imitation_loss;
    labelled += ls.labelled;
    agreement += ls.expert_agreement;
    kl += ls.approx_kl;
    policy += ls.policy_loss;
    value += ls.value_loss;
    entropy += ls.entropy;
    clip += ls.clip_fraction;
    gn_a += gn_a_in;
    gn_c += gn_c_in;
  }
  void MeansInto(PpoUpdateStats* st) const {
    if (count == 0) return;
    st->approx_kl = kl / count;
    st->policy_loss = policy / count;
    st->value_loss = value / count;
    st->entropy = entropy / count;
    st->clip_fraction = clip / count;
    st->actor_grad_norm = gn_a / count;
    st->critic_grad_norm = gn_c / count;
    st->imitation_loss = imitation / count;
    st->labelled = labelled / count;
    st->expert_agreement = labelled > 0 ? agreement / labelled : 0.0;
  }
};
}  // namespace

PpoUpdateStats PpoUpdater::Update(const actor::RolloutBuffer& ro, double lr, Rng& shuffle) {
  LOCUS_CHECK(ro.size() > 0);
  using Clock = SteadyClock;
  const auto update_start = Clock::now();
  // One path for one process and for R data-parallel ranks: one rank's collective is the
  // identity, so the sums below change nothing there.
  SoloCollective solo;
  Collective& ranks = collective_ != nullptr ? *collective_ : solo;
  const Layout at = LayoutOf(ro, ranks);
  const int64_t total = at.total;
  PpoUpdateStats st;
  st.samples = total;
  st.learning_rate = lr;
  PrepareTargets(ro, at, ranks, &st);
  st.gae_s = SecondsSince(update_start);

  const auto epochs_start = Clock::now();
  actor_opt_.set_learning_rate(lr);
  critic_opt_.set_learning_rate(lr);
  nn::PpoLossOptions loss_opts = LossOptions();
  loss_opts.imitation_coef = imitation_coef_;
  st.imitation_coef = imitation_coef_;
  const int64_t mb_max = std::min<int64_t>(config_.minibatch_size(), total);
  ResizeBuffers(ro, std::min<int64_t>(mb_max, ro.size()), total);
  StepSums sums;
  for (int epoch = 0; epoch < config_.epochs(); ++epoch) {
    for (int64_t i = 0; i < total; ++i) order_[i] = i;
    for (int64_t i = total - 1; i > 0; --i) {
      const int64_t j = static_cast<int64_t>(shuffle.UniformInt(static_cast<uint64_t>(i) + 1));
      std::swap(order_[i], order_[j]);
    }
    if (loss_opts.normalize_advantages) MinibatchAdvantageStats(at, mb_max, ranks);
    double epoch_kl = 0, epoch_clip = 0;
    int epoch_batches = 0;
    for (int64_t start = 0; start < total; start += mb_max) {
      const int b = static_cast<int>(std::min<int64_t>(mb_max, total - start));
      // A tail much smaller than a minibatch would give a noisy step: fold it away.
      if (b < mb_max / 2 && start > 0) break;
      const int bl = Gather(ro, at, start, b);
      const int64_t j = start / mb_max;
      loss_opts.batch_size = b;
      loss_opts.advantage_mean = loss_opts.normalize_advantages && b > 1 ? mb_sum_[j] : 0.0;
      loss_opts.advantage_std =
          loss_opts.normalize_advantages && b > 1 ? std::sqrt(mb_sq_[j] / (b - 1)) + 1e-8 : 1.0;
      st.sample_passes += bl;
      nn::PpoLossStats ls;
      double gn_a = 0, gn_c = 0;
      const StepResult r = Step(bl, ro.actions, loss_opts, ranks, &ls, &gn_a, &gn_c);
      if (r == StepResult::kStopped) {
        st.cancelled = true;
        st.epochs_s = SecondsSince(epochs_start);
        return st;
      }
      if (r == StepResult::kSkipped) {
        ++st.skipped;
        continue;
      }
      ++st.minibatches;
      ++epoch_batches;
      epoch_kl += ls.approx_kl;
      epoch_clip += ls.clip_fraction;
      sums.Add(ls, gn_a, gn_c);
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
  st.epochs_s = SecondsSince(epochs_start);
  sums.MeansInto(&st);
  return st;
}

}  // namespace locus::learner
