#include "actor/actor.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <random>
#include <thread>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "actor/actor_parts.h"
#include "actor/actor_transport.h"
#include "actor/chunk_writer.h"
#include "actor/model_factory.h"
#include "actor/rollout.h"
#include "actor/weights.h"
#include "common/clock.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_bundle.h"
#include "common/nn/model_io.h"
#include "common/nn/threads.h"
#include "common/rng.h"
#include "common/running_stats.h"
#include "env/game.h"
#include "env/vector_env.h"
#include "idl/topics.h"

namespace locus::actor {
namespace {

using Clock = SteadyClock;

constexpr uint64_t kActorEnvStream = 0xAC7012;
constexpr uint64_t kActorActionStream = 0xAC7013;

// The policy an actor runs: what one weights sample carries.
struct Policy {
  std::string run_id;
  int64_t version = -1;
  config::LocusConfig config;
  nn::ModelBundle bundle;
  ValueScale scale;
  int curriculum_stage = 0;  // train.curriculum: the stage to play (its size: env itself)
};

StatusOr<Policy> ParseWeights(const idl::Weights& w) {
  auto loaded = LoadWeights(w);
  if (!loaded.ok()) return loaded.status();
  const model::ModelFile* file = &loaded->file;
  nn::ModelBundle* bundle = &loaded->bundle;
  if (!bundle->critic || !bundle->encoder)
    return InvalidArgument("the weights need an actor, a critic and an encoder");
  if (bundle->actor->spec() != ActorSpec(file->config()) ||
      bundle->critic->spec() != CriticSpec(file->config()))
    return InvalidArgument("the networks do not match the config they came with");
  const int stages = file->config().train().curriculum_size();
  if (file->curriculum_stage() < 0 || file->curriculum_stage() > stages)
    return InvalidArgument(fmt::format("curriculum_stage = {} is out of range [0, {}]",
                                       file->curriculum_stage(), stages));
  Policy p;
  p.curriculum_stage = stages == 0 ? 0 : file->curriculum_stage();
  p.run_id = w.run_id();
  p.version = w.policy_version();
  p.config = file->config();
  p.bundle = std::move(*bundle);
  RunningMeanStd norm;
  if (file->has_value_norm()) LOCUS_RETURN_IF_ERROR(norm.FromProto(file->value_norm()));
  p.scale = ValueScaleOf(p.config.ppo(), norm);
  return p;
}

uint32_t DefaultActorId() {
  uint64_t h = 1469598103934665603ull;
  for (const char c : HostName()) h = (h ^ static_cast<uint8_t>(c)) * 1099511628211ull;
  h = DeriveSeed(h, {static_cast<uint64_t>(::getpid())});
  return static_cast<uint32_t>(h % 1000000000u) + 1000u;  // ids below 1000 are for --spawn-actors
}

// What a weights sample did to the run an actor follows.
enum class Took { kIgnored, kNewRun, kNewVersion };

// The run an actor follows: the policy of the newest weights sample, and what was built for the
// run (its environments, rollout worker and action RNG), its chunk sequence and the quota of the
// current policy version. A sample of another run, or of the same run with another config,
// starts a new run; any other one is a new version of the current run.
class FollowedRun {
 public:
  // `newer_weights` says whether a weights sample waits to be taken: in sync mode a chunk
  // under way is abandoned then (its version is no longer the learner's).
  FollowedRun(uint32_t actor_id, uint64_t incarnation, const ActorOptions& options,
              Clock::time_point start, std::function<bool()> newer_weights)
      : id_(actor_id),
        incarnation_(incarnation),
        options_(options),
        start_(start),
        newer_weights_(std::move(newer_weights)) {}

  // An error only when a new run's environments cannot be built; weights that do not parse are
  // ignored with a warning.
  StatusOr<Took> TakeWeights(const idl::Weights& w) {
    auto parsed = ParseWeights(w);
    if (!parsed.ok()) {
      spdlog::warn("actor {}: ignoring weights v{} of run '{}': {}", id_, w.policy_version(),
                   w.run_id().substr(0, 64), parsed.status().message());
      return Took::kIgnored;
    }
    if (!policy_)
      spdlog::info("actor {}: got weights v{} of run {} {:.3f} s after start", id_, parsed->version,
                   parsed->run_id, SecondsSince(start_));
    if (!policy_ || parsed->run_id != policy_->run_id ||
        parsed->config.SerializeAsString() != policy_->config.SerializeAsString()) {
      LOCUS_RETURN_IF_ERROR(NewRun(std::move(parsed).value()));
      return Took::kNewRun;
    }
    LOCUS_RETURN_IF_ERROR(NewVersion(std::move(parsed).value()));
    return Took::kNewVersion;
  }

  // The chunk last collected was not sent (newer weights made it stale before a learner took
  // it): its sequence number is the next one's, so that the learner sees no gap, which it would
  // count as a chunk lost in transport.
  void Withdraw() { --seq_; }

  bool started() const { return policy_ != nullptr; }
  const Policy& policy() const { return *policy_; }
  int envs() const { return venv_->num_envs(); }
  ChunkQuota& quota() { return *quota_; }

  enum class Collected { kChunk, kStopped, kPreempted };
  // One chunk's rollout with the current policy, next in the run's sequence, into `chunk`, and
  // its env steps; no chunk when the stop flag was raised, or (sync) newer weights arrived
  // during it. The envs keep their state: the next chunk goes on from there.
  Collected CollectChunk(idl::TrajectoryChunk* chunk, int64_t* env_steps) {
    episodes_.clear();
    if (!worker_->Collect(ChunkSteps(policy_->config), *rng_, policy_->scale, buffer_,
                          [&](const env::EpisodeStats& e) { episodes_.push_back(e); }))
      return worker_->preempted() ? Collected::kPreempted : Collected::kStopped;
    ToChunk(buffer_, episodes_, ChunkMeta{id_, policy_->run_id, seq_++, policy_->version}, chunk);
    *env_steps = int64_t{buffer_.steps} * venv_->num_envs();
    return Collected::kChunk;
  }

 private:
  // The environments, worker and action RNG of the run's config, seeded by the actor id and
  // incarnation; the chunk sequence starts again at 0.
  Status NewRun(Policy policy) {
    worker_.reset();
    venv_.reset();
    policy_ = std::make_unique<Policy>(std::move(policy));
    const auto& cfg = policy_->config;
    auto g = env::Game::CreateStage(cfg, policy_->curriculum_stage);
    if (!g.ok()) return g.status();
    game_ = *g;
    const int envs = options_.envs > 0 ? options_.envs : cfg.ppo().num_envs();
    venv_ = std::make_unique<env::VectorEnv>(game_, envs, cfg.seed(),
                                             DeriveSeed(kActorEnvStream, {id_, incarnation_}));
    venv_->Reset();
    worker_ = std::make_unique<RolloutWorker>(&policy_->bundle, venv_.get());
    worker_->set_stop(options_.stop);
    if (cfg.dist().mode() == config::SYNC) worker_->set_preempt(newer_weights_);
    worker_->set_flag_belief_threshold(cfg.model().flag_belief_threshold());
    rng_ = std::make_unique<Rng>(DeriveSeed(cfg.seed(), {kActorActionStream, id_, incarnation_}));
    seq_ = 0;
    quota_.emplace(cfg.dist());
    spdlog::info("actor {}: run {}: {} envs x {} steps per chunk, {} mode", id_, policy_->run_id,
                 envs, ChunkSteps(cfg), cfg.dist().mode() == config::ASYNC ? "async" : "sync");
    LogStage();
    return Status::Ok();
  }

  void LogStage() const {
    const int stages = policy_->config.train().curriculum_size();
    if (stages == 0) return;
    if (policy_->curriculum_stage >= stages)
      spdlog::info("actor {}: curriculum: past its {} stages, playing env itself", id_, stages);
    else
      spdlog::info("actor {}: curriculum stage {} of {}", id_, policy_->curriculum_stage + 1,
                   stages);
  }

  // The same run's networks, swapped in place: the worker keeps its pointer to the bundle. A
  // new curriculum stage starts a fresh episode in every env, on the stage's game.
  Status NewVersion(Policy policy) {
    if (policy.curriculum_stage != policy_->curriculum_stage) {
      auto g = env::Game::CreateStage(policy_->config, policy.curriculum_stage);
      if (!g.ok()) return g.status();
      game_ = *g;
      venv_->SetGame(game_);
      venv_->Reset();
      policy_->curriculum_stage = policy.curriculum_stage;
      LogStage();
    }
    policy_->version = policy.version;
    policy_->scale = policy.scale;
    policy_->bundle = std::move(policy.bundle);
    worker_->InvalidateEmbeddings();
    quota_->NewVersion();
    return Status::Ok();
  }

  const uint32_t id_;
  const uint64_t incarnation_;
  const ActorOptions& options_;
  const Clock::time_point start_;
  const std::function<bool()> newer_weights_;
  std::unique_ptr<Policy> policy_;
  std::shared_ptr<const env::Game> game_;
  std::unique_ptr<env::VectorEnv> venv_;
  std::unique_ptr<RolloutWorker> worker_;
  std::unique_ptr<Rng> rng_;
  uint64_t seq_ = 0;
  std::optional<ChunkQuota> quota_;
  RolloutBuffer buffer_;
  std::vector<env::EpisodeStats> episodes_;
};

}  // namespace

StatusOr<ActorResult> RunActor(const ActorOptions& options) {
  const uint32_t id =
      options.actor_id >= 0 ? static_cast<uint32_t>(options.actor_id) : DefaultActorId();
  const uint64_t incarnation = options.incarnation >= 0 ? static_cast<uint64_t>(options.incarnation)
                                                        : std::random_device{}();
  auto transport_or = ActorTransport::Create(options.transport);
  if (!transport_or.ok()) return transport_or.status();
  ActorTransport& transport = **transport_or;
  nn::SetNumThreads(options.threads);
  const auto start = Clock::now();
  spdlog::info("actor {} (pid {}): waiting for weights on DDS domain {} ({})", id, ::getpid(),
               options.transport.domain, options.transport.participant_profile);
  HeartbeatThread heartbeat(id, [&](idl::v2::ActorHeartbeat& hb) { transport.WriteHeartbeat(hb); });

  FollowedRun run(id, incarnation, options, start, [&] { return transport.HasNewWeights(); });
  idl::TrajectoryChunk chunk;
  ActorResult result;
  auto last_wait_note = start;
  if (options.transport.run.empty())
    spdlog::info("actor {}: no --run: it joins the run it finds on the domain", id);
  const bool secured_tcp = !options.transport.security_dir.empty() &&
                           options.transport.participant_profile == dds::kTcpProfile;
  const double rejoin_after = options.rejoin_after_s >= 0 ? options.rejoin_after_s
                              : secured_tcp               ? kDefaultRejoinAfterS
                                                          : 0.0;
  LearnerWatch watch(rejoin_after, start);
  const auto look = [&] {
    watch.See(run.started() && transport.LinkUp(), Clock::now());
    return watch.Overdue(Clock::now());
  };
  const ChunkLink link{
      [&](idl::TrajectoryChunk& c) { return transport.WriteChunk(c, std::chrono::seconds(1)); },
      [&] { return transport.HasNewWeights(); }, look};
  while (!(options.stop && options.stop->load())) {
    if (look()) {
      spdlog::info("actor {}: {} for {:.0f} s: making a new DDS participant", id,
                   run.started() ? "no link to the learner" : "no weights",
                   watch.Since(Clock::now()));
      LOCUS_RETURN_IF_ERROR(transport.Rejoin());
      watch.Rejoined(Clock::now());
    }
    if (transport.run().empty()) {
      auto joined = transport.TryJoinTheOnlyRun();
      if (!joined.ok()) return joined.status();
      if (!*joined) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));  // discovery is in flight
        if (SecondsSince(last_wait_note) > 10.0) {
          last_wait_note = Clock::now();
          spdlog::info("actor {}: no run found on the domain yet ({:.0f} s)", id,
                       SecondsSince(start));
        }
        continue;
      }
      spdlog::info("actor {}: joined run {}", id, transport.run());
    }
    const bool must_wait = !run.started() || run.quota().spent();
    if (auto w = transport.TakeWeights(std::chrono::milliseconds(must_wait ? 100 : 0))) {
      auto took = run.TakeWeights(*w);
      if (!took.ok()) return took.status();
      if (*took != Took::kIgnored) {
        const Policy& p = run.policy();
        heartbeat.SetPolicy(p.run_id, p.version, run.envs(), p.config.dist().heartbeat_period_s());
      }
    }
    if (!run.started()) {
      if (SecondsSince(last_wait_note) > 10.0) {
        last_wait_note = Clock::now();
        spdlog::info("actor {}: still waiting for weights ({:.0f} s)", id, SecondsSince(start));
      }
      continue;
    }
    if (run.quota().spent()) continue;
    const auto t0 = Clock::now();
    int64_t steps = 0;
    const auto collected = run.CollectChunk(&chunk, &steps);
    if (collected == FollowedRun::Collected::kStopped) break;
    if (collected == FollowedRun::Collected::kPreempted) {
      if (++result.chunks_preempted <= 3 || result.chunks_preempted % 100 == 0)
        spdlog::info(
            "actor {}: chunk of policy v{} abandoned: newer weights arrived (sync mode; {} so "
            "far)",
            id, run.policy().version, result.chunks_preempted);
      continue;
    }
    if (SendChunk(chunk, link, options.stop))
      ++result.chunks_sent;
    else
      run.Withdraw();  // never written: its number goes to the next chunk (no gap to count)
    run.quota().Count();
    result.env_steps += steps;
    heartbeat.SetProgress(result.env_steps, result.chunks_sent,
                          static_cast<double>(steps) / std::max(1e-9, SecondsSince(t0)));
    if (options.max_chunks > 0 && result.chunks_sent >= options.max_chunks) break;
  }
  spdlog::info("actor {}: stopping after {} chunks ({} env steps; {} abandoned for newer weights)",
               id, result.chunks_sent, result.env_steps, result.chunks_preempted);
  return result;
}

}  // namespace locus::actor
