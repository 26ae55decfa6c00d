#include "learner/eval/evaluate.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "common/check.h"
#include "common/rng.h"
#include "env/belief.h"
#include "env/game.h"

namespace locus::learner {

using nlohmann::json;

void ScenarioSummary::Add(const env::EpisodeStats& stats) {
  ++episodes;
  successes += stats.success ? 1 : 0;
  total_length += stats.length;
  total_cost += static_cast<double>(stats.cost);
  total_return += stats.episode_return;
  if (stats.wrong_flag) {
    ++(stats.flagged == env::Scenario::kAbsent ? wrong_absent_flags : wrong_unreachable_flags);
  }
  timeouts += stats.timed_out ? 1 : 0;
}

json ScenarioSummary::ToJson() const {
  return {{"episodes", episodes},
          {"success_rate", success_rate()},
          {"mean_length", mean_length()},
          {"mean_cost", mean_cost()},
          {"mean_return", mean_return()},
          {"wrong_absent_flags", wrong_absent_flags},
          {"wrong_unreachable_flags", wrong_unreachable_flags},
          {"timeouts", timeouts}};
}

void EvalSummary::Add(const env::EpisodeStats& stats) {
  per_scenario[static_cast<int>(stats.scenario)].Add(stats);
  overall.Add(stats);
  env_steps += stats.length;
}

json EvalSummary::ToJson() const {
  json scenarios = json::object();
  for (int s = 0; s < env::kNumScenarios; ++s) {
    if (per_scenario[s].episodes == 0) continue;
    scenarios[std::string(env::ScenarioName(static_cast<env::Scenario>(s)))] =
        per_scenario[s].ToJson();
  }
  return {{"episodes", overall.episodes},
          {"env_steps", env_steps},
          {"overall", overall.ToJson()},
          {"scenarios", scenarios}};
}

StatusOr<config::EnvConfig> RestrictEnv(const config::EnvConfig& env,
                                        std::optional<env::Scenario> scenario,
                                        std::optional<double> strength) {
  config::EnvConfig out = env;
  // The world plays one scenario, or one strength; the agents' belief (env.assumed) keeps the
  // problem's weights and strengths, so that it does not know which (unless env.assumed
  // already says what it believes).
  config::AssumedPhysics& assumed = *out.mutable_assumed();
  if (scenario && !assumed.has_scenario_weights())
    *assumed.mutable_scenario_weights() = env.scenario_weights();
  if (strength && assumed.strength_values_size() == 0) {
    auto full = env::Game::Create(env);
    if (!full.ok()) return full.status();
    for (double s : env::BeliefStrengths(env, (*full)->strengths())) assumed.add_strength_values(s);
  }
  if (scenario) {
    auto* weights = out.mutable_scenario_weights();
    weights->set_reachable(*scenario == env::Scenario::kReachable ? 1.0 : 0.0);
    weights->set_unreachable(*scenario == env::Scenario::kUnreachable ? 1.0 : 0.0);
    weights->set_absent(*scenario == env::Scenario::kAbsent ? 1.0 : 0.0);
  }
  if (strength) {
    auto full = env::Game::Create(env);
    if (!full.ok()) return full.status();
    out.set_reading_ref_cpm((*full)->cpm_ref());
    out.clear_strength_range();
    out.clear_strength_values();
    out.add_strength_values(*strength);
  }
  return out;
}

namespace {

json CellJson(env::Cell c) { return json::array({c.x, c.y}); }

// One JSON Lines record per step; the episode's first record also carries the layout and the
// start of the episode.
void LogStep(std::ostream& out, int64_t episode, const env::State& state,
             const std::vector<env::Cell>& previous_cells, const std::vector<uint8_t>& masks,
             std::span<const int> actions) {
  const env::Board& board = state.board();
  const env::Game& game = state.game();
  json record = {{"episode", episode},
                 {"step", state.step()},
                 {"scenario", env::ScenarioName(board.scenario)},
                 {"grid", {game.height(), game.width()}},
                 {"cell_size_m", game.config().cell_size_m()},
                 {"source", board.has_source() ? CellJson(board.source) : json(nullptr)},
                 {"strength", board.strength}};
  if (state.step() == 1) {
    json obstacles = json::array();
    for (int y = 0; y < board.height; ++y)
      for (int x = 0; x < board.width; ++x)
        if (board.is_obstacle(x, y)) obstacles.push_back({x, y});
    record["obstacles"] = std::move(obstacles);
    record["episode_seed"] = std::to_string(state.stats().seed);  // string: 64-bit exact
  }
  json agents = json::array();
  for (int a = 0; a < state.num_agents(); ++a) {
    json mask = json::array();
    for (int k = 0; k < env::kNumActions; ++k) mask.push_back(masks[a * env::kNumActions + k]);
    agents.push_back({{"from", CellJson(previous_cells[a])},
                      {"action", actions[a]},
                      {"mask", std::move(mask)},
                      {"cell", CellJson(state.agent_cell(a))},
                      {"reading_cpm", state.last_reading(a)}});
  }
  record["agents"] = std::move(agents);
  record["reward"] = state.reward();
  record["done"] = state.done();
  record["terminal"] = state.terminal();
  record["timeout"] = state.timeout();
  if (state.done()) {
    record["success"] = state.success();
    if (state.wrong_flag()) record["wrong_flag"] = env::ScenarioName(state.flagged());
  }
  out << record.dump() << '\n';
}

}  // namespace

EvalSummary Evaluate(std::shared_ptr<const env::Game> game, TeamPolicy& policy,
                     const EvalOptions& options) {
  EvalSummary summary;
  env::State state(game);
  const int n = game->num_agents();
  std::vector<int> actions(n);
  std::vector<uint8_t> masks(static_cast<size_t>(n) * env::kNumActions);
  std::vector<env::Cell> previous(n);
  for (int64_t episode = 0; episode < options.episodes; ++episode) {
    state.Reset(DeriveSeed(options.seed, {static_cast<uint64_t>(episode)}));
    policy.BeginEpisode(state);
    while (!state.done()) {
      for (int a = 0; a < n; ++a) {
        previous[a] = state.agent_cell(a);
        state.LegalActionMask(
            a, std::span<uint8_t>(masks).subspan(a * env::kNumActions, env::kNumActions));
      }
      policy.Act(state, actions);
      for (int a = 0; a < n; ++a)
        LOCUS_CHECK_MSG(actions[a] >= 0 && actions[a] < env::kNumActions &&
                            masks[a * env::kNumActions + actions[a]] != 0,
                        "policy chose an out-of-range or masked action");
      state.ApplyActions(actions);
      if (options.episode_log)
        LogStep(*options.episode_log, episode, state, previous, masks, actions);
    }
    summary.Add(state.stats());
  }
  return summary;
}

nlohmann::json LocalizationStats::ToJson(double cell_size_m) const {
  if (errors_m.empty()) return nlohmann::json::object();
  std::vector<double> e = errors_m;
  std::sort(e.begin(), e.end());
  double sum = 0;
  int64_t close = 0;
  for (double x : e) {
    sum += x;
    close += x <= cell_size_m ? 1 : 0;
  }
  const size_t n = e.size();
  return {{"flags", n},
          {"mean_error_m", sum / static_cast<double>(n)},
          {"median_error_m", e[n / 2]},
          {"p90_error_m", e[std::min(n - 1, n * 9 / 10)]},
          {"within_one_cell", static_cast<double>(close) / static_cast<double>(n)}};
}

void BayesPolicy::Act(const env::State& state, std::span<int> actions) {
  search_.Act(state, actions);
  const int n = state.num_agents();
  const auto flags = std::count(actions.begin(), actions.end(), env::kActionFlagUnreachable);
  if (2 * flags <= n || state.scenario() != env::Scenario::kUnreachable) return;
  double x = 0, y = 0;
  if (!search_.belief().PocketMean(&x, &y)) return;
  const env::Board& board = state.board();
  const double cell = state.game().config().cell_size_m();
  localization_.errors_m.push_back(
      std::hypot((x - (board.source.x + 0.5)) * cell, (y - (board.source.y + 0.5)) * cell));
}

}  // namespace locus::learner
