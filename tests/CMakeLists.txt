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
target_link_libraries(common_test PRIVATE locus_common locus_cpu_check)
# A program built for x86-64-v4 (AVX-512) whatever LOCUS_ARCH is: CpuCheckTest runs it and
# expects the start-up check to stop it, naming the missing extensions, on a CPU without them.
add_executable(cpu_check_v4_probe common/cpu_check_probe.cc ${PROJECT_SOURCE_DIR}/common/cpu_check.cc)
target_include_directories(cpu_check_v4_probe PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_options(cpu_check_v4_probe PRIVATE -march=x86-64-v4)
target_compile_definitions(cpu_check_v4_probe PRIVATE LOCUS_ARCH="x86-64-v4")
target_compile_definitions(common_test PRIVATE
                           LOCUS_CPU_PROBE_BIN="$<TARGET_FILE:cpu_check_v4_probe>")
add_dependencies(common_test cpu_check_v4_probe)
locus_test(env_test env)
target_link_libraries(env_test PRIVATE locus_env)
# locus-learner links Fast DDS (see idl_test below).
# The replays' text rendering leaves fontconfig's cache allocated at exit (tests/lsan.supp).
locus_test(learner_test learner ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0"
           ENVIRONMENT_MODIFICATION
           "LSAN_OPTIONS=set:suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
target_link_libraries(learner_test PRIVATE locus_training locus_pretrain locus_eval locus_replay locus_ddqn
                                           locus_report PkgConfig::CAIRO GIF::GIF)
locus_pch(learner_test tests)
# libfastrtps 2.9.1 itself deletes its statistics readers through a base pointer of another size
# (StatisticsReaderImpl, found by ASan's new-delete-type-mismatch in ~RTPSReader); that one check
# is off for the DDS tests, every other ASan check stays on.
locus_test(idl_test idl ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0")
target_link_libraries(idl_test PRIVATE locus_idl)
# `locus-bench scale`'s code, a library of its own: tests/dist/scale_test.cc runs it at K = 16
# and checks it (built with the tests, also where locus-bench is not).
add_library(locus_bench_scale STATIC bench/bench_scale.cc)
locus_warnings(locus_bench_scale)
target_link_libraries(locus_bench_scale PUBLIC locus_common nlohmann_json::nlohmann_json)
# The distributed tests run learners and actors as real processes over shared-memory DDS.
locus_test(dist_test dist ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0")
target_link_libraries(dist_test PRIVATE locus_dist locus_actor locus_agent locus_idl locus_bench_scale)
locus_pch(dist_test tests)
target_compile_definitions(dist_test PRIVATE LOCUS_LEARNER_BIN="$<TARGET_FILE:locus-learner>"
                                             LOCUS_ACTOR_BIN="$<TARGET_FILE:locus-actor>"
                                             LOCUS_AGENT_BIN="$<TARGET_FILE:locus-agent>"
                                             LOCUS_EVAL_BIN="$<TARGET_FILE:locus-eval>"
                                             LOCUS_MPIEXEC="$<$<BOOL:${LOCUS_MPI}>:${MPIEXEC_EXECUTABLE}>")
add_dependencies(dist_test locus-learner locus-actor locus-agent locus-eval)
# The learner tests also run the command-line programs as real processes.
target_compile_definitions(learner_test PRIVATE LOCUS_LEARNER_BIN="$<TARGET_FILE:locus-learner>"
                                                LOCUS_ACTOR_BIN="$<TARGET_FILE:locus-actor>"
                                                LOCUS_EVAL_BIN="$<TARGET_FILE:locus-eval>"
                                                LOCUS_REPORT_BIN="$<TARGET_FILE:locus-report>"
                                                LOCUS_BINARY_DIR="${PROJECT_BINARY_DIR}"
                                                LOCUS_CMAKE="${CMAKE_COMMAND}"
                                                LOCUS_MPIEXEC="$<$<BOOL:${LOCUS_MPI}>:${MPIEXEC_EXECUTABLE}>")
add_dependencies(learner_test locus-learner locus-eval locus-report locus-actor locus-agent)
# The Slurm test preloads it into the learner ranks: each fsync(2) is slow, as on a busy shared
# file system (a last checkpoint then takes longer than mpirun's one second after SIGTERM).
add_library(locus_slow_fsync MODULE learner/slow_fsync.cc)
target_compile_options(locus_slow_fsync PRIVATE -fno-sanitize=all)
target_link_options(locus_slow_fsync PRIVATE -fno-sanitize=all)
target_link_libraries(locus_slow_fsync PRIVATE ${CMAKE_DL_LIBS})
target_compile_definitions(learner_test PRIVATE
                           LOCUS_SLOW_FSYNC_LIB="$<TARGET_FILE:locus_slow_fsync>")
add_dependencies(learner_test locus_slow_fsync)

# The libFuzzer targets (tests/fuzz) replayed on their corpora and mutations of them in every
# test run: each target's entry points renamed so that the four fit in one gtest binary.
locus_test(fuzz_replay_test fuzz ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0")
foreach(pair config:Config model_file:ModelFile chunk:Chunk agent:Agent)
  string(REPLACE ":" ";" pair ${pair})
  list(GET pair 0 target)
  list(GET pair 1 camel)
  add_library(locus_fuzz_${target} OBJECT fuzz/fuzz_${target}.cc)
  target_compile_definitions(locus_fuzz_${target} PRIVATE
                             LLVMFuzzerTestOneInput=LocusFuzz${camel}One
                             LLVMFuzzerInitialize=LocusFuzz${camel}Init)
  target_link_libraries(locus_fuzz_${target} PRIVATE locus_dist locus_agent locus_actor)
  target_sources(fuzz_replay_test PRIVATE $<TARGET_OBJECTS:locus_fuzz_${target}>)
endforeach()
target_link_libraries(fuzz_replay_test PRIVATE locus_dist locus_agent locus_actor locus_rollout
                                               locus_common)

# Interoperability with another DDS implementation (tests/interop): a Cyclone DDS controller and
# monitor, their types generated by Cyclone's idlc from idl/locus.idl, against the locus
# programs. Without Cyclone the test is built to skip with the reason.
find_package(CycloneDDS CONFIG QUIET)
add_executable(interop_test interop/cyclone_test.cc)
locus_warnings(interop_test)
target_link_libraries(interop_test PRIVATE locus_common GTest::gtest_main GTest::gmock)
target_compile_definitions(interop_test PRIVATE LOCUS_LEARNER_BIN="$<TARGET_FILE:locus-learner>"
                                                LOCUS_AGENT_BIN="$<TARGET_FILE:locus-agent>")
add_dependencies(interop_test locus-learner locus-agent locus-actor)
if(CycloneDDS_FOUND)
  enable_language(C)  # idlc writes C sources
  idlc_generate(TARGET locus_cyclone_types FILES ${PROJECT_SOURCE_DIR}/idl/locus.idl)
  target_link_libraries(interop_test PRIVATE locus_cyclone_types CycloneDDS::ddsc)
  target_compile_definitions(interop_test PRIVATE LOCUS_HAVE_CYCLONE=1)
  message(STATUS "Cyclone DDS ${CycloneDDS_VERSION}: the interop test runs")
else()
  message(STATUS "Cyclone DDS not found (cyclonedds-dev): the interop test skips")
endif()
# The locus programs it runs link Fast DDS (see idl_test below for the one ASan check that is off).
gtest_discover_tests(interop_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 ENVIRONMENT
                     "ASAN_OPTIONS=new_delete_type_mismatch=0")

# The learner ranks over MPI: one gtest binary (its own main) that mpirun starts as 2 ranks, one
# ctest test. Shared memory and loopback only. Open MPI's plugins (dlopen'ed, closed again by
# MPI_Finalize) leave allocations that LeakSanitizer cannot attribute, so the MPI processes run
# without leak detection; every other test leak-checks the same code in one process.
if(LOCUS_MPI)
  add_executable(mpi_test mpi/ppo_ranks_test.cc)
  locus_warnings(mpi_test)
  target_link_libraries(mpi_test PRIVATE locus_training locus_mpi GTest::gmock GTest::gtest)
  add_test(NAME MpiPpoTest.TwoRanks
           COMMAND ${MPIEXEC_EXECUTABLE} --allow-run-as-root --oversubscribe -np 2
                   --mca btl self,vader --mca oob_tcp_if_include lo $<TARGET_FILE:mpi_test>)
  set_tests_properties(MpiPpoTest.TwoRanks PROPERTIES TIMEOUT 600 ENVIRONMENT
    "ASAN_OPTIONS=detect_leaks=0;OMPI_MCA_rmaps_base_oversubscribe=1")
endif()

# locus-monitor: its page model and pages (no DDS), and the program itself beside a secured run,
# loaded in headless Chromium.
locus_test(monitor_test monitor ENVIRONMENT "ASAN_OPTIONS=new_delete_type_mismatch=0")
target_link_libraries(monitor_test PRIVATE locus_monitor locus_idl PkgConfig::HTTPLIB)
target_compile_definitions(monitor_test PRIVATE LOCUS_MONITOR_BIN="$<TARGET_FILE:locus-monitor>"
                                                LOCUS_LEARNER_BIN="$<TARGET_FILE:locus-learner>")
add_dependencies(monitor_test locus-monitor locus-learner locus-actor)

# The Python module from /usr/bin/python3 (deploy/python/tests/test_locus.py, numpy only), in the
# build tree and installed; only where the module is built (not the sanitizer preset).
if(LOCUS_PYTHON)
  locus_test(python_test python)
  target_link_libraries(python_test PRIVATE locus_common)
  add_dependencies(python_test locus_python locus-eval locus-learner locus-actor locus-agent
                   locus-report)
  target_compile_definitions(python_test PRIVATE LOCUS_EVAL_BIN="$<TARGET_FILE:locus-eval>"
                                                 LOCUS_BINARY_DIR="${PROJECT_BINARY_DIR}"
                                                 LOCUS_CMAKE="${CMAKE_COMMAND}")
endif()

# The .deb of this build (cpack) installed with apt into a fresh Debian 12 root (debootstrap
# minbase) and its programs run there (tests/install). One ctest test: the root is made once per
# process. Not in the sanitizer preset (its package would need the sanitizer runtimes); skipped
# (exit 77) where the root cannot be made: not root, no debootstrap, no mirror.
if(NOT LOCUS_SANITIZE)
  add_executable(clean_root_test install/clean_root_test.cc)
  locus_warnings(clean_root_test)
  target_link_libraries(clean_root_test PRIVATE locus_common GTest::gtest GTest::gmock
                                                nlohmann_json::nlohmann_json)
  target_compile_definitions(clean_root_test PRIVATE LOCUS_BINARY_DIR="${PROJECT_BINARY_DIR}"
                                                     LOCUS_CPACK="${CMAKE_CPACK_COMMAND}"
                                                     LOCUS_TEST_MPI=$<BOOL:${LOCUS_MPI}>)
  add_dependencies(clean_root_test locus-learner locus-actor locus-agent locus-eval locus-report
                   locus-monitor)
  if(LOCUS_PYTHON)
    add_dependencies(clean_root_test locus_python)
  endif()
  add_test(NAME CleanRootTest COMMAND clean_root_test)
  # COST: ctest starts it first, so that its two minutes (mostly downloading and unpacking
  # packages) overlap the other tests instead of trailing them.
  set_tests_properties(CleanRootTest PROPERTIES TIMEOUT 1500 SKIP_RETURN_CODE 77 COST 10000)
endif()

if(LOCUS_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
