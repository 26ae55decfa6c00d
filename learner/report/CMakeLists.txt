# locus_report: the paper's comparisons as REPORT.md with figures (report.h), for
# `locus-report`; it evaluates, times and trains with the libraries above, draws with gnuplot
# and renders episode replays (replay/).
add_library(locus_report STATIC report.cc)
locus_warnings(locus_report)
target_link_libraries(locus_report PUBLIC locus_training
                      PRIVATE locus_replay nlohmann_json::nlohmann_json)
