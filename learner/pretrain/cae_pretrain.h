// Pre-training of the layout autoencoder on layouts drawn from the environment's own generator
// (SPEC section 2): BCE reconstruction (with decode_pockets, of the pocket map too), Adam,
// fresh layouts every batch; held-out layouts from a separate seed stream measure
// reconstruction (mean per-cell BCE, fraction of cells right at threshold 0.5). The decoder is
// discarded afterwards; the encoder embeds layouts for the policy.
#pragma once

#include <functional>
#include <memory>

#include <nlohmann/json.hpp>

#include "common/nn/models.h"
#include "common/proto/config.pb.h"
#include "common/status.h"
#include "env/game.h"

namespace locus::learner {

struct CaeMetrics {
  double bce = 0.0;              // mean per-cell binary cross-entropy, over every decoder output
  double cell_accuracy = 0.0;    // fraction of cells with (sigmoid > 0.5) == obstacle
  double layout_accuracy = 0.0;  // fraction of layouts reconstructed without a single wrong cell
  int64_t layouts = 0;
  // With model.autoencoder.decode_pockets only (else pocket_layouts is -1): how many layouts
  // have a pocket, the fraction of layouts whose pocket presence (any cell above 0.5) is right,
  // and the fraction whose pocket map is right in every cell.
  int64_t pocket_layouts = -1;
  double pocket_presence_accuracy = 0.0;
  double pocket_map_accuracy = 0.0;
  nlohmann::json ToJson() const;
};

struct CaeProgress {
  int64_t layouts_done = 0;
  int64_t layouts_total = 0;
  double train_bce = 0.0;  // running mean over the last batches
  double layouts_per_sec = 0.0;
};

struct CaeResult {
  std::unique_ptr<nn::LayoutCoder<float>> encoder;
  std::unique_ptr<nn::LayoutCoder<float>> decoder;
  CaeMetrics heldout;
  double seconds = 0.0;
};

// Trains an autoencoder for `game`'s layouts per config.model().autoencoder(). `progress` (may
// be empty) is called about every second.
StatusOr<CaeResult> PretrainAutoencoder(const config::LocusConfig& config,
                                        std::shared_ptr<const env::Game> game,
                                        const std::function<void(const CaeProgress&)>& progress);

// Reconstruction metrics of encoder+decoder on `count` layouts drawn with `seed`.
CaeMetrics EvaluateAutoencoder(nn::LayoutCoder<float>& encoder, nn::LayoutCoder<float>& decoder,
                               const env::Game& game, uint64_t seed, int64_t count);

}  // namespace locus::learner
