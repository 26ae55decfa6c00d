// libFuzzer target: what a deployed agent takes off DDS (actor/agent.h). The first byte modulo 3
// chooses: 0, the rest is a controller's observation (CDR, locus/agent/observation) for an agent
// that holds the tiny model; 1, it is a weights sample (CDR, locus/weights) loaded into a fresh
// agent, which then decides once; 2, a team observation (CDR, locus/agent/team_observation) for
// the Bayesian searcher of the tiny config, which keeps its posterior from one input to the
// next. Malformed input must get action -1 or a refused load.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "actor/agent.h"
#include "common/config.h"
#include "common/nn/model_io.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "tests/fuzz/fuzz_cdr.h"
#include "tests/fuzz/fuzz_util.h"
#include "tests/fuzz/tiny_model.h"

namespace {

locus::idl::Weights TinyWeights() {
  const std::string bytes = locus::nn::SerializeModelFile(locus::fuzz::TinyModelFile());
  locus::idl::Weights w;
  w.schema_version(locus::idl::kSchemaVersion);
  w.run_id("fuzz-run");
  w.policy_version(3);
  w.model().assign(bytes.begin(), bytes.end());
  return w;
}

// A well-formed observation for the tiny config: 9 channels of 5 x 5, a 10 x 10 layout.
locus::idl::AgentObservation TinyObservation() {
  locus::idl::AgentObservation o;
  o.schema_version(locus::idl::kSchemaVersion);
  o.decision_id(1);
  o.window(5);
  o.obs().assign(9 * 5 * 5, 0.25f);
  o.height(10);
  o.width(10);
  o.layout().assign(100, 0.0f);
  o.mask().assign(11, 1);
  return o;
}

locus::actor::AgentPolicy& Loaded() {
  static locus::actor::AgentPolicy* policy = [] {
    auto* p = new locus::actor::AgentPolicy();
    if (!p->Load(TinyWeights()).ok()) std::abort();
    return p;
  }();
  return *policy;
}

// A team observation of the tiny config's 2 agents at the start of an episode.
locus::idl::TeamObservation TinyTeamObservation() {
  locus::idl::TeamObservation o;
  o.schema_version(locus::idl::kSchemaVersion);
  o.decision_id(1);
  o.episode_id(1);
  o.height(10);
  o.width(10);
  o.obstacles().assign(100, 0);
  o.cell_x() = {1, 8};
  o.cell_y() = {2, 7};
  o.readings() = {55, 61};
  o.masks().assign(22, 1);
  return o;
}

locus::actor::BayesAgentPolicy& Searcher() {
  static locus::actor::BayesAgentPolicy* policy = [] {
    auto p = locus::actor::BayesAgentPolicy::Create(locus::fuzz::TinyModelFile().config());
    if (!p.ok()) std::abort();
    return p->release();
  }();
  return *policy;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  locus::idl::AgentObservation o = TinyObservation();
  locus::idl::Weights w = TinyWeights();
  locus::fuzz::WriteSeed(
      "observation.bin",
      std::string(1, '\0') + locus::fuzz::ToCdr<locus::idl::AgentObservationPubSubType>(o));
  locus::fuzz::WriteSeed(
      "weights.bin", std::string(1, '\1') + locus::fuzz::ToCdr<locus::idl::WeightsPubSubType>(w));
  locus::idl::TeamObservation team = TinyTeamObservation();
  locus::fuzz::WriteSeed(
      "team_observation.bin",
      std::string(1, '\2') + locus::fuzz::ToCdr<locus::idl::TeamObservationPubSubType>(team));
  Loaded();
  Searcher();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  if (data[0] % 3 == 2) {
    locus::idl::TeamObservation o;
    if (!locus::fuzz::FromCdr<locus::idl::TeamObservationPubSubType>(data + 1, size - 1, &o))
      return 0;
    (void)Searcher().Decide(o);
    return 0;
  }
  if (data[0] % 3 == 0) {
    locus::idl::AgentObservation o;
    if (!locus::fuzz::FromCdr<locus::idl::AgentObservationPubSubType>(data + 1, size - 1, &o))
      return 0;
    (void)Loaded().Decide(o);
    return 0;
  }
  locus::idl::Weights w;
  if (!locus::fuzz::FromCdr<locus::idl::WeightsPubSubType>(data + 1, size - 1, &w)) return 0;
  locus::actor::AgentPolicy fresh;
  if (fresh.Load(w).ok()) (void)fresh.Decide(TinyObservation());
  return 0;
}
