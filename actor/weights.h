// A weights sample (topic locus/weights) read back: the schema version, the model file (framing,
// checksum), the config it carries, and networks that load and fit together. What each reader
// needs on top (the actor: a critic that matches the config; the agent: an action head) it
// checks itself.
#pragma once

#include "common/nn/model_bundle.h"
#include "common/status.h"
#include "idl/locus.h"

namespace locus::actor {

struct LoadedWeights {
  model::ModelFile file;
  nn::ModelBundle bundle;
};

StatusOr<LoadedWeights> LoadWeights(const idl::Weights& weights);

}  // namespace locus::actor
