# locus_replay: episodes read back from an episode log and drawn as a PNG and an animated GIF
# (replay.h), for `locus-eval --render` and the report. Builds on the env and common only.
add_library(locus_replay STATIC replay.cc)
locus_warnings(locus_replay)
target_link_libraries(locus_replay PUBLIC locus_env locus_common
                      PRIVATE nlohmann_json::nlohmann_json PkgConfig::CAIRO GIF::GIF)
