// The tiny run's model (the learner tests' config, tests/learner/tiny_config.h) for the fuzz
// targets' seeds and the agent target's loaded policy.
#pragma once

#include <cstdlib>

#include "actor/model_factory.h"
#include "common/config.h"
#include "common/proto/model.pb.h"

namespace locus::fuzz {

inline constexpr const char* kTinyConfig = R"(
    seed: 7
    env { height: 10 width: 10 num_agents: 2 window: 5 max_steps: 12 strength_values: [1e9] }
    model {
      net { conv { out_channels: 4 } hidden: [16] }
      autoencoder { embedding_dim: 8 encoder_conv { out_channels: 4 } encoder_hidden: 16
                    decoder_hidden: 16 decoder_channels: 2 }
    })";

inline config::LocusConfig TinyConfig() {
  auto config = ParseConfigText(kTinyConfig, "tiny");
  if (!config.ok()) std::abort();
  return *config;
}

inline model::ModelFile TinyModelFile() {
  const config::LocusConfig config = TinyConfig();
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  bundle.policy_version = 3;
  model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = config;
  return file;
}

}  // namespace locus::fuzz
