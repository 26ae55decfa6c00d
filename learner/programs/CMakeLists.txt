# The learner side's programs, thin mains over the libraries: locus-eval (main_eval.cc),
# locus-report (main_report.cc) and locus-learner (main_learner.cc).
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
                                            locus_cpu_check CLI11::CLI11)
if(LOCUS_MPI)
  target_link_libraries(locus-learner PRIVATE locus_mpi)
  set_source_files_properties(main_learner.cc PROPERTIES COMPILE_DEFINITIONS LOCUS_MPI=1)
endif()

# The programs land in the build's learner/ folder (build/release/learner/locus-eval...), where
# the docs and scripts name them.
set_target_properties(locus-eval locus-report locus-learner PROPERTIES
                      RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/..)
