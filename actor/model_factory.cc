#include "actor/model_factory.h"

#include <fmt/format.h>

#include "common/nn/model_io.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/types.h"

namespace locus::actor {
namespace {
constexpr uint64_t kModelInitStream = 0x1A17;
}  // namespace

nn::PolicyNetSpec ActorSpec(const config::LocusConfig& config) {
  return nn::PolicyNetSpec::FromConfig(
      config.model().net(), env::Game::ActorChannels(config.env()), config.env().window(),
      config.model().autoencoder().embedding_dim(), {nn::ActionHead(env::kNumActions)});
}

nn::PolicyNetSpec CriticSpec(const config::LocusConfig& config) {
  return nn::PolicyNetSpec::FromConfig(
      config.model().net(), env::Game::CriticChannels(config.env()), config.env().window(),
      config.model().autoencoder().embedding_dim(), {nn::ValueHead()});
}

nn::AutoencoderSpec LayoutAutoencoderSpec(const config::LocusConfig& config) {
  return nn::AutoencoderSpec::FromConfig(config.model().autoencoder(), config.env().height(),
                                         config.env().width());
}

Status ValidateModelConfig(const config::LocusConfig& config) {
  LOCUS_RETURN_IF_ERROR(ActorSpec(config).Validate());
  LOCUS_RETURN_IF_ERROR(CriticSpec(config).Validate());
  return LayoutAutoencoderSpec(config).Validate();
}

StatusOr<std::unique_ptr<nn::LayoutCoder<float>>> LoadLayoutEncoder(
    const std::string& path, const config::LocusConfig& config) {
  auto file = nn::ReadModelFile(path);
  if (!file.ok()) return file.status();
  const model::Network* net = nn::FindNetwork(*file, "layout_encoder");
  if (net == nullptr) return InvalidArgument(path + ": no network named 'layout_encoder'");
  auto loaded = nn::LoadLayoutCoder(*net);
  if (!loaded.ok()) return InvalidArgument(path + ": " + loaded.status().message());
  std::unique_ptr<nn::LayoutCoder<float>> encoder = std::move(loaded).value();
  if (encoder->part() != nn::LayoutCoder<float>::Part::kEncoder)
    return InvalidArgument(path + ": 'layout_encoder' is a decoder");
  if (encoder->spec().height != config.env().height() ||
      encoder->spec().width != config.env().width())
    return InvalidArgument(
        fmt::format("{}: the encoder embeds {} x {} layouts, the config's grid is {} x {}", path,
                    encoder->spec().height, encoder->spec().width, config.env().height(),
                    config.env().width()));
  if (encoder->out_size() != config.model().autoencoder().embedding_dim())
    return InvalidArgument(
        fmt::format("{}: the encoder embeds to {} values, the config's actor takes {}", path,
                    encoder->out_size(), config.model().autoencoder().embedding_dim()));
  return encoder;
}

void SetFlagLogitBias(const config::LocusConfig& config, nn::PolicyNet<float>& actor) {
  const double bias = config.model().flag_logit_bias();
  if (bias == 0.0) return;
  const std::span<float> params = actor.params();
  for (const nn::TensorSlot& slot : actor.slots()) {
    if (slot.name != "head.action.bias") continue;
    for (int action : {env::kActionFlagNoTarget, env::kActionFlagUnreachable})
      params[slot.offset + action] = static_cast<float>(bias);
  }
}

nn::ModelBundle NewModelBundle(const config::LocusConfig& config,
                               std::unique_ptr<nn::LayoutCoder<float>> encoder) {
  Rng rng(DeriveSeed(config.seed(), {kModelInitStream}));
  nn::ModelBundle b;
  b.actor = std::make_unique<nn::PolicyNet<float>>(ActorSpec(config));
  b.critic = std::make_unique<nn::PolicyNet<float>>(CriticSpec(config));
  b.actor->Init(rng);
  b.critic->Init(rng);
  SetFlagLogitBias(config, *b.actor);
  if (!encoder) {
    encoder = std::make_unique<nn::LayoutCoder<float>>(LayoutAutoencoderSpec(config),
                                                       nn::LayoutCoder<float>::Part::kEncoder);
    encoder->Init(rng);
  }
  b.encoder = std::move(encoder);
  return b;
}

}  // namespace locus::actor
