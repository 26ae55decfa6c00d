// Evaluation of a policy on the environment: per-scenario success, length, cost and return, and
// an optional per-step episode log (JSON Lines, format in docs/EPISODE_LOG.md).
//
// Episode i of an evaluation with seed S is State::Reset(DeriveSeed(S, {i})), so the same
// (config, seed, episode count) evaluates every policy on the same boards.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <ostream>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/proto/config.pb.h"
#include "common/status.h"
#include "env/bayes_search.h"
#include "env/state.h"
#include "env/uniform_policy.h"

namespace locus::learner {

// A decision rule for a whole team, for evaluation.
class TeamPolicy {
 public:
  virtual ~TeamPolicy() = default;
  virtual std::string name() const = 0;
  // Called once at the start of each episode, before the first Act.
  virtual void BeginEpisode(const env::State& state) = 0;
  // Writes one legal action per agent.
  virtual void Act(const env::State& state, std::span<int> actions) = 0;
};

struct ScenarioSummary {
  int64_t episodes = 0;
  int64_t successes = 0;
  double total_length = 0.0;
  double total_cost = 0.0;
  double total_return = 0.0;
  // How the failures ended: a wrong majority flag ("no target", "target unreachable"), or the
  // step limit.
  int64_t wrong_absent_flags = 0;
  int64_t wrong_unreachable_flags = 0;
  int64_t timeouts = 0;

  void Add(const env::EpisodeStats& stats);
  double success_rate() const { return episodes ? static_cast<double>(successes) / episodes : 0.0; }
  double mean_length() const { return episodes ? total_length / episodes : 0.0; }
  double mean_cost() const { return episodes ? total_cost / episodes : 0.0; }
  double mean_return() const { return episodes ? total_return / episodes : 0.0; }
  nlohmann::json ToJson() const;
};

struct EvalSummary {
  std::array<ScenarioSummary, env::kNumScenarios> per_scenario;
  ScenarioSummary overall;
  int64_t env_steps = 0;

  void Add(const env::EpisodeStats& stats);
  // {"episodes", "env_steps", "overall": {...}, "scenarios": {"reachable": {...}, ...}};
  // scenarios with no episode are left out.
  nlohmann::json ToJson() const;
};

struct EvalOptions {
  int64_t episodes = 100;
  uint64_t seed = 1;
  std::ostream* episode_log = nullptr;  // JSON Lines, one object per step, when set
};

// `env` restricted to one scenario and/or every source of one strength S. With a strength, the
// readings keep `env`'s normalisation (its reference count rate), so that a reading means what it
// meant in training (the automatic one follows the largest strength). Only the world is
// restricted: the agents' belief (env.assumed's scenario_weights and strength_values, unless
// set) keeps `env`'s, so a team or searcher is not told the scenario or the strength.
StatusOr<config::EnvConfig> RestrictEnv(const config::EnvConfig& env,
                                        std::optional<env::Scenario> scenario,
                                        std::optional<double> strength);

// Runs `options.episodes` episodes of `policy` on `game`.
EvalSummary Evaluate(std::shared_ptr<const env::Game> game, TeamPolicy& policy,
                     const EvalOptions& options);

// The uniform lawnmower baseline as a TeamPolicy.
class UniformPolicy : public TeamPolicy {
 public:
  std::string name() const override { return "uniform"; }
  void BeginEpisode(const env::State& state) override { sweep_.Reset(state); }
  void Act(const env::State& state, std::span<int> actions) override { sweep_.Act(state, actions); }

 private:
  env::UniformSweep sweep_;
};

// The team's source estimate when it flags "unreachable" (a strict majority) on a board whose
// source is unreachable, for models that estimate (an estimate head or a separate estimator):
// the error of the mean of the agents' estimates, in metres.
struct LocalizationStats {
  std::vector<double> errors_m;
  // {"flags", "mean_error_m", "median_error_m", "p90_error_m", "within_one_cell"}; empty
  // without flags.
  nlohmann::json ToJson(double cell_size_m) const;
};

// The Bayesian searcher (env::BayesSearch) as a TeamPolicy. When the team rightly flags
// "unreachable", its estimate of the source is the posterior mean over the pocket cells, and
// its error is counted in localization().
class BayesPolicy : public TeamPolicy {
 public:
  explicit BayesPolicy(env::BayesSearch::Options options = {}) : search_(std::move(options)) {}
  std::string name() const override { return "bayes"; }
  void BeginEpisode(const env::State& state) override { search_.Reset(state); }
  void Act(const env::State& state, std::span<int> actions) override;
  const LocalizationStats& localization() const { return localization_; }

 private:
  env::BayesSearch search_;
  LocalizationStats localization_;
};

// The bound (env::OracleSearch): a team that knows the board.
class OraclePolicy : public TeamPolicy {
 public:
  std::string name() const override { return "oracle"; }
  void BeginEpisode(const env::State& state) override { oracle_.Reset(state); }
  void Act(const env::State& state, std::span<int> actions) override {
    oracle_.Act(state, actions);
  }

 private:
  env::OracleSearch oracle_;
};

}  // namespace locus::learner
