// Topic names and the schema version of the DDS types in idl/locus.idl, defined once.
#pragma once

#include <cstdint>

namespace locus::idl {

// Carried in every sample; a reader rejects samples of another version.
inline constexpr uint32_t kSchemaVersion = 1;

inline constexpr const char* kWeightsTopic = "locus/weights";
inline constexpr const char* kTrajectoryTopic = "locus/trajectories";
inline constexpr const char* kActorStatusTopic = "locus/actor_status";
inline constexpr const char* kLearnerStatusTopic = "locus/learner_status";
inline constexpr const char* kAgentObservationTopic = "locus/agent/observation";
inline constexpr const char* kAgentActionTopic = "locus/agent/action";

}  // namespace locus::idl
