# locus_actor: the actor role (actor_transport.h) and process loop (actor.h); locus-actor.
add_library(locus_actor STATIC actor.cc actor_transport.cc)
locus_warnings(locus_actor)
target_link_libraries(locus_actor PUBLIC locus_learner locus_idl)

add_executable(locus-actor main_actor.cc)
locus_warnings(locus-actor)
target_link_libraries(locus-actor PRIVATE locus_actor CLI11::CLI11)
