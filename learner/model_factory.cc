#include "learner/model_factory.h"

#include "common/rng.h"
#include "env/types.h"

namespace locus::learner {
namespace {
constexpr uint64_t kModelInitStream = 0x1A17;
}  // namespace

nn::PolicyNetSpec ActorSpec(const config::LocusConfig& config) {
  return nn::PolicyNetSpec::FromConfig(config.model().net(), env::kActorChannels,
                                       config.env().window(),
                                       config.model().autoencoder().embedding_dim(),
                                       {nn::ActionHead(env::kNumActions)});
}

nn::PolicyNetSpec CriticSpec(const config::LocusConfig& config) {
  return nn::PolicyNetSpec::FromConfig(config.model().net(), env::kCriticChannels,
                                       config.env().window(),
                                       config.model().autoencoder().embedding_dim(),
                                       {nn::ValueHead()});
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

nn::ModelBundle NewModelBundle(const config::LocusConfig& config,
                               std::unique_ptr<nn::LayoutCoder<float>> encoder) {
  Rng rng(DeriveSeed(config.seed(), {kModelInitStream}));
  nn::ModelBundle b;
  b.actor = std::make_unique<nn::PolicyNet<float>>(ActorSpec(config));
  b.critic = std::make_unique<nn::PolicyNet<float>>(CriticSpec(config));
  b.actor->Init(rng);
  b.critic->Init(rng);
  if (!encoder) {
    encoder = std::make_unique<nn::LayoutCoder<float>>(LayoutAutoencoderSpec(config),
                                                      nn::LayoutCoder<float>::Part::kEncoder);
    encoder->Init(rng);
  }
  b.encoder = std::move(encoder);
  return b;
}

}  // namespace locus::learner
