# The acting side. Nothing here links learner code (the layering check in the top-level
# CMakeLists.txt fails the build when a file under actor/ includes a learner/ header).

# locus_rollout: what both roles run to act: the network specs a config implies and a fresh
# model (model_factory.h), and rollout collection into a sample buffer (rollout.h). No DDS.
add_library(locus_rollout STATIC rollout.cc model_factory.cc)
locus_warnings(locus_rollout)
target_link_libraries(locus_rollout PUBLIC locus_env locus_common)

# locus_weights: a weights sample (topic locus/weights) read into networks; actors and live agents.
add_library(locus_weights STATIC weights.cc)
locus_warnings(locus_weights)
target_link_libraries(locus_weights PUBLIC locus_idl locus_common)

# locus_actor: the actor of training: its DDS role (actor_transport.h), chunk writing
# (chunk_writer.h) and process loop (actor.h).
add_library(locus_actor STATIC actor.cc actor_parts.cc actor_transport.cc chunk_writer.cc)
locus_warnings(locus_actor)
target_link_libraries(locus_actor PUBLIC locus_rollout locus_weights locus_idl)

# locus_agent: the live agent of a deployed team member (agent.h).
add_library(locus_agent STATIC agent.cc)
locus_warnings(locus_agent)
target_link_libraries(locus_agent PUBLIC locus_weights locus_env locus_idl)

add_executable(locus-actor main_actor.cc)
locus_warnings(locus-actor)
locus_pch(locus-actor programs)
target_link_libraries(locus-actor PRIVATE locus_actor locus_cpu_check CLI11::CLI11)

add_executable(locus-agent main_agent.cc)
locus_warnings(locus-agent)
locus_pch(locus-agent programs)
target_link_libraries(locus-agent PRIVATE locus_agent locus_cpu_check CLI11::CLI11)
