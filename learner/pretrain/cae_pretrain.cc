#include "learner/pretrain/cae_pretrain.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <span>
#include <vector>

#include <fmt/format.h>

#include "common/clock.h"
#include "common/config.h"
#include "common/nn/losses.h"
#include "common/nn/optim.h"
#include "common/rng.h"
#include "env/grid.h"

namespace locus::learner {
namespace {

// Seed streams of the run seed used here (distinct from the env and eval streams).
constexpr uint64_t kCaeInitStream = 0xCAE0;
constexpr uint64_t kCaeTrainStream = 0xCAE1;
constexpr uint64_t kCaeHeldoutStream = 0xCAE2;

// Draws `count` layouts into `layouts` (count x hw) and, with `outputs` = 2, the decoder's
// targets into `targets` (per layout: the layout, then its pocket map); with 1 the targets are
// the layouts.
void DrawLayouts(const env::Game& game, Rng& rng, int count, int outputs, env::Board& board,
                 env::Game::Scratch& scratch, std::vector<float>& layouts,
                 std::vector<float>& targets) {
  const int hw = game.num_cells();
  layouts.resize(static_cast<size_t>(count) * hw);
  targets.resize(static_cast<size_t>(count) * hw * outputs);
  for (int b = 0; b < count; ++b) {
    game.GenerateBoard(rng, &board, &scratch);
    float* layout = layouts.data() + size_t(b) * hw;
    float* target = targets.data() + size_t(b) * hw * outputs;
    for (int i = 0; i < hw; ++i) layout[i] = board.obstacle[i] ? 1.0f : 0.0f;
    std::copy_n(layout, hw, target);
    if (outputs == 2) {
      env::PocketMap(env::GridView(game.height(), game.width(), board.obstacle),
                     std::span<float>(target + hw, hw), scratch.label, scratch.sizes,
                     scratch.stack);
    }
  }
}

}  // namespace

nlohmann::json CaeMetrics::ToJson() const {
  nlohmann::json j = {{"layouts", layouts},
                      {"bce", bce},
                      {"cell_accuracy", cell_accuracy},
                      {"layout_accuracy", layout_accuracy}};
  if (pocket_layouts >= 0) {
    j["pocket_layouts"] = pocket_layouts;
    j["pocket_presence_accuracy"] = pocket_presence_accuracy;
    j["pocket_map_accuracy"] = pocket_map_accuracy;
  }
  return j;
}

CaeMetrics EvaluateAutoencoder(nn::LayoutCoder<float>& encoder, nn::LayoutCoder<float>& decoder,
                               const env::Game& game, uint64_t seed, int64_t count) {
  Rng rng(seed);
  env::Board board;
  env::Game::Scratch scratch;
  std::vector<float> layouts, targets, d_scratch;
  const int hw = game.num_cells();
  const int outputs = decoder.spec().decoder_outputs;
  const int batch = 256;
  CaeMetrics m;
  double bce_sum = 0.0;
  int64_t right = 0, perfect = 0, with_pockets = 0, presence_right = 0, pocket_layouts_right = 0;
  for (int64_t done = 0; done < count; done += batch) {
    const int b = static_cast<int>(std::min<int64_t>(batch, count - done));
    DrawLayouts(game, rng, b, outputs, board, scratch, layouts, targets);
    const float* logits = decoder.Forward(encoder.Forward(layouts.data(), b), b);
    d_scratch.resize(targets.size());
    bce_sum +=
        nn::BceWithLogitsLoss(logits, targets.data(), int64_t{b} * hw * outputs, d_scratch.data()) *
        double(b) * hw * outputs;
    for (int s = 0; s < b; ++s) {
      const float* out = logits + size_t(s) * hw * outputs;
      const float* want = targets.data() + size_t(s) * hw * outputs;
      int wrong = 0;
      for (int i = 0; i < hw; ++i) wrong += ((out[i] > 0.0f) != (want[i] > 0.5f));
      right += hw - wrong;
      perfect += wrong == 0 ? 1 : 0;
      if (outputs == 2) {
        bool has = false, predicted = false;
        int pocket_wrong = 0;
        for (int i = hw; i < 2 * hw; ++i) {
          has |= want[i] > 0.5f;
          predicted |= out[i] > 0.0f;
          pocket_wrong += (out[i] > 0.0f) != (want[i] > 0.5f);
        }
        with_pockets += has ? 1 : 0;
        presence_right += has == predicted ? 1 : 0;
        pocket_layouts_right += pocket_wrong == 0 ? 1 : 0;
      }
    }
  }
  m.layouts = count;
  m.bce = bce_sum / (double(count) * hw * outputs);
  m.cell_accuracy = double(right) / (double(count) * hw);
  m.layout_accuracy = double(perfect) / double(count);
  if (outputs == 2) {
    m.pocket_layouts = with_pockets;
    m.pocket_presence_accuracy = double(presence_right) / double(count);
    m.pocket_map_accuracy = double(pocket_layouts_right) / double(count);
  }
  return m;
}

StatusOr<CaeResult> PretrainAutoencoder(const config::LocusConfig& config,
                                        std::shared_ptr<const env::Game> game,
                                        const std::function<void(const CaeProgress&)>& progress) {
  const auto& cfg = config.model().autoencoder();
  const nn::AutoencoderSpec spec =
      nn::AutoencoderSpec::FromConfig(cfg, game->height(), game->width());
  LOCUS_RETURN_IF_ERROR(ValidateConfig(config));  // training settings: batch, count, rate
  LOCUS_RETURN_IF_ERROR(spec.Validate());

  CaeResult result;
  using Coder = nn::LayoutCoder<float>;
  result.encoder = std::make_unique<Coder>(spec, Coder::Part::kEncoder);
  result.decoder = std::make_unique<Coder>(spec, Coder::Part::kDecoder);
  Coder& enc = *result.encoder;
  Coder& dec = *result.decoder;
  Rng init_rng(DeriveSeed(config.seed(), {kCaeInitStream}));
  enc.Init(init_rng);
  dec.Init(init_rng);
  nn::AdamOptions adam;
  adam.learning_rate = cfg.learning_rate();
  adam.epsilon = 1e-8;
  nn::Adam<float> enc_opt(enc.num_params(), adam), dec_opt(dec.num_params(), adam);

  Rng data_rng(DeriveSeed(config.seed(), {kCaeTrainStream}));
  env::Board board;
  env::Game::Scratch scratch;
  std::vector<float> layouts, targets, d_logits, d_embedding;
  const int hw = game->num_cells();
  const int batch = cfg.batch_size();
  const int64_t total = cfg.train_layouts();
  const auto start = std::chrono::steady_clock::now();
  auto last_report = start;
  double running = 0.0;
  for (int64_t done = 0; done < total;) {
    const int b = static_cast<int>(std::min<int64_t>(batch, total - done));
    DrawLayouts(*game, data_rng, b, spec.decoder_outputs, board, scratch, layouts, targets);
    enc.ZeroGrad();
    dec.ZeroGrad();
    const float* logits = dec.Forward(enc.Forward(layouts.data(), b), b);
    d_logits.resize(targets.size());
    const float loss = nn::BceWithLogitsLoss(
        logits, targets.data(), int64_t{b} * hw * spec.decoder_outputs, d_logits.data());
    if (!std::isfinite(loss))
      return Internal(fmt::format("autoencoder loss became {} after {} layouts", loss, done));
    d_embedding.resize(static_cast<size_t>(b) * spec.embedding_dim);
    dec.Backward(d_logits.data(), d_embedding.data(), b);
    enc.Backward(d_embedding.data(), nullptr, b);
    enc_opt.Step(enc.params(), enc.grads());
    dec_opt.Step(dec.params(), dec.grads());
    done += b;
    running = done == b ? loss : 0.98 * running + 0.02 * loss;
    const auto now = std::chrono::steady_clock::now();
    if (progress &&
        (std::chrono::duration<double>(now - last_report).count() >= 1.0 || done == total)) {
      last_report = now;
      const double secs = std::chrono::duration<double>(now - start).count();
      progress({done, total, running, done / std::max(secs, 1e-9)});
    }
  }
  result.seconds = SecondsSince(start);
  result.heldout =
      EvaluateAutoencoder(enc, dec, *game, DeriveSeed(config.seed(), {kCaeHeldoutStream}),
                          std::max<int64_t>(1, cfg.heldout_layouts()));
  return result;
}

}  // namespace locus::learner
