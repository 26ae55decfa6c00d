#include "actor/actor.h"

#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <random>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "actor/actor_transport.h"
#include "actor/chunk_writer.h"
#include "actor/model_factory.h"
#include "actor/rollout.h"
#include "actor/weights.h"
#include "common/config.h"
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

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

constexpr uint64_t kActorEnvStream = 0xAC7012;
constexpr uint64_t kActorActionStream = 0xAC7013;

// The policy an actor runs: what one weights sample carries.
struct Policy {
  std::string run_id;
  int64_t version = -1;
  config::LocusConfig config;
  nn::ModelBundle bundle;
  ValueScale scale;
};

StatusOr<Policy> ParseWeights(const idl::Weights& w) {
  auto loaded = LoadWeights(w);
  if (!loaded.ok()) return loaded.status();
  const model::ModelFile* file = &loaded->file;
  nn::ModelBundle* bundle = &loaded->bundle;
  if (!bundle->critic || !bundle->encoder) return InvalidArgument("the weights need an actor, a critic and an encoder");
  if (bundle->actor->spec() != ActorSpec(file->config()) ||
      bundle->critic->spec() != CriticSpec(file->config()))
    return InvalidArgument("the networks do not match the config they came with");
  Policy p;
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
  char host[256] = {};
  ::gethostname(host, sizeof(host) - 1);
  uint64_t h = 1469598103934665603ull;
  for (const char* c = host; *c; ++c) h = (h ^ static_cast<uint8_t>(*c)) * 1099511628211ull;
  h = DeriveSeed(h, {static_cast<uint64_t>(::getpid())});
  return static_cast<uint32_t>(h % 1000000000u) + 1000u;  // ids below 1000 are for --spawn-actors
}

}  // namespace

StatusOr<ActorResult> RunActor(const ActorOptions& options) {
  const uint32_t id = options.actor_id >= 0 ? static_cast<uint32_t>(options.actor_id) : DefaultActorId();
  const uint64_t incarnation =
      options.incarnation >= 0 ? static_cast<uint64_t>(options.incarnation) : std::random_device{}();
  auto transport_or = ActorTransport::Create(options.transport);
  if (!transport_or.ok()) return transport_or.status();
  ActorTransport& transport = **transport_or;
  nn::SetNumThreads(options.threads);
  const auto start = Clock::now();
  spdlog::info("actor {} (pid {}): waiting for weights on DDS domain {} ({})", id, ::getpid(),
               options.transport.domain, options.transport.participant_profile);

  // Shared with the heartbeat thread.
  std::mutex mu;
  std::condition_variable cv;
  bool done = false;
  int64_t hb_version = -1, hb_env_steps = 0, hb_chunks = 0, hb_envs = 0;
  double hb_sps = 0.0, hb_period = 0.5;
  std::string hb_run;
  std::thread heartbeat([&] {
    std::unique_lock lock(mu);
    while (!done) {
      idl::ActorHeartbeat hb;
      hb.actor_id(id);
      hb.schema_version(idl::kSchemaVersion);
      hb.run_id(hb_run);
      hb.policy_version(hb_version);
      hb.env_steps(static_cast<uint64_t>(hb_env_steps));
      hb.env_steps_per_s(hb_sps);
      hb.chunks_sent(static_cast<uint64_t>(hb_chunks));
      hb.envs(static_cast<uint32_t>(hb_envs));
      hb.pid(::getpid());
      lock.unlock();
      transport.WriteHeartbeat(hb);
      lock.lock();
      cv.wait_for(lock, std::chrono::duration<double>(hb_period), [&] { return done; });
    }
  });
  struct Joiner {
    std::function<void()> f;
    ~Joiner() { f(); }
  } joiner{[&] {
    {
      std::lock_guard lock(mu);
      done = true;
    }
    cv.notify_all();
    heartbeat.join();
  }};

  std::unique_ptr<Policy> policy;
  std::shared_ptr<const env::Game> game;
  std::unique_ptr<env::VectorEnv> venv;
  std::unique_ptr<RolloutWorker> worker;
  std::unique_ptr<Rng> rng;
  RolloutBuffer buffer;
  idl::TrajectoryChunk chunk;
  std::vector<env::EpisodeStats> episodes;
  ActorResult result;
  uint64_t seq = 0;
  // Chunks sent with the current policy version. Sync mode sends one per version; async mode at
  // most max_policy_lag + 1 (any more would be too old when they are used), which bounds the
  // backlog an actor faster than the learner can build.
  int sent_for_current = 0;
  auto last_wait_note = start;
  while (!(options.stop && options.stop->load())) {
    auto quota = [&] {
      return policy->config.dist().mode() == config::SYNC ? 1 : policy->config.dist().max_policy_lag() + 1;
    };
    const bool must_wait = !policy || sent_for_current >= quota();
    if (auto w = transport.TakeWeights(std::chrono::milliseconds(must_wait ? 100 : 0))) {
      auto parsed = ParseWeights(*w);
      if (!parsed.ok()) {
        spdlog::warn("actor {}: ignoring weights v{} of run '{}': {}", id, w->policy_version(), w->run_id().substr(0, 64),
                     parsed.status().message());
      } else {
        const bool new_run = !policy || parsed->run_id != policy->run_id ||
                             parsed->config.SerializeAsString() != policy->config.SerializeAsString();
        if (!policy)
          spdlog::info("actor {}: got weights v{} of run {} {:.3f} s after start", id, parsed->version, parsed->run_id,
                       Since(start));
        if (new_run) {
          worker.reset();
          venv.reset();
          policy = std::make_unique<Policy>(std::move(parsed).value());
          const auto& cfg = policy->config;
          auto g = env::Game::Create(cfg.env());
          if (!g.ok()) return g.status();
          game = *g;
          const int envs = options.envs > 0 ? options.envs : cfg.ppo().num_envs();
          venv = std::make_unique<env::VectorEnv>(game, envs, cfg.seed(), DeriveSeed(kActorEnvStream, {id, incarnation}));
          venv->Reset();
          worker = std::make_unique<RolloutWorker>(&policy->bundle, venv.get());
          worker->set_stop(options.stop);
          rng = std::make_unique<Rng>(DeriveSeed(cfg.seed(), {kActorActionStream, id, incarnation}));
          seq = 0;
          std::lock_guard lock(mu);
          hb_run = policy->run_id;
          hb_envs = envs;
          hb_period = cfg.dist().heartbeat_period_s();
          spdlog::info("actor {}: run {}: {} envs x {} steps per chunk, {} mode", id, policy->run_id, envs,
                       ChunkSteps(cfg), cfg.dist().mode() == config::ASYNC ? "async" : "sync");
        } else {
          policy->version = parsed->version;
          policy->scale = parsed->scale;
          policy->bundle = std::move(parsed->bundle);  // in place: the worker keeps its pointer
          worker->InvalidateEmbeddings();
        }
        sent_for_current = 0;
        std::lock_guard lock(mu);
        hb_version = policy->version;
      }
    }
    if (!policy) {
      if (Since(last_wait_note) > 10.0) {
        last_wait_note = Clock::now();
        spdlog::info("actor {}: still waiting for weights ({:.0f} s)", id, Since(start));
      }
      continue;
    }
    if (sent_for_current >= quota()) continue;
    const auto t0 = Clock::now();
    episodes.clear();
    if (!worker->Collect(ChunkSteps(policy->config), *rng, policy->scale, buffer,
                         [&](const env::EpisodeStats& e) { episodes.push_back(e); }))
      break;
    ToChunk(buffer, episodes, ChunkMeta{id, policy->run_id, seq++, policy->version}, &chunk);
    const int64_t steps = int64_t{buffer.steps} * venv->num_envs();
    // No learner matched: keep the chunk and retry while it is still of the newest policy (a
    // learner that comes back publishes new weights, which make it stale).
    bool sent = false;
    for (int attempt = 0; !sent && !(options.stop && options.stop->load()); ++attempt) {
      sent = transport.WriteChunk(chunk, std::chrono::seconds(1));
      if (sent) break;
      if (attempt % 10 == 0)
        spdlog::warn("actor {}: chunk {} (policy v{}) not delivered yet: no learner matched", id, seq - 1,
                     policy->version);
      if (transport.HasNewWeights()) break;
    }
    if (sent) ++result.chunks_sent;
    ++sent_for_current;
    result.env_steps += steps;
    {
      std::lock_guard lock(mu);
      hb_env_steps = result.env_steps;
      hb_chunks = result.chunks_sent;
      hb_sps = static_cast<double>(steps) / std::max(1e-9, Since(t0));
    }
    if (options.max_chunks > 0 && result.chunks_sent >= options.max_chunks) break;
  }
  spdlog::info("actor {}: stopping after {} chunks ({} env steps)", id, result.chunks_sent, result.env_steps);
  return result;
}

}  // namespace locus::actor
