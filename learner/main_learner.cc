// locus-learner: the learner process. Subcommands so far:
//   pretrain-cae --config FILE --out FILE     train the layout autoencoder, save the encoder
//   init-model --config FILE --out FILE [--encoder FILE]
//                                             a freshly initialised actor + critic model file
#include <unistd.h>

#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/config.h"
#include "common/nn/model_io.h"
#include "common/nn/threads.h"
#include "env/game.h"
#include "learner/cae_pretrain.h"
#include "learner/model_factory.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "locus-learner: error: %s\n", message.c_str());
  return 2;
}

int PretrainCae(const std::string& config_path, const std::string& out_path, bool keep_decoder) {
  auto config = locus::LoadConfigFile(config_path);
  if (!config.ok()) return Fail(config.status().message());
  auto game = locus::env::Game::Create(config->env());
  if (!game.ok()) return Fail(game.status().message());
  locus::nn::SetNumThreads(config->model().threads());
  const bool tty = ::isatty(STDERR_FILENO) != 0;
  int last_decile = -1;
  auto progress = [&](const locus::learner::CaeProgress& p) {
    const double frac = double(p.layouts_done) / double(p.layouts_total);
    const std::string line = fmt::format(
        "pretrain-cae {:>3.0f}%  {}/{} layouts  train BCE {:.4f}  {:.0f} layouts/s", 100 * frac,
        p.layouts_done, p.layouts_total, p.train_bce, p.layouts_per_sec);
    if (tty) {
      std::fprintf(stderr, "\r%s   ", line.c_str());
      if (p.layouts_done == p.layouts_total) std::fprintf(stderr, "\n");
    } else if (static_cast<int>(frac * 10) != last_decile) {
      last_decile = static_cast<int>(frac * 10);
      std::fprintf(stderr, "%s\n", line.c_str());
    }
  };
  auto result = locus::learner::PretrainAutoencoder(*config, *game, progress);
  if (!result.ok()) return Fail(result.status().message());

  locus::model::ModelFile file;
  *file.add_networks() = locus::nn::ExportNetwork("layout_encoder", *result->encoder);
  if (keep_decoder) *file.add_networks() = locus::nn::ExportNetwork("layout_decoder", *result->decoder);
  *file.mutable_config() = *config;
  locus::Status written = locus::nn::WriteModelFile(out_path, file);
  if (!written.ok()) return Fail(written.message());
  nlohmann::json summary = {{"command", "pretrain-cae"},
                            {"out", out_path},
                            {"train_layouts", config->model().autoencoder().train_layouts()},
                            {"seconds", result->seconds},
                            {"encoder_params", result->encoder->num_params()},
                            {"decoder_params", result->decoder->num_params()},
                            {"heldout", result->heldout.ToJson()}};
  std::cout << summary.dump(2) << std::endl;
  return 0;
}

// Writes a freshly initialised actor + critic (+ encoder) model file.
int InitModel(const std::string& config_path, const std::string& out_path,
              const std::string& encoder_path) {
  auto config = locus::LoadConfigFile(config_path);
  if (!config.ok()) return Fail(config.status().message());
  locus::Status model_ok = locus::learner::ValidateModelConfig(*config);
  if (!model_ok.ok()) return Fail(config_path + ": " + model_ok.message());
  std::unique_ptr<locus::nn::LayoutCoder<float>> encoder;
  if (!encoder_path.empty()) {
    auto file = locus::nn::ReadModelFile(encoder_path);
    if (!file.ok()) return Fail(file.status().message());
    const locus::model::Network* net = locus::nn::FindNetwork(*file, "layout_encoder");
    if (net == nullptr) return Fail(encoder_path + ": no network named 'layout_encoder'");
    auto loaded = locus::nn::LoadLayoutCoder(*net);
    if (!loaded.ok()) return Fail(encoder_path + ": " + loaded.status().message());
    encoder = std::move(loaded).value();
    if (encoder->part() != locus::nn::LayoutCoder<float>::Part::kEncoder)
      return Fail(encoder_path + ": 'layout_encoder' is a decoder");
    if (encoder->spec().height != config->env().height() ||
        encoder->spec().width != config->env().width())
      return Fail(fmt::format("{}: the encoder embeds {} x {} layouts, the config's grid is {} x {}",
                              encoder_path, encoder->spec().height, encoder->spec().width,
                              config->env().height(), config->env().width()));
  }
  locus::nn::ModelBundle bundle = locus::learner::NewModelBundle(*config, std::move(encoder));
  if (bundle.encoder->out_size() != bundle.actor->spec().embedding_dim)
    return Fail(fmt::format("{}: the encoder embeds to {} values, the config's actor takes {}",
                            encoder_path, bundle.encoder->out_size(), bundle.actor->spec().embedding_dim));
  locus::model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = *config;
  locus::Status written = locus::nn::WriteModelFile(out_path, file);
  if (!written.ok()) return Fail(written.message());
  std::cout << nlohmann::json({{"command", "init-model"},
                               {"out", out_path},
                               {"actor_params", bundle.actor->num_params()},
                               {"critic_params", bundle.critic->num_params()},
                               {"encoder_params", bundle.encoder->num_params()}})
                   .dump(2)
            << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locus-learner: PPO learner for the radiation localization team"};
  app.require_subcommand(1);
  auto* cae = app.add_subcommand("pretrain-cae", "train the layout autoencoder and save the encoder");
  std::string config_path, out_path;
  bool keep_decoder = false;
  cae->add_option("--config", config_path, "Run config (text-format LocusConfig)")
      ->required()
      ->check(CLI::ExistingFile);
  cae->add_option("--out", out_path, "Model file to write (the encoder)")->required();
  cae->add_flag("--keep-decoder", keep_decoder, "Also save the decoder (for inspection)");
  auto* init = app.add_subcommand("init-model", "write a freshly initialised actor + critic model");
  std::string init_config, init_out, init_encoder;
  init->add_option("--config", init_config, "Run config")->required()->check(CLI::ExistingFile);
  init->add_option("--out", init_out, "Model file to write")->required();
  init->add_option("--encoder", init_encoder, "Pre-trained layout encoder (default: random)")
      ->check(CLI::ExistingFile);
  CLI11_PARSE(app, argc, argv);
  if (cae->parsed()) return PretrainCae(config_path, out_path, keep_decoder);
  if (init->parsed()) return InitModel(init_config, init_out, init_encoder);
  return 0;
}
