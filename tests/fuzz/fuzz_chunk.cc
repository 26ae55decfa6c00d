// libFuzzer target: a trajectory chunk's bytes as they come off locus/trajectories, decoded as
// the learner's reader does and validated as ChunkIngest does (learner/chunk.h); a chunk that
// passes is combined into a rollout buffer, as an update would. A hostile chunk must be refused
// with a reason, never crash or overrun.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "actor/chunk_writer.h"
#include "actor/rollout.h"
#include "idl/locusPubSubTypes.h"
#include "learner/dist/chunk.h"
#include "learner/eval/evaluate.h"
#include "tests/fuzz/fuzz_cdr.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

// The run the fuzzed chunks claim to belong to: small shapes, so that valid chunks are short.
locus::learner::ChunkExpectation Expect() {
  locus::learner::ChunkExpectation e;
  e.run_id = "fuzz-run";
  e.steps = 2;
  e.agents = 2;
  e.actor_obs_size = 3;
  e.critic_obs_size = 4;
  e.embedding_dim = 2;
  e.actions = 11;
  e.max_streams = 64;
  return e;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const locus::learner::ChunkExpectation e = Expect();
  locus::actor::RolloutBuffer b;
  b.Resize(e.steps, 2 * e.agents, e.actor_obs_size, e.critic_obs_size, e.embedding_dim, e.actions);
  std::fill(b.masks.begin(), b.masks.end(), 1);
  std::fill(b.log_probs.begin(), b.log_probs.end(), -2.0f);
  locus::idl::TrajectoryChunk chunk;
  locus::actor::ToChunk(b, {}, locus::actor::ChunkMeta{1, e.run_id, 0, 0}, &chunk);
  locus::fuzz::WriteSeed("valid_chunk.cdr",
                         locus::fuzz::ToCdr<locus::idl::TrajectoryChunkPubSubType>(chunk));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locus::idl::TrajectoryChunk chunk;
  if (!locus::fuzz::FromCdr<locus::idl::TrajectoryChunkPubSubType>(data, size, &chunk)) return 0;
  static const locus::learner::ChunkExpectation expect = Expect();
  if (locus::learner::ValidateChunk(chunk, expect)) return 0;  // refused, with its reason
  (void)locus::learner::ChunkEnvSteps(chunk, expect.agents);
  locus::actor::RolloutBuffer out;
  locus::learner::ScenarioSummary episodes;
  locus::learner::CombineChunks({&chunk}, &out, &episodes);
  return 0;
}
