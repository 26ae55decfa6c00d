// Warm start (train.init_from): a new run's networks from an earlier run's model file.
//
// Tensors are copied by name and must keep their shapes, except the input channels of a policy
// network's first convolution, which are matched by channel name (env::Game::ActorChannelNames
// and CriticChannelNames of each file's config): a channel the earlier run did not have starts
// with weight 0, so the network computes what it computed before until training moves it, and
// a channel the new run dropped is an error. The optimizer and the counters start afresh.
#pragma once

#include <string>
#include <vector>

#include "common/nn/model_bundle.h"
#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/status.h"

namespace locus::learner {

struct WarmStartReport {
  bool critic = false;                    // the critic came from the file (else it is fresh)
  std::vector<std::string> new_channels;  // the new run's input channels the file lacked
};

// Overwrites the actor's (and the critic's, when `from` has one) weights in `bundle`, built
// for `to`, with those of `from` (`source` names it in errors). Leaves `bundle` unchanged on
// error.
StatusOr<WarmStartReport> WarmStart(const model::ModelFile& from, std::string_view source,
                                    const config::LocusConfig& to, nn::ModelBundle& bundle);

}  // namespace locus::learner
