# locus_learner: evaluation, autoencoder pre-training, rollouts, PPO, the serial trainer with its
# checkpoints (and, later, the learner role over DDS).
add_library(locus_learner STATIC evaluate.cc cae_pretrain.cc model_factory.cc model_forward.cc gae.cc
            rollout.cc ppo.cc model_policy.cc trainer.cc chunk.cc learner_transport.cc distributed.cc
            actor_spawner.cc estimator.cc)
locus_warnings(locus_learner)
target_link_libraries(locus_learner PUBLIC locus_env locus_common locus_idl nlohmann_json::nlohmann_json)

add_executable(locus-eval main_eval.cc)
locus_warnings(locus-eval)
target_link_libraries(locus-eval PRIVATE locus_learner CLI11::CLI11)

add_executable(locus-learner main_learner.cc)
locus_warnings(locus-learner)
target_link_libraries(locus-learner PRIVATE locus_learner CLI11::CLI11)
