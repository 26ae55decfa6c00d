# locus_ddqn: the centralized double-DQN baseline's training (ddqn.h), `locus-learner
# train-ddqn`; its run directory is training/'s.
add_library(locus_ddqn STATIC ddqn.cc)
locus_warnings(locus_ddqn)
target_link_libraries(locus_ddqn PUBLIC locus_training)
