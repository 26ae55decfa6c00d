# locus_learner: evaluation (and, later, PPO, checkpoints and the learner role).
add_library(locus_learner STATIC evaluate.cc)
locus_warnings(locus_learner)
target_link_libraries(locus_learner PUBLIC locus_env locus_common nlohmann_json::nlohmann_json)

add_executable(locus-eval main_eval.cc)
locus_warnings(locus-eval)
target_link_libraries(locus-eval PRIVATE locus_learner CLI11::CLI11)
