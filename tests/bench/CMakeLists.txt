# locus-bench: measurement programs that print JSON (numbers never come from timed tests).
# `scale` is a library of its own, defined in tests/CMakeLists.txt (the test suites run it).
add_executable(locus-bench locus_bench.cc bench_nn.cc bench_train.cc bench_transport.cc bench_agent.cc
                           bench_soak.cc bench_isolation.cc
                           alloc_counter.cc)
locus_warnings(locus-bench)
locus_pch(locus-bench programs)
# It replaces operator new and delete: no precompiled standard library in it, and a translation
# unit of its own (in a unity batch the compiler sees its operator new beside other sources'
# frees and warns of a mismatch).
set_source_files_properties(alloc_counter.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON
                                                        SKIP_UNITY_BUILD_INCLUSION ON)
target_link_libraries(locus-bench PRIVATE locus_bench_scale locus_cpu_check locus_actor locus_agent locus_dist locus_training locus_env locus_common locus_idl CLI11::CLI11
  nlohmann_json::nlohmann_json)
# `transport` spawns actors for its end-to-end case.
target_compile_definitions(locus-bench PRIVATE LOCUS_ACTOR_BIN="$<TARGET_FILE:locus-actor>"
                                               LOCUS_AGENT_BIN="$<TARGET_FILE:locus-agent>"
                                               LOCUS_LEARNER_BIN="$<TARGET_FILE:locus-learner>"
                                               LOCUS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(locus-bench locus-actor locus-agent locus-learner)
# `allreduce` (under mpirun) measures the learner ranks' gradient sums.
if(LOCUS_MPI)
  target_sources(locus-bench PRIVATE bench_allreduce.cc)
  target_link_libraries(locus-bench PRIVATE locus_mpi)
  set_source_files_properties(locus_bench.cc PROPERTIES COMPILE_DEFINITIONS LOCUS_MPI=1)
endif()
