# locus_actor: what runs on the acting side: the actor role (actor_transport.h) and process loop
# (actor.h) of training, and the live agent of a deployed team member (agent.h).
add_library(locus_actor STATIC actor.cc actor_transport.cc agent.cc weights.cc)
locus_warnings(locus_actor)
target_link_libraries(locus_actor PUBLIC locus_learner locus_idl)

add_executable(locus-actor main_actor.cc)
locus_warnings(locus-actor)
target_link_libraries(locus-actor PRIVATE locus_actor CLI11::CLI11)

add_executable(locus-agent main_agent.cc)
locus_warnings(locus-agent)
target_link_libraries(locus-agent PRIVATE locus_actor CLI11::CLI11)
