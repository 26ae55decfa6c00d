// An actor's rollout buffer and the episodes it finished, as one trajectory chunk
// (idl::TrajectoryChunk, topic locus/trajectories); the learner validates it (learner/chunk.h).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "actor/rollout.h"
#include "env/types.h"
#include "idl/locus.h"

namespace locus::actor {

struct ChunkMeta {
  uint32_t actor_id = 0;
  std::string run_id;
  uint64_t chunk_seq = 0;
  int64_t policy_version = 0;
};

void ToChunk(const RolloutBuffer& buffer, const std::vector<env::EpisodeStats>& episodes,
             const ChunkMeta& meta, idl::TrajectoryChunk* out);

}  // namespace locus::actor
