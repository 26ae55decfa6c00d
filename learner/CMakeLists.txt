# The learner side, one folder per library (each folder's CMakeLists.txt says what it owns), in
# the order they build on each other:
#   eval/      locus_eval      evaluation of a team, the model and DDQN policies, model-forward
#   replay/    locus_replay    episode logs drawn as PNG and GIF
#   pretrain/  locus_pretrain  the layout autoencoder's pre-training and the source estimator
#   training/  locus_training  GAE, PPO, the training loop and its run directory
#   ddqn/      locus_ddqn      the centralized double-DQN baseline
#   report/    locus_report    the paper's comparisons (locus-report)
#   dist/      locus_dist      the distributed learner role over DDS (the only one with Fast DDS)
#   mpi/       locus_mpi       learner ranks over MPI
#   monitor/   locus_monitor   the read-only participant that serves a run's live page
#   programs/  locus-eval, locus-learner and locus-report: the thin mains
# What each folder may include is checked on every build (the layering rules in the top-level
# CMakeLists.txt).
add_subdirectory(eval)
add_subdirectory(replay)
add_subdirectory(pretrain)
add_subdirectory(training)
add_subdirectory(ddqn)
add_subdirectory(report)
add_subdirectory(dist)
if(LOCUS_MPI)
  add_subdirectory(mpi)
endif()
add_subdirectory(programs)
add_subdirectory(monitor)
