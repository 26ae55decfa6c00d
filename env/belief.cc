#include "env/belief.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "common/check.h"
#include "common/rng.h"

namespace locus::env {

double SourceGain(const config::EnvConfig& cfg, const GridView& grid, Cell reader, Cell source) {
  const double d = cfg.cell_size_m() * std::hypot(reader.x - source.x, reader.y - source.y);
  const double r = std::max(d, cfg.min_distance_m());
  return cfg.detector_k() *
         std::exp(-cfg.attenuation_mu() * ObstaclesOnSegment(grid, reader, source)) / (r * r);
}

config::EnvConfig AssumedModel(const config::EnvConfig& world) {
  config::EnvConfig model = world;
  if (!world.has_assumed()) return model;
  const config::AssumedPhysics& a = world.assumed();
  if (a.has_attenuation_mu()) model.set_attenuation_mu(a.attenuation_mu());
  if (a.has_detector_k()) model.set_detector_k(a.detector_k());
  if (a.has_background_cpm()) model.set_background_cpm(a.background_cpm());
  if (a.has_scenario_weights()) *model.mutable_scenario_weights() = a.scenario_weights();
  return model;
}

void DrawAgentsMap(const config::EnvConfig& world, const Board& board, uint64_t seed,
                   std::vector<uint8_t>& out) {
  out.assign(board.obstacle.begin(), board.obstacle.end());
  const config::AssumedPhysics& a = world.assumed();
  if (a.map_missing() <= 0.0 && a.map_added() <= 0.0) return;
  std::vector<int> obstacles, free;
  std::vector<uint8_t> start(out.size(), 0);
  for (const Cell& c : board.agents) start[c.y * board.width + c.x] = 1;
  for (int i = 0; i < static_cast<int>(out.size()); ++i) {
    if (out[i]) {
      obstacles.push_back(i);
    } else if (!start[i]) {
      free.push_back(i);
    }
  }
  const double count = static_cast<double>(obstacles.size());
  Rng rng(DeriveSeed(seed, {0x3A9}));
  // The first k of a partial Fisher-Yates shuffle of `cells`.
  const auto draw = [&rng](std::vector<int>& cells, size_t k) {
    k = std::min(k, cells.size());
    for (size_t i = 0; i < k; ++i) {
      const size_t j = i + static_cast<size_t>(rng.UniformInt(cells.size() - i));
      std::swap(cells[i], cells[j]);
    }
    cells.resize(k);
  };
  draw(obstacles, static_cast<size_t>(std::lround(a.map_missing() * count)));
  draw(free, static_cast<size_t>(std::lround(a.map_added() * count)));
  for (int i : obstacles) out[i] = 0;
  for (int i : free) out[i] = 1;
}

std::vector<double> BeliefStrengths(const config::EnvConfig& cfg,
                                    const std::vector<double>& strengths) {
  if (cfg.assumed().strength_values_size() > 0)
    return {cfg.assumed().strength_values().begin(), cfg.assumed().strength_values().end()};
  if (!cfg.has_strength_range()) return strengths;
  std::vector<double> out;
  const double lo = std::log(cfg.strength_range().min());
  const double hi = std::log(cfg.strength_range().max());
  constexpr int kPoints = 8;
  for (int j = 0; j < kPoints; ++j) out.push_back(std::exp(lo + (hi - lo) * (j + 0.5) / kPoints));
  return out;
}

SourceBelief::SourceBelief(const config::EnvConfig& model, std::vector<double> strengths)
    : model_(model),
      height_(model.height()),
      width_(model.width()),
      strengths_(std::move(strengths)) {
  LOCUS_CHECK(!strengths_.empty());
  const size_t cells = static_cast<size_t>(height_) * width_;
  obstacle_.resize(cells);
  loglik_.resize(strengths_.size() * cells);
  region_.resize(cells);
  gain_row_.resize(cells, -1);
  post_.resize(cells);
}

void SourceBelief::Reset(std::span<const uint8_t> obstacle, std::span<const float> pockets) {
  const size_t cells = obstacle_.size();
  LOCUS_CHECK(obstacle.size() == cells && pockets.size() == cells);
  std::copy(obstacle.begin(), obstacle.end(), obstacle_.begin());
  for (size_t i = 0; i < cells; ++i) region_[i] = obstacle[i] ? 0 : (pockets[i] > 0.0f ? 2 : 1);
  std::fill(loglik_.begin(), loglik_.end(), 0.0);
  absent_loglik_ = 0.0;
  std::fill(gain_row_.begin(), gain_row_.end(), -1);
  gain_rows_ = 0;
}

void SourceBelief::Relabel(std::span<const uint8_t> obstacle, std::span<const float> pockets) {
  const size_t cells = obstacle_.size();
  LOCUS_CHECK(obstacle.size() == cells && pockets.size() == cells);
  for (size_t i = 0; i < cells; ++i)
    if (region_[i] != 0) region_[i] = obstacle[i] ? 0 : (pockets[i] > 0.0f ? 2 : 1);
}

void SourceBelief::AddReading(Cell at, int64_t cpm) {
  const int w = width_, cells = height_ * width_;
  const GridView grid(height_, w, obstacle_);
  const double k = static_cast<double>(cpm), b = model_.background_cpm();
  const size_t n_strengths = strengths_.size();
  absent_loglik_ += k * std::log(b) - b;
  // The gains depend on the layout and the two cells only: an agent that stays, or comes back,
  // reads at a cell whose row is made.
  int& row = gain_row_[at.y * w + at.x];
  if (row < 0 && gain_rows_ < kGainRows) {
    const size_t begin = static_cast<size_t>(gain_rows_) * cells;
    if (gain_.size() < begin + cells) gain_.resize(begin + cells);
    for (int i = 0; i < cells; ++i)
      gain_[begin + i] = region_[i] == 0 ? 0.0 : SourceGain(model_, grid, at, Cell{i % w, i / w});
    row = gain_rows_++;
  }
  const double* gains = row >= 0 ? gain_.data() + static_cast<size_t>(row) * cells : nullptr;
  for (int i = 0; i < cells; ++i) {
    if (region_[i] == 0) continue;
    // MeanReading's lambda = B + S g for a source of strength S at cell i.
    const double g = gains != nullptr ? gains[i] : SourceGain(model_, grid, at, Cell{i % w, i / w});
    double* loglik = loglik_.data() + i;
    for (size_t j = 0; j < n_strengths; ++j) {
      const double lambda = b + strengths_[j] * g;
      loglik[j * cells] += k * std::log(lambda) - lambda;
    }
  }
}

void SourceBelief::Update(std::span<const int> visited) {
  const auto& weights = model_.scenario_weights();
  const int cells = height_ * width_;
  const size_t n_strengths = strengths_.size();
  int n_reachable = 0, n_pocket = 0;
  for (int i = 0; i < cells; ++i) {
    if (region_[i] == 1 && visited[i] == 0) ++n_reachable;
    if (region_[i] == 2) ++n_pocket;
  }
  constexpr double kNone = -std::numeric_limits<double>::infinity();
  // Log prior of one (cell, strength) hypothesis in each region; an unreachable source needs a
  // pocket, a reachable one is not on a cell an agent has stood on (the episode would have ended).
  const auto log_prior = [&](double weight, int count) {
    return weight > 0.0 && count > 0 ? std::log(weight / (static_cast<double>(count) * n_strengths))
                                     : kNone;
  };
  const double prior_reachable = log_prior(weights.reachable(), n_reachable);
  const double prior_pocket = log_prior(weights.unreachable(), n_pocket);
  const double log_absent =
      weights.absent() > 0.0 ? std::log(weights.absent()) + absent_loglik_ : kNone;
  double best_cell = kNone;
  for (int i = 0; i < cells; ++i) {
    const double prior = region_[i] == 2                      ? prior_pocket
                         : region_[i] == 1 && visited[i] == 0 ? prior_reachable
                                                              : kNone;
    double value = kNone;
    if (prior != kNone) {
      const double* loglik = loglik_.data() + i;
      double top = kNone;
      for (size_t j = 0; j < n_strengths; ++j) top = std::max(top, loglik[j * cells]);
      double sum = 0.0;
      for (size_t j = 0; j < n_strengths; ++j) sum += std::exp(loglik[j * cells] - top);
      value = prior + top + std::log(sum);
    }
    post_[i] = value;
    best_cell = std::max(best_cell, value);
  }
  best_cell_ = best_cell;
  const double best = std::max(best_cell, log_absent);
  any_ = best != kNone;
  if (!any_) {  // no hypothesis has weight: nothing to believe
    p_absent_ = p_unreachable_ = 0.0;
    return;
  }
  double total = log_absent == kNone ? 0.0 : std::exp(log_absent - best), pocket = 0.0;
  for (int i = 0; i < cells; ++i) {
    const double value = post_[i];
    if (value == kNone) continue;
    const double p = std::exp(value - best);
    total += p;
    if (region_[i] == 2) pocket += p;
  }
  p_absent_ = log_absent == kNone ? 0.0 : std::exp(log_absent - best) / total;
  p_unreachable_ = pocket / total;
}

bool SourceBelief::PocketMean(double* x, double* y) const {
  double total = 0.0, sx = 0.0, sy = 0.0;
  for (int i = 0; i < height_ * width_; ++i) {
    if (region_[i] != 2 || post_[i] == -std::numeric_limits<double>::infinity()) continue;
    const double p = std::exp(post_[i] - best_cell_);
    total += p;
    sx += p * (i % width_ + 0.5);
    sy += p * (i / width_ + 0.5);
  }
  if (!(total > 0.0)) return false;
  *x = sx / total;
  *y = sy / total;
  return true;
}

Cell SourceBelief::MostLikelyReachable(std::span<const uint8_t> blocked) const {
  Cell out{-1, -1};
  double best = -std::numeric_limits<double>::infinity();
  for (int i = 0; i < height_ * width_; ++i)
    if (region_[i] == 1 && (blocked.empty() || !blocked[i]) && post_[i] > best) {
      best = post_[i];
      out = Cell{i % width_, i / width_};
    }
  return out;
}

}  // namespace locus::env
