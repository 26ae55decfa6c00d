# locus_env: the radiation source localization environment (SPEC section 1). No DDS, no NN.
add_library(locus_env STATIC
  game.cc
  grid.cc
  state.cc
  vector_env.cc
  belief.cc
  bayes_search.cc
  ascii.cc
  uniform_policy.cc)
locus_warnings(locus_env)
target_link_libraries(locus_env PUBLIC locus_common)
