#include "tests/bench/bench_agent.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>

#include <fastdds/dds/subscriber/SampleInfo.hpp>

#include "actor/agent.h"
#include "actor/model_factory.h"
#include "common/config.h"
#include "common/nn/model_io.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/state.h"
#include "idl/dds.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"

extern char** environ;

namespace locus::bench {
namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

double Pct(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
}

}  // namespace

json BenchAgent(const std::string& config_path, int decisions, int domain) {
  config::LocusConfig config;
  if (!config_path.empty()) {
    auto c = LoadConfigFile(config_path);
    if (!c.ok()) return {{"error", c.status().message()}};
    config = *c;
  }
  // The SPEC actor with both heads, randomly initialised (latency does not depend on training).
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  nn::PolicyNetSpec spec = bundle.actor->spec();
  spec.heads.push_back(nn::EstimateHead());
  bundle.actor = std::make_unique<nn::PolicyNet<float>>(spec);
  Rng rng(1);
  bundle.actor->Init(rng);
  bundle.policy_version = 1;
  model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = config;
  idl::Weights w;
  w.schema_version(idl::kSchemaVersion);
  w.run_id("bench");
  w.policy_version(1);
  const std::string bytes = nn::SerializeModelFile(file);
  w.model().assign(bytes.begin(), bytes.end());

  auto game = env::Game::Create(config.env());
  if (!game.ok()) return {{"error", game.status().message()}};
  env::State state(*game);
  state.Reset(7);
  idl::AgentObservation o;
  o.team_id(0);
  o.agent_id(0);
  o.schema_version(idl::kSchemaVersion);
  o.window((*game)->window());
  o.obs().resize((*game)->actor_obs_size());
  state.ObservationTensor(0, o.obs());
  o.mask().resize(env::kNumActions);
  state.LegalActionMask(0, o.mask());
  o.height((*game)->height());
  o.width((*game)->width());
  o.layout().resize((*game)->layout_size());
  state.LayoutTensor(o.layout());
  o.estimate_requested(true);

  // In process: the decision alone.
  actor::AgentPolicy local;
  if (Status s = local.Load(w); !s.ok()) return {{"error", s.message()}};
  std::vector<double> local_us;
  for (int i = 0; i < decisions; ++i) {
    const auto t0 = Clock::now();
    idl::AgentAction a = local.Decide(o);
    local_us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
    if (a.action() < 0) return {{"error", a.error()}};
  }

  // Over DDS, to a locus-agent process.
  const std::string dom = std::to_string(domain);
  std::vector<std::string> args = {LOCUS_AGENT_BIN, "--agent-id", "0", "--domain", dom};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, STDERR_FILENO, "/dev/null", O_WRONLY, 0);
  pid_t pid = -1;
  posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  dds::TransportOptions t;
  t.domain = domain;
  auto p = dds::Participant::Create(t);
  if (!p.ok()) return {{"error", p.status().message()}};
  auto wt = (*p)->Topic<idl::WeightsPubSubType>(idl::kWeightsTopic);
  auto ot = (*p)->Topic<idl::AgentObservationPubSubType>(idl::kAgentObservationTopic);
  auto at = (*p)->Topic<idl::AgentActionPubSubType>(idl::kAgentActionTopic);
  auto ww = (*p)->Writer(*wt, dds::kWeightsWriterProfile);
  auto ow = (*p)->Writer(*ot, dds::kAgentWriterProfile);
  auto ar = (*p)->Reader(*at, dds::kAgentReaderProfile);
  if (!ww.ok() || !ow.ok() || !ar.ok()) return {{"error", "cannot create the endpoints"}};
  (*ww)->write(&w);
  dds::WaitUntil([&] { return dds::MatchedReaders(*ow) > 0 && dds::MatchedWriters(*ar) > 0; },
                 std::chrono::seconds(30));
  std::vector<double> rtt_ms;
  int refused = 0, lost = 0;
  idl::AgentAction a;
  dds::fdds::SampleInfo info;
  for (int i = 0; i < decisions + 20; ++i) {  // the first 20 warm up
    o.decision_id(static_cast<uint64_t>(i) + 1);
    const auto t0 = Clock::now();
    (*ow)->write(&o);
    bool got = false;
    while (!got && Clock::now() - t0 < std::chrono::seconds(5)) {
      (*ar)->wait_for_unread_message(eprosima::fastrtps::Duration_t(0.5));
      while ((*ar)->take_next_sample(&a, &info) == ReturnCode_t::RETCODE_OK)
        if (info.valid_data && a.decision_id() == o.decision_id()) got = true;
    }
    if (!got) {
      ++lost;
      continue;
    }
    if (a.action() < 0) ++refused;  // e.g. no weights yet during the warm-up
    if (i >= 20)
      rtt_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  kill(pid, SIGTERM);
  waitpid(pid, nullptr, 0);
  return {{"benchmark", "agent"},
          {"model", "SPEC actor + estimate head (default config), 1 thread"},
          {"transport", "locus_shm (shared memory), one locus-agent process"},
          {"decisions", rtt_ms.size()},
          {"lost", lost},
          {"refused", refused},
          {"observation_to_action_ms_p50", Pct(rtt_ms, 0.5)},
          {"observation_to_action_ms_p99", Pct(rtt_ms, 0.99)},
          {"in_process_decision_us_p50", Pct(local_us, 0.5)},
          {"in_process_decision_us_p99", Pct(local_us, 0.99)}};
}

}  // namespace locus::bench
