// Trajectory chunks (idl::TrajectoryChunk, topic locus/trajectories; actors write them with
// actor/chunk_writer.h): the learner's validation of every chunk it receives (a malformed or
// hostile sample is rejected with a named reason, never trusted); and the concatenation of
// accepted chunks into the one rollout a PPO update takes.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "actor/rollout.h"
#include "env/types.h"
#include "idl/locus.h"
#include "learner/eval/evaluate.h"

namespace locus::learner {

enum class ChunkReject {
  kSchema,         // unknown schema_version
  kRunId,          // another run's chunk
  kShape,          // shapes differ from the run's, or arrays disagree with the shapes
  kNonFinite,      // NaN / Inf (or an impossible log-prob)
  kInvalidAction,  // an action out of range or masked, an empty mask, a mask not 0/1
  kBadFlags,  // terminal / episode_end not 0/1, terminal without episode_end, bad episode records
  kFutureVersion,  // a policy version the learner has not published
  kOutOfOrder,     // a chunk sequence number not after the actor's last one
  kCount
};
inline constexpr int kNumChunkRejects = static_cast<int>(ChunkReject::kCount);
std::string_view ChunkRejectName(ChunkReject reason);

struct ChunkError {
  ChunkReject reason;
  std::string message;
};

// What the learner's run expects of every chunk.
struct ChunkExpectation {
  std::string run_id;
  int steps = 0;   // dist.chunk_steps (resolved)
  int agents = 0;  // streams must be a positive multiple of it
  int actor_obs_size = 0, critic_obs_size = 0, embedding_dim = 0, actions = 0;
  int max_streams = 1 << 16;
};

// Everything that the chunk alone decides (not its version lag or sequence number).
std::optional<ChunkError> ValidateChunk(const idl::TrajectoryChunk& chunk,
                                        const ChunkExpectation& expect);

// Env steps in a validated chunk.
int64_t ChunkEnvSteps(const idl::TrajectoryChunk& chunk, int agents);

// The bytes a deserialized chunk of `expect`'s shapes holds per env step (all agents): its
// observations, embeddings, masks and per-sample scalars (the learner's memory bound).
int64_t ChunkBytesPerEnvStep(const ChunkExpectation& expect);

// Concatenates validated chunks of equal `steps` along streams into `out` (time-major, the
// chunks' streams side by side) and adds their finished episodes to `episodes`.
void CombineChunks(const std::vector<const idl::TrajectoryChunk*>& chunks,
                   actor::RolloutBuffer* out, ScenarioSummary* episodes);

}  // namespace locus::learner
