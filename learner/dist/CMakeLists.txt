# locus_dist: the distributed learner role: chunk validation and combination (chunk.h,
# chunk_ingest.h), the learner's DDS transport (learner_transport.h), the experience source
# over DDS (distributed.h) and the actor spawner (actor_spawner.h). The only learner library
# that links Fast DDS (through locus_idl).
add_library(locus_dist STATIC
  chunk.cc chunk_ingest.cc learner_transport.cc distributed.cc actor_spawner.cc)
locus_warnings(locus_dist)
target_link_libraries(locus_dist PUBLIC locus_training locus_idl)
