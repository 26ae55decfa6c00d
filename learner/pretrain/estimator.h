// The estimator by transfer learning (SPEC section 2, "Estimator"; issue 6): the trained policy
// is rolled out greedily on `unreachable` episodes. At the step where the team flags
// "unreachable", each agent's observation and the true source cell are recorded. A new
// 256 -> 2 head ("estimate", the source's (x, y) as a fraction of the area) is trained with MSE
// (Adam) on a copy of the actor's trunk. The copy is frozen, so the action head is unchanged. The
// result is one actor with two heads (action, estimate), the deployed model. The same head on a
// frozen random trunk, and a whole network trained from scratch, are the comparisons that
// measure what the transfer is worth.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/nn/model_bundle.h"
#include "common/proto/config.pb.h"
#include "common/status.h"

namespace locus::learner {

struct EstimatorOptions {
  int64_t episodes = 2000;           // unreachable episodes rolled out
  double validation_fraction = 0.2;  // of the episodes (split by episode)
  int epochs = 40;
  int batch_size = 64;
  double learning_rate = 1e-3;
  uint64_t seed = 0x357;    // episodes, split, head init and minibatch order
  bool comparisons = true;  // also random-frozen-trunk and from-scratch
};

// The recorded data: one row per agent at each episode's flag step.
struct EstimatorData {
  int obs_size = 0, embedding_dim = 0;
  std::vector<float> obs, embedding, target;  // [rows, obs], [rows, D], [rows, 2]
  std::vector<int64_t> episode;               // the episode of each row
  // Per row, the geometric estimate (as a fraction of the area, like `target`): the centroid of
  // the free cells that no agent can reach at the flag step (what shuts the source in).
  std::vector<float> geometric;
  int64_t episodes_rolled = 0, episodes_flagged = 0;
};

struct EstimatorEpoch {
  std::string variant;
  int epoch = 0;
  double train_mse = 0, validation_mse = 0;
};

struct EstimatorVariantResult {
  // "transfer", "random_frozen_trunk", "scratch", "policy_conv_trained_fc" (the policy's
  // convolutions frozen, the fully connected layers and the head trained on their features and
  // the layout embedding), "transfer_on_centroid" (the transfer head trained as a correction to
  // the enclosure centroid), "scratch_on_centroid" (the same correction by a network trained
  // from scratch), and the untrained "mean_baseline" and "enclosure_centroid"
  std::string variant;
  double train_mse = 0, validation_mse = 0;
  double mean_error_m = 0, median_error_m = 0;  // team estimate (mean of its agents'), held out
  int64_t trained_params = 0;
  double seconds = 0;
};

struct EstimatorResult {
  EstimatorData data;
  int64_t train_rows = 0, validation_rows = 0, validation_episodes = 0;
  std::vector<EstimatorEpoch> curve;
  std::vector<EstimatorVariantResult> variants;
  // The policy's file with the estimate of `deployed_variant`: the deployable variant (not a
  // correction to the centroid, which needs the team's positions) of the lowest mean error on the
  // held-out episodes. "transfer": the actor with two heads; any other: the policy's actor and a
  // separate network "estimator" with only the estimate head.
  model::ModelFile deployed;
  std::string deployed_variant;
};

// Rolls out `policy` (greedy) on unreachable episodes of `config`'s environment.
StatusOr<EstimatorData> CollectEstimatorData(nn::ModelBundle& policy,
                                             const config::LocusConfig& config,
                                             const EstimatorOptions& options);

StatusOr<EstimatorResult> FitEstimator(const model::ModelFile& policy_file,
                                       const config::LocusConfig& config,
                                       const EstimatorOptions& options);

}  // namespace locus::learner
