// The centralized double-DQN baseline of the paper (SPEC section 3, `ddqn`; Liu et al. 2019
// extended to a team the way the paper does): one network sees the whole team and scores every
// joint action, 11^N of them. This header holds what playing it needs (locus-eval, the report):
// the joint action code, the team's observation, the masked argmax and the policy; the training
// is learner/ddqn.h.
//
// The team's observation, (2N + 7) channels of n x n (the paper's "(2N + 7) I"): the seven
// channels of agent 0's observation that are not its location (team_local, team_global,
// visits_local, visits_global, readings_local, readings_global, layout_local: the team's maps
// around agent 0 and resampled), then for each agent i its location twice: in agent 0's window
// (1 at agent i's cell when it is within it) and resampled (agent i's loc_global). The paper
// adds "two reduced observations" per agent for their location; anchoring the local ones on
// agent 0 makes them say where each teammate is, not a constant centre pixel.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "common/nn/models.h"
#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/status.h"
#include "env/state.h"
#include "learner/eval/evaluate.h"

namespace locus::learner {

// The network's name in a model file: a file holding it is a DDQN policy.
inline constexpr const char* kDdqnNetwork = "ddqn";

// 11^N joint actions (N <= 5: the network's output layer would not fit nn::kMaxParams beyond).
inline constexpr int kMaxDdqnAgents = 5;
int64_t JointActionCount(int agents);
// Joint action index <-> one action per agent: agent 0 is the least significant base-11 digit.
int64_t EncodeJointAction(std::span<const int> actions);
void DecodeJointAction(int64_t index, std::span<int> actions);

int CentralChannels(int agents);  // 2N + 7
// The team's observation of `state` into out (CentralChannels(N) n n floats); `scratch` is
// resized to one agent's observation.
void CentralObservation(const env::State& state, std::span<float> out, std::vector<float>& scratch);

// The legal joint action of highest q (q: JointActionCount(N) values) under the agents' masks
// (N x 11 bytes, 1 = legal), agent by agent: a joint action is legal when each agent's part is.
int64_t MaskedJointArgmax(std::span<const float> q, std::span<const uint8_t> masks, int agents);

// The network for `config` (its env's team size and window): the SPEC trunk of config.ddqn.net
// (empty: conv 16, 32 and the widths {512, 48}) on CentralChannels(N) channels, no layout
// embedding, one head "q" of JointActionCount(N) outputs. The width 48 is the paper's: its DDQN
// gains 6,771k parameters from N = 4 to 5, for 146,410 more joint actions, about 46 each.
StatusOr<nn::PolicyNetSpec> DdqnNetSpec(const config::LocusConfig& config);

// The greedy DDQN team: the masked argmax of the network's q each step. `net` is not owned.
class DdqnPolicy : public TeamPolicy {
 public:
  explicit DdqnPolicy(nn::PolicyNet<float>* net, std::string name = "ddqn");
  std::string name() const override { return name_; }
  void BeginEpisode(const env::State&) override {}
  void Act(const env::State& state, std::span<int> actions) override;

 private:
  nn::PolicyNet<float>* net_;
  std::string name_;
  std::vector<float> obs_, scratch_;
  std::vector<uint8_t> masks_;
};

// A DDQN model file: its network "ddqn" and the config it was trained with.
struct DdqnModel {
  std::unique_ptr<nn::PolicyNet<float>> net;
  config::LocusConfig config;
  int64_t env_steps = 0;  // the policy_version field: env steps trained
};
bool IsDdqnModelFile(const model::ModelFile& file);
// OK when `net` can play `env`: its input is the team observation of env's team size and window,
// its output the joint actions; otherwise an error naming `source` and what differs.
Status CheckDdqnFitsEnv(const nn::PolicyNet<float>& net, const config::EnvConfig& env,
                        const std::string& source);
StatusOr<DdqnModel> LoadDdqnModel(const model::ModelFile& file, const std::string& source);

}  // namespace locus::learner
