// Loading and validating the run configuration (common/proto/config.proto).
//
// The config is read once from a text-format file, validated once, and then passed by const
// reference. Every error names the field ("env.window = 6 must be odd") or, for a parse error,
// the file, line and column.
#pragma once

#include <string>
#include <string_view>

#include "common/proto/config.pb.h"
#include "common/status.h"

namespace locus {

// Parses text-format `text`; `source_name` (a file name) prefixes parse errors.
// Unknown fields and malformed values are errors. Does not validate ranges.
StatusOr<config::LocusConfig> ParseConfigText(std::string_view text, std::string_view source_name);

// Reads and parses `path`, then validates it. NotFound if the file cannot be read.
StatusOr<config::LocusConfig> LoadConfigFile(const std::string& path);

// Checks every field against its allowed range; the first violation is returned, naming the
// field path, the bad value and what is allowed.
Status ValidateConfig(const config::LocusConfig& config);
Status ValidateEnvConfig(const config::EnvConfig& env, std::string_view prefix = "env");
// The `ppo` section alone (part of ValidateConfig).
Status ValidatePpoConfig(const config::PpoConfig& ppo);
Status ValidateDdqnConfig(const config::DdqnConfig& ddqn);

// train.curriculum: the stage a run with `env_steps` env steps trains in (0-based), or
// curriculum_size() once past every stage (env itself).
int CurriculumStageAt(const config::TrainConfig& train, int64_t env_steps);
// The env of curriculum stage `stage`: env with the stage's fields set; env itself for a stage
// past the last one. The caller pins reading_ref_cpm to the full problem's.
config::EnvConfig CurriculumEnv(const config::LocusConfig& config, int stage);
// train.imitation's coefficient at `env_steps` (0 without imitation).
double ImitationCoefAt(const config::TrainConfig& train, int64_t env_steps);

// Env steps per env in one trajectory chunk: dist.chunk_steps, or
// ceil(ppo.horizon_env_steps / ppo.num_envs).
int ChunkSteps(const config::LocusConfig& config);

// Text format of `config` with every field that has a value, for saving with a run.
std::string ConfigToText(const config::LocusConfig& config);

}  // namespace locus
