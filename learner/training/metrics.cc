#include "learner/training/metrics.h"

#include <algorithm>

#include <fmt/format.h>

#include "env/types.h"

namespace locus::learner {
namespace {

// A scenario summary's five columns, named `prefix` + episodes, return, length, cost, success.
void AddSummary(CsvRow& row, const std::string& prefix, const ScenarioSummary& s) {
  row.Int(prefix + "episodes", s.episodes)
      .Sig(prefix + "return", s.mean_return())
      .Sig(prefix + "length", s.mean_length())
      .Sig(prefix + "cost", s.mean_cost())
      .Sig(prefix + "success", s.success_rate());
}

}  // namespace

void CsvRow::Name(std::string_view name) {
  if (!header_.empty()) {
    header_ += ',';
    row_ += ',';
  }
  header_ += name;
}

CsvRow& CsvRow::Int(std::string_view name, int64_t value) {
  Name(name);
  fmt::format_to(std::back_inserter(row_), "{}", value);
  return *this;
}

CsvRow& CsvRow::Sig(std::string_view name, double value, int digits) {
  Name(name);
  fmt::format_to(std::back_inserter(row_), "{:.{}g}", value, digits);
  return *this;
}

CsvRow& CsvRow::Fixed(std::string_view name, double value, int decimals) {
  Name(name);
  fmt::format_to(std::back_inserter(row_), "{:.{}f}", value, decimals);
  return *this;
}

CsvRow TrainRow(const UpdateRecord& r) {
  const PpoUpdateStats& st = r.ppo;
  const CollectStats& cs = r.collect;
  CsvRow row;
  row.Int("update", r.update)
      .Int("env_steps", r.env_steps)
      .Int("samples", st.samples)
      .Int("policy_version", r.policy_version)
      .Fixed("seconds", r.seconds, 3)
      .Fixed("env_steps_per_s", r.env_steps_per_s, 1)
      .Fixed("rollout_s", r.rollout_s, 3)
      .Fixed("update_s", r.update_s, 3)
      .Sig("learning_rate", st.learning_rate)
      .Sig("policy_loss", st.policy_loss)
      .Sig("value_loss", st.value_loss)
      .Sig("entropy", st.entropy)
      .Sig("approx_kl", st.approx_kl)
      .Sig("clip_fraction", st.clip_fraction)
      .Sig("explained_variance", st.explained_variance)
      .Sig("actor_grad_norm", st.actor_grad_norm)
      .Sig("critic_grad_norm", st.critic_grad_norm)
      .Int("epochs", st.epochs)
      .Int("minibatches", st.minibatches)
      .Int("skipped", st.skipped)
      .Sig("value_norm_mean", r.value_scale.mean)
      .Sig("value_norm_std", r.value_scale.stddev)
      .Int("train_episodes", r.episodes.episodes)
      .Sig("train_return", r.episodes.mean_return())
      .Sig("train_length", r.episodes.mean_length())
      .Sig("train_success", r.episodes.success_rate())
      .Int("actors", cs.actors)
      .Int("chunks", cs.chunks)
      .Int("stale_chunks", cs.stale)
      .Int("rejected_chunks", cs.rejected)
      .Sig("lag_mean", cs.lag_mean, 4)
      .Int("lag_max", cs.lag_max)
      .Fixed("gae_s", st.gae_s, 3)
      .Fixed("epochs_s", st.epochs_s, 3)
      .Fixed("publish_s", r.publish_s, 3)
      .Fixed("eval_s", r.eval_s, 3)
      .Sig("update_gflops", r.update_gflops, 4)
      .Int("train_wrong_flags", r.episodes.wrong_absent_flags + r.episodes.wrong_unreachable_flags)
      .Int("train_timeouts", r.episodes.timeouts);
  const auto first = [](const std::vector<double>& v) { return v.empty() ? 0.0 : v.front(); };
  const auto last = [](const std::vector<double>& v) { return v.empty() ? 0.0 : v.back(); };
  row.Sig("kl_first_epoch", first(st.epoch_kl))
      .Sig("kl_last_epoch", last(st.epoch_kl))
      .Sig("clip_first_epoch", first(st.epoch_clip))
      .Sig("clip_last_epoch", last(st.epoch_clip));
  for (int k = 0; k < env::kNumScenarios; ++k) {
    const std::string name(env::ScenarioName(static_cast<env::Scenario>(k)));
    const ScenarioSignal& sig = st.scenarios[k];
    row.Int(name + "_samples", sig.samples)
        .Sig(name + "_adv_mean", sig.advantage_mean)
        .Sig(name + "_adv_std", sig.advantage_std)
        .Sig(name + "_return_mean", sig.return_mean);
  }
  row.Sig("imitation_coef", st.imitation_coef)
      .Sig("imitation_loss", st.imitation_loss)
      .Sig("expert_agreement", st.expert_agreement);
  return row;
}

std::string TrainHeader() { return TrainRow(UpdateRecord{}).header(); }

std::string FormatDuration(double seconds) {
  const int64_t s = static_cast<int64_t>(std::max(0.0, seconds) + 0.5);
  if (s >= 3600) return fmt::format("{}h{:02d}m", s / 3600, (s % 3600) / 60);
  if (s >= 60) return fmt::format("{}m{:02d}s", s / 60, s % 60);
  return fmt::format("{}s", s);
}

std::string UpdateLogLine(const UpdateRecord& r, bool distributed, double last_eval_success) {
  const PpoUpdateStats& st = r.ppo;
  const CollectStats& cs = r.collect;
  const std::string skipped =
      st.skipped ? fmt::format(" | {} steps skipped (non-finite)", st.skipped) : "";
  std::string sources;
  if (distributed) {
    sources = fmt::format(" | actors {} chunks {} lag {:.2f}/{} stale {} rejected {}", cs.actors,
                          cs.chunks, cs.lag_mean, cs.lag_max, cs.stale, cs.rejected);
    if (last_eval_success >= 0)
      sources += fmt::format(" | last eval {:.0f}%", 100 * last_eval_success);
  }
  if (st.imitation_coef > 0)
    sources += fmt::format(" | imitation {:.3g} loss {:.3f} agree {:.0f}%", st.imitation_coef,
                           st.imitation_loss, 100 * st.expert_agreement);
  const std::string eta = r.eta_s >= 0 ? " ETA " + FormatDuration(r.eta_s) : std::string();
  return fmt::format(
      "update {} | {} env steps {:.1f}%{} | {:.0f} env steps/s | policy v{} | train return {:.1f} "
      "success {:.0f}% | kl {:.4f} clip {:.3f} ev {:.2f} entropy {:.2f} | vloss {:.4f}{}{}",
      r.update, r.env_steps, 100 * r.done, eta, r.env_steps_per_s, r.policy_version,
      r.episodes.mean_return(), 100 * r.episodes.success_rate(), st.approx_kl, st.clip_fraction,
      st.explained_variance, st.entropy, st.value_loss, skipped, sources);
}

CsvRow EvalRow(int64_t update, int64_t env_steps, const EvalSummary& e) {
  CsvRow row;
  row.Int("update", update).Int("env_steps", env_steps);
  AddSummary(row, "", e.overall);
  for (int k = 0; k < env::kNumScenarios; ++k)
    AddSummary(row, std::string(env::ScenarioName(static_cast<env::Scenario>(k))) + "_",
               e.per_scenario[k]);
  return row;
}

std::string EvalHeader() { return EvalRow(0, 0, EvalSummary{}).header(); }

std::string EvalLogLine(int64_t env_steps, const EvalSummary& e, double seconds) {
  std::string scenarios;
  for (int k = 0; k < env::kNumScenarios; ++k)
    if (e.per_scenario[k].episodes > 0)
      scenarios +=
          fmt::format("  {} {:.0f}% len {:.1f}", env::ScenarioName(static_cast<env::Scenario>(k)),
                      100 * e.per_scenario[k].success_rate(), e.per_scenario[k].mean_length());
  return fmt::format(
      "eval @ {} env steps: {} episodes, success {:.1f}%, return {:.1f}, length {:.1f}, cost "
      "{:.1f} |{} ({:.1f} s)",
      env_steps, e.overall.episodes, 100 * e.overall.success_rate(), e.overall.mean_return(),
      e.overall.mean_length(), e.overall.mean_cost(), scenarios, seconds);
}

}  // namespace locus::learner
