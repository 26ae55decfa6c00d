// The SPEC networks for a run config: actor (9 channels + embedding -> 11 action logits), critic
// (the 11 critic channels + embedding -> value), and the layout autoencoder sized to the grid.
#pragma once

#include "common/nn/model_bundle.h"
#include "common/nn/models.h"
#include "common/proto/config.pb.h"
#include "common/status.h"

namespace locus::actor {

nn::PolicyNetSpec ActorSpec(const config::LocusConfig& config);
nn::PolicyNetSpec CriticSpec(const config::LocusConfig& config);
nn::AutoencoderSpec LayoutAutoencoderSpec(const config::LocusConfig& config);
// Checks the model section of `config` (architecture sizes); errors name the field.
Status ValidateModelConfig(const config::LocusConfig& config);

// Loads the 'layout_encoder' of the model file at `path` and checks it fits `config` (grid size,
// embedding width); errors name the file.
StatusOr<std::unique_ptr<nn::LayoutCoder<float>>> LoadLayoutEncoder(
    const std::string& path, const config::LocusConfig& config);

// Sets the action head's two flag biases to model.flag_logit_bias (no change when it is 0).
void SetFlagLogitBias(const config::LocusConfig& config, nn::PolicyNet<float>& actor);

// A freshly initialised actor (flag biases from model.flag_logit_bias) and critic, seeded from
// the run seed, with `encoder` as the layout encoder (a random one if null).
nn::ModelBundle NewModelBundle(const config::LocusConfig& config,
                               std::unique_ptr<nn::LayoutCoder<float>> encoder);

}  // namespace locus::actor
