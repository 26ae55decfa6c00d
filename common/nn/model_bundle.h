// ModelBundle: the networks a policy needs, loaded together and checked against each other:
// the actor (action head, optionally an estimate head), the critic (training only), a separate
// estimator (deployed models: a network with only the estimate head, on the actor's inputs),
// and the frozen layout encoder whose embedding they all take as input.
#pragma once

#include <memory>
#include <string>

#include "common/nn/model_io.h"
#include "common/nn/models.h"
#include "common/status.h"

namespace locus::nn {

struct ModelBundle {
  std::unique_ptr<PolicyNet<float>> actor;
  std::unique_ptr<PolicyNet<float>> critic;     // may be null (deployed models)
  std::unique_ptr<PolicyNet<float>> estimator;  // may be null; its only head is "estimate"
  std::unique_ptr<LayoutCoder<float>> encoder;  // null iff actor's embedding_dim == 0
  int64_t policy_version = 0;

  // Loads networks "actor" (required), "critic", "estimator" and "layout_encoder" from `file`
  // and checks that they fit together (same window, embedding sizes equal, the actor has an
  // "action" head, the critic a "value" head, the estimator only an "estimate" head of 2 outputs
  // on the actor's observation). `source` prefixes errors.
  static StatusOr<ModelBundle> FromFile(const model::ModelFile& file, std::string_view source);
  static StatusOr<ModelBundle> Load(const std::string& path);
  // The network whose "estimate" head gives the source estimate: the estimator when there is
  // one, else the actor when it has the head, else null.
  PolicyNet<float>* estimate_net() const;
  // The bundle as a model file (tensors, architecture, policy version).
  model::ModelFile ToFile() const;
};

}  // namespace locus::nn
