// Topic names and the schema version of the DDS types in idl/locus.idl, defined once.
#pragma once

#include <cstdint>
#include <string_view>

namespace locus::idl {

// Carried in every sample; a reader rejects samples of another version. The status topics'
// types (locus/actor_status, locus/learner_status) are at schema 2, module locus::idl::v2 of
// idl/locus.idl; the others at 1.
inline constexpr uint32_t kSchemaVersion = 1;
inline constexpr uint32_t kStatusSchemaVersion = 2;

inline constexpr const char* kWeightsTopic = "locus/weights";
inline constexpr const char* kTrajectoryTopic = "locus/trajectories";
inline constexpr const char* kActorStatusTopic = "locus/actor_status";
inline constexpr const char* kLearnerStatusTopic = "locus/learner_status";
inline constexpr const char* kAgentObservationTopic = "locus/agent/observation";
inline constexpr const char* kAgentActionTopic = "locus/agent/action";
inline constexpr const char* kTeamObservationTopic = "locus/agent/team_observation";

// The topics of a training run (weights, chunks, heartbeats, learner status) travel in the run's
// DDS partition, so that runs sharing a domain neither see nor stall each other; the live
// agents' controller topics stay in the default partition (docs/DISTRIBUTED.md, "Runs").
inline bool IsRunTopic(std::string_view topic) { return !topic.starts_with("locus/agent/"); }

}  // namespace locus::idl
