#include "learner/training/session.h"

#include <string>

#include <fmt/format.h>

#include "common/check.h"
#include "common/config.h"
#include "learner/training/checkpoint.h"

namespace locus::learner {
namespace {

// Seed streams of the run seed (the model init, CAE and eval streams are elsewhere).
constexpr uint64_t kTrainEnvStream = 1;  // the serial learner's VectorEnv (actors use others)
constexpr uint64_t kActionStream = 0xAC71;
constexpr uint64_t kShuffleStream = 0x5F1E;

}  // namespace

Session::Session(const config::LocusConfig& config, std::shared_ptr<const env::Game> game,
                 nn::ModelBundle bundle, bool serial)
    : config_(config),
      game_(std::move(game)),
      bundle_(std::move(bundle)),
      updater_(config.ppo(), &bundle_),
      action_rng_(DeriveSeed(config.seed(), {kActionStream})),
      shuffle_rng_(DeriveSeed(config.seed(), {kShuffleStream})) {
  stage_ = CurriculumStageAt(config_.train(), 0);
  if (serial) {
    venv_ = std::make_unique<env::VectorEnv>(StageGame(stage_), config.ppo().num_envs(),
                                             config.seed(), kTrainEnvStream);
    worker_ = std::make_unique<actor::RolloutWorker>(&bundle_, venv_.get());
    worker_->set_flag_belief_threshold(config_.model().flag_belief_threshold());
    SetExpert();
    venv_->Reset();
  }
}

void Session::SetExpert() {
  if (!config_.train().has_imitation()) return;
  env::BayesSearch::Options expert;
  expert.flag_threshold = config_.train().imitation().flag_threshold();
  worker_->set_expert(expert);
}

Status Session::Restore(const model::ModelFile& file) {
  const model::TrainingState& t = file.training();
  LOCUS_RETURN_IF_ERROR(OptimizersFromProto(file, updater_));
  LOCUS_RETURN_IF_ERROR(updater_.value_norm().FromProto(t.value_norm()));
  if (t.update() < 0 || t.env_steps() < 0 || t.episodes() < 0 || t.next_eval_env_steps() < 0)
    return InvalidArgument("negative step counters");
  if (!action_rng_.set_state(RngFromProto(t.action_rng())) ||
      !shuffle_rng_.set_state(RngFromProto(t.shuffle_rng())))
    return InvalidArgument("an RNG state is missing or all zero");
  const std::vector<env::EnvSnapshot> snaps = EnvsFromProto(t);
  // A checkpoint of the distributed learner has no environments: a serial resume of it
  // starts its environments fresh.
  if (venv_ && !snaps.empty()) {
    const int stages = config_.train().curriculum_size();
    if (t.curriculum_stage() < 0 || t.curriculum_stage() > stages)
      return InvalidArgument(fmt::format("curriculum_stage = {} is out of range [0, {}]",
                                         t.curriculum_stage(), stages));
    // The envs' episodes were drawn in the checkpoint's stage (a checkpoint from before
    // train.curriculum existed has none: stage 0, env itself).
    const int stage = stages == 0 ? 0 : t.curriculum_stage();
    if (stage != stage_) venv_->SetGame(StageGame(stage));
    Status restored = venv_->Restore(snaps);
    if (!restored.ok()) {
      if (stage != stage_) venv_->SetGame(StageGame(stage_));
      return restored;
    }
    stage_ = stage;
    worker_->InvalidateEmbeddings();
  }
  update_ = t.update();
  env_steps_ = t.env_steps();
  if (t.version_offset() < 0) return InvalidArgument("negative version_offset");
  version_offset_ = t.version_offset();
  // The distributed learner's actors play the stage of the run's env steps.
  if (!venv_) stage_ = CurriculumStageAt(config_.train(), env_steps_);
  episodes_ = t.episodes();
  next_eval_ = t.next_eval_env_steps();
  elapsed_ = t.elapsed_seconds();
  bundle_.policy_version = file.policy_version();
  if (t.averaged_updates() < 0) return InvalidArgument("negative averaged_updates");
  averaged_ = t.averaged_updates();
  average_.clear();
  if (averaged_ > 0)
    LOCUS_RETURN_IF_ERROR(ReadAverageNetwork(file, averaged_, *bundle_.actor, average_));
  return Status::Ok();
}

void Session::ShardEnvs(int rank, int ranks) {
  LOCUS_CHECK(venv_ && ranks >= 1 && rank >= 0 && rank < ranks);
  const int total = config_.ppo().num_envs();
  LOCUS_CHECK_MSG(total >= ranks, "fewer ppo.num_envs than learner ranks");
  const int first = static_cast<int>(int64_t{total} * rank / ranks);
  const int count = static_cast<int>(int64_t{total} * (rank + 1) / ranks) - first;
  if (rank > 0)
    action_rng_ = Rng(DeriveSeed(config_.seed(), {kActionStream, static_cast<uint64_t>(rank),
                                                  static_cast<uint64_t>(update_)}));
  if (count == total) return;
  sharded_ = true;
  worker_.reset();
  venv_ = std::make_unique<env::VectorEnv>(StageGame(stage_), count, config_.seed(),
                                           kTrainEnvStream, first);
  worker_ = std::make_unique<actor::RolloutWorker>(&bundle_, venv_.get());
  worker_->set_flag_belief_threshold(config_.model().flag_belief_threshold());
  SetExpert();
  venv_->Reset();
}

std::shared_ptr<const env::Game> Session::StageGame(int stage) const {
  if (stage >= config_.train().curriculum_size()) return game_;
  auto game = env::Game::CreateStage(config_, stage);
  // ValidateConfig checked every stage's env.
  LOCUS_CHECK_MSG(game.ok(), std::string(game.status().message()).c_str());
  return *game;
}

bool Session::AdvanceCurriculum() {
  if (config_.train().curriculum_size() == 0) return false;
  const int stage = CurriculumStageAt(config_.train(), env_steps_);
  if (stage == stage_) return false;
  if (venv_) {
    venv_->SetGame(StageGame(stage));
    venv_->Reset();
    worker_->InvalidateEmbeddings();
  }
  stage_ = stage;
  return true;
}

bool Session::Accumulate(int64_t total) {
  const double f = config_.train().average_policy_fraction();
  if (f <= 0.0 || static_cast<double>(env_steps_) <= (1.0 - f) * static_cast<double>(total))
    return false;
  const auto w = bundle_.actor->params();
  if (averaged_ == 0) {
    average_.assign(w.begin(), w.end());
  } else {
    const double k = 1.0 / static_cast<double>(averaged_ + 1);
    for (size_t i = 0; i < w.size(); ++i)
      average_[i] += static_cast<float>((static_cast<double>(w[i]) - average_[i]) * k);
  }
  return ++averaged_ == 1;
}

model::ModelFile Session::Checkpoint() {
  model::ModelFile file = bundle_.ToFile();
  *file.mutable_config() = config_;
  OptimizersToProto(updater_, file);
  model::TrainingState* t = file.mutable_training();
  t->set_update(update_);
  if (version_offset_ > 0) t->set_version_offset(version_offset_);
  t->set_env_steps(env_steps_);
  t->set_episodes(episodes_);
  t->set_next_eval_env_steps(next_eval_);
  *t->mutable_action_rng() = RngToProto(action_rng_);
  *t->mutable_shuffle_rng() = RngToProto(shuffle_rng_);
  if (venv_) {
    // Ranks' shares of the envs are not one process's envs: their checkpoint has none (a resume
    // starts fresh episodes, as after the distributed learner).
    if (!sharded_) EnvsToProto(venv_->Snapshot(), *t);
  }
  if (stage_ > 0) t->set_curriculum_stage(stage_);
  *t->mutable_value_norm() = updater_.value_norm().ToProto();
  t->set_elapsed_seconds(elapsed_);
  t->set_skipped_steps(skipped_);
  if (averaged_ > 0) {
    t->set_averaged_updates(averaged_);
    AddAverageNetwork(*bundle_.actor, average_, file);
  }
  return file;
}

model::ModelFile Session::Weights(int64_t env_steps) const {
  model::ModelFile w = bundle_.ToFile();
  *w.mutable_config() = config_;
  *w.mutable_value_norm() = updater_.value_norm().ToProto();
  if (config_.train().curriculum_size() > 0)
    w.set_curriculum_stage(CurriculumStageAt(config_.train(), env_steps));
  return w;
}

uint64_t Session::WeightsHash() const {
  return HashFloats(bundle_.actor->params()) * 31 + HashFloats(bundle_.critic->params());
}

}  // namespace locus::learner
