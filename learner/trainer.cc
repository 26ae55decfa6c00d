#include "learner/trainer.h"

#include <google/protobuf/util/message_differencer.h>
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <random>
#include <sstream>

#include <fmt/format.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_bundle.h"
#include "common/nn/model_io.h"
#include "common/nn/threads.h"
#include "env/game.h"
#include "env/vector_env.h"
#include "learner/cae_pretrain.h"
#include "actor/model_factory.h"
#include "learner/model_policy.h"
#include "learner/ppo.h"
#include "actor/rollout.h"

namespace locus::learner {
namespace fs = std::filesystem;
namespace {

// Seed streams of the run seed (the model init, CAE and eval streams are elsewhere).
constexpr uint64_t kTrainEnvStream = 1;  // the serial learner's VectorEnv (actors use others)
constexpr uint64_t kActionStream = 0xAC71;
constexpr uint64_t kShuffleStream = 0x5F1E;

// The checkpoint's running mean of the actor's weights (train.average_policy_fraction).
constexpr const char* kAverageNetwork = "actor_average";

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

constexpr const char* kTrainHeader =
    "update,env_steps,samples,policy_version,seconds,env_steps_per_s,rollout_s,update_s,"
    "learning_rate,policy_loss,value_loss,entropy,approx_kl,clip_fraction,explained_variance,"
    "actor_grad_norm,critic_grad_norm,epochs,minibatches,skipped,value_norm_mean,value_norm_std,"
    "train_episodes,train_return,train_length,train_success,actors,chunks,stale_chunks,rejected_chunks,"
    "lag_mean,lag_max";

std::string EvalHeader() {
  std::string h = "update,env_steps,episodes,return,length,cost,success";
  for (int s = 0; s < env::kNumScenarios; ++s) {
    const std::string name(env::ScenarioName(static_cast<env::Scenario>(s)));
    h += fmt::format(",{0}_episodes,{0}_return,{0}_length,{0}_cost,{0}_success", name);
  }
  return h;
}

std::string SummaryColumns(const ScenarioSummary& s) {
  return fmt::format("{},{:.6g},{:.6g},{:.6g},{:.6g}", s.episodes, s.mean_return(), s.mean_length(),
                     s.mean_cost(), s.success_rate());
}

std::string CheckpointName(int64_t update) { return fmt::format("ckpt-{:08d}.pb", update); }

// Checkpoint paths of run_dir, newest first.
std::vector<fs::path> ListCheckpoints(const std::string& run_dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  const fs::path dir = fs::path(run_dir) / "checkpoints";
  if (!fs::is_directory(dir, ec)) return out;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.size() == 16 && name.rfind("ckpt-", 0) == 0 && name.ends_with(".pb")) out.push_back(entry.path());
  }
  std::sort(out.begin(), out.end(), std::greater<>());
  return out;
}

// Keeps the rows of a CSV whose first column (the update) is <= `update`: a resumed run
// rewrites what the interrupted one logged after its checkpoint.
Status TruncateCsv(const fs::path& path, const std::string& header, int64_t update) {
  std::error_code ec;
  std::string kept = header + "\n";
  if (fs::exists(path, ec)) {
    std::ifstream in(path);
    std::string line;
    bool first = true;
    while (std::getline(in, line)) {
      if (first) {
        first = false;
        continue;
      }
      const auto comma = line.find(',');
      try {
        if (comma != std::string::npos && std::stoll(line.substr(0, comma)) <= update) kept += line + "\n";
      } catch (const std::exception&) {
        // A torn last line of a killed run: dropped.
      }
    }
  }
  return WriteFileAtomic(path.string(), kept);
}

std::array<uint64_t, 4> RngFromProto(const model::RngState& s) {
  std::array<uint64_t, 4> out{};
  for (int i = 0; i < 4 && i < s.words_size(); ++i) out[i] = s.words(i);
  return out;
}
model::RngState RngToProto(const Rng& rng) {
  model::RngState s;
  for (uint64_t w : rng.state()) s.add_words(w);
  return s;
}

void AdamToProto(nn::Adam<float>& opt, model::AdamState* out) {
  out->set_steps(opt.steps());
  out->set_learning_rate(opt.options().learning_rate);
  out->mutable_first_moment()->Assign(opt.first_moment().begin(), opt.first_moment().end());
  out->mutable_second_moment()->Assign(opt.second_moment().begin(), opt.second_moment().end());
}

Status AdamFromProto(const model::AdamState& in, std::string_view network, nn::Adam<float>& opt) {
  const auto m = opt.first_moment(), v = opt.second_moment();
  if (in.first_moment_size() != static_cast<int>(m.size()) ||
      in.second_moment_size() != static_cast<int>(v.size()))
    return InvalidArgument(fmt::format("{} optimizer state has {} / {} moments, the network has {} parameters",
                                       network, in.first_moment_size(), in.second_moment_size(), m.size()));
  if (in.steps() < 0) return InvalidArgument(fmt::format("{} optimizer step count {} < 0", network, in.steps()));
  for (int i = 0; i < in.first_moment_size(); ++i)
    if (!std::isfinite(in.first_moment(i)) || !std::isfinite(in.second_moment(i)) || in.second_moment(i) < 0)
      return InvalidArgument(fmt::format("{} optimizer moment {} is not finite", network, i));
  std::copy(in.first_moment().begin(), in.first_moment().end(), m.begin());
  std::copy(in.second_moment().begin(), in.second_moment().end(), v.begin());
  opt.set_steps(in.steps());
  return Status::Ok();
}

// A training run in memory: models, environments, optimizer, RNGs and counters.
class Session {
 public:
  // `serial`: the session runs its own environments (the distributed learner has none).
  Session(const config::LocusConfig& config, std::shared_ptr<const env::Game> game, nn::ModelBundle bundle,
          bool serial)
      : config_(config),
        game_(std::move(game)),
        bundle_(std::move(bundle)),
        updater_(config.ppo(), &bundle_),
        action_rng_(DeriveSeed(config.seed(), {kActionStream})),
        shuffle_rng_(DeriveSeed(config.seed(), {kShuffleStream})) {
    if (serial) {
      venv_ = std::make_unique<env::VectorEnv>(game_, config.ppo().num_envs(), config.seed(), kTrainEnvStream);
      worker_ = std::make_unique<actor::RolloutWorker>(&bundle_, venv_.get());
      venv_->Reset();
    }
  }

  // Restores everything but the networks' weights (already in the bundle) from a checkpoint.
  Status Restore(const model::ModelFile& file) {
    const model::TrainingState& t = file.training();
    for (const char* name : {"actor", "critic"}) {
      const model::Network* net = nn::FindNetwork(file, name);
      if (net == nullptr || !net->has_adam())
        return InvalidArgument(fmt::format("network '{}' has no optimizer state", name));
    }
    LOCUS_RETURN_IF_ERROR(AdamFromProto(nn::FindNetwork(file, "actor")->adam(), "actor", updater_.actor_optimizer()));
    LOCUS_RETURN_IF_ERROR(AdamFromProto(nn::FindNetwork(file, "critic")->adam(), "critic", updater_.critic_optimizer()));
    LOCUS_RETURN_IF_ERROR(updater_.value_norm().FromProto(t.value_norm()));
    if (t.update() < 0 || t.env_steps() < 0 || t.episodes() < 0 || t.next_eval_env_steps() < 0)
      return InvalidArgument("negative step counters");
    if (!action_rng_.set_state(RngFromProto(t.action_rng())) ||
        !shuffle_rng_.set_state(RngFromProto(t.shuffle_rng())))
      return InvalidArgument("an RNG state is missing or all zero");
    std::vector<env::EnvSnapshot> snaps(t.envs_size());
    for (int e = 0; e < t.envs_size(); ++e) {
      snaps[e].seed_stream = RngFromProto(t.envs(e).seed_stream());
      snaps[e].episode_seed = t.envs(e).episode_seed();
      snaps[e].actions.assign(t.envs(e).actions().begin(), t.envs(e).actions().end());
    }
    // A checkpoint of the distributed learner has no environments: a serial resume of it
    // starts its environments fresh.
    if (venv_ && !snaps.empty()) {
      LOCUS_RETURN_IF_ERROR(venv_->Restore(snaps));
      worker_->InvalidateEmbeddings();
    }
    update_ = t.update();
    env_steps_ = t.env_steps();
    episodes_ = t.episodes();
    next_eval_ = t.next_eval_env_steps();
    elapsed_ = t.elapsed_seconds();
    bundle_.policy_version = file.policy_version();
    if (t.averaged_updates() < 0) return InvalidArgument("negative averaged_updates");
    averaged_ = t.averaged_updates();
    average_.clear();
    if (averaged_ > 0) {
      const model::Network* avg = nn::FindNetwork(file, kAverageNetwork);
      if (avg == nullptr)
        return InvalidArgument(
            fmt::format("the actor's mean over {} updates is missing (no network '{}')", averaged_,
                        kAverageNetwork));
      average_.resize(bundle_.actor->params().size());
      LOCUS_RETURN_IF_ERROR(nn::ImportTensors(*avg, bundle_.actor->slots(), average_));
    }
    return Status::Ok();
  }

  // train.average_policy_fraction: after an update, folds the actor's weights into the running
  // mean once the run is past (1 - f) of `total` env steps. Returns true for the first update
  // it folds in.
  bool Accumulate(int64_t total) {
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

  model::ModelFile Checkpoint() {
    model::ModelFile file = bundle_.ToFile();
    *file.mutable_config() = config_;
    for (auto& net : *file.mutable_networks()) {
      if (net.name() == "actor") AdamToProto(updater_.actor_optimizer(), net.mutable_adam());
      if (net.name() == "critic") AdamToProto(updater_.critic_optimizer(), net.mutable_adam());
    }
    model::TrainingState* t = file.mutable_training();
    t->set_update(update_);
    t->set_env_steps(env_steps_);
    t->set_episodes(episodes_);
    t->set_next_eval_env_steps(next_eval_);
    *t->mutable_action_rng() = RngToProto(action_rng_);
    *t->mutable_shuffle_rng() = RngToProto(shuffle_rng_);
    if (venv_)
      for (const env::EnvSnapshot& s : venv_->Snapshot()) {
        model::EnvSnapshot* out = t->add_envs();
        for (uint64_t w : s.seed_stream) out->mutable_seed_stream()->add_words(w);
        out->set_episode_seed(s.episode_seed);
        out->mutable_actions()->Assign(s.actions.begin(), s.actions.end());
      }
    *t->mutable_value_norm() = updater_.value_norm().ToProto();
    t->set_elapsed_seconds(elapsed_);
    t->set_skipped_steps(skipped_);
    if (averaged_ > 0) {
      t->set_averaged_updates(averaged_);
      model::Network* avg = file.add_networks();
      *avg = *nn::FindNetwork(file, "actor");
      avg->set_name(kAverageNetwork);
      avg->clear_adam();
      // ExportNetwork writes one tensor per slot, in slot order.
      const std::vector<nn::TensorSlot>& slots = bundle_.actor->slots();
      for (size_t i = 0; i < slots.size(); ++i) {
        auto* data = avg->mutable_tensors(static_cast<int>(i))->mutable_data();
        std::copy_n(average_.begin() + slots[i].offset, slots[i].size(), data->begin());
      }
    }
    return file;
  }

  config::LocusConfig config_;
  std::shared_ptr<const env::Game> game_;
  nn::ModelBundle bundle_;
  std::unique_ptr<env::VectorEnv> venv_;   // serial mode only
  std::unique_ptr<actor::RolloutWorker> worker_;
  PpoUpdater updater_;
  Rng action_rng_, shuffle_rng_;
  actor::RolloutBuffer rollout_;
  int64_t update_ = 0, env_steps_ = 0, episodes_ = 0, next_eval_ = 0, skipped_ = 0;
  double elapsed_ = 0.0;
  std::vector<float> average_;  // the running mean of the actor's weights (its params' layout)
  int64_t averaged_ = 0;        // updates in it
};

// A policy file: the networks without optimizer or training state. A checkpoint's running mean
// of the actor (train.average_policy_fraction) becomes the policy file's actor.
model::ModelFile PolicyFile(model::ModelFile checkpoint) {
  auto* nets = checkpoint.mutable_networks();
  for (int i = 0; i < nets->size(); ++i) {
    if (nets->Get(i).name() != kAverageNetwork) continue;
    for (auto& net : *nets)
      if (net.name() == "actor") *net.mutable_tensors() = nets->Get(i).tensors();
    nets->DeleteSubrange(i, 1);
    break;
  }
  checkpoint.clear_training();
  for (auto& net : *nets) net.clear_adam();
  return checkpoint;
}

std::shared_ptr<spdlog::logger> MakeLogger(const std::string& run_dir, bool to_stderr) {
  std::vector<spdlog::sink_ptr> sinks;
  if (to_stderr) sinks.push_back(std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
  sinks.push_back(std::make_shared<spdlog::sinks::basic_file_sink_mt>(
      (fs::path(run_dir) / "learner.log").string(), /*truncate=*/false));
  auto logger = std::make_shared<spdlog::logger>("learner", sinks.begin(), sinks.end());
  logger->set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] %v");
  logger->flush_on(spdlog::level::info);
  return logger;
}

// The layout encoder of a new run: the configured file, the one an earlier attempt at this run
// pre-trained, or a freshly pre-trained one (saved as RUN_DIR/encoder.pb).
StatusOr<std::unique_ptr<nn::LayoutCoder<float>>> AcquireEncoder(
    const config::LocusConfig& config, std::shared_ptr<const env::Game> game,
    const std::string& run_dir, spdlog::logger& log) {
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
    const int decile = static_cast<int>(10.0 * p.layouts_done / std::max<int64_t>(1, p.layouts_total));
    if (decile == last_decile) return;
    last_decile = decile;
    log.info("pretrain-cae {:>3}%  {}/{} layouts  train BCE {:.4f}  {:.0f} layouts/s", decile * 10,
             p.layouts_done, p.layouts_total, p.train_bce, p.layouts_per_sec);
  };
  auto result = PretrainAutoencoder(config, game, progress);
  if (!result.ok()) return result.status();
  log.info("pretrain-cae done in {:.0f} s: held-out cell accuracy {:.4f}, BCE {:.4f}", result->seconds,
           result->heldout.cell_accuracy, result->heldout.bce);
  if (result->heldout.pocket_layouts >= 0)
    log.info("pretrain-cae pocket map: {} of {} held-out layouts have a pocket; presence right in "
             "{:.4f}, whole map right in {:.4f}",
             result->heldout.pocket_layouts, result->heldout.layouts,
             result->heldout.pocket_presence_accuracy, result->heldout.pocket_map_accuracy);
  model::ModelFile file;
  *file.add_networks() = nn::ExportNetwork("layout_encoder", *result->encoder);
  *file.mutable_config() = config;
  LOCUS_RETURN_IF_ERROR(nn::WriteModelFile(saved, file));
  return std::move(result->encoder);
}

Status CheckResumeConfig(const config::LocusConfig& given, const config::LocusConfig& saved) {
  config::LocusConfig a = given, b = saved;
  a.clear_train();
  b.clear_train();
  a.mutable_model()->clear_threads();  // may change too (bit-identity holds at equal threads)
  b.mutable_model()->clear_threads();
  a.clear_dist();  // transport settings and the distributed mode
  b.clear_dist();
  google::protobuf::util::MessageDifferencer diff;
  std::string report;
  diff.ReportDifferencesToString(&report);
  if (diff.Compare(b, a)) return Status::Ok();
  return InvalidArgument(fmt::format(
      "--config differs from the run's config outside `train` (only train.*, dist.* and model.threads may change on resume): {}",
      report.substr(0, report.find('\n'))));
}

// A checkpoint that reads, carries a training state and a valid config, and whose networks load
// and match that config. (Restoring the rest can still fail: Session::Restore.)
struct Candidate {
  model::ModelFile file;
  nn::ModelBundle bundle;
};
StatusOr<Candidate> ReadCandidate(const fs::path& path) {
  auto file = nn::ReadModelFile(path.string());
  if (!file.ok()) return file.status();
  if (!file->has_training() || !file->has_config())
    return InvalidArgument(path.string() + ": not a training checkpoint (no training state or config)");
  if (Status v = ValidateConfig(file->config()); !v.ok())
    return InvalidArgument(path.string() + ": config: " + v.message());
  auto bundle = nn::ModelBundle::FromFile(*file, path.string());
  if (!bundle.ok()) return bundle.status();
  if (!bundle->critic) return InvalidArgument(path.string() + ": the checkpoint has no critic");
  if (bundle->actor->spec() != actor::ActorSpec(file->config()) ||
      bundle->critic->spec() != actor::CriticSpec(file->config()))
    return InvalidArgument(path.string() + ": the networks do not match the checkpoint's config");
  return Candidate{std::move(file).value(), std::move(bundle).value()};
}

}  // namespace

StatusOr<FoundCheckpoint> FindLatestCheckpoint(const std::string& run_dir) {
  FoundCheckpoint found;
  for (const fs::path& path : ListCheckpoints(run_dir)) {
    auto candidate = ReadCandidate(path);
    if (candidate.ok()) {
      found.path = path.string();
      found.file = std::move(candidate->file);
      return found;
    }
    found.skipped.push_back(candidate.status().message());
  }
  std::string message = fmt::format("{}: no valid checkpoint in {}", run_dir,
                                    (fs::path(run_dir) / "checkpoints").string());
  for (const std::string& s : found.skipped) message += "\n  skipped " + s;
  return NotFound(message);
}

StatusOr<TrainResult> TrainSerial(const config::LocusConfig* given, const TrainerOptions& options) {
  const fs::path run_dir(options.run_dir);
  std::error_code ec;
  if (options.resume && ListCheckpoints(options.run_dir).empty())
    return NotFound(fmt::format("{}: no checkpoint to resume from (in {})", run_dir.string(),
                                (run_dir / "checkpoints").string()));
  fs::create_directories(run_dir / "checkpoints", ec);
  if (ec) return InvalidArgument(fmt::format("cannot create run directory {}: {}", run_dir.string(), ec.message()));
  if (!options.resume && !ListCheckpoints(options.run_dir).empty())
    return InvalidArgument(fmt::format(
        "{} already holds a training run (checkpoints/): resume it with --resume {} or choose another --out",
        run_dir.string(), run_dir.string()));
  auto log_ptr = MakeLogger(options.run_dir, options.log_to_stderr);
  spdlog::logger& log = *log_ptr;

  // The run's config and networks: from the newest valid checkpoint, or new.
  std::unique_ptr<Session> session;
  config::LocusConfig config;
  if (options.resume) {
    const std::vector<fs::path> candidates = ListCheckpoints(options.run_dir);
    for (const fs::path& path : candidates) {
      auto candidate = ReadCandidate(path);
      Status why = candidate.status();
      if (why.ok()) {
        config = candidate->file.config();
        if (given != nullptr) {
          Status same = CheckResumeConfig(*given, config);
          if (!same.ok()) return same;
          *config.mutable_train() = given->train();
          *config.mutable_dist() = given->dist();
          if (given->model().threads() != config.model().threads()) {
            log.info("model.threads {} -> {}: results stay valid but are no longer bit-identical "
                     "to an uninterrupted run", config.model().threads(), given->model().threads());
            config.mutable_model()->set_threads(given->model().threads());
          }
          LOCUS_RETURN_IF_ERROR(ValidateConfig(config));
        }
        auto game = env::Game::Create(config.env());
        if (!game.ok()) return game.status();
        auto s = std::make_unique<Session>(config, *game, std::move(candidate->bundle), options.source == nullptr);
        why = s->Restore(candidate->file);
        if (why.ok()) {
          session = std::move(s);
          log.info("resuming {} from {} (update {}, {} env steps)", run_dir.string(), path.string(),
                   session->update_, session->env_steps_);
          break;
        }
      }
      log.warn("skipping checkpoint {}: {}", path.string(), why.message());
    }
    if (!session) return NotFound(fmt::format("{}: no valid checkpoint to resume from", run_dir.string()));
  } else {
    if (given == nullptr) return InvalidArgument("a new run needs a config");
    config = *given;
    LOCUS_RETURN_IF_ERROR(ValidateConfig(config));
    LOCUS_RETURN_IF_ERROR(actor::ValidateModelConfig(config));
    auto game = env::Game::Create(config.env());
    if (!game.ok()) return game.status();
    nn::SetNumThreads(config.model().threads());
    auto encoder = AcquireEncoder(config, *game, options.run_dir, log);
    if (!encoder.ok()) return encoder.status();
    if (options.stop && options.stop->load()) {
      TrainResult r;
      r.interrupted = true;
      return r;
    }
    session = std::make_unique<Session>(config, *game, actor::NewModelBundle(config, std::move(encoder).value()),
                                        options.source == nullptr);
  }
  Session& s = *session;
  nn::SetNumThreads(config.model().threads());
  LOCUS_RETURN_IF_ERROR(WriteFileAtomic((run_dir / "config.textproto").string(), ConfigToText(config)));
  const std::string eval_header = EvalHeader();
  LOCUS_RETURN_IF_ERROR(TruncateCsv(run_dir / "train.csv", kTrainHeader, s.update_));
  LOCUS_RETURN_IF_ERROR(TruncateCsv(run_dir / "eval.csv", eval_header, s.update_));
  // The run id tells this run's trajectory chunks from any other's; it survives restarts.
  std::string run_id;
  {
    const std::string path = (run_dir / "run_id").string();
    auto saved = ReadFile(path);
    if (saved.ok() && !saved->empty()) {
      run_id = saved->substr(0, saved->find('\n'));
    } else {
      run_id = fmt::format("{:016x}", std::random_device{}() * 0x9E3779B97F4A7C15ull ^
                                          static_cast<uint64_t>(Clock::now().time_since_epoch().count()));
      LOCUS_RETURN_IF_ERROR(WriteFileAtomic(path, run_id + "\n"));
    }
  }
  std::ofstream train_csv(run_dir / "train.csv", std::ios::app);
  std::ofstream eval_csv(run_dir / "eval.csv", std::ios::app);

  const auto& ppo = config.ppo();
  const int num_envs = ppo.num_envs();
  const int steps_per_env = (ppo.horizon_env_steps() + num_envs - 1) / num_envs;
  const int64_t env_steps_per_update = int64_t{steps_per_env} * num_envs;
  const int64_t total = config.train().total_env_steps();
  const uint64_t eval_seed = config.seed() + config.eval().seed_offset();
  if (s.worker_) s.worker_->set_stop(options.stop);
  s.updater_.set_stop(options.stop);
  if (options.source) {
    LOCUS_RETURN_IF_ERROR(options.source->Attach(&log, run_id, config));
    log.info("distributed PPO ({}), run {}: {} epochs, minibatch {}, {} env steps in total, {} thread(s)",
             config.dist().mode() == config::ASYNC
                 ? fmt::format("async, policy lag <= {}", config.dist().max_policy_lag())
                 : std::string("sync"),
             run_id, ppo.epochs(), ppo.minibatch_size(), total, nn::NumThreads());
  } else {
    log.info("serial PPO: {} envs x {} steps = {} env steps ({} samples) per update, {} epochs, "
             "minibatch {}, {} env steps in total, {} thread(s)",
             num_envs, steps_per_env, env_steps_per_update, env_steps_per_update * config.env().num_agents(),
             ppo.epochs(), ppo.minibatch_size(), total, nn::NumThreads());
  }
  LearnerProgress progress;

  auto write_checkpoint = [&](const model::ModelFile& file, int64_t update) -> Status {
    const fs::path path = run_dir / "checkpoints" / CheckpointName(update);
    LOCUS_RETURN_IF_ERROR(nn::WriteModelFile(path.string(), file));
    std::vector<fs::path> all = ListCheckpoints(options.run_dir);
    for (size_t i = static_cast<size_t>(config.train().keep_checkpoints()); i < all.size(); ++i)
      fs::remove(all[i], ec);
    return Status::Ok();
  };
  auto run_eval = [&] {
    const auto start = Clock::now();
    EvalSummary e = EvaluateGreedy(s.bundle_, s.game_, config.eval().test_env_steps(), eval_seed);
    std::string row = fmt::format("{},{},{}", s.update_, s.env_steps_, SummaryColumns(e.overall));
    std::string scen;
    for (int k = 0; k < env::kNumScenarios; ++k) {
      row += fmt::format(",{}", SummaryColumns(e.per_scenario[k]));
      if (e.per_scenario[k].episodes > 0)
        scen += fmt::format("  {} {:.0f}% len {:.1f}", env::ScenarioName(static_cast<env::Scenario>(k)),
                            100 * e.per_scenario[k].success_rate(), e.per_scenario[k].mean_length());
    }
    eval_csv << row << "\n" << std::flush;
    progress.eval_success = e.overall.success_rate();
    progress.eval_return = e.overall.mean_return();
    log.info("eval @ {} env steps: {} episodes, success {:.1f}%, return {:.1f}, length {:.1f}, cost {:.1f} |{} ({:.1f} s)",
             s.env_steps_, e.overall.episodes, 100 * e.overall.success_rate(), e.overall.mean_return(),
             e.overall.mean_length(), e.overall.mean_cost(), scen, Since(start));
  };

  // The weights the actors get: the networks, the config and the value normaliser.
  auto make_weights = [&] {
    model::ModelFile w = s.bundle_.ToFile();
    *w.mutable_config() = config;
    *w.mutable_value_norm() = s.updater_.value_norm().ToProto();
    return w;
  };
  std::optional<model::ModelFile> weights;
  TrainResult result;
  if (s.update_ == 0 && s.next_eval_ == 0) {
    run_eval();
    s.next_eval_ = config.eval().interval_env_steps();
  }
  model::ModelFile boundary = s.Checkpoint();
  const std::string policy_path = (run_dir / "policy.pb").string();
  // Checkpoints the last complete update (an update a stop interrupted is dropped) and saves its
  // policy: at the end of the run, and before a failing source ends it.
  auto save_last = [&]() -> Status {
    LOCUS_RETURN_IF_ERROR(write_checkpoint(boundary, boundary.training().update()));
    return nn::WriteModelFile(policy_path, PolicyFile(boundary));
  };
  auto fail = [&](const Status& err) -> Status {
    log.error("{}; saving the last complete update ({}) before stopping", err.ToString(),
              boundary.training().update());
    if (Status saved = save_last(); !saved.ok()) log.error("could not save it: {}", saved.ToString());
    return err;
  };
  while (s.env_steps_ < total &&
         (options.stop_after_updates <= 0 || s.update_ < options.stop_after_updates)) {
    const auto update_start = Clock::now();
    double lr = ppo.learning_rate();
    if (ppo.lr_schedule() == config::LINEAR)
      lr *= std::max(0.0, 1.0 - static_cast<double>(s.env_steps_) / static_cast<double>(total));
    ScenarioSummary train_eps;
    CollectStats cs;
    bool collected = false;
    if (options.source) {
      if (!weights) weights = make_weights();  // the first update's (later ones come with Publish below)
      auto got = options.source->Collect(*weights, s.rollout_, train_eps, cs);
      if (!got.ok()) return fail(got.status());
      collected = *got;
    } else {
      collected = s.worker_->Collect(steps_per_env, s.action_rng_, s.updater_.value_scale(), s.rollout_,
                                     [&](const env::EpisodeStats& st) { train_eps.Add(st); });
      cs.env_steps = env_steps_per_update;
    }
    const double rollout_s = Since(update_start);
    PpoUpdateStats st;
    if (collected) st = s.updater_.Update(s.rollout_, lr, s.shuffle_rng_);
    if (!collected || st.cancelled) {
      result.interrupted = true;
      break;
    }
    ++s.update_;
    s.bundle_.policy_version = s.update_;
    if (options.source) {
      // The new version is published at once (inside the update's time), so that the actors
      // start on it while this update is logged and checkpointed; the next Collect finds it
      // published.
      weights = make_weights();
      if (Status published = options.source->Publish(*weights); !published.ok()) return fail(published);
    }
    const double update_s = Since(update_start) - rollout_s;
    const double wall = Since(update_start);
    s.env_steps_ += cs.env_steps;
    if (s.Accumulate(total))
      log.info("policy.pb will hold the mean of the actor's weights from update {} ({} env "
               "steps) on", s.update_, s.env_steps_);
    s.episodes_ += train_eps.episodes;
    s.skipped_ += st.skipped;
    s.elapsed_ += wall;
    const double sps = static_cast<double>(cs.env_steps) / wall;
    const actor::ValueScale vs = s.updater_.value_scale();
    train_csv << fmt::format(
        "{},{},{},{},{:.3f},{:.1f},{:.3f},{:.3f},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},"
        "{:.6g},{:.6g},{},{},{},{:.6g},{:.6g},{},{:.6g},{:.6g},{:.6g},{},{},{},{},{:.4g},{}\n",
        s.update_, s.env_steps_, st.samples, s.bundle_.policy_version, s.elapsed_, sps, rollout_s,
        update_s, st.learning_rate, st.policy_loss, st.value_loss, st.entropy, st.approx_kl,
        st.clip_fraction, st.explained_variance, st.actor_grad_norm, st.critic_grad_norm, st.epochs,
        st.minibatches, st.skipped, vs.mean, vs.stddev, train_eps.episodes, train_eps.mean_return(),
        train_eps.mean_length(), train_eps.success_rate(), cs.actors, cs.chunks, cs.stale, cs.rejected,
        cs.lag_mean, cs.lag_max);
    train_csv.flush();
    log.info("update {} | {} env steps | {:.0f} env steps/s | policy v{} | train return {:.1f} success {:.0f}% "
             "| kl {:.4f} clip {:.3f} ev {:.2f} entropy {:.2f} | vloss {:.4f}{}{}",
             s.update_, s.env_steps_, sps, s.bundle_.policy_version, train_eps.mean_return(),
             100 * train_eps.success_rate(), st.approx_kl, st.clip_fraction, st.explained_variance,
             st.entropy, st.value_loss, st.skipped ? fmt::format(" | {} steps skipped (non-finite)", st.skipped) : "",
             options.source ? fmt::format(" | actors {} chunks {} lag {:.2f}/{} stale {} rejected {}{}", cs.actors,
                                          cs.chunks, cs.lag_mean, cs.lag_max, cs.stale, cs.rejected,
                                          progress.eval_success >= 0
                                              ? fmt::format(" | last eval {:.0f}%", 100 * progress.eval_success)
                                              : std::string())
                            : std::string());
    while (s.env_steps_ >= s.next_eval_) {
      if (s.next_eval_ + config.eval().interval_env_steps() > s.env_steps_) run_eval();
      s.next_eval_ += config.eval().interval_env_steps();
    }
    if (options.source) {
      progress.update = s.update_;
      progress.policy_version = s.bundle_.policy_version;
      progress.env_steps = s.env_steps_;
      progress.env_steps_per_s = sps;
      progress.policy_loss = st.policy_loss;
      progress.value_loss = st.value_loss;
      progress.entropy = st.entropy;
      progress.approx_kl = st.approx_kl;
      options.source->Report(progress);
    }
    boundary = s.Checkpoint();
    if (s.update_ % config.train().checkpoint_every_updates() == 0)
      LOCUS_RETURN_IF_ERROR(write_checkpoint(boundary, s.update_));
  }
  // The end, a stop request or --stop-after-updates.
  LOCUS_RETURN_IF_ERROR(save_last());
  const int64_t last = boundary.training().update();
  result.policy_path = policy_path;
  result.updates = last;
  result.env_steps = boundary.training().env_steps();
  log.info("{} after update {} ({} env steps, {:.0f} s of training, {:.0f} env steps/s overall): "
           "checkpoint {}, policy {}",
           result.interrupted ? "stopped" : (s.env_steps_ >= total ? "done" : "paused"), last,
           result.env_steps, boundary.training().elapsed_seconds(),
           result.env_steps / std::max(1e-9, boundary.training().elapsed_seconds()),
           (run_dir / "checkpoints" / CheckpointName(last)).string(), result.policy_path);
  if (const int64_t n = boundary.training().averaged_updates(); n > 0)
    log.info("policy {} is the mean of the actor's weights over the last {} updates",
             policy_path, n);
  if (options.source) log.info("{}", options.source->Summary());
  return result;
}

}  // namespace locus::learner
