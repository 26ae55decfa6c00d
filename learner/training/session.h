// A training run in memory: models, environments, optimizers, RNGs and counters, and the
// checkpoint that holds all of it (the codec: learner/checkpoint.h).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "actor/rollout.h"
#include "common/nn/model_bundle.h"
#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/rng.h"
#include "common/status.h"
#include "env/game.h"
#include "env/vector_env.h"
#include "learner/training/ppo.h"

namespace locus::learner {

class Session {
 public:
  // `serial`: the session runs its own environments (the distributed learner has none).
  Session(const config::LocusConfig& config, std::shared_ptr<const env::Game> game,
          nn::ModelBundle bundle, bool serial);

  // Restores everything but the networks' weights (already in the bundle) from a checkpoint.
  Status Restore(const model::ModelFile& file);

  // train.average_policy_fraction: after an update, folds the actor's weights into the running
  // mean once the run is past (1 - f) of `total` env steps. Returns true for the first update
  // it folds in.
  bool Accumulate(int64_t total);

  // train.curriculum: moves to the stage of the run's env steps when it differs from the
  // current one (serial mode: the environments, with a fresh episode in every env; the
  // distributed learner's actors follow the stage its weights name). Returns true when it did.
  bool AdvanceCurriculum();
  // The curriculum stage the environments play (curriculum_size(): env itself).
  int curriculum_stage() const { return stage_; }
  // Data-parallel learner rank `rank` of `ranks` (serial mode): the session plays its share of
  // the ppo.num_envs envs (rank r: a contiguous block, the envs one process would play there),
  // fresh episodes in each; ranks other than 0 draw their actions from streams of their own.
  void ShardEnvs(int rank, int ranks);

  model::ModelFile Checkpoint();
  // The weights the actors get for the update that starts at `env_steps`: the networks, the
  // config, the value normaliser and (train.curriculum) the stage their episodes come from.
  model::ModelFile Weights(int64_t env_steps) const;
  // A hash of the actor's and the critic's weights: versions.csv's, and the ranks' check that
  // they hold the same weights.
  uint64_t WeightsHash() const;

  // The run's state, as a checkpoint holds it. A record rather than an object with hidden
  // state: its one writer is the Trainer of its run (trainer.cc, whose loop reads as the steps
  // it takes on these), the checkpoint codec fills it on Restore, and the invariants that span
  // members (policy_version = update_ + version_offset_; average_ the mean of averaged_ updates;
  // venv_ playing stage_) are kept by the methods above.
  config::LocusConfig config_;
  std::shared_ptr<const env::Game> game_;  // env itself: evaluations, encoder, shapes
  nn::ModelBundle bundle_;
  std::unique_ptr<env::VectorEnv> venv_;  // serial mode only
  std::unique_ptr<actor::RolloutWorker> worker_;
  PpoUpdater updater_;
  Rng action_rng_, shuffle_rng_;
  actor::RolloutBuffer rollout_;
  int64_t update_ = 0, env_steps_ = 0, episodes_ = 0, next_eval_ = 0, skipped_ = 0;
  int64_t version_offset_ = 0;  // policy_version = update_ + version_offset_
  double elapsed_ = 0.0;
  std::vector<float> average_;  // the running mean of the actor's weights (its params' layout)
  int64_t averaged_ = 0;        // updates in it
  int stage_ = 0;               // train.curriculum stage of venv_'s game
  bool sharded_ = false;        // venv_ is a learner rank's share of the envs

 private:
  // The game of curriculum stage `stage` (game_ itself past the last stage).
  std::shared_ptr<const env::Game> StageGame(int stage) const;
  // train.imitation: the worker labels its samples with the expert's actions.
  void SetExpert();
};

}  // namespace locus::learner
