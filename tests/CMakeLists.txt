# Tests: one gtest binary per area (every *_test.cc of the folder), discovered by ctest;
# benchmarks in bench/ print JSON.
include(GoogleTest)

# locus_test(NAME DIR [ENV VAR=VALUE...]): the gtest binary of DIR, each test its own ctest test;
# each binary links the libraries of its area (target_link_libraries below).
function(locus_test name dir)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cc)
  if(NOT sources)
    return()
  endif()
  add_executable(${name} ${sources})
  locus_warnings(${name})
  target_compile_definitions(${name} PRIVATE LOCUS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  target_link_libraries(${name} PRIVATE GTest::gtest_main GTest::gmock)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 ${ARGN})
endfunction()
# The learner and distributed tests share a precompiled header (the top-level CMakeLists.txt).

locus_test(common_test common)
target_link_libraries(common_test PRIVATE locus_common)
locus_test(env_test env)
target_link_libraries(env_test PRIVATE locus_env)
# locus-learner links Fast DDS (see idl_test below).
locus_test(learner_test learner ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0")
target_link_libraries(learner_test PRIVATE locus_training locus_pretrain locus_eval locus_replay
                                           PkgConfig::CAIRO GIF::GIF)
locus_pch(learner_test tests)
# libfastrtps 2.9.1 itself deletes its statistics readers through a base pointer of another size
# (StatisticsReaderImpl, found by ASan's new-delete-type-mismatch in ~RTPSReader); that one check
# is off for the DDS tests, every other ASan check stays on.
locus_test(idl_test idl ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0")
target_link_libraries(idl_test PRIVATE locus_idl)
# The distributed tests run learners and actors as real processes over shared-memory DDS.
locus_test(dist_test dist ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0")
target_link_libraries(dist_test PRIVATE locus_dist locus_actor locus_agent locus_idl)
locus_pch(dist_test tests)
target_compile_definitions(dist_test PRIVATE LOCUS_LEARNER_BIN="$<TARGET_FILE:locus-learner>"
                                             LOCUS_ACTOR_BIN="$<TARGET_FILE:locus-actor>"
                                             LOCUS_AGENT_BIN="$<TARGET_FILE:locus-agent>"
                                             LOCUS_EVAL_BIN="$<TARGET_FILE:locus-eval>")
add_dependencies(dist_test locus-learner locus-actor locus-agent locus-eval)
# The learner tests also run the command-line programs as real processes.
target_compile_definitions(learner_test PRIVATE LOCUS_LEARNER_BIN="$<TARGET_FILE:locus-learner>"
                                                LOCUS_ACTOR_BIN="$<TARGET_FILE:locus-actor>"
                                                LOCUS_EVAL_BIN="$<TARGET_FILE:locus-eval>"
                                                LOCUS_BINARY_DIR="${PROJECT_BINARY_DIR}"
                                                LOCUS_CMAKE="${CMAKE_COMMAND}"
                                                LOCUS_MPIEXEC="$<$<BOOL:${LOCUS_MPI}>:${MPIEXEC_EXECUTABLE}>")
add_dependencies(learner_test locus-learner locus-eval locus-actor locus-agent)

# The learner ranks over MPI: one gtest binary (its own main) that mpirun starts as 2 ranks, one
# ctest test. Shared memory and loopback only. Open MPI's plugins (dlopen'ed, closed again by
# MPI_Finalize) leave allocations that LeakSanitizer cannot attribute, so the MPI processes run
# without leak detection; every other test leak-checks the same code in one process.
if(LOCUS_MPI)
  add_executable(mpi_test mpi/ppo_ranks_test.cc)
  locus_warnings(mpi_test)
  target_link_libraries(mpi_test PRIVATE locus_training locus_mpi GTest::gtest)
  add_test(NAME MpiPpoTest.TwoRanks
           COMMAND ${MPIEXEC_EXECUTABLE} --allow-run-as-root --oversubscribe -np 2
                   --mca btl self,vader --mca oob_tcp_if_include lo $<TARGET_FILE:mpi_test>)
  set_tests_properties(MpiPpoTest.TwoRanks PROPERTIES TIMEOUT 600 ENVIRONMENT
    "ASAN_OPTIONS=detect_leaks=0;OMPI_MCA_rmaps_base_oversubscribe=1")
endif()

if(LOCUS_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
