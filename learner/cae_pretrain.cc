#include "learner/cae_pretrain.h"

#include <chrono>
#include <cmath>
#include <vector>

#include <fmt/format.h>

#include "common/config.h"
#include "common/nn/losses.h"
#include "common/nn/optim.h"
#include "common/rng.h"

namespace locus::learner {
namespace {

// Seed streams of the run seed used here (distinct from the env and eval streams).
constexpr uint64_t kCaeInitStream = 0xCAE0;
constexpr uint64_t kCaeTrainStream = 0xCAE1;
constexpr uint64_t kCaeHeldoutStream = 0xCAE2;

void DrawLayouts(const env::Game& game, Rng& rng, int count, env::Board& board,
                 env::Game::Scratch& scratch, std::vector<float>& out) {
  const int hw = game.num_cells();
  out.resize(static_cast<size_t>(count) * hw);
  for (int b = 0; b < count; ++b) {
    game.GenerateBoard(rng, &board, &scratch);
    for (int i = 0; i < hw; ++i) out[b * hw + i] = board.obstacle[i] ? 1.0f : 0.0f;
  }
}

}  // namespace

nlohmann::json CaeMetrics::ToJson() const {
  return {{"layouts", layouts},
          {"bce", bce},
          {"cell_accuracy", cell_accuracy},
          {"layout_accuracy", layout_accuracy}};
}

CaeMetrics EvaluateAutoencoder(nn::LayoutCoder<float>& encoder, nn::LayoutCoder<float>& decoder,
                               const env::Game& game, uint64_t seed, int64_t count) {
  Rng rng(seed);
  env::Board board;
  env::Game::Scratch scratch;
  std::vector<float> layouts, d_scratch;
  const int hw = game.num_cells();
  const int batch = 256;
  CaeMetrics m;
  double bce_sum = 0.0;
  int64_t right = 0, perfect = 0;
  for (int64_t done = 0; done < count; done += batch) {
    const int b = static_cast<int>(std::min<int64_t>(batch, count - done));
    DrawLayouts(game, rng, b, board, scratch, layouts);
    const float* logits = decoder.Forward(encoder.Forward(layouts.data(), b), b);
    d_scratch.resize(layouts.size());
    bce_sum += nn::BceWithLogitsLoss(logits, layouts.data(), int64_t{b} * hw, d_scratch.data()) *
               double(b) * hw;
    for (int s = 0; s < b; ++s) {
      int wrong = 0;
      for (int i = 0; i < hw; ++i) wrong += ((logits[s * hw + i] > 0.0f) != (layouts[s * hw + i] > 0.5f));
      right += hw - wrong;
      perfect += wrong == 0 ? 1 : 0;
    }
  }
  m.layouts = count;
  m.bce = bce_sum / (double(count) * hw);
  m.cell_accuracy = double(right) / (double(count) * hw);
  m.layout_accuracy = double(perfect) / double(count);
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
  std::vector<float> layouts, d_logits, d_embedding;
  const int hw = game->num_cells();
  const int batch = cfg.batch_size();
  const int64_t total = cfg.train_layouts();
  const auto start = std::chrono::steady_clock::now();
  auto last_report = start;
  double running = 0.0;
  for (int64_t done = 0; done < total;) {
    const int b = static_cast<int>(std::min<int64_t>(batch, total - done));
    DrawLayouts(*game, data_rng, b, board, scratch, layouts);
    enc.ZeroGrad();
    dec.ZeroGrad();
    const float* logits = dec.Forward(enc.Forward(layouts.data(), b), b);
    d_logits.resize(layouts.size());
    const float loss = nn::BceWithLogitsLoss(logits, layouts.data(), int64_t{b} * hw, d_logits.data());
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
    if (progress && (std::chrono::duration<double>(now - last_report).count() >= 1.0 || done == total)) {
      last_report = now;
      const double secs = std::chrono::duration<double>(now - start).count();
      progress({done, total, running, done / std::max(secs, 1e-9)});
    }
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result.heldout = EvaluateAutoencoder(enc, dec, *game, DeriveSeed(config.seed(), {kCaeHeldoutStream}),
                                       std::max<int64_t>(1, cfg.heldout_layouts()));
  return result;
}

}  // namespace locus::learner
