# locus_eval: evaluation of a team policy (evaluate.h), the greedy model policy and the batched
# in-training evaluation (model_policy.h), `model-forward` (model_forward.h), and the DDQN
# baseline's policy (ddqn_policy.h). Builds on the env and common only.
add_library(locus_eval STATIC evaluate.cc model_policy.cc model_forward.cc ddqn_policy.cc)
locus_warnings(locus_eval)
target_link_libraries(locus_eval PUBLIC locus_env locus_common nlohmann_json::nlohmann_json)
