# locus-bench: measurement programs that print JSON (numbers never come from timed tests).
add_executable(locus-bench locus_bench.cc bench_nn.cc alloc_counter.cc)
locus_warnings(locus-bench)
target_link_libraries(locus-bench PRIVATE locus_learner locus_env locus_common CLI11::CLI11
  nlohmann_json::nlohmann_json)
