#include "env/game.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "common/check.h"
#include "common/config.h"
#include "env/grid.h"

namespace locus::env {

std::string_view ScenarioName(Scenario scenario) {
  switch (scenario) {
    case Scenario::kReachable:
      return "reachable";
    case Scenario::kUnreachable:
      return "unreachable";
    case Scenario::kAbsent:
      return "absent";
  }
  return "unknown";
}

bool ParseScenario(std::string_view name, Scenario* out) {
  for (int s = 0; s < kNumScenarios; ++s) {
    if (name == ScenarioName(static_cast<Scenario>(s))) {
      *out = static_cast<Scenario>(s);
      return true;
    }
  }
  return false;
}

std::vector<float> ResampleWeights(int in, int out, config::Downsample filter) {
  const double scale = static_cast<double>(in) / out;
  const double support =
      (filter == config::BILINEAR_ANTIALIAS && scale > 1.0) ? scale : 1.0;  // filter radius
  std::vector<float> weights(static_cast<size_t>(in) * out, 0.0f);
  for (int o = 0; o < out; ++o) {
    const double center = (o + 0.5) * scale;  // input coordinates; cell i spans [i, i+1)
    double total = 0.0;
    std::vector<double> row(in, 0.0);
    for (int i = 0; i < in; ++i) {
      const double t = std::fabs(i + 0.5 - center) / support;
      row[i] = std::max(0.0, 1.0 - t);
      total += row[i];
    }
    LOCUS_CHECK(total > 0.0);
    for (int i = 0; i < in; ++i) weights[o * in + i] = static_cast<float>(row[i] / total);
  }
  return weights;
}

namespace {
std::vector<std::pair<int, int>> Taps(const std::vector<float>& weights, int in, int out) {
  std::vector<std::pair<int, int>> taps(out);
  for (int o = 0; o < out; ++o) {
    int begin = in, end = 0;
    for (int i = 0; i < in; ++i) {
      if (weights[o * in + i] != 0.0f) {
        begin = std::min(begin, i);
        end = i + 1;
      }
    }
    taps[o] = {begin, end};
  }
  return taps;
}
}  // namespace

Game::Game(const config::EnvConfig& config) : config_(config) {
  if (config_.strength_values_size() > 0) {
    strengths_.assign(config_.strength_values().begin(), config_.strength_values().end());
  } else if (!config_.has_strength_range()) {
    strengths_ = {1e8, 5e8, 1e9};  // the paper's grid (config.proto documents this default)
  }
  const double max_strength = config_.has_strength_range()
                                  ? config_.strength_range().max()
                                  : *std::max_element(strengths_.begin(), strengths_.end());
  const double d_min = config_.min_distance_m();
  cpm_ref_ = config_.reading_ref_cpm() > 0.0
                 ? config_.reading_ref_cpm()
                 : config_.background_cpm() + config_.detector_k() * max_strength / (d_min * d_min);
  const auto& w = config_.scenario_weights();
  scenario_weights_ = {w.reachable(), w.unreachable(), w.absent()};
  row_weights_ = ResampleWeights(height(), window(), config_.downsample());
  col_weights_ = ResampleWeights(width(), window(), config_.downsample());
  row_taps_ = Taps(row_weights_, height(), window());
  col_taps_ = Taps(col_weights_, width(), window());
}

StatusOr<std::shared_ptr<const Game>> Game::CreateStage(const config::LocusConfig& config,
                                                        int stage) {
  auto full = Create(config.env());
  if (!full.ok() || stage >= config.train().curriculum_size()) return full;
  config::EnvConfig env = CurriculumEnv(config, stage);
  env.set_reading_ref_cpm((*full)->cpm_ref());
  return Create(env);
}

std::vector<std::string> Game::ActorChannelNames(const config::EnvConfig& config) {
  std::vector<std::string> names = {"loc_local",      "loc_global",      "team_local",
                                    "team_global",    "visits_local",    "visits_global",
                                    "readings_local", "readings_global", "layout_local"};
  if (config.observe_pockets()) names.insert(names.end(), {"pockets_local", "pockets_global"});
  if (config.observe_team_flags())
    names.insert(names.end(), {"flags_no_target", "flags_unreachable"});
  if (config.observe_time()) names.push_back("time");
  if (config.observe_team_reading()) names.push_back("team_best_reading");
  if (config.observe_source_belief())
    names.insert(names.end(),
                 {"belief_local", "belief_global", "belief_absent", "belief_unreachable"});
  LOCUS_CHECK(names.size() == static_cast<size_t>(ActorChannels(config)));
  return names;
}

void Game::MaskFlagsByBelief(const config::EnvConfig& config, const float* obs, uint8_t* mask,
                             double threshold) {
  if (threshold <= 0.0 || !config.observe_source_belief()) return;
  // The belief's two constant planes are the actor's last channels (ActorChannelNames).
  const int nn = config.window() * config.window(), channels = ActorChannels(config);
  if (obs[static_cast<size_t>(channels - 2) * nn] < threshold) mask[kActionFlagNoTarget] = 0;
  if (obs[static_cast<size_t>(channels - 1) * nn] < threshold) mask[kActionFlagUnreachable] = 0;
}

std::vector<std::string> Game::CriticChannelNames(const config::EnvConfig& config) {
  std::vector<std::string> names = ActorChannelNames(config);
  names.insert(names.end(), {"source_local", "source_global"});
  if (config.critic_state_channels())
    names.insert(names.end(),
                 {"state_distance", "state_time", "state_reachable", "state_unreachable"});
  LOCUS_CHECK(names.size() == static_cast<size_t>(CriticChannels(config)));
  return names;
}

StatusOr<std::shared_ptr<const Game>> Game::Create(const config::EnvConfig& config) {
  LOCUS_RETURN_IF_ERROR(ValidateEnvConfig(config));
  return std::shared_ptr<const Game>(new Game(config));
}

void Game::AddObstaclePiece(Rng& rng, const Area& area, std::vector<uint8_t>& obstacle) const {
  // Drawn in the area's own coordinates.
  const int h = area.height, w = area.width;
  auto set = [&](int x, int y) {
    if (x >= 0 && y >= 0 && x < w && y < h) obstacle[(area.y0 + y) * width() + area.x0 + x] = 1;
  };
  const double kind = rng.Uniform();
  if (kind < 0.5) {
    // A straight wall, sometimes with a one-cell opening.
    const bool horizontal = rng.Bernoulli(0.5);
    const int span = horizontal ? w : h;
    const int length = static_cast<int>(rng.UniformInt(3, std::max(3, span / 2)));
    const int x0 = static_cast<int>(rng.UniformInt(0, w - 1));
    const int y0 = static_cast<int>(rng.UniformInt(0, h - 1));
    const int gap =
        (length >= 5 && rng.Bernoulli(0.5)) ? static_cast<int>(rng.UniformInt(1, length - 2)) : -1;
    for (int i = 0; i < length; ++i) {
      if (i == gap) continue;
      horizontal ? set(x0 + i, y0) : set(x0, y0 + i);
    }
  } else if (kind < 0.75) {
    // A solid block.
    const int bw = static_cast<int>(rng.UniformInt(1, 3));
    const int bh = static_cast<int>(rng.UniformInt(1, 3));
    const int x0 = static_cast<int>(rng.UniformInt(0, w - bw));
    const int y0 = static_cast<int>(rng.UniformInt(0, h - bh));
    for (int y = y0; y < y0 + bh; ++y)
      for (int x = x0; x < x0 + bw; ++x) set(x, y);
  } else {
    // A hollow room (rectangle outline) with a one-cell door in one side.
    const int rw = static_cast<int>(rng.UniformInt(4, std::min(8, w)));
    const int rh = static_cast<int>(rng.UniformInt(4, std::min(8, h)));
    const int x0 = static_cast<int>(rng.UniformInt(0, w - rw));
    const int y0 = static_cast<int>(rng.UniformInt(0, h - rh));
    const int side = static_cast<int>(rng.UniformInt(0, 3));
    const int door = side < 2 ? static_cast<int>(rng.UniformInt(1, rw - 2))
                              : static_cast<int>(rng.UniformInt(1, rh - 2));
    for (int i = 0; i < rw; ++i) {
      if (!(side == 0 && i == door)) set(x0 + i, y0);
      if (!(side == 1 && i == door)) set(x0 + i, y0 + rh - 1);
    }
    for (int j = 1; j < rh - 1; ++j) {
      if (!(side == 2 && j == door)) set(x0, y0 + j);
      if (!(side == 3 && j == door)) set(x0 + rw - 1, y0 + j);
    }
  }
}

void Game::GenerateBoard(Rng& rng, Board* out, Scratch* scratch) const {
  const int h = height(), w = width(), n = num_cells();
  Board& board = *out;
  board.height = h;
  board.width = w;
  board.scenario = static_cast<Scenario>(rng.Categorical(scenario_weights_));
  board.strength = 0.0;
  board.source = {};
  if (board.has_source()) {
    board.strength = config_.has_strength_range()
                         ? std::exp(rng.Uniform(std::log(config_.strength_range().min()),
                                                std::log(config_.strength_range().max())))
                         : strengths_[rng.UniformInt(strengths_.size())];
  }
  std::vector<int>& label = scratch->label;
  std::vector<int>& sizes = scratch->sizes;
  std::vector<int>& candidates = scratch->candidates;
  candidates.reserve(n);
  const Area area = PlayableArea();
  for (int attempt = 0;; ++attempt) {
    LOCUS_CHECK_MSG(attempt < 1000, "board generator failed to find a valid layout");
    board.obstacle.assign(n, 0);
    if (area.width < w || area.height < h) {
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
          if (!area.contains(x, y)) board.obstacle[y * w + x] = 1;
    }
    // Fewer pieces on retries so that a crowded draw cannot loop forever.
    const int max_pieces = attempt < 50 ? config_.max_obstacles() : 0;
    const int pieces = static_cast<int>(rng.UniformInt(0, max_pieces));
    for (int i = 0; i < pieces; ++i) AddObstaclePiece(rng, area, board.obstacle);

    int enclosure_x0 = -1, enclosure_y0 = -1, inner_w = 0, inner_h = 0;
    if (config_.has_decoy_enclosures()) {
      if (!AddEnclosures(rng, area, board)) continue;  // no room for the rings: draw again
    } else if (board.scenario == Scenario::kUnreachable) {
      const int max_inner = config_.max_enclosure_interior();
      inner_w = static_cast<int>(rng.UniformInt(1, max_inner));
      inner_h = static_cast<int>(rng.UniformInt(1, max_inner));
      enclosure_x0 = area.x0 + static_cast<int>(rng.UniformInt(0, area.width - inner_w - 2));
      enclosure_y0 = area.y0 + static_cast<int>(rng.UniformInt(0, area.height - inner_h - 2));
      for (int y = enclosure_y0; y < enclosure_y0 + inner_h + 2; ++y) {
        for (int x = enclosure_x0; x < enclosure_x0 + inner_w + 2; ++x) {
          const bool ring = y == enclosure_y0 || y == enclosure_y0 + inner_h + 1 ||
                            x == enclosure_x0 || x == enclosure_x0 + inner_w + 1;
          board.obstacle[y * w + x] = ring ? 1 : 0;
        }
      }
      board.source = {enclosure_x0 + 1 + static_cast<int>(rng.UniformInt(inner_w)),
                      enclosure_y0 + 1 + static_cast<int>(rng.UniformInt(inner_h))};
    }

    const GridView grid(h, w, board.obstacle);
    ConnectedComponents(grid, label, sizes, scratch->stack);
    // The largest region outside the enclosure (its interior is a region of its own).
    int best = -1;
    for (int c = 0; c < static_cast<int>(sizes.size()); ++c) {
      if (board.scenario == Scenario::kUnreachable &&
          c == label[board.source.y * w + board.source.x])
        continue;
      if (best < 0 || sizes[c] > sizes[best]) best = c;
    }
    // Keep the play area a real area: at least a quarter of it and room for the team.
    if (best < 0 || sizes[best] < std::max(area.width * area.height / 4, 2)) continue;
    candidates.clear();
    for (int i = 0; i < n; ++i)
      if (label[i] == best) candidates.push_back(i);
    if (board.scenario == Scenario::kReachable) {
      const int s = candidates[rng.UniformInt(candidates.size())];
      board.source = {s % w, s / w};
      candidates.erase(std::find(candidates.begin(), candidates.end(), s));
    }
    // Distinct start cells when the region has room (agents may share cells later).
    board.agents.clear();
    for (int a = 0; a < num_agents(); ++a) {
      const size_t pick = rng.UniformInt(candidates.size());
      const int cell = candidates[pick];
      board.agents.push_back({cell % w, cell / w});
      if (candidates.size() > 1) {
        candidates[pick] = candidates.back();
        candidates.pop_back();
      }
    }
    return;
  }
}

bool Game::AddEnclosures(Rng& rng, const Area& area, Board& board) const {
  const config::CountRange& range = config_.decoy_enclosures();
  const int count = static_cast<int>(rng.UniformInt(range.min(), range.max()));
  const int max_inner = config_.max_enclosure_interior(), w = width();
  struct Box {
    int x0, y0, x1, y1;  // the ring's cells: [x0, x1) x [y0, y1)
  };
  std::vector<Box> rings;
  for (int r = 0; r < count; ++r) {
    bool placed = false;
    for (int attempt = 0; attempt < 100 && !placed; ++attempt) {
      const int inner_w = static_cast<int>(rng.UniformInt(1, max_inner));
      const int inner_h = static_cast<int>(rng.UniformInt(1, max_inner));
      const int x0 = area.x0 + static_cast<int>(rng.UniformInt(0, area.width - inner_w - 2));
      const int y0 = area.y0 + static_cast<int>(rng.UniformInt(0, area.height - inner_h - 2));
      const Box box{x0, y0, x0 + inner_w + 2, y0 + inner_h + 2};
      placed = std::none_of(rings.begin(), rings.end(), [&](const Box& o) {
        return box.x0 < o.x1 && o.x0 < box.x1 && box.y0 < o.y1 && o.y0 < box.y1;
      });
      if (placed) rings.push_back(box);
    }
    if (!placed) return false;
  }
  for (const Box& b : rings)
    for (int y = b.y0; y < b.y1; ++y)
      for (int x = b.x0; x < b.x1; ++x) {
        const bool ring = y == b.y0 || y == b.y1 - 1 || x == b.x0 || x == b.x1 - 1;
        board.obstacle[y * w + x] = ring ? 1 : 0;
      }
  if (board.scenario == Scenario::kUnreachable) {
    const Box& b = rings[rng.UniformInt(rings.size())];
    board.source = {b.x0 + 1 + static_cast<int>(rng.UniformInt(b.x1 - b.x0 - 2)),
                    b.y0 + 1 + static_cast<int>(rng.UniformInt(b.y1 - b.y0 - 2))};
  }
  return true;
}

Game::Area Game::PlayableArea() const {
  const int side = config_.playable_size();
  if (side <= 0) return {0, 0, width(), height()};
  return {(width() - side) / 2, (height() - side) / 2, side, side};
}

Status Game::ValidateBoard(const Board& board) const {
  const int h = height(), w = width();
  if (board.height != h || board.width != w)
    return InvalidArgument(
        fmt::format("board is {} x {}, the game is {} x {}", board.height, board.width, h, w));
  if (static_cast<int>(board.obstacle.size()) != h * w)
    return InvalidArgument(
        fmt::format("board has {} obstacle cells, expected {}", board.obstacle.size(), h * w));
  if (static_cast<int>(board.agents.size()) != num_agents())
    return InvalidArgument(
        fmt::format("board has {} agents, the game has {}", board.agents.size(), num_agents()));
  const GridView grid(h, w, board.obstacle);
  for (size_t a = 0; a < board.agents.size(); ++a) {
    const Cell c = board.agents[a];
    if (!grid.inside(c.x, c.y) || grid.blocked(c.x, c.y))
      return InvalidArgument(fmt::format(
          "agent {} starts at ({}, {}), which is off the grid or an obstacle", a, c.x, c.y));
  }
  if (!board.has_source()) return Status::Ok();
  if (!std::isfinite(board.strength) || board.strength <= 0)
    return InvalidArgument(fmt::format("source strength {} must be > 0", board.strength));
  const Cell s = board.source;
  if (!grid.inside(s.x, s.y) || grid.blocked(s.x, s.y))
    return InvalidArgument(
        fmt::format("source at ({}, {}) is off the grid or an obstacle", s.x, s.y));
  std::vector<int> dist, queue;
  BfsDistances(grid, s, dist, queue);
  for (size_t a = 0; a < board.agents.size(); ++a) {
    const bool reachable = dist[board.agents[a].y * w + board.agents[a].x] != kUnreachable;
    if (board.scenario == Scenario::kReachable && !reachable)
      return InvalidArgument(fmt::format("reachable board: agent {} cannot reach the source", a));
    if (board.scenario == Scenario::kUnreachable && reachable)
      return InvalidArgument(fmt::format("unreachable board: agent {} can reach the source", a));
  }
  return Status::Ok();
}

StatusOr<config::EnvConfig> ObservedAs(const config::EnvConfig& problem,
                                       const config::EnvConfig& policy) {
  auto trained = Game::Create(policy);
  if (!trained.ok()) return trained.status();
  config::EnvConfig out = problem;
  out.set_reading_ref_cpm((*trained)->cpm_ref());
  out.set_downsample(policy.downsample());
  out.set_observe_pockets(policy.observe_pockets());
  out.set_readings_above_background(policy.readings_above_background());
  out.set_count_idle_visits(policy.count_idle_visits());
  out.set_critic_state_channels(policy.critic_state_channels());
  out.set_observe_team_flags(policy.observe_team_flags());
  out.set_observe_time(policy.observe_time());
  out.set_observe_team_reading(policy.observe_team_reading());
  out.set_observe_source_belief(policy.observe_source_belief());
  return out;
}

}  // namespace locus::env
