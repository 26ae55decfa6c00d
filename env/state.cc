#include "env/state.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <fmt/format.h>

#include "common/check.h"
#include "env/belief.h"
#include "env/grid.h"

namespace locus::env {
State::State(std::shared_ptr<const Game> game) : game_(std::move(game)) {
  LOCUS_CHECK(game_ != nullptr);
  const int cells = game_->num_cells();
  const int nn = game_->window() * game_->window();
  agents_.resize(game_->num_agents());
  last_reading_.resize(game_->num_agents());
  agent_count_.resize(cells);
  visits_.resize(cells);
  visits_f_.resize(cells);
  readings_.resize(cells);
  layout_.resize(cells);
  lambda_cache_.resize(cells);
  agents_global_.resize(nn);
  visits_global_.resize(nn);
  readings_global_.resize(nn);
  source_global_.resize(nn);
  if (game_->config().observe_pockets() || game_->config().observe_source_belief()) {
    pockets_.resize(cells);
    pockets_global_.resize(nn);
  }
  if (game_->config().observe_source_belief()) {
    // The team's belief assumes the agents' model of the world (env.assumed), not the world.
    source_belief_.emplace(AssumedModel(game_->config()),
                           BeliefStrengths(game_->config(), game_->strengths()));
    belief_.resize(cells);
    belief_global_.resize(nn);
  }
  scratch_.resize(static_cast<size_t>(game_->window()) * game_->width());
  if (game_->config().readings_above_background()) {
    log_background_ = std::log1p(game_->config().background_cpm());
    inv_log_ref_ = 1.0 / (std::log1p(game_->cpm_ref()) - log_background_);
  } else {
    inv_log_ref_ = 1.0 / std::log1p(game_->cpm_ref());
  }
  moved_.resize(game_->num_agents());
  last_action_.resize(game_->num_agents());
  Reset(0);
}

void State::Reset(uint64_t episode_seed) {
  rng_.Seed(episode_seed);
  seed_ = episode_seed;
  game_->GenerateBoard(rng_, &board_, &generator_scratch_);
  StartEpisode();
}

Status State::ResetFromBoard(const Board& board, uint64_t reading_seed) {
  LOCUS_RETURN_IF_ERROR(game_->ValidateBoard(board));
  board_ = board;
  if (!board_.has_source()) board_.strength = 0.0;
  rng_.Seed(reading_seed);
  seed_ = reading_seed;
  StartEpisode();
  return Status::Ok();
}

void State::StartEpisode() {
  const int w = game_->width();
  const int cells = game_->num_cells();
  const int n = game_->window();
  step_ = 0;
  cost_ = 0;
  return_ = 0.0;
  reward_ = 0.0;
  terminal_ = timeout_ = success_ = wrong_flag_ = false;
  flagged_ = Scenario::kAbsent;
  std::fill(last_action_.begin(), last_action_.end(), -1);
  votes_absent_ = votes_unreachable_ = 0;
  std::fill(agent_count_.begin(), agent_count_.end(), 0);
  std::fill(visits_.begin(), visits_.end(), 0);
  std::fill(readings_.begin(), readings_.end(), 0.0f);
  std::fill(lambda_cache_.begin(), lambda_cache_.end(), -1.0);
  max_visits_ = 0;
  DrawAgentsMap(game_->config(), board_, seed_, agents_map_);
  for (int i = 0; i < cells; ++i) layout_[i] = agents_map_[i] ? 1.0f : 0.0f;
  for (int a = 0; a < num_agents(); ++a) {
    agents_[a] = board_.agents[a];
    ++agent_count_[Index(agents_[a])];
  }
  std::fill(source_global_.begin(), source_global_.end(), 0.0f);
  if (board_.has_source()) {
    const Cell s = board_.source;
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j)
        source_global_[i * n + j] = game_->row_weight(i, s.y) * game_->col_weight(j, s.x);
    if (board_.scenario == Scenario::kReachable) {
      BfsDistances(GridView(game_->height(), w, board_.obstacle), s, source_dist_, bfs_queue_);
    }
  }
  if (!pockets_.empty()) {
    const GridView grid(game_->height(), w, agents_map_);
    PocketMap(grid, pockets_, generator_scratch_.label, generator_scratch_.sizes,
              generator_scratch_.stack);
    Downsample(pockets_, 1.0f, pockets_global_.data());
  }
  if (source_belief_) source_belief_->Reset(agents_map_, pockets_);
  // The agents take a first reading where they start, so the first observation has data.
  TakeReadings();
  min_dist_ = MinDistance();
  UpdateGlobalMaps();
}

double State::MeanReading(Cell cell) const {
  double& cached = lambda_cache_[Index(cell)];
  if (cached >= 0.0) return cached;
  const auto& cfg = game_->config();
  double lambda = cfg.background_cpm();
  if (board_.has_source()) {
    const GridView grid(game_->height(), game_->width(), board_.obstacle);
    lambda += board_.strength * SourceGain(cfg, grid, cell, board_.source);
  }
  cached = lambda;
  return lambda;
}

void State::TakeReadings(const uint8_t* moved) {
  const bool idle_visits = moved == nullptr || game_->config().count_idle_visits();
  for (int a = 0; a < num_agents(); ++a) {
    const Cell c = agents_[a];
    const int64_t cpm = rng_.Poisson(MeanReading(c));
    last_reading_[a] = cpm;
    if (source_belief_) source_belief_->AddReading(c, cpm);
    const int i = Index(c);
    const double level = (std::log1p(static_cast<double>(cpm)) - log_background_) * inv_log_ref_;
    readings_[i] = static_cast<float>(std::clamp(level, 0.0, 1.0));
    if (idle_visits || moved[a]) max_visits_ = std::max(max_visits_, ++visits_[i]);
  }
}

double State::MinDistance() const {
  double best = 0.0;
  if (board_.scenario == Scenario::kAbsent) return best;
  best = 1e300;
  for (int a = 0; a < num_agents(); ++a) {
    const Cell c = agents_[a];
    const double d = board_.scenario == Scenario::kReachable
                         ? static_cast<double>(source_dist_[Index(c)])
                         : std::hypot(c.x - board_.source.x, c.y - board_.source.y);
    best = std::min(best, d);
  }
  return best;
}

void State::Downsample(std::span<const float> map, float scale, float* out) {
  const int n = game_->window(), w = game_->width();
  for (int i = 0; i < n; ++i) {
    float* row = scratch_.data() + static_cast<size_t>(i) * w;
    std::fill(row, row + w, 0.0f);
    const auto [y0, y1] = game_->row_taps(i);
    for (int y = y0; y < y1; ++y) {
      const float wy = game_->row_weight(i, y);
      const float* src = map.data() + static_cast<size_t>(y) * w;
      for (int x = 0; x < w; ++x) row[x] += wy * src[x];
    }
  }
  for (int i = 0; i < n; ++i) {
    const float* row = scratch_.data() + static_cast<size_t>(i) * w;
    for (int j = 0; j < n; ++j) {
      const auto [x0, x1] = game_->col_taps(j);
      float acc = 0.0f;
      for (int x = x0; x < x1; ++x) acc += game_->col_weight(j, x) * row[x];
      out[i * n + j] = acc * scale;
    }
  }
}

void State::UpdateGlobalMaps() {
  const int n = game_->window();
  const int cells = game_->num_cells();
  for (int i = 0; i < cells; ++i) visits_f_[i] = static_cast<float>(visits_[i]);
  Downsample(visits_f_, max_visits_ > 0 ? 1.0f / static_cast<float>(max_visits_) : 0.0f,
             visits_global_.data());
  Downsample(readings_, 1.0f, readings_global_.data());
  // The agent-count map is a sum of one-hot maps, so its resample is a sum of outer products.
  std::fill(agents_global_.begin(), agents_global_.end(), 0.0f);
  for (int a = 0; a < num_agents(); ++a) {
    const Cell c = agents_[a];
    for (int i = 0; i < n; ++i) {
      const float wy = game_->row_weight(i, c.y);
      if (wy == 0.0f) continue;
      for (int j = 0; j < n; ++j) agents_global_[i * n + j] += wy * game_->col_weight(j, c.x);
    }
  }
  if (source_belief_) UpdateBelief();
}

bool State::IsLegal(int agent, int action) const {
  if (action < 0 || action >= kNumActions) return false;
  if (action < kNumMoves) {
    const Cell c = agents_[agent];
    return GridView(game_->height(), game_->width(), board_.obstacle).CanMove(c.x, c.y, action);
  }
  if (action == kActionIdle) return true;
  return game_->config().flag_actions();
}

void State::LegalActionMask(int agent, std::span<uint8_t> out) const {
  LOCUS_CHECK(out.size() >= static_cast<size_t>(kNumActions));
  const Cell c = agents_[agent];
  const GridView grid(game_->height(), game_->width(), board_.obstacle);
  for (int m = 0; m < kNumMoves; ++m) out[m] = grid.CanMove(c.x, c.y, m) ? 1 : 0;
  out[kActionIdle] = 1;
  const uint8_t flags = game_->config().flag_actions() ? 1 : 0;
  out[kActionFlagNoTarget] = flags;
  out[kActionFlagUnreachable] = flags;
}

Status State::CheckActions(std::span<const int> actions) const {
  if (done()) return FailedPrecondition("the episode has ended: reset it before the next step");
  if (actions.size() != static_cast<size_t>(num_agents()))
    return InvalidArgument(
        fmt::format("{} actions given, one per agent expected ({})", actions.size(), num_agents()));
  for (int a = 0; a < num_agents(); ++a) {
    if (IsLegal(a, actions[a])) continue;
    std::string legal;
    for (int i = 0; i < kNumActions; ++i)
      if (IsLegal(a, i)) legal += fmt::format("{}{}", legal.empty() ? "" : " ", i);
    return InvalidArgument(
        fmt::format("agent {}: action {} is not legal here (legal: {})", a, actions[a], legal));
  }
  return Status::Ok();
}

void State::ApplyActions(std::span<const int> actions) {
  LOCUS_CHECK(!done());
  LOCUS_CHECK(actions.size() == static_cast<size_t>(num_agents()));
  const int n_agents = num_agents();
  int moved = 0, votes_absent = 0, votes_unreachable = 0;
  for (int a = 0; a < n_agents; ++a) {
    const int action = actions[a];
    LOCUS_CHECK_MSG(IsLegal(a, action), "illegal (masked) action");
    moved_[a] = action < kNumMoves ? 1 : 0;
    if (action < kNumMoves) {
      --agent_count_[Index(agents_[a])];
      agents_[a].x += kMoveDx[action];
      agents_[a].y += kMoveDy[action];
      ++agent_count_[Index(agents_[a])];
      ++moved;
    } else if (action == kActionFlagNoTarget) {
      ++votes_absent;
    } else if (action == kActionFlagUnreachable) {
      ++votes_unreachable;
    }
    last_action_[a] = action;
  }
  votes_absent_ = votes_absent;
  votes_unreachable_ = votes_unreachable;
  ++step_;
  cost_ += moved;
  TakeReadings(moved_.data());

  bool wrong_flag = false;
  if (2 * votes_absent > n_agents) {
    (board_.scenario == Scenario::kAbsent ? success_ : wrong_flag) = true;
    flagged_ = Scenario::kAbsent;
  } else if (2 * votes_unreachable > n_agents) {
    (board_.scenario == Scenario::kUnreachable ? success_ : wrong_flag) = true;
    flagged_ = Scenario::kUnreachable;
  }
  wrong_flag_ = wrong_flag;
  if (!wrong_flag && board_.scenario == Scenario::kReachable) {
    for (int a = 0; a < n_agents; ++a)
      if (agents_[a] == board_.source) success_ = true;
  }

  const double previous = min_dist_;
  min_dist_ = MinDistance();
  if (wrong_flag) {
    reward_ = -game_->config().wrong_flag_penalty();
  } else {
    const bool closer = board_.scenario != Scenario::kAbsent && min_dist_ < previous;
    reward_ = -static_cast<double>(moved) + (closer ? 1.0 : -1.0);
  }
  return_ += reward_;
  terminal_ = wrong_flag || success_;
  timeout_ = !terminal_ && step_ >= game_->max_steps();
  UpdateGlobalMaps();
}

void State::WriteActorChannels(int agent, float* out) const {
  const int n = game_->window(), r = n / 2, nn = n * n;
  const int w = game_->width(), h = game_->height();
  const Cell c = agents_[agent];
  const int others = num_agents() - 1;
  const float team_scale = others > 0 ? 1.0f / static_cast<float>(others) : 0.0f;
  const float visit_scale = max_visits_ > 0 ? 1.0f / static_cast<float>(max_visits_) : 0.0f;
  float* loc_local = out + kLocLocal * nn;
  float* loc_global = out + kLocGlobal * nn;
  float* team_local = out + kTeamLocal * nn;
  float* team_global = out + kTeamGlobal * nn;
  float* visits_local = out + kVisitsLocal * nn;
  float* visits_global = out + kVisitsGlobal * nn;
  float* readings_local = out + kReadingsLocal * nn;
  float* readings_global = out + kReadingsGlobal * nn;
  float* layout_local = out + kLayoutLocal * nn;

  std::fill(loc_local, loc_local + nn, 0.0f);
  loc_local[r * n + r] = 1.0f;
  const int own = Index(c);
  for (int a = 0; a < n; ++a) {
    const int y = c.y - r + a;
    for (int b = 0; b < n; ++b) {
      const int x = c.x - r + b;
      const int k = a * n + b;
      if (y < 0 || y >= h || x < 0 || x >= w) {
        team_local[k] = visits_local[k] = readings_local[k] = 0.0f;
        layout_local[k] = 1.0f;
        continue;
      }
      const int i = y * w + x;
      team_local[k] = static_cast<float>(agent_count_[i] - (i == own ? 1 : 0)) * team_scale;
      visits_local[k] = static_cast<float>(visits_[i]) * visit_scale;
      readings_local[k] = readings_[i];
      layout_local[k] = layout_[i];
    }
  }
  for (int i = 0; i < n; ++i) {
    const float wy = game_->row_weight(i, c.y);
    for (int j = 0; j < n; ++j) {
      const int k = i * n + j;
      const float self = wy * game_->col_weight(j, c.x);
      loc_global[k] = self;
      // Clamp: float rounding may leave a tiny negative when the agent is alone in a cell.
      team_global[k] = std::max(0.0f, (agents_global_[k] - self) * team_scale);
    }
  }
  std::copy(visits_global_.begin(), visits_global_.end(), visits_global);
  std::copy(readings_global_.begin(), readings_global_.end(), readings_global);
  float* plane = out + kActorChannels * nn;
  if (game_->config().observe_pockets()) {
    WritePocketChannels(c, plane);
    plane += kPocketChannels * nn;
  }
  const auto fill = [&](float value) {
    std::fill(plane, plane + nn, value);
    plane += nn;
  };
  if (game_->config().observe_team_flags()) {
    // The teammates' flags: this agent's own last action is not counted.
    const int own_absent = last_action_[agent] == kActionFlagNoTarget ? 1 : 0;
    const int own_unreachable = last_action_[agent] == kActionFlagUnreachable ? 1 : 0;
    fill(static_cast<float>(votes_absent_ - own_absent) * team_scale);
    fill(static_cast<float>(votes_unreachable_ - own_unreachable) * team_scale);
  }
  if (game_->config().observe_time())
    fill(static_cast<float>(step_) / static_cast<float>(game_->max_steps()));
  if (game_->config().observe_team_reading()) {
    // The strongest latest reading of a teammate: the level its cell holds now (it read there
    // this step; two agents on one cell read the same level).
    float best = 0.0f;
    for (int b = 0; b < num_agents(); ++b)
      if (b != agent) best = std::max(best, readings_[Index(agents_[b])]);
    fill(best);
  }
  if (source_belief_) WriteBeliefChannels(c, plane);
}

void State::UpdateBelief() {
  SourceBelief& b = *source_belief_;
  b.Update(visits_);
  if (!b.any()) {  // no hypothesis has weight: nothing to believe
    std::fill(belief_.begin(), belief_.end(), 0.0f);
    std::fill(belief_global_.begin(), belief_global_.end(), 0.0f);
    belief_absent_ = belief_unreachable_ = 0.0f;
    return;
  }
  constexpr double kNone = -std::numeric_limits<double>::infinity();
  const std::span<const double> post = b.log_posterior();
  for (size_t i = 0; i < post.size(); ++i)
    // The map's shape whatever the mass of "no source": scaled to its own peak.
    belief_[i] = post[i] == kNone ? 0.0f : static_cast<float>(std::exp(post[i] - b.best_cell()));
  belief_absent_ = static_cast<float>(b.p_absent());
  belief_unreachable_ = static_cast<float>(b.p_unreachable());
  Downsample(belief_, 1.0f, belief_global_.data());
}

void State::WriteWindow(Cell c, std::span<const float> map, float* out) const {
  const int n = game_->window(), r = n / 2;
  const int w = game_->width(), h = game_->height();
  for (int a = 0; a < n; ++a) {
    const int y = c.y - r + a;
    for (int b = 0; b < n; ++b) {
      const int x = c.x - r + b;
      const bool on_grid = y >= 0 && y < h && x >= 0 && x < w;
      out[a * n + b] = on_grid ? map[y * w + x] : 0.0f;
    }
  }
}

void State::WriteBeliefChannels(Cell c, float* out) const {
  const int nn = game_->window() * game_->window();
  WriteWindow(c, belief_, out);
  std::copy(belief_global_.begin(), belief_global_.end(), out + nn);
  std::fill(out + 2 * nn, out + 3 * nn, belief_absent_);
  std::fill(out + 3 * nn, out + 4 * nn, belief_unreachable_);
}

void State::WritePocketChannels(Cell c, float* out) const {
  WriteWindow(c, pockets_, out);
  std::copy(pockets_global_.begin(), pockets_global_.end(),
            out + game_->window() * game_->window());
}

void State::ObservationTensor(int agent, std::span<float> out) const {
  LOCUS_CHECK(agent >= 0 && agent < num_agents());
  LOCUS_CHECK(out.size() == static_cast<size_t>(game_->actor_obs_size()));
  WriteActorChannels(agent, out.data());
}

void State::CriticObservationTensor(int agent, std::span<float> out) const {
  LOCUS_CHECK(agent >= 0 && agent < num_agents());
  LOCUS_CHECK(out.size() == static_cast<size_t>(game_->critic_obs_size()));
  WriteActorChannels(agent, out.data());
  const int n = game_->window(), r = n / 2, nn = n * n;
  // After the actor's channels (Game::ActorChannels).
  float* source_local = out.data() + game_->actor_channels() * nn;
  float* source_global = source_local + nn;
  std::fill(source_local, source_local + nn, 0.0f);
  if (board_.has_source()) {
    const int a = board_.source.y - agents_[agent].y + r;
    const int b = board_.source.x - agents_[agent].x + r;
    if (a >= 0 && a < n && b >= 0 && b < n) source_local[a * n + b] = 1.0f;
  }
  std::copy(source_global_.begin(), source_global_.end(), source_global);
  if (!game_->config().critic_state_channels()) return;
  float* plane = source_global + nn;
  const auto fill = [&](float value) {
    std::fill(plane, plane + nn, value);
    plane += nn;
  };
  fill(static_cast<float>(min_dist_ / (game_->height() + game_->width())));
  fill(static_cast<float>(step_) / static_cast<float>(game_->max_steps()));
  fill(board_.scenario == Scenario::kReachable ? 1.0f : 0.0f);
  fill(board_.scenario == Scenario::kUnreachable ? 1.0f : 0.0f);
}

void State::LayoutTensor(std::span<float> out) const {
  LOCUS_CHECK(out.size() == layout_.size());
  std::copy(layout_.begin(), layout_.end(), out.begin());
}

void State::FullMaps(int agent, std::span<float> out) const {
  const int cells = game_->num_cells();
  LOCUS_CHECK(out.size() == static_cast<size_t>(5 * cells));
  const int own = Index(agents_[agent]);
  const int others = num_agents() - 1;
  for (int i = 0; i < cells; ++i) {
    out[i] = i == own ? 1.0f : 0.0f;
    out[cells + i] =
        others > 0 ? static_cast<float>(agent_count_[i] - (i == own ? 1 : 0)) / others : 0.0f;
    out[2 * cells + i] = max_visits_ > 0 ? static_cast<float>(visits_[i]) / max_visits_ : 0.0f;
    out[3 * cells + i] = readings_[i];
    out[4 * cells + i] = layout_[i];
  }
}

EpisodeStats State::stats() const {
  EpisodeStats s;
  s.scenario = board_.scenario;
  s.strength = board_.strength;
  s.length = step_;
  s.cost = cost_;
  s.episode_return = return_;
  s.success = success_;
  s.timed_out = timeout_;
  s.wrong_flag = wrong_flag_;
  s.flagged = flagged_;
  s.seed = seed_;
  return s;
}

std::string State::ToAscii() const {
  const int w = game_->width(), h = game_->height();
  std::string out;
  out.reserve(static_cast<size_t>(h) * (w + 1));
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const Cell c{x, y};
      char ch = board_.obstacle[Index(c)] ? '#' : '.';
      if (board_.has_source() && c == board_.source) ch = 'S';
      const int count = agent_count_[Index(c)];
      if (count > 1) {
        ch = '+';
      } else if (count == 1) {
        if (ch == 'S') {
          ch = '*';
        } else {
          for (int a = 0; a < num_agents(); ++a)
            if (agents_[a] == c)
              ch = a < 10 ? static_cast<char>('0' + a) : static_cast<char>('a' + a - 10);
        }
      }
      out.push_back(ch);
    }
    out.push_back('\n');
  }
  return out;
}

}  // namespace locus::env
