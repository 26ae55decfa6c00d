// A live agent (`locus-agent`, issue 6): the policy on a deployed team member. It subscribes to
// locus/weights (the learner or `locus-learner serve-weights` is the source), takes its own
// controller's observations on locus/agent/observation and answers on locus/agent/action with
// the greedy (masked argmax) action and, when its action is "flag unreachable" or the
// controller asks, the source estimate of the model's estimate head. New weights are swapped in
// between decisions, never during one. docs/AGENT.md documents the exchange.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "common/nn/model_bundle.h"
#include "common/proto/config.pb.h"
#include "common/status.h"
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

struct AgentOptions {
  dds::TransportOptions transport;
  uint32_t team_id = 0;
  uint32_t agent_id = 0;
  int threads = 1;
  int64_t max_decisions = 0;  // > 0: exit after this many decisions
  const std::atomic<bool>* stop = nullptr;
};

// Runs until stopped; returns the number of decisions.
StatusOr<int64_t> RunAgent(const AgentOptions& options);

}  // namespace locus::actor
