// One rollout of `envs` envs of a config's team from its initial weights (seeds fixed), every
// sample tagged with a scenario (i % 3): the input of the PPO update tests, alone and over
// ranks.
#pragma once

#include <gtest/gtest.h>

#include "actor/model_factory.h"
#include "actor/rollout.h"
#include "common/nn/model_bundle.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/vector_env.h"

namespace locus::learner {

inline actor::RolloutBuffer TaggedRollout(const config::LocusConfig& config, int envs, int steps) {
  auto game = env::Game::Create(config.env()).value();
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  env::VectorEnv venv(game, envs, 11, 1);
  venv.Reset();
  actor::RolloutWorker worker(&bundle, &venv);
  Rng rng(5);
  actor::RolloutBuffer ro;
  EXPECT_TRUE(worker.Collect(steps, rng, {}, ro, {}));
  for (int64_t i = 0; i < ro.size(); ++i) ro.scenario[i] = static_cast<uint8_t>(i % 3);
  return ro;
}

}  // namespace locus::learner
