// A live agent (`locus-agent`, issue 6): the policy on a deployed team member. It subscribes to
// locus/weights (the learner or `locus-learner serve-weights` is the source), takes its own
// controller's observations on locus/agent/observation and answers on locus/agent/action with
// the greedy (masked argmax) action and, when its action is "flag unreachable" or the
// controller asks, the source estimate of the model's estimate head. New weights are swapped in
// between decisions, never during one. With --policy bayes it runs the Bayesian searcher
// (env::BayesSearch) instead: no weights; it takes what the team has on
// locus/agent/team_observation and answers its part of the searcher's joint action on the same
// action topic. docs/AGENT.md documents both exchanges.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "common/nn/model_bundle.h"
#include "common/proto/config.pb.h"
#include "common/status.h"
#include "env/bayes_search.h"
#include "env/game.h"
#include "idl/dds.h"
#include "idl/locus.h"

namespace locus::actor {

// The decision rule, without transport (tested on its own).
class AgentPolicy {
 public:
  // Loads a weights sample: an actor (action head; optionally an estimate head) and, if the
  // actor takes an embedding, the layout encoder. Keeps the current policy on error.
  Status Load(const idl::Weights& weights);
  bool loaded() const { return bundle_.actor != nullptr; }
  int64_t version() const { return version_; }
  const std::string& run_id() const { return run_id_; }
  // The model gives source estimates (an estimate head on the actor, or a separate estimator).
  bool has_estimate_head() const { return estimate_head_ >= 0; }
  // One decision. A malformed observation gets action -1 and the reason in `error`.
  idl::AgentAction Decide(const idl::AgentObservation& observation);

 private:
  nn::ModelBundle bundle_;
  config::LocusConfig config_;
  std::string run_id_;
  int64_t version_ = -1;
  int action_head_ = -1, estimate_head_ = -1;
  std::vector<float> layout_, embedding_;  // the cached layout and its embedding
};

// The Bayesian searcher's decision rule, without transport (tested on its own). Every agent of
// the team keeps the same posterior from the same team observations, so each answers its part
// of one joint action: the agent nearest to the posterior's most likely cell walks, the others
// stay idle, and all flag together. The action's policy_version is -1 (no weights).
class BayesAgentPolicy {
 public:
  // The problem (area, team size, physics and priors: env and env.assumed) is `config`'s.
  // InvalidArgument naming the field if its env section is not valid.
  static StatusOr<std::unique_ptr<BayesAgentPolicy>> Create(const config::LocusConfig& config);
  // One decision. A malformed observation gets action -1 and the reason in `error`, and leaves
  // the posterior as it was. A new episode_id starts a new posterior from the observation's map.
  idl::AgentAction Decide(const idl::TeamObservation& observation);
  const env::BayesSearch& search() const { return search_; }

 private:
  explicit BayesAgentPolicy(std::shared_ptr<const env::Game> game) : game_(std::move(game)) {}
  // The reason `o` cannot be decided on, or "".
  std::string Check(const idl::TeamObservation& o, bool new_episode) const;

  std::shared_ptr<const env::Game> game_;
  env::BayesSearch search_;
  bool started_ = false;
  uint64_t episode_ = 0;
  int step_ = 0;
  std::vector<uint8_t> map_;
  std::vector<env::Cell> cells_;
  std::vector<int64_t> readings_;
  std::vector<int> actions_;
};

struct AgentOptions {
  dds::TransportOptions transport;
  uint32_t team_id = 0;
  uint32_t agent_id = 0;
  int threads = 1;
  int64_t max_decisions = 0;  // > 0: exit after this many decisions
  const std::atomic<bool>* stop = nullptr;
  // Set: the Bayesian searcher on this config's problem instead of a policy from locus/weights.
  std::optional<config::LocusConfig> bayes;
};

// Runs until stopped; returns the number of decisions.
StatusOr<int64_t> RunAgent(const AgentOptions& options);

}  // namespace locus::actor
