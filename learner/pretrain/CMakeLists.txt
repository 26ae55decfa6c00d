# locus_pretrain: the layout autoencoder's pre-training (cae_pretrain.h) and the transfer-learned
# source estimator (estimator.h). Builds on eval/.
add_library(locus_pretrain STATIC cae_pretrain.cc estimator.cc)
locus_warnings(locus_pretrain)
target_link_libraries(locus_pretrain PUBLIC locus_eval locus_env locus_common)
