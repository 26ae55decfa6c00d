#include "learner/ddqn.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "common/check.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "common/nn/optim.h"
#include "common/nn/threads.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/types.h"
#include "learner/checkpoint.h"
#include "learner/ddqn_policy.h"
#include "learner/evaluate.h"
#include "learner/metrics.h"
#include "learner/run_dir.h"

namespace locus::learner {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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
constexpr const char* kCheckpoint = "checkpoint.pb";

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

}  // namespace

StatusOr<DdqnResult> TrainDdqn(const config::LocusConfig* given, const DdqnOptions& options) {
  const fs::path dir = options.run_dir;
  std::optional<model::ModelFile> checkpoint;
  config::LocusConfig config;
  if (options.resume) {
    auto file = nn::ReadModelFile((dir / kCheckpoint).string());
    if (!file.ok())
      return FailedPrecondition(fmt::format("--resume {}: no valid {}: {}", dir.string(),
                                            kCheckpoint, file.status().message()));
    if (!file->has_training() || nn::FindNetwork(*file, kTargetNetwork) == nullptr)
      return InvalidArgument(
          fmt::format("{}: not a DDQN checkpoint", (dir / kCheckpoint).string()));
    auto merged = ResumeConfig(file->config(), given);
    if (!merged.ok()) return merged.status();
    config = *merged;
    checkpoint = std::move(file).value();
  } else {
    if (given == nullptr) return InvalidArgument("a new DDQN run needs a config");
    config = *given;
  }
  LOCUS_RETURN_IF_ERROR(ValidateConfig(config));
  if (config.train().curriculum_size() > 0)
    return InvalidArgument(
        "train.curriculum: the DDQN baseline trains on env alone (remove the curriculum)");
  auto spec = DdqnNetSpec(config);
  if (!spec.ok()) return spec.status();
  auto game_or = env::Game::Create(config.env());
  if (!game_or.ok()) return game_or.status();
  const std::shared_ptr<const env::Game> game = *game_or;
  std::error_code ec;
  if (!options.resume && fs::exists(dir) && !fs::is_empty(dir, ec))
    return FailedPrecondition(
        fmt::format("{} exists and is not empty: give a new --out, or --resume it", dir.string()));
  fs::create_directories(dir, ec);
  if (ec) return InvalidArgument(fmt::format("--out {}: {}", dir.string(), ec.message()));
  auto lock = RunLock::Acquire(dir);
  if (!lock.ok()) return lock.status();
  LOCUS_RETURN_IF_ERROR(WriteFileAtomic((dir / "config.textproto").string(), ConfigToText(config)));
  auto log = MakeRunLogger(dir.string(), options.log_to_stderr);
  nn::SetNumThreads(config.model().threads());

  const config::DdqnConfig& d = config.ddqn();
  const int agents = game->num_agents();
  const int64_t actions = JointActionCount(agents);
  const int obs_size = CentralChannels(agents) * game->window() * game->window();
  const int mask_size = agents * env::kNumActions;
  const int envs = d.num_envs();
  const int batch = d.batch_size();
  const int64_t total = config.train().total_env_steps();

  nn::PolicyNet<float> online(*spec), target(*spec);
  Rng rng(DeriveSeed(config.seed(), {0xDD0}));
  online.Init(rng);
  // Untried joint actions score the same pessimistic constant in every state (ddqn.h).
  const double q_init = DdqnInitialQ(config);
  for (const nn::TensorSlot& slot : online.slots())
    if (slot.name == "head.q.weight" || slot.name == "head.q.bias")
      std::fill_n(online.params().begin() + slot.offset, slot.size(),
                  slot.name == "head.q.bias" ? static_cast<float>(q_init) : 0.0f);
  std::copy(online.params().begin(), online.params().end(), target.params().begin());
  nn::AdamOptions adam_options;
  adam_options.learning_rate = d.learning_rate();
  nn::Adam<float> adam(online.num_params(), adam_options);
  Replay replay(d.replay_capacity(), obs_size, mask_size);
  const config::EvalConfig& ev = config.eval();
  int64_t env_steps = 0, updates = 0, next_eval = ev.interval_env_steps();
  double elapsed_before = 0;
  if (checkpoint) {
    for (auto [name, net] : {std::pair<const char*, nn::PolicyNet<float>*>{kDdqnNetwork, &online},
                             {kTargetNetwork, &target}}) {
      const model::Network* saved = nn::FindNetwork(*checkpoint, name);
      if (saved == nullptr)
        return InvalidArgument(fmt::format("{}: no network '{}'", kCheckpoint, name));
      auto loaded = nn::LoadPolicyNet(*saved);
      if (!loaded.ok() || !((*loaded)->spec() == *spec))
        return InvalidArgument(
            fmt::format("{}: network '{}' is not the config's DDQN network", kCheckpoint, name));
      std::copy((*loaded)->params().begin(), (*loaded)->params().end(), net->params().begin());
    }
    const model::Network* saved = nn::FindNetwork(*checkpoint, kDdqnNetwork);
    if (!saved->has_adam())
      return InvalidArgument(fmt::format("{}: no Adam state for 'ddqn'", kCheckpoint));
    LOCUS_RETURN_IF_ERROR(AdamFromProto(saved->adam(), kDdqnNetwork, adam));
    const model::TrainingState& t = checkpoint->training();
    if (!rng.set_state(RngFromProto(t.action_rng())))
      return InvalidArgument(fmt::format("{}: its RNG state is invalid", kCheckpoint));
    env_steps = t.env_steps();
    updates = t.update();
    next_eval = t.next_eval_env_steps();
    elapsed_before = t.elapsed_seconds();
    log->info("resumed {} at {} env steps, {} updates; the replay buffer refills first",
              dir.string(), env_steps, updates);
  }
  log->info(
      "DDQN: {} agents, {} joint actions, {} channels of {} x {}; network {} parameters, "
      "{:.2f} M multiply-adds per decision; replay {} transitions; {} env steps",
      agents, actions, CentralChannels(agents), game->window(), game->window(), online.num_params(),
      online.MacsPerSample() / 1e6, d.replay_capacity(), total);

  std::vector<env::State> states(envs, env::State(game));
  std::vector<uint64_t> episode_of(envs, 0);
  // A resumed run's episodes come from a stream of its own (named by the env steps it resumed
  // at), so that they are not the first run's again.
  const uint64_t stream =
      checkpoint ? static_cast<uint64_t>(checkpoint->training().env_steps()) : 0;
  auto reset = [&](int e) {
    states[e].Reset(
        DeriveSeed(config.seed(), {0xDD1, stream, static_cast<uint64_t>(e), episode_of[e]++}));
  };
  for (int e = 0; e < envs; ++e) reset(e);

  std::vector<float> obs(static_cast<size_t>(envs) * obs_size), next_obs(obs_size), scratch;
  std::vector<uint8_t> masks(static_cast<size_t>(envs) * mask_size), next_masks(mask_size);
  for (int e = 0; e < envs; ++e) {
    CentralObservation(states[e], std::span<float>(obs).subspan(e * obs_size, obs_size), scratch);
    for (int i = 0; i < agents; ++i)
      states[e].LegalActionMask(i, std::span<uint8_t>(masks).subspan(
                                       e * mask_size + i * env::kNumActions, env::kNumActions));
  }
  // Minibatch buffers.
  std::vector<float> b_obs(static_cast<size_t>(batch) * obs_size), b_next(b_obs.size());
  std::vector<uint8_t> b_masks(static_cast<size_t>(batch) * mask_size), b_terminal(batch);
  std::vector<int64_t> b_actions(batch);
  std::vector<float> b_rewards(batch), b_targets(batch),
      d_features(static_cast<size_t>(batch) * online.feature_size());
  QHeadRows online_q(online), target_q(target);
  std::vector<int> joint(agents);

  const std::string train_header =
      "env_steps,updates,epsilon,loss,mean_q,train_episodes,train_success,train_return,"
      "train_length,seconds,env_steps_per_s";
  if (checkpoint) {  // the rows an interrupted run wrote after its checkpoint go
    LOCUS_RETURN_IF_ERROR(TruncateCsv(dir / "eval.csv", EvalHeader(), updates));
    LOCUS_RETURN_IF_ERROR(TruncateCsv(dir / "train.csv", train_header, env_steps));
  }
  std::ofstream eval_csv(dir / "eval.csv", std::ios::app),
      train_csv(dir / "train.csv", std::ios::app);
  if (!checkpoint) {
    eval_csv << EvalHeader() << "\n";
    train_csv << train_header << "\n";
  }
  const int64_t eval_episodes = std::max<int64_t>(
      1, (ev.test_env_steps() + config.env().max_steps() - 1) / config.env().max_steps());
  DdqnPolicy greedy(&online, "ddqn");
  auto evaluate = [&](int64_t at_env_steps, int64_t at_updates) -> Status {
    const auto t0 = Clock::now();
    EvalOptions eo;
    eo.episodes = eval_episodes;
    eo.seed = DeriveSeed(config.seed(), {0xE7A1});
    const EvalSummary summary = Evaluate(game, greedy, eo);
    eval_csv << EvalRow(at_updates, at_env_steps, summary).row() << "\n";
    eval_csv.flush();
    log->info("{}", EvalLogLine(at_env_steps, summary,
                                std::chrono::duration<double>(Clock::now() - t0).count()));
    return nn::WriteModelFile((dir / "policy.pb").string(),
                              DdqnPolicyFile(online, config, at_env_steps));
  };
  const auto start = Clock::now();
  // checkpoint.pb: what a resumed run continues from (all but the replay buffer).
  auto save_checkpoint = [&]() -> Status {
    model::ModelFile file = DdqnPolicyFile(online, config, env_steps);
    AdamToProto(adam, file.mutable_networks(0)->mutable_adam());
    *file.add_networks() = nn::ExportNetwork(kTargetNetwork, target);
    model::TrainingState& t = *file.mutable_training();
    t.set_update(updates);
    t.set_env_steps(env_steps);
    t.set_next_eval_env_steps(next_eval);
    *t.mutable_action_rng() = RngToProto(rng);
    t.set_elapsed_seconds(elapsed_before +
                          std::chrono::duration<double>(Clock::now() - start).count());
    return nn::WriteModelFile((dir / kCheckpoint).string(), file);
  };
  if (!checkpoint) {
    LOCUS_RETURN_IF_ERROR(evaluate(0, 0));
    LOCUS_RETURN_IF_ERROR(save_checkpoint());
  }

  const int64_t target_every = d.target_update_env_steps();
  int64_t next_sync = (env_steps / target_every + 1) * target_every, update_credit = 0;
  // Updates start once the buffer holds learning_starts transitions (or all it can hold).
  const int64_t min_replay = std::max<int64_t>(
      batch, std::min<int64_t>(d.replay_capacity(), d.learning_starts_env_steps()));
  double loss_sum = 0, q_sum = 0;
  int64_t loss_count = 0;
  // The speed logged is that since the last row (a resumed run's whole-run average would mix in
  // its earlier sessions' machines and builds).
  double row_seconds = elapsed_before;
  int64_t row_env_steps = env_steps;
  ScenarioSummary train_episodes;
  bool interrupted = false;
  while (env_steps < total) {
    if (options.stop && options.stop->load()) {
      interrupted = true;
      break;
    }
    const double decay = std::max(1.0, d.epsilon_decay_fraction() * static_cast<double>(total));
    const double epsilon =
        d.epsilon_start() + (d.epsilon_end() - d.epsilon_start()) *
                                std::min(1.0, static_cast<double>(env_steps) / decay);
    online.Forward(obs.data(), nullptr, envs);
    const std::span<const float> q_now(online.head_output(0), static_cast<size_t>(envs) * actions);
    for (int e = 0; e < envs; ++e) {
      const std::span<const uint8_t> m(masks.data() + e * mask_size, mask_size);
      if (rng.Uniform() < epsilon) {
        for (int i = 0; i < agents; ++i) {
          int legal[env::kNumActions], count = 0;
          for (int a = 0; a < env::kNumActions; ++a)
            if (m[i * env::kNumActions + a]) legal[count++] = a;
          joint[i] = legal[rng.UniformInt(static_cast<uint64_t>(count))];
        }
      } else {
        DecodeJointAction(MaskedJointArgmax(q_now.subspan(e * actions, actions), m, agents), joint);
      }
      env::State& s = states[e];
      s.ApplyActions(joint);
      CentralObservation(s, next_obs, scratch);
      for (int i = 0; i < agents; ++i)
        s.LegalActionMask(
            i, std::span<uint8_t>(next_masks).subspan(i * env::kNumActions, env::kNumActions));
      replay.Add(obs.data() + e * obs_size, EncodeJointAction(joint),
                 static_cast<float>(s.reward() * d.reward_scale()), next_obs.data(),
                 next_masks.data(), s.terminal());
      if (s.done()) {
        train_episodes.Add(s.stats());
        reset(e);
        CentralObservation(s, std::span<float>(obs).subspan(e * obs_size, obs_size), scratch);
        for (int i = 0; i < agents; ++i)
          s.LegalActionMask(i, std::span<uint8_t>(masks).subspan(
                                   e * mask_size + i * env::kNumActions, env::kNumActions));
      } else {
        std::copy(next_obs.begin(), next_obs.end(), obs.begin() + e * obs_size);
        std::copy(next_masks.begin(), next_masks.end(), masks.begin() + e * mask_size);
      }
    }
    env_steps += envs;
    if (replay.size() >= min_replay) update_credit += envs;
    for (; update_credit >= d.train_every_env_steps(); update_credit -= d.train_every_env_steps()) {
      replay.Sample(rng, batch, b_obs, b_next, b_masks, b_actions, b_rewards, b_terminal);
      online.Forward(b_next.data(), nullptr, batch);  // every joint action: the argmax
      target.ForwardTrunk(b_next.data(), nullptr, batch);
      DoubleQTargets(
          std::span<const float>(online.head_output(0), static_cast<size_t>(batch) * actions),
          [&](size_t b, int64_t a) { return target_q.Value(static_cast<int>(b), a); }, b_masks,
          b_rewards, b_terminal, d.gamma(), agents, b_targets);
      online.ForwardTrunk(b_obs.data(), nullptr, batch);
      online.ZeroGrad();
      const double delta = d.huber_delta();
      for (int b = 0; b < batch; ++b) {
        const float qa = online_q.Value(b, b_actions[b]);
        const double td = qa - b_targets[b];
        loss_sum += std::abs(td) <= delta ? 0.5 * td * td : delta * (std::abs(td) - 0.5 * delta);
        q_sum += qa;
        ++loss_count;
        online_q.Backward(
            b, b_actions[b],
            static_cast<float>(std::clamp(td, -delta, delta) / static_cast<double>(batch)),
            d_features.data() + static_cast<size_t>(b) * online.feature_size());
      }
      online.BackwardTrunk(d_features.data(), batch);
      nn::ClipGradNorm(online.grads(), d.max_grad_norm());
      adam.Step(online.params(), online.grads());
      ++updates;
    }
    if (env_steps >= next_sync) {
      std::copy(online.params().begin(), online.params().end(), target.params().begin());
      next_sync += target_every;
    }
    if (env_steps >= next_eval || env_steps >= total) {
      const double seconds =
          elapsed_before + std::chrono::duration<double>(Clock::now() - start).count();
      const double rate = seconds > row_seconds ? static_cast<double>(env_steps - row_env_steps) /
                                                      (seconds - row_seconds)
                                                : 0.0;
      row_seconds = seconds;
      row_env_steps = env_steps;
      train_csv << fmt::format(
          "{},{},{:.4f},{:.6g},{:.6g},{},{:.4f},{:.6g},{:.4g},{:.1f},{:.1f}\n", env_steps, updates,
          epsilon, loss_count ? loss_sum / loss_count : 0.0, loss_count ? q_sum / loss_count : 0.0,
          train_episodes.episodes, train_episodes.success_rate(), train_episodes.mean_return(),
          train_episodes.mean_length(), seconds, rate);
      train_csv.flush();
      log->info(
          "DDQN {} env steps ({:.1f}%) | {} updates | epsilon {:.3f} | loss {:.4g} mean Q "
          "{:.3g} | train episodes {} success {:.1f}% | {:.0f} env steps/s",
          env_steps, 100.0 * env_steps / total, updates, epsilon,
          loss_count ? loss_sum / loss_count : 0.0, loss_count ? q_sum / loss_count : 0.0,
          train_episodes.episodes, 100 * train_episodes.success_rate(), rate);
      loss_sum = q_sum = 0;
      loss_count = 0;
      train_episodes = {};
      LOCUS_RETURN_IF_ERROR(evaluate(env_steps, updates));
      while (next_eval <= env_steps) next_eval += ev.interval_env_steps();
      LOCUS_RETURN_IF_ERROR(save_checkpoint());
    }
  }
  if (interrupted) {  // what was learned since the last evaluation is kept
    LOCUS_RETURN_IF_ERROR(nn::WriteModelFile((dir / "policy.pb").string(),
                                             DdqnPolicyFile(online, config, env_steps)));
    LOCUS_RETURN_IF_ERROR(save_checkpoint());
  }
  if (!eval_csv || !train_csv) return Internal("writing " + dir.string() + "'s CSV files failed");
  log->info("DDQN done: {} env steps, {} updates; policy {}", env_steps, updates,
            (dir / "policy.pb").string());
  return DdqnResult{env_steps, updates, interrupted, (dir / "policy.pb").string()};
}

}  // namespace locus::learner
