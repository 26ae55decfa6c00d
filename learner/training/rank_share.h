// Learner ranks of the distributed learner (`mpirun -np R locus-learner --config ... --out ...`
// with actors): rank 0 alone talks to the actors (its DistributedSource), and every update's
// experience is shared out from it, so that each rank trains on its share of the streams as the
// serial learner's ranks do on their share of the envs (PpoUpdater sums the gradients).
#pragma once

#include <string>

#include "learner/training/collective.h"
#include "learner/training/trainer.h"

namespace locus::learner {

class RankShareSource final : public ExperienceSource {
 public:
  // `ranks` has more than one rank; `leader_source` is rank 0's source (the actors' chunks) on
  // rank 0 and null on every other rank.
  RankShareSource(Collective* ranks, ExperienceSource* leader_source);

  Status Attach(spdlog::logger* log, const std::string& run_id,
                const config::LocusConfig& config) override;
  // Rank 0 collects and broadcasts the update's rollout (its shape, what it holds, the collect
  // statistics and episodes, or that it stopped or failed); every rank keeps streams
  // [r * S / R, (r + 1) * S / R) of its S streams in `out`. Collective: every rank calls it.
  StatusOr<bool> Collect(const model::ModelFile& weights, actor::RolloutBuffer& out,
                         ScenarioSummary& episodes, CollectStats& stats) override;
  Status Publish(const model::ModelFile& weights) override;  // rank 0 only
  void Report(const LearnerProgress& progress) override;     // rank 0 only
  std::string Summary() const override;

 private:
  bool leader() const { return ranks_->rank() == 0; }

  Collective* const ranks_;
  ExperienceSource* const source_;
  actor::RolloutBuffer whole_;  // rank 0: the update's whole rollout; others: the broadcast copy
};

}  // namespace locus::learner
