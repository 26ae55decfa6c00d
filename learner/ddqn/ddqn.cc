#include "learner/ddqn/ddqn.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <optional>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "common/check.h"
#include "common/clock.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "common/nn/optim.h"
#include "common/nn/threads.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/types.h"
#include "learner/eval/ddqn_policy.h"
#include "learner/eval/evaluate.h"
#include "learner/training/checkpoint.h"
#include "learner/training/metrics.h"
#include "learner/training/run_dir.h"

namespace locus::learner {

namespace fs = std::filesystem;
using Clock = SteadyClock;

void DoubleQTargets(std::span<const float> q_online_next,
                    const std::function<float(size_t b, int64_t action)>& q_target_next,
                    std::span<const uint8_t> next_masks, std::span<const float> rewards,
                    std::span<const uint8_t> terminal, double gamma, int agents,
                    std::span<float> out) {
  const int64_t actions = JointActionCount(agents);
  const size_t batch = rewards.size();
  const size_t mask_size = static_cast<size_t>(agents) * env::kNumActions;
  LOCUS_CHECK(q_online_next.size() == batch * actions);
  LOCUS_CHECK(next_masks.size() == batch * mask_size && terminal.size() == batch &&
              out.size() == batch);
  for (size_t b = 0; b < batch; ++b) {
    if (terminal[b]) {
      out[b] = rewards[b];
      continue;
    }
    const int64_t best = MaskedJointArgmax(q_online_next.subspan(b * actions, actions),
                                           next_masks.subspan(b * mask_size, mask_size), agents);
    out[b] = static_cast<float>(rewards[b] + gamma * q_target_next(b, best));
  }
}

QHeadRows::QHeadRows(nn::PolicyNet<float>& net) : net_(net), width_(net.feature_size()) {
  for (const nn::TensorSlot& slot : net.slots()) {
    if (slot.name == "head.q.weight") weight_ = slot.offset;
    if (slot.name == "head.q.bias") bias_ = slot.offset;
  }
  LOCUS_CHECK(weight_ >= 0 && bias_ >= 0);
}

float QHeadRows::Value(int b, int64_t a) const {
  const float* w = net_.params().data() + weight_ + a * width_;
  const float* f = net_.features() + static_cast<int64_t>(b) * width_;
  float sum = net_.params()[bias_ + a];
  for (int k = 0; k < width_; ++k) sum += w[k] * f[k];
  return sum;
}

void QHeadRows::Backward(int b, int64_t a, float g, float* d_feature) {
  const float* w = net_.params().data() + weight_ + a * width_;
  const float* f = net_.features() + static_cast<int64_t>(b) * width_;
  float* dw = net_.grads().data() + weight_ + a * width_;
  for (int k = 0; k < width_; ++k) {
    dw[k] += g * f[k];
    d_feature[k] = g * w[k];
  }
  net_.grads()[bias_ + a] += g;
}

double DdqnInitialQ(const config::LocusConfig& config) {
  const config::DdqnConfig& d = config.ddqn();
  if (d.has_q_init()) return d.q_init();
  const double gamma = d.gamma();
  const int steps = config.env().max_steps();
  const double horizon =
      gamma < 1.0 ? (1.0 - std::pow(gamma, steps)) / (1.0 - gamma) : static_cast<double>(steps);
  return -(config.env().num_agents() + 1) * d.reward_scale() * horizon;
}

namespace {

// FIFO replay of transitions (s, a, r, s', legal actions of s', terminal).
class Replay {
 public:
  Replay(int64_t capacity, int obs_size, int mask_size)
      : capacity_(capacity),
        obs_size_(obs_size),
        mask_size_(mask_size),
        obs_(capacity * obs_size),
        next_obs_(capacity * obs_size),
        next_masks_(capacity * mask_size),
        actions_(capacity),
        rewards_(capacity),
        terminal_(capacity) {}

  void Add(const float* obs, int64_t action, float reward, const float* next_obs,
           const uint8_t* next_masks, bool terminal) {
    const int64_t i = next_;
    std::copy(obs, obs + obs_size_, obs_.begin() + i * obs_size_);
    std::copy(next_obs, next_obs + obs_size_, next_obs_.begin() + i * obs_size_);
    std::copy(next_masks, next_masks + mask_size_, next_masks_.begin() + i * mask_size_);
    actions_[i] = action;
    rewards_[i] = reward;
    terminal_[i] = terminal ? 1 : 0;
    next_ = (next_ + 1) % capacity_;
    size_ = std::min(size_ + 1, capacity_);
  }
  int64_t size() const { return size_; }

  // A uniform sample (with replacement) of `batch` transitions into the arrays given.
  void Sample(Rng& rng, int batch, std::vector<float>& obs, std::vector<float>& next_obs,
              std::vector<uint8_t>& next_masks, std::vector<int64_t>& actions,
              std::vector<float>& rewards, std::vector<uint8_t>& terminal) const {
    for (int b = 0; b < batch; ++b) {
      const int64_t i = static_cast<int64_t>(rng.UniformInt(static_cast<uint64_t>(size_)));
      std::copy_n(obs_.begin() + i * obs_size_, obs_size_, obs.begin() + b * obs_size_);
      std::copy_n(next_obs_.begin() + i * obs_size_, obs_size_, next_obs.begin() + b * obs_size_);
      std::copy_n(next_masks_.begin() + i * mask_size_, mask_size_,
                  next_masks.begin() + b * mask_size_);
      actions[b] = actions_[i];
      rewards[b] = rewards_[i];
      terminal[b] = terminal_[i];
    }
  }

 private:
  int64_t capacity_;
  int obs_size_, mask_size_;
  std::vector<float> obs_, next_obs_;
  std::vector<uint8_t> next_masks_;
  std::vector<int64_t> actions_;
  std::vector<float> rewards_;
  std::vector<uint8_t> terminal_;
  int64_t next_ = 0, size_ = 0;
};

model::ModelFile DdqnPolicyFile(const nn::PolicyNet<float>& net, const config::LocusConfig& config,
                                int64_t env_steps) {
  model::ModelFile file;
  file.set_format_version(nn::kModelFormatVersion);
  file.set_policy_version(env_steps);
  *file.add_networks() = nn::ExportNetwork(kDdqnNetwork, net);
  *file.mutable_config() = config;
  return file;
}

constexpr const char* kTargetNetwork = "ddqn_target";
// The checkpoint file of a DDQN run directory written before DDQN runs used RunDirectory.
constexpr const char* kOldCheckpoint = "checkpoint.pb";
constexpr const char* kTrainHeader =
    "update,env_steps,epsilon,loss,mean_q,train_episodes,train_success,train_return,"
    "train_length,seconds,env_steps_per_s";

// The config of a resumed run: the checkpoint's, with the given one's `train` section and
// threads (PPO's rule, CheckResumeConfig: anything else that differs is refused by name).
StatusOr<config::LocusConfig> ResumeConfig(const config::LocusConfig& saved,
                                           const config::LocusConfig* given) {
  if (given == nullptr) return saved;
  LOCUS_RETURN_IF_ERROR(CheckResumeConfig(*given, saved));
  config::LocusConfig out = saved;
  *out.mutable_train() = given->train();
  out.mutable_model()->set_threads(given->model().threads());
  return out;
}

// A run directory of the layout before this one (checkpoint.pb beside train.csv by env steps)
// is neither resumed nor overwritten.
Status RefuseOldLayout(const fs::path& dir) {
  if (!fs::exists(dir / kOldCheckpoint)) return Status::Ok();
  return FailedPrecondition(fmt::format(
      "{} is a DDQN run directory of an older locus ({} and a train.csv by env steps; runs now "
      "keep checkpoints/ckpt-UUUUUUUU.pb and CSVs by update, as PPO runs): it cannot be resumed "
      "by this version; give a new --out, and keep its policy.pb, which still loads",
      dir.string(), (dir / kOldCheckpoint).string()));
}

// The newest checkpoint of `run` that is a DDQN checkpoint (newer ones that are not are
// skipped, with a warning).
StatusOr<model::ModelFile> NewestDdqnCheckpoint(const RunDirectory& run) {
  for (const fs::path& path : run.Checkpoints()) {
    auto file = nn::ReadModelFile(path.string());
    if (!file.ok()) {
      run.log().warn("skipping checkpoint {}: {}", path.string(), file.status().message());
    } else if (!file->has_training() || nn::FindNetwork(*file, kTargetNetwork) == nullptr ||
               nn::FindNetwork(*file, kDdqnNetwork) == nullptr) {
      run.log().warn("skipping checkpoint {}: not a DDQN checkpoint", path.string());
    } else {
      return std::move(file).value();
    }
  }
  return NotFound(fmt::format("{}: no valid DDQN checkpoint to resume from (in {})",
                              run.path().string(), (run.path() / "checkpoints").string()));
}

// One DDQN run: its networks, optimizer, replay, environments and counters, over a
// RunDirectory (the same files, lock and CSV rules as a PPO run's).
class DdqnTrainer {
 public:
  DdqnTrainer(RunDirectory& run, const config::LocusConfig& config, const nn::PolicyNetSpec& spec,
              std::shared_ptr<const env::Game> game, const std::atomic<bool>* stop);
  Status Restore(const model::ModelFile& checkpoint);
  // Trains to train.total_env_steps (or the stop flag); writes policy.pb and checkpoints.
  StatusOr<DdqnResult> Run(bool resumed);

 private:
  double Epsilon() const;
  void ObserveReset(int e);
  void Act(double epsilon);  // one env step of every env, into the replay
  void Learn();              // one Adam step on a replay minibatch
  Status Report(double epsilon);
  Status Evaluate(int64_t at_env_steps, int64_t at_updates);
  model::ModelFile Checkpoint();
  double Seconds() const { return elapsed_before_ + SecondsSince(start_); }

  RunDirectory& run_;
  spdlog::logger& log_;
  const config::LocusConfig config_;
  const config::DdqnConfig& d_;
  std::shared_ptr<const env::Game> game_;
  const std::atomic<bool>* stop_;
  const int agents_, obs_size_, mask_size_, envs_, batch_;
  const int64_t actions_, total_;
  nn::PolicyNet<float> online_, target_;
  Rng rng_;
  nn::Adam<float> adam_;
  Replay replay_;
  QHeadRows online_q_, target_q_;
  DdqnPolicy greedy_;
  int64_t env_steps_ = 0, updates_ = 0, next_eval_ = 0;
  double elapsed_before_ = 0;
  Clock::time_point start_ = Clock::now();
  uint64_t stream_ = 0;  // a resumed run's episodes: a stream of its own
  // The environments and what they show.
  std::vector<env::State> states_;
  std::vector<uint64_t> episode_of_;
  std::vector<float> obs_, next_obs_, scratch_;
  std::vector<uint8_t> masks_, next_masks_;
  std::vector<int> joint_;
  // Minibatch buffers.
  std::vector<float> b_obs_, b_next_, b_rewards_, b_targets_, d_features_;
  std::vector<uint8_t> b_masks_, b_terminal_;
  std::vector<int64_t> b_actions_;
  // Since the last train.csv row.
  double loss_sum_ = 0, q_sum_ = 0, row_seconds_ = 0;
  int64_t loss_count_ = 0, row_env_steps_ = 0;
  ScenarioSummary train_episodes_;
};

nn::AdamOptions DdqnAdam(const config::DdqnConfig& d) {
  nn::AdamOptions o;
  o.learning_rate = d.learning_rate();
  return o;
}

DdqnTrainer::DdqnTrainer(RunDirectory& run, const config::LocusConfig& config,
                         const nn::PolicyNetSpec& spec, std::shared_ptr<const env::Game> game,
                         const std::atomic<bool>* stop)
    : run_(run),
      log_(run.log()),
      config_(config),
      d_(config_.ddqn()),
      game_(std::move(game)),
      stop_(stop),
      agents_(game_->num_agents()),
      obs_size_(CentralChannels(agents_) * game_->window() * game_->window()),
      mask_size_(agents_ * env::kNumActions),
      envs_(d_.num_envs()),
      batch_(d_.batch_size()),
      actions_(JointActionCount(agents_)),
      total_(config_.train().total_env_steps()),
      online_(spec),
      target_(spec),
      rng_(DeriveSeed(config_.seed(), {0xDD0})),
      adam_(online_.num_params(), DdqnAdam(d_)),
      replay_(d_.replay_capacity(), obs_size_, mask_size_),
      online_q_(online_),
      target_q_(target_),
      greedy_(&online_, "ddqn"),
      next_eval_(config_.eval().interval_env_steps()),
      joint_(agents_) {
  online_.Init(rng_);
  // Untried joint actions score the same pessimistic constant in every state (ddqn.h).
  const double q_init = DdqnInitialQ(config_);
  for (const nn::TensorSlot& slot : online_.slots())
    if (slot.name == "head.q.weight" || slot.name == "head.q.bias")
      std::fill_n(online_.params().begin() + slot.offset, slot.size(),
                  slot.name == "head.q.bias" ? static_cast<float>(q_init) : 0.0f);
  std::copy(online_.params().begin(), online_.params().end(), target_.params().begin());
  b_obs_.resize(static_cast<size_t>(batch_) * obs_size_);
  b_next_.resize(b_obs_.size());
  b_masks_.resize(static_cast<size_t>(batch_) * mask_size_);
  b_terminal_.resize(batch_);
  b_actions_.resize(batch_);
  b_rewards_.resize(batch_);
  b_targets_.resize(batch_);
  d_features_.resize(static_cast<size_t>(batch_) * online_.feature_size());
}

Status DdqnTrainer::Restore(const model::ModelFile& checkpoint) {
  for (auto [name, net] : {std::pair<const char*, nn::PolicyNet<float>*>{kDdqnNetwork, &online_},
                           {kTargetNetwork, &target_}}) {
    auto loaded = nn::LoadPolicyNet(*nn::FindNetwork(checkpoint, name));
    if (!loaded.ok() || !((*loaded)->spec() == online_.spec()))
      return InvalidArgument(
          fmt::format("the checkpoint's network '{}' is not the config's DDQN "
                      "network",
                      name));
    std::copy((*loaded)->params().begin(), (*loaded)->params().end(), net->params().begin());
  }
  const model::Network* saved = nn::FindNetwork(checkpoint, kDdqnNetwork);
  if (!saved->has_adam()) return InvalidArgument("the checkpoint has no Adam state for 'ddqn'");
  LOCUS_RETURN_IF_ERROR(AdamFromProto(saved->adam(), kDdqnNetwork, adam_));
  const model::TrainingState& t = checkpoint.training();
  if (!rng_.set_state(RngFromProto(t.action_rng())))
    return InvalidArgument("the checkpoint's RNG state is invalid");
  env_steps_ = t.env_steps();
  updates_ = t.update();
  next_eval_ = t.next_eval_env_steps();
  elapsed_before_ = t.elapsed_seconds();
  stream_ = static_cast<uint64_t>(t.env_steps());
  log_.info("resumed {} at {} env steps, {} updates; the replay buffer refills first",
            run_.path().string(), env_steps_, updates_);
  return Status::Ok();
}

double DdqnTrainer::Epsilon() const {
  const double decay = std::max(1.0, d_.epsilon_decay_fraction() * static_cast<double>(total_));
  return d_.epsilon_start() + (d_.epsilon_end() - d_.epsilon_start()) *
                                  std::min(1.0, static_cast<double>(env_steps_) / decay);
}

void DdqnTrainer::ObserveReset(int e) {
  states_[e].Reset(
      DeriveSeed(config_.seed(), {0xDD1, stream_, static_cast<uint64_t>(e), episode_of_[e]++}));
  CentralObservation(states_[e], std::span<float>(obs_).subspan(e * obs_size_, obs_size_),
                     scratch_);
  for (int i = 0; i < agents_; ++i)
    states_[e].LegalActionMask(i, std::span<uint8_t>(masks_).subspan(
                                      e * mask_size_ + i * env::kNumActions, env::kNumActions));
}

void DdqnTrainer::Act(double epsilon) {
  online_.Forward(obs_.data(), nullptr, envs_);
  const std::span<const float> q_now(online_.head_output(0), static_cast<size_t>(envs_) * actions_);
  for (int e = 0; e < envs_; ++e) {
    const std::span<const uint8_t> m(masks_.data() + e * mask_size_, mask_size_);
    if (rng_.Uniform() < epsilon) {
      for (int i = 0; i < agents_; ++i) {
        int legal[env::kNumActions], count = 0;
        for (int a = 0; a < env::kNumActions; ++a)
          if (m[i * env::kNumActions + a]) legal[count++] = a;
        joint_[i] = legal[rng_.UniformInt(static_cast<uint64_t>(count))];
      }
    } else {
      DecodeJointAction(MaskedJointArgmax(q_now.subspan(e * actions_, actions_), m, agents_),
                        joint_);
    }
    env::State& s = states_[e];
    s.ApplyActions(joint_);
    CentralObservation(s, next_obs_, scratch_);
    for (int i = 0; i < agents_; ++i)
      s.LegalActionMask(
          i, std::span<uint8_t>(next_masks_).subspan(i * env::kNumActions, env::kNumActions));
    replay_.Add(obs_.data() + e * obs_size_, EncodeJointAction(joint_),
                static_cast<float>(s.reward() * d_.reward_scale()), next_obs_.data(),
                next_masks_.data(), s.terminal());
    if (s.done()) {
      train_episodes_.Add(s.stats());
      ObserveReset(e);
    } else {
      std::copy(next_obs_.begin(), next_obs_.end(), obs_.begin() + e * obs_size_);
      std::copy(next_masks_.begin(), next_masks_.end(), masks_.begin() + e * mask_size_);
    }
  }
  env_steps_ += envs_;
}

void DdqnTrainer::Learn() {
  replay_.Sample(rng_, batch_, b_obs_, b_next_, b_masks_, b_actions_, b_rewards_, b_terminal_);
  online_.Forward(b_next_.data(), nullptr, batch_);  // every joint action: the argmax
  target_.ForwardTrunk(b_next_.data(), nullptr, batch_);
  DoubleQTargets(
      std::span<const float>(online_.head_output(0), static_cast<size_t>(batch_) * actions_),
      [&](size_t b, int64_t a) { return target_q_.Value(static_cast<int>(b), a); }, b_masks_,
      b_rewards_, b_terminal_, d_.gamma(), agents_, b_targets_);
  online_.ForwardTrunk(b_obs_.data(), nullptr, batch_);
  online_.ZeroGrad();
  const double delta = d_.huber_delta();
  for (int b = 0; b < batch_; ++b) {
    const float qa = online_q_.Value(b, b_actions_[b]);
    const double td = qa - b_targets_[b];
    loss_sum_ += std::abs(td) <= delta ? 0.5 * td * td : delta * (std::abs(td) - 0.5 * delta);
    q_sum_ += qa;
    ++loss_count_;
    online_q_.Backward(
        b, b_actions_[b],
        static_cast<float>(std::clamp(td, -delta, delta) / static_cast<double>(batch_)),
        d_features_.data() + static_cast<size_t>(b) * online_.feature_size());
  }
  online_.BackwardTrunk(d_features_.data(), batch_);
  nn::ClipGradNorm(online_.grads(), d_.max_grad_norm());
  adam_.Step(online_.params(), online_.grads());
  ++updates_;
}

Status DdqnTrainer::Evaluate(int64_t at_env_steps, int64_t at_updates) {
  const auto t0 = Clock::now();
  const config::EvalConfig& ev = config_.eval();
  EvalOptions eo;
  eo.episodes = std::max<int64_t>(
      1, (ev.test_env_steps() + config_.env().max_steps() - 1) / config_.env().max_steps());
  eo.seed = DeriveSeed(config_.seed(), {0xE7A1});
  const EvalSummary summary = learner::Evaluate(game_, greedy_, eo);
  run_.AppendEval(EvalRow(at_updates, at_env_steps, summary).row());
  log_.info("{}", EvalLogLine(at_env_steps, summary, SecondsSince(t0)));
  return run_.WritePolicy(DdqnPolicyFile(online_, config_, at_env_steps));
}

// A checkpoint: what a resumed run continues from (all but the replay buffer).
model::ModelFile DdqnTrainer::Checkpoint() {
  model::ModelFile file = DdqnPolicyFile(online_, config_, env_steps_);
  AdamToProto(adam_, file.mutable_networks(0)->mutable_adam());
  *file.add_networks() = nn::ExportNetwork(kTargetNetwork, target_);
  model::TrainingState& t = *file.mutable_training();
  t.set_update(updates_);
  t.set_env_steps(env_steps_);
  t.set_next_eval_env_steps(next_eval_);
  *t.mutable_action_rng() = RngToProto(rng_);
  t.set_elapsed_seconds(Seconds());
  return file;
}

Status DdqnTrainer::Report(double epsilon) {
  const double seconds = Seconds();
  // The speed logged is that since the last row (a resumed run's whole-run average would mix
  // in its earlier sessions' machines and builds).
  const double rate = seconds > row_seconds_ ? static_cast<double>(env_steps_ - row_env_steps_) /
                                                   (seconds - row_seconds_)
                                             : 0.0;
  row_seconds_ = seconds;
  row_env_steps_ = env_steps_;
  const double loss = loss_count_ ? loss_sum_ / loss_count_ : 0.0;
  const double q = loss_count_ ? q_sum_ / loss_count_ : 0.0;
  run_.AppendTrain(fmt::format("{},{},{:.4f},{:.6g},{:.6g},{},{:.4f},{:.6g},{:.4g},{:.1f},{:.1f}",
                               updates_, env_steps_, epsilon, loss, q, train_episodes_.episodes,
                               train_episodes_.success_rate(), train_episodes_.mean_return(),
                               train_episodes_.mean_length(), seconds, rate));
  log_.info(
      "DDQN {} env steps ({:.1f}%) | {} updates | epsilon {:.3f} | loss {:.4g} mean Q {:.3g} | "
      "train episodes {} success {:.1f}% | {:.0f} env steps/s",
      env_steps_, 100.0 * env_steps_ / total_, updates_, epsilon, loss, q, train_episodes_.episodes,
      100 * train_episodes_.success_rate(), rate);
  loss_sum_ = q_sum_ = 0;
  loss_count_ = 0;
  train_episodes_ = {};
  LOCUS_RETURN_IF_ERROR(Evaluate(env_steps_, updates_));
  while (next_eval_ <= env_steps_) next_eval_ += config_.eval().interval_env_steps();
  return run_.WriteCheckpoint(Checkpoint());
}

StatusOr<DdqnResult> DdqnTrainer::Run(bool resumed) {
  log_.info(
      "DDQN: {} agents, {} joint actions, {} channels of {} x {}; network {} parameters, "
      "{:.2f} M multiply-adds per decision; replay {} transitions; {} env steps",
      agents_, actions_, CentralChannels(agents_), game_->window(), game_->window(),
      online_.num_params(), online_.MacsPerSample() / 1e6, d_.replay_capacity(), total_);
  states_.assign(envs_, env::State(game_));
  episode_of_.assign(envs_, 0);
  obs_.resize(static_cast<size_t>(envs_) * obs_size_);
  masks_.resize(static_cast<size_t>(envs_) * mask_size_);
  next_obs_.resize(obs_size_);
  next_masks_.resize(mask_size_);
  for (int e = 0; e < envs_; ++e) ObserveReset(e);
  start_ = Clock::now();
  row_seconds_ = elapsed_before_;
  row_env_steps_ = env_steps_;
  if (!resumed) {
    LOCUS_RETURN_IF_ERROR(Evaluate(0, 0));
    LOCUS_RETURN_IF_ERROR(run_.WriteCheckpoint(Checkpoint()));
  }
  const int64_t target_every = d_.target_update_env_steps();
  int64_t next_sync = (env_steps_ / target_every + 1) * target_every, update_credit = 0;
  // Updates start once the buffer holds learning_starts transitions (or all it can hold).
  const int64_t min_replay = std::max<int64_t>(
      batch_, std::min<int64_t>(d_.replay_capacity(), d_.learning_starts_env_steps()));
  bool interrupted = false;
  while (env_steps_ < total_) {
    if (stop_ && stop_->load()) {
      interrupted = true;
      break;
    }
    const double epsilon = Epsilon();
    Act(epsilon);
    if (replay_.size() >= min_replay) update_credit += envs_;
    for (; update_credit >= d_.train_every_env_steps(); update_credit -= d_.train_every_env_steps())
      Learn();
    if (env_steps_ >= next_sync) {
      std::copy(online_.params().begin(), online_.params().end(), target_.params().begin());
      next_sync += target_every;
    }
    if (env_steps_ >= next_eval_ || env_steps_ >= total_) LOCUS_RETURN_IF_ERROR(Report(epsilon));
  }
  if (interrupted) {  // what was learned since the last evaluation is kept
    LOCUS_RETURN_IF_ERROR(run_.WritePolicy(DdqnPolicyFile(online_, config_, env_steps_)));
    LOCUS_RETURN_IF_ERROR(run_.WriteCheckpoint(Checkpoint()));
  }
  log_.info("DDQN done: {} env steps, {} updates; policy {}", env_steps_, updates_,
            run_.PolicyPath());
  return DdqnResult{env_steps_, updates_, interrupted, run_.PolicyPath()};
}

}  // namespace

StatusOr<DdqnResult> TrainDdqn(const config::LocusConfig* given, const DdqnOptions& options) {
  const fs::path dir = options.run_dir;
  LOCUS_RETURN_IF_ERROR(RefuseOldLayout(dir));
  if (!options.resume && given == nullptr) return InvalidArgument("a new DDQN run needs a config");
  auto run = RunDirectory::Open(dir.string(), options.resume, options.log_to_stderr);
  if (!run.ok()) return run.status();
  config::LocusConfig config;
  std::optional<model::ModelFile> checkpoint;
  if (options.resume) {
    auto file = NewestDdqnCheckpoint(*run);
    if (!file.ok()) return file.status();
    auto merged = ResumeConfig(file->config(), given);
    if (!merged.ok()) return merged.status();
    config = *merged;
    checkpoint = std::move(file).value();
  } else {
    config = *given;
  }
  LOCUS_RETURN_IF_ERROR(ValidateConfig(config));
  if (config.train().curriculum_size() > 0)
    return InvalidArgument(
        "train.curriculum: the DDQN baseline trains on env alone (remove the curriculum)");
  auto spec = DdqnNetSpec(config);
  if (!spec.ok()) return spec.status();
  auto game = env::Game::Create(config.env());
  if (!game.ok()) return game.status();
  nn::SetNumThreads(config.model().threads());
  DdqnTrainer trainer(*run, config, *spec, *game, options.stop);
  if (checkpoint) LOCUS_RETURN_IF_ERROR(trainer.Restore(*checkpoint));
  LOCUS_RETURN_IF_ERROR(
      run->Begin(config, checkpoint ? checkpoint->training().update() : -1, kTrainHeader));
  return trainer.Run(checkpoint.has_value());
}

}  // namespace locus::learner
