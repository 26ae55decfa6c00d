# The learner side: one library per concern. Only locus_dist links Fast DDS.

# locus_eval: evaluation of a team policy (evaluate.h), the greedy model policy and the batched
# in-training evaluation (model_policy.h), `model-forward` (model_forward.h), and the DDQN
# baseline's policy (ddqn_policy.h).
add_library(locus_eval STATIC evaluate.cc model_policy.cc model_forward.cc ddqn_policy.cc)
locus_warnings(locus_eval)
target_link_libraries(locus_eval PUBLIC locus_env locus_common nlohmann_json::nlohmann_json)

# locus_replay: episodes read back from an episode log and drawn as a PNG and an animated GIF
# (replay.h), for `locus-eval --render`.
add_library(locus_replay STATIC replay.cc)
locus_warnings(locus_replay)
target_link_libraries(locus_replay PUBLIC locus_env locus_common
                      PRIVATE nlohmann_json::nlohmann_json PkgConfig::CAIRO GIF::GIF)

# locus_pretrain: the layout autoencoder's pre-training (cae_pretrain.h) and the transfer-learned
# source estimator (estimator.h).
add_library(locus_pretrain STATIC cae_pretrain.cc estimator.cc)
locus_warnings(locus_pretrain)
target_link_libraries(locus_pretrain PUBLIC locus_eval locus_env locus_common)

# locus_training: GAE, the PPO update and the training loop (trainer.h) over its parts: the run
# directory (run_dir.h), the session (session.h), the checkpoint codec (checkpoint.h) and the
# CSV rows (metrics.h); serial mode collects with the acting side's rollout library.
add_library(locus_training STATIC
  gae.cc ppo.cc collective.cc trainer.cc session.cc checkpoint.cc run_dir.cc metrics.cc
  warm_start.cc rank_share.cc)
locus_warnings(locus_training)
target_link_libraries(locus_training PUBLIC locus_rollout locus_eval locus_pretrain)

# locus_ddqn: the centralized double-DQN baseline's training (ddqn.h), `locus-learner train-ddqn`.
add_library(locus_ddqn STATIC ddqn.cc)
locus_warnings(locus_ddqn)
target_link_libraries(locus_ddqn PUBLIC locus_training)

# locus_report: the paper's comparisons as REPORT.md with figures (report.h), for `locus-report`;
# it evaluates, times and trains with the libraries above, draws with gnuplot and renders
# episode replays (locus_replay).
add_library(locus_report STATIC report.cc)
locus_warnings(locus_report)
target_link_libraries(locus_report PUBLIC locus_training PRIVATE locus_replay nlohmann_json::nlohmann_json)

# locus_dist: the distributed learner role: chunk validation and combination (chunk.h), the
# learner's DDS transport, the experience source over DDS and the actor spawner.
add_library(locus_dist STATIC
  chunk.cc chunk_ingest.cc learner_transport.cc distributed.cc actor_spawner.cc)
locus_warnings(locus_dist)
target_link_libraries(locus_dist PUBLIC locus_training locus_idl)

# locus_mpi: the learner ranks over MPI (mpi_collective.h; its header does not include mpi.h,
# and MPI's flags stay inside this library).
if(LOCUS_MPI)
  add_library(locus_mpi STATIC mpi_collective.cc)
  locus_warnings(locus_mpi)
  target_link_libraries(locus_mpi PUBLIC locus_common PRIVATE MPI::MPI_CXX)
endif()

add_executable(locus-eval main_eval.cc)
locus_warnings(locus-eval)
locus_pch(locus-eval programs)
target_link_libraries(locus-eval PRIVATE locus_eval locus_replay locus_cpu_check CLI11::CLI11)

add_executable(locus-report main_report.cc)
locus_warnings(locus-report)
locus_pch(locus-report programs)
target_link_libraries(locus-report PRIVATE locus_report locus_cpu_check CLI11::CLI11)

add_executable(locus-learner main_learner.cc)
locus_warnings(locus-learner)
locus_pch(locus-learner programs)
target_link_libraries(locus-learner PRIVATE locus_dist locus_training locus_pretrain locus_ddqn
                                            locus_cpu_check
                                            CLI11::CLI11)
if(LOCUS_MPI)
  target_link_libraries(locus-learner PRIVATE locus_mpi)
  set_source_files_properties(main_learner.cc PROPERTIES COMPILE_DEFINITIONS LOCUS_MPI=1)
endif()

# locus-monitor (learner/monitor/): the read-only DDS participant that serves a run's live page.
add_subdirectory(monitor)
