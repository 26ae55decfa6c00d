// SourceBelief: the exact posterior of the source from an episode's readings, under the SPEC's
// reading model (SourceGain), for the actor's belief channels (env.observe_source_belief, kept
// by State) and for the Bayesian searcher (env/bayes_search.h).
//
// Hypotheses: a source of strength S_j at free cell c (j over the strengths believed: the game's
// set, or 8 log-spaced points of strength_range), or no source. Each reading k (CPM) at cell r
// adds log Poisson(k; lambda) up to a constant, lambda = B + S_j g(r, c) for a source and B for
// none. The prior: scenario_weights' reachable weight spread over the free cells of the largest
// region that no agent has stood on (a reachable source there would have ended the episode),
// the unreachable weight over the pocket cells (what an enclosure shuts in), the absent weight
// on "no source"; each cell's share split evenly over the strengths.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/proto/config.pb.h"
#include "env/grid.h"
#include "env/types.h"

namespace locus::env {

// The SPEC's reading model: a source of strength S at `source` adds S g to the mean reading
// (CPM) at `reader`, g = k exp(-mu n) / max(d, d_min)^2 with d the distance in metres and n the
// obstacle cells the segment crosses.
double SourceGain(const config::EnvConfig& cfg, const GridView& grid, Cell reader, Cell source);

// The strengths a belief of `config` weighs: env.assumed's strength_values when set, else its
// strength_values, or 8 log-spaced points of strength_range (`strengths`: the game's set).
std::vector<double> BeliefStrengths(const config::EnvConfig& config,
                                    const std::vector<double>& strengths);

// The agents' model of the world `world` describes: `world` with env.assumed's fields in place
// of the world's (attenuation_mu, detector_k, background_cpm, scenario_weights); `world` itself
// without them.
config::EnvConfig AssumedModel(const config::EnvConfig& world);

// The agents' map of `board`'s obstacles (h w, 1 = obstacle) under env.assumed.map_missing and
// map_added: round(map_missing * O) of the O obstacle cells are free on it and round(map_added
// * O) free cells where no agent starts are obstacles on it, drawn uniformly from a stream of
// `seed` of their own (the episode's other draws are untouched). Without them: the board's own.
void DrawAgentsMap(const config::EnvConfig& world, const Board& board, uint64_t seed,
                   std::vector<uint8_t>& out);

class SourceBelief {
 public:
  // `model`: the physics and the priors believed (cell_size_m, min_distance_m, detector_k,
  // attenuation_mu, background_cpm, scenario_weights), on a height x width grid.
  SourceBelief(const config::EnvConfig& model, std::vector<double> strengths);

  // A new episode on `obstacle` (h w, 1 = obstacle) whose pocket cells are pockets[i] > 0.
  void Reset(std::span<const uint8_t> obstacle, std::span<const float> pockets);
  // The regions again, on the map of Reset with obstacles learned since (cells only ever become
  // obstacles) and its pocket map: the readings so far are kept; Update next.
  void Relabel(std::span<const uint8_t> obstacle, std::span<const float> pockets);
  // One reading of `cpm` counts at `at`.
  void AddReading(Cell at, int64_t cpm);
  // The posterior, given the cells agents have stood on (visited[i] > 0).
  void Update(std::span<const int> visited);

  // After Update. Per cell: the log of its posterior mass up to a constant (-inf: no
  // hypothesis), and its peak over cells; the probabilities of no source and of a source in a
  // pocket; whether any hypothesis has weight.
  std::span<const double> log_posterior() const { return post_; }
  double best_cell() const { return best_cell_; }
  double p_absent() const { return p_absent_; }
  double p_unreachable() const { return p_unreachable_; }
  bool any() const { return any_; }
  // 1: a free cell of the largest region, 2: a pocket cell, 0: an obstacle.
  uint8_t region(int cell) const { return region_[cell]; }
  // The free cell of the largest region with the most posterior mass, or {-1, -1} if none has;
  // with `blocked`, among the cells not blocked there (obstacles learned since Reset).
  Cell MostLikelyReachable(std::span<const uint8_t> blocked = {}) const;
  // The posterior mean of the source's position given that it is in a pocket, in cells (cell
  // (i, j) spans [i, i + 1) x [j, j + 1)); false when no pocket cell has mass.
  bool PocketMean(double* x, double* y) const;

 private:
  config::EnvConfig model_;
  int height_ = 0, width_ = 0;
  std::vector<double> strengths_;
  std::vector<uint8_t> obstacle_;
  // The summed log-likelihood of every reading for a source of strength j at cell c (j * cells
  // + c) and for no source; the regions; the posterior.
  std::vector<double> loglik_;
  double absent_loglik_ = 0.0;
  std::vector<uint8_t> region_;
  std::vector<double> post_;
  double best_cell_ = 0.0, p_absent_ = 0.0, p_unreachable_ = 0.0;
  bool any_ = false;
  // SourceGain from a cell read at this episode to every cell (0 on obstacles), row
  // gain_row_[cell] (-1: none yet) of gain_, num_cells wide, for the first kGainRows cells read
  // at; readings at other cells compute their gains afresh.
  static constexpr int kGainRows = 64;
  std::vector<double> gain_;
  std::vector<int> gain_row_;
  int gain_rows_ = 0;
};

}  // namespace locus::env
