// The tiny training run of the learner tests: small networks and a small autoencoder, so that a
// whole run takes well under a second.
#pragma once

#include <gtest/gtest.h>

#include "common/config.h"

namespace locus::learner {

inline constexpr const char* kTinyConfigText = R"(
    seed: 7
    env { height: 10 width: 10 num_agents: 2 window: 5 max_steps: 12 strength_values: [1e9] }
    eval { interval_env_steps: 96 test_env_steps: 48 }
    model {
      net { conv { out_channels: 4 } hidden: [16] }
      autoencoder { embedding_dim: 8 encoder_conv { out_channels: 4 } encoder_hidden: 16
                    decoder_hidden: 16 decoder_channels: 2 train_layouts: 256
                    heldout_layouts: 32 batch_size: 32 }
    }
    ppo { num_envs: 4 horizon_env_steps: 48 epochs: 2 minibatch_size: 40 lr_schedule: LINEAR }
    train { total_env_steps: 192 checkpoint_every_updates: 1 keep_checkpoints: 2 })";

inline config::LocusConfig TinyConfig() {
  auto config = ParseConfigText(kTinyConfigText, "tiny");
  EXPECT_TRUE(config.ok()) << config.status().ToString();
  EXPECT_TRUE(ValidateConfig(*config).ok());
  return *config;
}

}  // namespace locus::learner
