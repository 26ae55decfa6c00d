# libFuzzer targets (deploy/fuzz.sh builds them with clang, ASan + UBSan and coverage
# instrumentation, -fsanitize=fuzzer-no-link, in build/fuzz): the parsers that take outside
# input. Each one's seed corpus is tests/fuzz/corpus/TARGET.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "LOCUS_FUZZ needs clang (libFuzzer): configure with CXX=clang++, as "
                      "deploy/fuzz.sh does")
endif()
# locus_fuzzer(NAME LIBRARY...): the target of NAME.cc.
function(locus_fuzzer name)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endfunction()
locus_fuzzer(fuzz_config locus_common)
locus_fuzzer(fuzz_model_file locus_rollout locus_common)
locus_fuzzer(fuzz_chunk locus_dist locus_actor locus_rollout)
locus_fuzzer(fuzz_agent locus_agent locus_rollout)
locus_fuzzer(fuzz_status locus_monitor)
