// `locus-eval model-forward`: runs a model file's actor (and critic) on observations given as
// JSON (format in docs/MODEL_FORMAT.md) and returns logits, masked probabilities and values.
#pragma once

#include <nlohmann/json.hpp>

#include "common/nn/model_bundle.h"
#include "common/status.h"

namespace locus::learner {

// `input` is {"observations": [{"actor": [...], "mask": [...], "layout" | "embedding": [...],
// "critic": [...]}, ...]}. Errors name the observation index and field.
StatusOr<nlohmann::json> ModelForward(nn::ModelBundle& model, const nlohmann::json& input);

}  // namespace locus::learner
