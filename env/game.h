// Game: the immutable description of the radiation localization environment (SPEC section 1).
//
// A Game holds the validated EnvConfig and everything derived from it once (observation shapes,
// resampling weights, the strength set, cpm_ref), and draws random episode boards. It is shared,
// immutable, between States: std::shared_ptr<const Game>.
//
// Config fields (common/proto/config.proto, EnvConfig) and their defaults:
//   height, width          int     20, 20   grid size, 10..100
//   cell_size_m            double  50       metres per cell side
//   num_agents             int     4        team size N
//   max_obstacles          int     6        wall / rectangle pieces per episode, drawn in 0..max
//   max_steps              int     100      time-out (not a terminal state)
//   window                 int     7        n of the n x n reduced maps (odd)
//   scenario_weights       3 x double 1,1,1 reachable / unreachable / absent
//   strength_values        double[] {1e8, 5e8, 1e9} (or strength_range, log-uniform)
//   attenuation_mu         double  0.1      per obstacle cell on the line of sight
//   detector_k             double  0.015    K
//   background_cpm         double  50       B
//   min_distance_m         double  10       d_min
//   wrong_flag_penalty     double  500      Q
//   reading_ref_cpm        double  0 (auto) cpm_ref of the readings normalisation
//   downsample             enum    BILINEAR_ANTIALIAS
//   flag_actions           bool    true     false masks actions 9 and 10 (ODMTL)
//   max_enclosure_interior int     3        enclosure interior side, unreachable scenario
//   decoy_enclosures       range   unset    rings on boards of every scenario, min..max of them
//   observe_pockets        bool    false    two more actor channels: the layout's pocket map
//   readings_above_background bool false   readings map relative to B (0 = background)
//   count_idle_visits      bool    true     false: only moves add visits
//   critic_state_channels  bool    false    four more critic planes: distance, time, scenario
//   playable_size          int     0        side of a centred playable square (0: whole grid)
//   observe_team_flags     bool    false    two more actor planes: teammates' last flags
//   observe_time           bool    false    one more actor plane: step / max_steps
//   observe_team_reading   bool    false    one more actor plane: the teammates' strongest reading
//   observe_source_belief  bool    false    four more actor channels: the posterior of the source
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "common/proto/config.pb.h"
#include "common/rng.h"
#include "common/status.h"
#include "env/types.h"

namespace locus::env {

class Game {
 public:
  // Validates `config` (errors name the field) and derives the constants.
  static StatusOr<std::shared_ptr<const Game>> Create(const config::EnvConfig& config);

  const config::EnvConfig& config() const { return config_; }
  int height() const { return config_.height(); }
  int width() const { return config_.width(); }
  int num_cells() const { return config_.height() * config_.width(); }
  int num_agents() const { return config_.num_agents(); }
  int window() const { return config_.window(); }
  int max_steps() const { return config_.max_steps(); }
  double cpm_ref() const { return cpm_ref_; }
  const std::vector<double>& strengths() const { return strengths_; }

  // Channels of ObservationTensor (9; 2 more with env.observe_pockets, 2 more with
  // env.observe_team_flags, 1 more with env.observe_time, 1 more with env.observe_team_reading,
  // 4 more with env.observe_source_belief)
  // and CriticObservationTensor (2 more:
  // source_local, source_global; 4 more after those with env.critic_state_channels).
  int actor_channels() const { return ActorChannels(config_); }
  int critic_channels() const { return CriticChannels(config_); }
  static int ActorChannels(const config::EnvConfig& config) {
    return kActorChannels + (config.observe_pockets() ? kPocketChannels : 0) +
           (config.observe_team_flags() ? kTeamFlagChannels : 0) +
           (config.observe_time() ? kTimeChannels : 0) +
           (config.observe_team_reading() ? kTeamReadingChannels : 0) +
           (config.observe_source_belief() ? kBeliefChannels : 0);
  }
  static int CriticChannels(const config::EnvConfig& config) {
    return ActorChannels(config) + 2 + (config.critic_state_channels() ? kCriticStateChannels : 0);
  }
  // The game of curriculum stage `stage` of config.train() (config::CurriculumEnv): env with
  // the stage's fields, keeping the full problem's readings normalisation (its cpm_ref), so an
  // observation means the same at every stage; env itself for a stage past the last. The
  // serial learner and the actors play the same stage alike.
  static StatusOr<std::shared_ptr<const Game>> CreateStage(const config::LocusConfig& config,
                                                           int stage);
  // The channels' names in order ("loc_local", ..., "pockets_local", "flags_no_target",
  // "flags_unreachable", "time"; the critic's add "source_local", "source_global",
  // "state_distance", "state_time", "state_reachable", "state_unreachable"): what a warm start
  // (train.init_from) matches a network's input channels by.
  static std::vector<std::string> ActorChannelNames(const config::EnvConfig& config);
  static std::vector<std::string> CriticChannelNames(const config::EnvConfig& config);
  // The policy's own flag rule (model.flag_belief_threshold; needs env.observe_source_belief):
  // clears mask[9] ("no target") when the belief_absent plane of `obs`, one agent's
  // ObservationTensor, is below `threshold`, and mask[10] ("unreachable") when its
  // belief_unreachable plane is. The environment's own masks are untouched; a threshold of 0
  // clears nothing.
  static void MaskFlagsByBelief(const config::EnvConfig& config, const float* obs, uint8_t* mask,
                                double threshold);
  // Floats per agent in ObservationTensor, CriticObservationTensor and LayoutTensor (h w).
  int actor_obs_size() const { return actor_channels() * window() * window(); }
  int critic_obs_size() const { return critic_channels() * window() * window(); }
  int layout_size() const { return num_cells(); }

  // Resampling weights of the global maps: out[i][j] = sum_{y,x} row(i, y) * col(j, x) * M[y][x].
  // Rows of both matrices are non-negative and sum to 1.
  float row_weight(int i, int y) const { return row_weights_[i * height() + y]; }
  float col_weight(int j, int x) const { return col_weights_[j * width() + x]; }
  // Non-zero tap range [begin, end) of output row i / column j.
  std::pair<int, int> row_taps(int i) const { return row_taps_[i]; }
  std::pair<int, int> col_taps(int j) const { return col_taps_[j]; }

  // Draws a random board: scenario by scenario_weights, strength, obstacle pieces, and (for
  // unreachable) a closed enclosure around the source; the agents start in the largest connected
  // free region, which contains the source when it is reachable.
  // `board` and `scratch` are overwritten; their storage is reused, so a warmed-up caller
  // allocates nothing.
  struct Scratch {
    std::vector<int> label, sizes, stack, candidates;
  };
  void GenerateBoard(Rng& rng, Board* board, Scratch* scratch) const;
  Board GenerateBoard(Rng& rng) const {
    Board board;
    Scratch scratch;
    GenerateBoard(rng, &board, &scratch);
    return board;
  }

  // The cells episodes play in: the whole grid, or the centred playable_size square (every
  // cell outside it an obstacle).
  struct Area {
    int x0 = 0, y0 = 0, width = 0, height = 0;
    bool contains(int x, int y) const {
      return x >= x0 && y >= y0 && x < x0 + width && y < y0 + height;
    }
  };
  Area PlayableArea() const;

  // Checks that `board` fits this game: size, agent count, cells on the grid and free, source
  // free; reachable sources reachable from every agent and unreachable ones from none.
  Status ValidateBoard(const Board& board) const;

 private:
  explicit Game(const config::EnvConfig& config);
  void AddObstaclePiece(Rng& rng, const Area& area, std::vector<uint8_t>& obstacle) const;
  // env.decoy_enclosures: draws the board's closed rings (and, unreachable, the source in one of
  // them); false when they did not fit apart, so that the layout is drawn again.
  bool AddEnclosures(Rng& rng, const Area& area, Board& board) const;

  config::EnvConfig config_;
  double cpm_ref_ = 0.0;
  std::vector<double> strengths_;
  std::vector<double> scenario_weights_;
  std::vector<float> row_weights_;  // n x h
  std::vector<float> col_weights_;  // n x w
  std::vector<std::pair<int, int>> row_taps_;
  std::vector<std::pair<int, int>> col_taps_;
};

// Resampling weights from `in` cells to `out` cells (row-major out x in); see config.proto's
// Downsample for the two filters.
std::vector<float> ResampleWeights(int in, int out, config::Downsample filter);

// `problem` as a policy trained on `policy`'s config observes it: `problem` with `policy`'s
// observation fields (downsample, observe_pockets, readings_above_background, count_idle_visits,
// critic_state_channels, observe_team_flags, observe_time, observe_team_reading,
// observe_source_belief) and its readings' scale (reading_ref_cpm set to the cpm_ref of
// `policy`'s Game, which an unset field derives from its strengths). None of them changes a
// board, a reading, a move or a reward, so a policy plays the same episodes of a seed whatever
// they are, and it sees them encoded as in its training. Errors: `policy` does not validate. A
// benchmark of policies trained with different observation settings needs this: a network fed, say,
// visit counts that include idle steps when it learned without them reads noise, with no shape
// mismatch to say so. The window stays `problem`'s (a different one does not fit the network, and
// is refused as such).
StatusOr<config::EnvConfig> ObservedAs(const config::EnvConfig& problem,
                                       const config::EnvConfig& policy);

}  // namespace locus::env
