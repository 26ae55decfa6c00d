#include "learner/training/trainer.h"

#include <algorithm>
#include <chrono>
#include <deque>
#include <filesystem>
#include <optional>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "actor/model_factory.h"
#include "actor/rollout.h"
#include "common/clock.h"
#include "common/config.h"
#include "common/nn/model_bundle.h"
#include "common/nn/model_io.h"
#include "common/nn/threads.h"
#include "env/game.h"
#include "learner/eval/model_policy.h"
#include "learner/pretrain/cae_pretrain.h"
#include "learner/training/checkpoint.h"
#include "learner/training/metrics.h"
#include "learner/training/ppo.h"
#include "learner/training/run_dir.h"
#include "learner/training/session.h"
#include "learner/training/warm_start.h"

namespace locus::learner {
namespace fs = std::filesystem;
namespace {

using Clock = SteadyClock;

// The layout encoder of a new run: the configured file, the one an earlier attempt at this run
// pre-trained, or a freshly pre-trained one (saved as RUN_DIR/encoder.pb).
StatusOr<std::unique_ptr<nn::LayoutCoder<float>>> AcquireEncoder(
    const config::LocusConfig& config, std::shared_ptr<const env::Game> game,
    const std::string& run_dir, const model::ModelFile* init, spdlog::logger& log) {
  // A warm start's actor was trained on its own encoder's embeddings.
  if (init != nullptr && nn::FindNetwork(*init, "layout_encoder") != nullptr) {
    if (!config.train().encoder_file().empty())
      log.warn("train.encoder_file is ignored: train.init_from brings its own layout encoder");
    log.info("layout encoder: {} (train.init_from)", config.train().init_from());
    return actor::LoadLayoutEncoder(config.train().init_from(), config);
  }
  if (!config.train().encoder_file().empty()) {
    log.info("layout encoder: {}", config.train().encoder_file());
    return actor::LoadLayoutEncoder(config.train().encoder_file(), config);
  }
  const std::string saved = (fs::path(run_dir) / "encoder.pb").string();
  std::error_code ec;
  if (fs::exists(saved, ec)) {
    log.info("layout encoder: {} (pre-trained earlier for this run)", saved);
    return actor::LoadLayoutEncoder(saved, config);
  }
  log.info("no train.encoder_file: pre-training the layout autoencoder on {} layouts first",
           config.model().autoencoder().train_layouts());
  int last_decile = -1;
  auto progress = [&](const CaeProgress& p) {
    const int decile =
        static_cast<int>(10.0 * p.layouts_done / std::max<int64_t>(1, p.layouts_total));
    if (decile == last_decile) return;
    last_decile = decile;
    log.info("pretrain-cae {:>3}%  {}/{} layouts  train BCE {:.4f}  {:.0f} layouts/s", decile * 10,
             p.layouts_done, p.layouts_total, p.train_bce, p.layouts_per_sec);
  };
  auto result = PretrainAutoencoder(config, game, progress);
  if (!result.ok()) return result.status();
  log.info("pretrain-cae done in {:.0f} s: held-out cell accuracy {:.4f}, BCE {:.4f}",
           result->seconds, result->heldout.cell_accuracy, result->heldout.bce);
  if (result->heldout.pocket_layouts >= 0)
    log.info(
        "pretrain-cae pocket map: {} of {} held-out layouts have a pocket; presence right in "
        "{:.4f}, whole map right in {:.4f}",
        result->heldout.pocket_layouts, result->heldout.layouts,
        result->heldout.pocket_presence_accuracy, result->heldout.pocket_map_accuracy);
  model::ModelFile file;
  *file.add_networks() = nn::ExportNetwork("layout_encoder", *result->encoder);
  *file.mutable_config() = config;
  LOCUS_RETURN_IF_ERROR(nn::WriteModelFile(saved, file));
  return std::move(result->encoder);
}

// The session of a new run, or null when `stop` was raised while the encoder pre-trained.
StatusOr<std::unique_ptr<Session>> NewSession(const config::LocusConfig* given,
                                              const TrainerOptions& options, spdlog::logger& log) {
  if (given == nullptr) return InvalidArgument("a new run needs a config");
  const config::LocusConfig& config = *given;
  LOCUS_RETURN_IF_ERROR(ValidateConfig(config));
  LOCUS_RETURN_IF_ERROR(actor::ValidateModelConfig(config));
  auto game = env::Game::Create(config.env());
  if (!game.ok()) return game.status();
  nn::SetNumThreads(config.model().threads());
  std::optional<model::ModelFile> init;
  const std::string& init_path = config.train().init_from();
  if (!init_path.empty()) {
    auto file = nn::ReadModelFile(init_path);
    if (!file.ok()) return InvalidArgument("train.init_from: " + file.status().message());
    init = std::move(file).value();
  }
  auto encoder = AcquireEncoder(config, *game, options.run_dir, init ? &*init : nullptr, log);
  if (!encoder.ok()) return encoder.status();
  if (options.stop && options.stop->load()) return std::unique_ptr<Session>();
  nn::ModelBundle bundle = actor::NewModelBundle(config, std::move(encoder).value());
  std::optional<WarmStartReport> warm;
  if (init) {
    auto report = WarmStart(*init, "train.init_from " + init_path, config, bundle);
    if (!report.ok()) return report.status();
    warm = std::move(report).value();
  }
  auto session =
      std::make_unique<Session>(config, *game, std::move(bundle), options.source == nullptr);
  if (warm) {
    // The critic's outputs are standardised returns: its scale comes with it.
    const model::RunningStatsState* norm = init->has_training() && init->training().has_value_norm()
                                               ? &init->training().value_norm()
                                           : init->has_value_norm() ? &init->value_norm()
                                                                    : nullptr;
    if (warm->critic && norm != nullptr)
      LOCUS_RETURN_IF_ERROR(session->updater_.value_norm().FromProto(*norm));
    log.info("warm start from {} (policy v{}): the actor{}{}", init_path, init->policy_version(),
             warm->critic ? " and the critic" : ", a fresh critic",
             warm->new_channels.empty() ? std::string()
                                        : fmt::format("; new input channels at weight 0: {}",
                                                      fmt::join(warm->new_channels, ", ")));
  }
  return session;
}

// The config a resumed run continues with: the checkpoint's (`saved`), with the train and dist
// sections and the thread count of `given` (the resume's --config) when there is one.
StatusOr<config::LocusConfig> ResumeConfig(const config::LocusConfig* given,
                                           config::LocusConfig saved, spdlog::logger& log) {
  if (given == nullptr) return saved;
  LOCUS_RETURN_IF_ERROR(CheckResumeConfig(*given, saved));
  // The curriculum is the run's own: its stages are where the checkpoint's episodes come from.
  const auto curriculum = saved.train().curriculum();
  const auto& asked = given->train().curriculum();
  bool same = asked.size() == curriculum.size();
  for (int i = 0; same && i < asked.size(); ++i)
    same = asked[i].SerializeAsString() == curriculum[i].SerializeAsString();
  if (!asked.empty() && !same)
    log.warn("train.curriculum of --config is ignored: a resumed run keeps its own ({} stages)",
             curriculum.size());
  *saved.mutable_train() = given->train();
  *saved.mutable_train()->mutable_curriculum() = curriculum;
  *saved.mutable_dist() = given->dist();
  if (given->model().threads() != saved.model().threads()) {
    log.info(
        "model.threads {} -> {}: results stay valid but are no longer bit-identical "
        "to an uninterrupted run",
        saved.model().threads(), given->model().threads());
    saved.mutable_model()->set_threads(given->model().threads());
  }
  LOCUS_RETURN_IF_ERROR(ValidateConfig(saved));
  return saved;
}

// The session of a resumed run: from the newest checkpoint that reads and restores (the newer
// ones are skipped, with a warning). A config that may not resume the run ends it.
StatusOr<std::unique_ptr<Session>> ResumeSession(const config::LocusConfig* given,
                                                 const RunDirectory& run, bool serial) {
  spdlog::logger& log = run.log();
  std::unique_ptr<Session> session;
  std::vector<std::string> skipped;
  const Status walked = WalkCheckpoints(
      run.path().string(),
      [&](const fs::path& path, Candidate& candidate, bool* next) -> Status {
        auto config = ResumeConfig(given, candidate.file.config(), log);
        if (!config.ok()) return config.status();  // the config may not resume this run
        auto game = env::Game::Create(config->env());
        if (!game.ok()) return game.status();
        auto restored =
            std::make_unique<Session>(*config, *game, std::move(candidate.bundle), serial);
        const Status why = restored->Restore(candidate.file);
        *next = true;
        if (!why.ok()) return why;
        log.info("resuming {} from {} (update {}, {} env steps)", run.path().string(),
                 path.string(), restored->update_, restored->env_steps_);
        session = std::move(restored);
        return Status::Ok();
      },
      &skipped);
  for (const std::string& s : skipped) log.warn("skipping checkpoint {}", s);
  if (walked.code() == StatusCode::kNotFound && session == nullptr)
    return NotFound(fmt::format("{}: no valid checkpoint to resume from", run.path().string()));
  if (!walked.ok()) return walked;
  return session;
}

// The training loop over a session in its run directory.
class Trainer {
 public:
  Trainer(RunDirectory& run, Session& session, const TrainerOptions& options)
      : run_(run),
        s_(session),
        config_(session.config_),
        options_(options),
        log_(run.log()),
        steps_per_env_((config_.ppo().horizon_env_steps() + config_.ppo().num_envs() - 1) /
                       config_.ppo().num_envs()),
        env_steps_per_update_(int64_t{steps_per_env_} * config_.ppo().num_envs()),
        total_(config_.train().total_env_steps()),
        eval_seed_(config_.seed() + config_.eval().seed_offset()),
        ranks_(options.ranks != nullptr && options.ranks->size() > 1 ? options.ranks : nullptr) {}

  // Hands the stop flag on, attaches the experience source and logs what the run does.
  Status Start();
  StatusOr<TrainResult> Run();

 private:
  bool Done() const {
    return s_.env_steps_ >= total_ ||
           (options_.stop_after_updates > 0 && s_.update_ >= options_.stop_after_updates);
  }
  // The next update's experience; false when stopped.
  StatusOr<bool> Collect(UpdateRecord& r);
  // The PPO update; false when stopped (the networks are part-updated: the update is dropped).
  bool Update(UpdateRecord& r);
  // The distributed learner publishes the new version at once (inside the update's time), so
  // that the actors start on it while this update is logged and checkpointed; the next Collect
  // finds it published.
  Status Publish(const UpdateRecord& r);
  // Appends weights_'s version and weights hash to versions.csv (before it is published).
  Status RecordVersion();
  // Counts the update into the session and completes its record; `wall` is its time.
  void Account(UpdateRecord& r, double wall);
  // Runs an evaluation and writes its eval.csv row; returns its log line.
  std::string Evaluate();
  // Evaluates at each eval.interval_env_steps boundary the update crossed (once when it
  // crossed several), timed into r.eval_s; returns the log line, if it evaluated.
  std::optional<std::string> MaybeEvaluate(UpdateRecord& r);
  // The update's GFLOP/s, the run's progress and the time left at the recent whole-loop rate.
  void Progress(UpdateRecord& r, double loop_s);
  // Which curriculum stage the training episodes come from, and what it plays.
  std::string CurriculumLine() const;
  // The end-of-run line: where the loop's time went.
  std::string TimeLine() const;
  void Report(const UpdateRecord& r);
  Status MaybeCheckpoint();
  // Checkpoints the last complete update (an update a stop interrupted is dropped) and saves its
  // policy: at the end of the run, and before a failing source ends it.
  Status SaveLast();
  Status Fail(const Status& err);
  TrainResult Finish(bool interrupted);
  double LearningRate() const;
  // Rank 0 of data-parallel learner ranks, or the only process: it evaluates and writes.
  bool Leader() const { return ranks_ == nullptr || ranks_->rank() == 0; }
  // Every rank_check_every updates: the ranks' weights must hash alike.
  Status CheckRanks() const;

  RunDirectory& run_;
  Session& s_;
  const config::LocusConfig& config_;
  const TrainerOptions& options_;
  spdlog::logger& log_;
  const int steps_per_env_;
  const int64_t env_steps_per_update_, total_;
  const uint64_t eval_seed_;
  Collective* const ranks_;  // null: this process alone
  LearnerProgress progress_;
  std::optional<model::ModelFile> weights_;  // the latest published (distributed learner)
  TimeSplit time_;                           // this process's updates
  // (env steps, whole-loop seconds) of the last updates, for the time left.
  std::deque<std::pair<int64_t, double>> recent_;
  model::ModelFile boundary_;  // the checkpoint of the last complete update
  static constexpr int kMaxFailedCheckpoints = 3;
  int failed_checkpoints_ = 0;  // in a row
};

Status Trainer::Start() {
  if (s_.worker_) s_.worker_->set_stop(options_.stop);
  s_.updater_.set_stop(options_.stop);
  s_.updater_.set_collective(ranks_);
  const auto& ppo = config_.ppo();
  if (ranks_ != nullptr && options_.source == nullptr)
    log_.info(
        "data-parallel learner: {}; each rank runs about {} of the {} envs and computes "
        "the gradients of its share of every minibatch",
        ranks_->Describe(), ppo.num_envs() / ranks_->size(), ppo.num_envs());
  if (ranks_ != nullptr && options_.source != nullptr)
    log_.info(
        "data-parallel learner: {}; rank 0 takes the actors' chunks and each rank trains on "
        "its share of every update's streams and computes the gradients of its share of every "
        "minibatch",
        ranks_->Describe());
  if (options_.source && config_.train().has_imitation())
    return InvalidArgument(
        "train.imitation needs the serial learner (--serial): the actors' chunks carry no "
        "expert labels");
  if (options_.source) {
    LOCUS_RETURN_IF_ERROR(options_.source->Attach(&log_, run_.run_id(), config_));
    log_.info(
        "distributed PPO ({}), run {}: {} epochs, minibatch {}, {} env steps in total, {} "
        "thread(s)",
        config_.dist().mode() == config::ASYNC
            ? fmt::format("async, policy lag <= {}", config_.dist().max_policy_lag())
            : std::string("sync"),
        run_.run_id(), ppo.epochs(), ppo.minibatch_size(), total_, nn::NumThreads());
  } else {
    log_.info(
        "serial PPO: {} envs x {} steps = {} env steps ({} samples) per update, {} epochs, "
        "minibatch {}, {} env steps in total, {} thread(s)",
        ppo.num_envs(), steps_per_env_, env_steps_per_update_,
        env_steps_per_update_ * config_.env().num_agents(), ppo.epochs(), ppo.minibatch_size(),
        total_, nn::NumThreads());
  }
  if (config_.train().curriculum_size() > 0) log_.info("{}", CurriculumLine());
  return Status::Ok();
}

StatusOr<TrainResult> Trainer::Run() {
  if (s_.update_ == 0 && s_.next_eval_ == 0) {
    log_.info("{}", Evaluate());
    s_.next_eval_ = config_.eval().interval_env_steps();
  }
  boundary_ = s_.Checkpoint();
  bool interrupted = false;
  while (!Done()) {
    const auto start = Clock::now();
    UpdateRecord r;
    auto collected = Collect(r);
    if (!collected.ok()) return Fail(collected.status());
    r.rollout_s = SecondsSince(start);
    if (!*collected || !Update(r)) {
      interrupted = true;
      break;
    }
    if (Status same = CheckRanks(); !same.ok()) return Fail(same);
    const auto publish_start = Clock::now();
    if (Status published = Publish(r); !published.ok()) return Fail(published);
    r.publish_s = SecondsSince(publish_start);
    r.update_s = SecondsSince(start) - r.rollout_s;
    Account(r, SecondsSince(start));
    const double last_eval_success = progress_.eval_success;
    const std::optional<std::string> eval_line = MaybeEvaluate(r);
    Progress(r, SecondsSince(start));
    run_.AppendTrain(TrainRow(r).row());
    log_.info("{}", UpdateLogLine(r, options_.source != nullptr, last_eval_success));
    if (eval_line) log_.info("{}", *eval_line);
    Report(r);
    if (Status saved = MaybeCheckpoint(); !saved.ok()) return Fail(saved);
    const double loop_s = SecondsSince(start);
    recent_.emplace_back(r.collect.env_steps, loop_s);
    if (recent_.size() > 20) recent_.pop_front();
    time_.collect_s += r.rollout_s;
    time_.gae_s += r.ppo.gae_s;
    time_.epochs_s += r.ppo.epochs_s;
    time_.publish_s += r.publish_s;
    time_.eval_s += r.eval_s;
    time_.wall_s += loop_s;
    time_.update_flops += r.update_flops;
    time_.env_steps += r.collect.env_steps;
    ++time_.updates;
  }
  // The end, a stop request or --stop-after-updates.
  LOCUS_RETURN_IF_ERROR(SaveLast());
  return Finish(interrupted);
}

double Trainer::LearningRate() const {
  const auto& ppo = config_.ppo();
  double lr = ppo.learning_rate();
  if (ppo.lr_schedule() == config::LINEAR)
    lr *= std::max(0.0, 1.0 - static_cast<double>(s_.env_steps_) / static_cast<double>(total_));
  return lr;
}

StatusOr<bool> Trainer::Collect(UpdateRecord& r) {
  if (s_.AdvanceCurriculum()) log_.info("{}", CurriculumLine());
  if (const auto& train = config_.train();
      train.has_imitation() && s_.worker_ && train.imitation().final_coef() == 0.0 &&
      s_.env_steps_ >= train.imitation().anneal_until_env_steps())
    s_.worker_->clear_expert();  // the labels would weigh nothing from here on
  if (options_.source == nullptr) {
    r.collect.env_steps = env_steps_per_update_;
    const bool complete =
        s_.worker_->Collect(steps_per_env_, s_.action_rng_, s_.updater_.value_scale(), s_.rollout_,
                            [&](const env::EpisodeStats& st) { r.episodes.Add(st); });
    if (ranks_ == nullptr) return complete;
    // Every rank's episodes, and a stop any rank saw (then every rank stops here).
    ScenarioSummary& e = r.episodes;
    std::array<double, 9> sums{complete ? 0.0 : 1.0,
                               static_cast<double>(e.episodes),
                               static_cast<double>(e.successes),
                               e.total_length,
                               e.total_cost,
                               e.total_return,
                               static_cast<double>(e.wrong_absent_flags),
                               static_cast<double>(e.wrong_unreachable_flags),
                               static_cast<double>(e.timeouts)};
    ranks_->Sum(sums);
    e.episodes = static_cast<int64_t>(sums[1]);
    e.successes = static_cast<int64_t>(sums[2]);
    e.total_length = sums[3];
    e.total_cost = sums[4];
    e.total_return = sums[5];
    e.wrong_absent_flags = static_cast<int64_t>(sums[6]);
    e.wrong_unreachable_flags = static_cast<int64_t>(sums[7]);
    e.timeouts = static_cast<int64_t>(sums[8]);
    return sums[0] == 0.0;
  }
  // The first update's (later ones come with Publish).
  if (!weights_) {
    weights_ = s_.Weights(s_.env_steps_);
    LOCUS_RETURN_IF_ERROR(RecordVersion());
  }
  return options_.source->Collect(*weights_, s_.rollout_, r.episodes, r.collect);
}

bool Trainer::Update(UpdateRecord& r) {
  s_.updater_.set_imitation_coef(ImitationCoefAt(config_.train(), s_.env_steps_));
  r.ppo = s_.updater_.Update(s_.rollout_, LearningRate(), s_.shuffle_rng_);
  if (r.ppo.cancelled) return false;
  ++s_.update_;
  s_.bundle_.policy_version = s_.update_ + s_.version_offset_;
  return true;
}

Status Trainer::RecordVersion() {
  if (!Leader()) return Status::Ok();
  return run_.RecordVersion(weights_->policy_version(), s_.WeightsHash());
}

Status Trainer::Publish(const UpdateRecord& r) {
  if (options_.source == nullptr) return Status::Ok();
  // The next update's: its stage is that of the env steps after this one.
  weights_ = s_.Weights(s_.env_steps_ + r.collect.env_steps);
  LOCUS_RETURN_IF_ERROR(RecordVersion());
  return options_.source->Publish(*weights_);
}

void Trainer::Account(UpdateRecord& r, double wall) {
  s_.env_steps_ += r.collect.env_steps;
  if (s_.Accumulate(total_))
    log_.info(
        "policy.pb will hold the mean of the actor's weights from update {} ({} env "
        "steps) on",
        s_.update_, s_.env_steps_);
  s_.episodes_ += r.episodes.episodes;
  s_.skipped_ += r.ppo.skipped;
  s_.elapsed_ += wall;
  r.update = s_.update_;
  r.env_steps = s_.env_steps_;
  r.policy_version = s_.bundle_.policy_version;
  r.seconds = s_.elapsed_;
  r.env_steps_per_s = static_cast<double>(r.collect.env_steps) / wall;
  r.value_scale = s_.updater_.value_scale();
}

Status Trainer::CheckRanks() const {
  if (ranks_ == nullptr || options_.rank_check_every <= 0 ||
      s_.update_ % options_.rank_check_every != 0)
    return Status::Ok();
  const uint64_t mine = s_.WeightsHash();
  const std::vector<int64_t> all = ranks_->AllGather(static_cast<int64_t>(mine));
  for (int r = 1; r < ranks_->size(); ++r)
    if (all[r] != all[0])
      return Internal(fmt::format(
          "the learner ranks diverged at update {}: rank {}'s weights differ from rank 0's "
          "(hash {:016x} against {:016x}); do all ranks run the same binary and config?",
          s_.update_, r, static_cast<uint64_t>(all[r]), static_cast<uint64_t>(all[0])));
  return Status::Ok();
}

std::string Trainer::Evaluate() {
  if (!Leader()) return std::string();  // rank 0 evaluates for the run
  const auto start = Clock::now();
  const EvalSummary e = EvaluateGreedy(s_.bundle_, s_.game_, config_.eval().test_env_steps(),
                                       eval_seed_, 16, config_.model().flag_belief_threshold());
  run_.AppendEval(EvalRow(s_.update_, s_.env_steps_, e).row());
  progress_.eval_success = e.overall.success_rate();
  progress_.eval_return = e.overall.mean_return();
  progress_.eval_env_steps = s_.env_steps_;
  for (int k = 0; k < env::kNumScenarios; ++k) {
    const ScenarioSummary& sc = e.per_scenario[k];
    progress_.eval_success_by_scenario[k] = sc.episodes ? sc.success_rate() : -1.0;
    progress_.eval_length_by_scenario[k] = sc.episodes ? sc.mean_length() : -1.0;
    progress_.eval_return_by_scenario[k] = sc.episodes ? sc.mean_return() : -1.0;
  }
  return EvalLogLine(s_.env_steps_, e, SecondsSince(start));
}

std::optional<std::string> Trainer::MaybeEvaluate(UpdateRecord& r) {
  const int64_t interval = config_.eval().interval_env_steps();
  std::optional<std::string> line;
  while (s_.env_steps_ >= s_.next_eval_) {
    if (s_.next_eval_ + interval > s_.env_steps_) {
      const auto start = Clock::now();
      line = Evaluate();
      r.eval_s += SecondsSince(start);
    }
    s_.next_eval_ += interval;
  }
  return line;
}

void Trainer::Progress(UpdateRecord& r, double loop_s) {
  // Forward and backward of the actor and the critic: about 3 x the forward multiply-adds,
  // 2 FLOPs each.
  const double macs =
      static_cast<double>(s_.bundle_.actor->MacsPerSample() + s_.bundle_.critic->MacsPerSample());
  r.update_flops = 6.0 * macs * static_cast<double>(r.ppo.sample_passes);
  r.update_gflops = r.ppo.epochs_s > 0 ? r.update_flops / r.ppo.epochs_s / 1e9 : 0.0;
  r.done = std::min(1.0, static_cast<double>(s_.env_steps_) / static_cast<double>(total_));
  int64_t steps = r.collect.env_steps;
  double seconds = loop_s;
  for (const auto& [n, t] : recent_) {
    steps += n;
    seconds += t;
  }
  if (steps > 0 && seconds > 0)
    r.eta_s = static_cast<double>(std::max<int64_t>(0, total_ - s_.env_steps_)) * seconds /
              static_cast<double>(steps);
}

std::string Trainer::CurriculumLine() const {
  const auto& stages = config_.train().curriculum();
  const int k = s_.curriculum_stage();
  if (k >= stages.size())
    return fmt::format("curriculum: past its {} stages at {} env steps, training on env itself",
                       stages.size(), s_.env_steps_);
  const config::EnvConfig env = CurriculumEnv(config_, k);
  const int side = env.playable_size();
  return fmt::format(
      "curriculum stage {} of {} (until {} env steps): {}, up to {} obstacle pieces, S in "
      "{{{}}}",
      k + 1, stages.size(), stages[k].until_env_steps(),
      side > 0 ? fmt::format("a {} x {} playable area", side, side) : std::string("the whole grid"),
      env.max_obstacles(),
      !env.strength_values().empty()
          ? fmt::format("{:g}", fmt::join(env.strength_values(), ", "))
          : (env.has_strength_range()
                 ? fmt::format("[{}, {}]", env.strength_range().min(), env.strength_range().max())
                 : std::string("1e+08, 5e+08, 1e+09")));
}

std::string Trainer::TimeLine() const {
  const TimeSplit& t = time_;
  const double wall = std::max(1e-9, t.wall_s);
  return fmt::format(
      "this process: {} updates, {} env steps in {:.0f} s ({:.0f} env steps/s including "
      "evaluations and checkpoints): collect {:.1f}%, GAE {:.1f}%, PPO epochs {:.1f}% ({:.1f} "
      "GFLOP/s), publish {:.1f}%, evaluation {:.1f}%, other {:.1f}%",
      t.updates, t.env_steps, t.wall_s, static_cast<double>(t.env_steps) / wall,
      100 * t.collect_s / wall, 100 * t.gae_s / wall, 100 * t.epochs_s / wall, t.update_gflops(),
      100 * t.publish_s / wall, 100 * t.eval_s / wall, 100 * t.other_s() / wall);
}

void Trainer::Report(const UpdateRecord& r) {
  if (options_.source == nullptr) return;
  progress_.update = r.update;
  progress_.policy_version = r.policy_version;
  progress_.env_steps = r.env_steps;
  progress_.env_steps_per_s = r.env_steps_per_s;
  progress_.policy_loss = r.ppo.policy_loss;
  progress_.value_loss = r.ppo.value_loss;
  progress_.entropy = r.ppo.entropy;
  progress_.approx_kl = r.ppo.approx_kl;
  progress_.clip_fraction = r.ppo.clip_fraction;
  progress_.total_env_steps = total_;
  progress_.eta_s = r.eta_s;
  progress_.wall_s = r.seconds;
  progress_.train_return = r.episodes.mean_return();
  progress_.train_length = r.episodes.mean_length();
  progress_.train_success = r.episodes.episodes ? r.episodes.success_rate() : -1.0;
  options_.source->Report(progress_);
}

Status Trainer::MaybeCheckpoint() {
  boundary_ = s_.Checkpoint();
  if (s_.update_ % config_.train().checkpoint_every_updates() != 0) return Status::Ok();
  Status written = run_.WriteCheckpoint(boundary_);
  if (written.ok()) {
    failed_checkpoints_ = 0;
    return written;
  }
  // A full disk (or a quota) leaves the checkpoints already written as they were: the write is
  // atomic. Training goes on and tries again at the next checkpoint; three failures in a row
  // end the run with the error.
  const auto newest = run_.Checkpoints();
  log_.error("checkpoint of update {} not written: {}; the newest checkpoint is still {}",
             s_.update_, written.message(),
             newest.empty() ? std::string("none") : newest.front().string());
  if (++failed_checkpoints_ >= kMaxFailedCheckpoints) return written;
  return Status::Ok();
}

Status Trainer::SaveLast() {
  LOCUS_RETURN_IF_ERROR(run_.WriteCheckpoint(boundary_));
  return run_.WritePolicy(PolicyFile(boundary_));
}

Status Trainer::Fail(const Status& err) {
  log_.error("{}; saving the last complete update ({}) before stopping", err.ToString(),
             boundary_.training().update());
  if (Status saved = SaveLast(); !saved.ok()) log_.error("could not save it: {}", saved.ToString());
  return err;
}

TrainResult Trainer::Finish(bool interrupted) {
  const model::TrainingState& t = boundary_.training();
  TrainResult result;
  result.interrupted = interrupted;
  result.policy_path = run_.PolicyPath();
  result.updates = t.update();
  result.env_steps = t.env_steps();
  result.time = time_;
  log_.info(
      "{} after update {} ({} env steps, {:.0f} s of training, {:.0f} env steps/s overall): "
      "checkpoint {}, policy {}",
      interrupted ? "stopped" : (s_.env_steps_ >= total_ ? "done" : "paused"), t.update(),
      result.env_steps, t.elapsed_seconds(), result.env_steps / std::max(1e-9, t.elapsed_seconds()),
      run_.CheckpointPath(t.update()), result.policy_path);
  if (const int64_t n = t.averaged_updates(); n > 0)
    log_.info("policy {} is the mean of the actor's weights over the last {} updates",
              result.policy_path, n);
  if (time_.updates > 0) log_.info("{}", TimeLine());
  if (options_.source) {
    // The run's last status: monitors see it end (the sample stays for late joiners).
    progress_.state = !interrupted && s_.env_steps_ >= total_ ? "finished" : "stopped";
    progress_.eta_s = 0;
    options_.source->Report(progress_);
    log_.info("{}", options_.source->Summary());
  }
  return result;
}

}  // namespace

StatusOr<TrainResult> TrainSerial(const config::LocusConfig* given, const TrainerOptions& options) {
  Collective* ranks =
      options.ranks != nullptr && options.ranks->size() > 1 ? options.ranks : nullptr;
  const bool leader = ranks == nullptr || ranks->rank() == 0;
  std::optional<RunDirectory> run;
  std::unique_ptr<Session> session;
  // Rank 0 opens (creates, locks) the run directory and makes the session first: it may
  // pre-train the layout encoder, which the other ranks then read from the run directory.
  const auto start = [&]() -> Status {
    if (leader) {
      auto opened = RunDirectory::Open(options.run_dir, options.resume, options.log_to_stderr);
      if (!opened.ok()) return opened.status();
      run.emplace(std::move(opened).value());
    } else {
      run.emplace(RunDirectory::Follower(options.run_dir, ranks->rank()));
    }
    auto made = options.resume ? ResumeSession(given, *run, options.source == nullptr)
                               : NewSession(given, options, run->log());
    if (!made.ok()) return made.status();
    session = std::move(made).value();
    return Status::Ok();
  };
  Status started = leader ? start() : Status::Ok();
  if (ranks != nullptr) {
    // Every rank makes the same two gathers unless rank 0 did not start (then none goes on).
    // 0: started, 1: failed, 2: stopped before it had a session.
    const auto outcome = [&] {
      return static_cast<int64_t>(!started.ok() ? 1 : (session == nullptr ? 2 : 0));
    };
    const std::vector<int64_t> first = ranks->AllGather(leader ? outcome() : 0);
    if (first[0] == 1 && !leader)
      return Status(StatusCode::kUnavailable,
                    "learner rank 0 could not start the run (its log says why)");
    if (first[0] == 0) {
      if (!leader) started = start();
      const std::vector<int64_t> all = ranks->AllGather(outcome());
      for (int r = 0; r < ranks->size(); ++r)
        if (all[r] != 0 && outcome() == 0)
          return Status(
              StatusCode::kUnavailable,
              fmt::format("learner rank {} could not start the run (its log says why)", r));
    }
  }
  if (!started.ok()) return started;
  if (session == nullptr) {
    TrainResult stopped;
    stopped.interrupted = true;
    return stopped;
  }
  Session& s = *session;
  nn::SetNumThreads(s.config_.model().threads());
  if (ranks != nullptr) {
    if (options.source == nullptr) {
      if (s.config_.ppo().num_envs() < ranks->size())
        return InvalidArgument(fmt::format("ppo.num_envs = {} is fewer than the {} learner ranks",
                                           s.config_.ppo().num_envs(), ranks->size()));
      // A resumed run's environments were rank 0's alone: every rank starts fresh episodes.
      // (With actors, rank 0's source shares out each update's rollout: learner/rank_share.h.)
      s.ShardEnvs(ranks->rank(), ranks->size());
    }
    ranks->Broadcast(s.bundle_.actor->params(), 0);
    ranks->Broadcast(s.bundle_.critic->params(), 0);
  }
  // A new run keeps no row of an earlier start that never checkpointed (its eval at 0 included).
  LOCUS_RETURN_IF_ERROR(run->Begin(s.config_, options.resume ? s.update_ : -1));
  // A distributed learner resumed behind versions its predecessor published: the next version
  // skips past them and past the policy lag, so their chunks are stale, never used.
  const int64_t dead = run->last_recorded_version();
  if (options.source && options.resume && dead > s.bundle_.policy_version) {
    const int64_t lag =
        s.config_.dist().mode() == config::ASYNC ? s.config_.dist().max_policy_lag() : 0;
    s.version_offset_ = dead + lag - s.update_;
    run->log().info(
        "versions up to v{} were published after checkpoint v{}: the next update is v{}, so "
        "none of their chunks is used",
        dead, s.bundle_.policy_version, s.update_ + 1 + s.version_offset_);
  }
  Trainer trainer(*run, s, options);
  LOCUS_RETURN_IF_ERROR(trainer.Start());
  return trainer.Run();
}

}  // namespace locus::learner
