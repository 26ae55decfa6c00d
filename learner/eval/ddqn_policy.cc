#include "learner/eval/ddqn_policy.h"

#include <algorithm>
#include <array>
#include <limits>

#include <fmt/format.h>

#include "common/check.h"
#include "common/nn/model_io.h"
#include "env/types.h"

namespace locus::learner {

int64_t JointActionCount(int agents) {
  int64_t count = 1;
  for (int i = 0; i < agents; ++i) count *= env::kNumActions;
  return count;
}

int64_t EncodeJointAction(std::span<const int> actions) {
  int64_t index = 0;
  for (size_t i = actions.size(); i-- > 0;) index = index * env::kNumActions + actions[i];
  return index;
}

void DecodeJointAction(int64_t index, std::span<int> actions) {
  for (int& a : actions) {
    a = static_cast<int>(index % env::kNumActions);
    index /= env::kNumActions;
  }
}

int CentralChannels(int agents) { return 2 * agents + 7; }

void CentralObservation(const env::State& state, std::span<float> out,
                        std::vector<float>& scratch) {
  const env::Game& game = state.game();
  const int n = game.window(), nn = n * n, agents = state.num_agents();
  LOCUS_CHECK(static_cast<int>(out.size()) == CentralChannels(agents) * nn);
  scratch.resize(static_cast<size_t>(game.actor_obs_size()));
  // Agent 0's channels 2..8 (team, visits, readings, layout; the SPEC order of env/types.h).
  state.ObservationTensor(0, scratch);
  std::copy(scratch.begin() + 2 * nn, scratch.begin() + 9 * nn, out.begin());
  const env::Cell c0 = state.agent_cell(0);
  const int r = n / 2;
  for (int i = 0; i < agents; ++i) {
    float* local = out.data() + (7 + 2 * i) * nn;
    std::fill(local, local + nn, 0.0f);
    const env::Cell c = state.agent_cell(i);
    const int a = c.y - c0.y + r, b = c.x - c0.x + r;
    if (a >= 0 && a < n && b >= 0 && b < n) local[a * n + b] = 1.0f;
    if (i > 0) state.ObservationTensor(i, scratch);
    std::copy(scratch.begin() + nn, scratch.begin() + 2 * nn, local + nn);  // loc_global
  }
}

int64_t MaskedJointArgmax(std::span<const float> q, std::span<const uint8_t> masks, int agents) {
  const int64_t count = JointActionCount(agents);
  LOCUS_CHECK(static_cast<int64_t>(q.size()) == count);
  LOCUS_CHECK(static_cast<int>(masks.size()) == agents * env::kNumActions);
  LOCUS_CHECK(agents >= 1 && agents <= kMaxDdqnAgents);
  // Each agent's legal actions, as offsets into q (action x 11^i), in increasing order.
  std::array<std::array<int64_t, env::kNumActions>, kMaxDdqnAgents> legal{};
  std::array<int, kMaxDdqnAgents> legal_count{};
  int64_t stride = 1;
  for (int i = 0; i < agents; ++i, stride *= env::kNumActions)
    for (int a = 0; a < env::kNumActions; ++a)
      if (masks[i * env::kNumActions + a]) legal[i][legal_count[i]++] = a * stride;
  for (int i = 0; i < agents; ++i) LOCUS_CHECK(legal_count[i] > 0);  // idle is always legal
  // An odometer over agents 1..N-1 (higher digits), agent 0 innermost: the legal joint actions
  // in increasing index order, so that the first of equal maxima wins, as in a plain scan.
  std::array<int, kMaxDdqnAgents> pos{};
  int64_t best = -1;
  float best_q = -std::numeric_limits<float>::infinity();
  while (true) {
    int64_t base = 0;
    for (int i = 1; i < agents; ++i) base += legal[i][pos[i]];
    const float* row = q.data() + base;
    for (int k = 0; k < legal_count[0]; ++k) {
      const int64_t j = legal[0][k];
      if (best < 0 || row[j] > best_q) {
        best = base + j;
        best_q = row[j];
      }
    }
    int i = 1;
    for (; i < agents; ++i) {
      if (++pos[i] < legal_count[i]) break;
      pos[i] = 0;
    }
    if (i == agents) break;
  }
  return best;
}

StatusOr<nn::PolicyNetSpec> DdqnNetSpec(const config::LocusConfig& config) {
  const int agents = config.env().num_agents();
  if (agents < 1 || agents > kMaxDdqnAgents)
    return InvalidArgument(fmt::format(
        "env.num_agents = {}: the DDQN baseline takes 1..{} agents (its output layer scores "
        "all 11^N joint actions)",
        agents, kMaxDdqnAgents));
  nn::PolicyNetSpec spec = nn::PolicyNetSpec::FromConfig(
      config.ddqn().net(), CentralChannels(agents), config.env().window(), 0,
      {nn::HeadSpec{"q", static_cast<int>(JointActionCount(agents)), 1.0}});
  if (config.ddqn().net().hidden_size() == 0) spec.hidden = {512, 48};
  LOCUS_RETURN_IF_ERROR(spec.Validate());
  return spec;
}

DdqnPolicy::DdqnPolicy(nn::PolicyNet<float>* net, std::string name)
    : net_(net), name_(std::move(name)) {}

void DdqnPolicy::Act(const env::State& state, std::span<int> actions) {
  const int agents = state.num_agents();
  obs_.resize(static_cast<size_t>(net_->obs_size()));
  CentralObservation(state, obs_, scratch_);
  masks_.resize(static_cast<size_t>(agents * env::kNumActions));
  for (int i = 0; i < agents; ++i)
    state.LegalActionMask(
        i, std::span<uint8_t>(masks_).subspan(i * env::kNumActions, env::kNumActions));
  net_->Forward(obs_.data(), nullptr, 1);
  const std::span<const float> q(net_->head_output(0),
                                 static_cast<size_t>(JointActionCount(agents)));
  DecodeJointAction(MaskedJointArgmax(q, masks_, agents), actions);
}

bool IsDdqnModelFile(const model::ModelFile& file) {
  return nn::FindNetwork(file, kDdqnNetwork) != nullptr;
}

Status CheckDdqnFitsEnv(const nn::PolicyNet<float>& net, const config::EnvConfig& env,
                        const std::string& source) {
  const nn::PolicyNetSpec& s = net.spec();
  const int agents = env.num_agents();
  if (agents < 1 || agents > kMaxDdqnAgents || s.in_channels != CentralChannels(agents) ||
      s.window != env.window() || s.heads.size() != 1 ||
      s.heads[0].outputs != JointActionCount(agents))
    return InvalidArgument(fmt::format(
        "{}: the DDQN network takes {} channels of {} x {} and scores {} joint actions; the "
        "config's env has {} agents ({} channels, {} joint actions) and a window of {}",
        source, s.in_channels, s.window, s.window, s.heads.empty() ? 0 : s.heads[0].outputs, agents,
        CentralChannels(agents), JointActionCount(agents), env.window()));
  return Status::Ok();
}

StatusOr<DdqnModel> LoadDdqnModel(const model::ModelFile& file, const std::string& source) {
  const model::Network* network = nn::FindNetwork(file, kDdqnNetwork);
  if (network == nullptr) return InvalidArgument(source + ": no network named 'ddqn'");
  if (!file.has_config()) return InvalidArgument(source + ": a DDQN model carries its config");
  auto net = nn::LoadPolicyNet(*network);
  if (!net.ok()) return InvalidArgument(source + ": " + net.status().message());
  auto expected = DdqnNetSpec(file.config());
  if (!expected.ok()) return InvalidArgument(source + ": " + expected.status().message());
  if (!((*net)->spec() == *expected))
    return InvalidArgument(fmt::format(
        "{}: the 'ddqn' network is not the one its config implies ({} channels of {} x {}, {} "
        "joint actions)",
        source, expected->in_channels, expected->window, expected->window,
        expected->heads[0].outputs));
  DdqnModel m;
  m.net = std::move(net).value();
  m.config = file.config();
  m.env_steps = file.policy_version();
  return m;
}

}  // namespace locus::learner
