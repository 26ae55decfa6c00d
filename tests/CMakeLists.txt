# Tests: one gtest binary per area, discovered by ctest; benchmarks print JSON.
include(GoogleTest)

function(locus_test name)
  add_executable(${name} ${ARGN})
  locus_warnings(${name})
  target_link_libraries(${name} PRIVATE locus_learner locus_env locus_common GTest::gtest_main GTest::gmock)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

locus_test(common_test common/status_test.cc common/rng_test.cc common/config_test.cc)
locus_test(env_test env/grid_test.cc env/state_test.cc env/conformance_test.cc
  env/observation_test.cc env/reading_test.cc env/vector_env_test.cc env/uniform_test.cc)

add_subdirectory(bench)
