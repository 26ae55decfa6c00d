# locus_training: GAE (gae.h), the PPO update (ppo.h) over a Collective of ranks (collective.h,
# rank_share.h) and the training loop (trainer.h) over its parts: the run directory
# (run_dir.h), the session (session.h), the checkpoint codec (checkpoint.h), warm starts
# (warm_start.h) and the CSV rows (metrics.h). Serial mode collects with the acting side's
# rollout library; no transport here.
add_library(locus_training STATIC
  gae.cc ppo.cc collective.cc trainer.cc session.cc checkpoint.cc run_dir.cc metrics.cc
  warm_start.cc rank_share.cc)
locus_warnings(locus_training)
target_link_libraries(locus_training PUBLIC locus_rollout locus_eval locus_pretrain)
