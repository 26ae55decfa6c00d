// The checkpoint codec: what a training checkpoint (a model::ModelFile) holds besides the
// networks' weights, and the checks a checkpoint passes before a run resumes from it. A
// checkpoint has the bundle's networks, the run's config and
//   - each of the actor's and the critic's Adam state on its network;
//   - the training state: counters, the action and shuffle RNGs, the serial learner's
//     environments, the value normaliser;
//   - with train.average_policy_fraction, the running mean of the actor's weights as network
//     "actor_average" (the actor's architecture, no Adam state).
// Session (learner/session.h) puts its state in and takes it out with these.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string_view>
#include <vector>

#include "common/nn/model_bundle.h"
#include "common/nn/optim.h"
#include "common/proto/config.pb.h"
#include "common/proto/model.pb.h"
#include "common/rng.h"
#include "common/status.h"
#include "env/vector_env.h"
#include "learner/training/ppo.h"

namespace locus::learner {

// The checkpoint's running mean of the actor's weights (train.average_policy_fraction).
inline constexpr const char* kAverageNetwork = "actor_average";

model::RngState RngToProto(const Rng& rng);
std::array<uint64_t, 4> RngFromProto(const model::RngState& s);

void AdamToProto(nn::Adam<float>& opt, model::AdamState* out);
// Checks the moments (count, finite) before it sets any; `network` names it in errors.
Status AdamFromProto(const model::AdamState& in, std::string_view network, nn::Adam<float>& opt);
// The updater's two Adam states, each on its network ("actor", "critic") in `file`.
void OptimizersToProto(PpoUpdater& updater, model::ModelFile& file);
Status OptimizersFromProto(const model::ModelFile& file, PpoUpdater& updater);

void EnvsToProto(const std::vector<env::EnvSnapshot>& envs, model::TrainingState& out);
std::vector<env::EnvSnapshot> EnvsFromProto(const model::TrainingState& t);

// Adds `average` (laid out as `actor`'s params) as network kAverageNetwork: a copy of file's
// actor without its Adam state, with the mean's tensors.
void AddAverageNetwork(const nn::PolicyNet<float>& actor, const std::vector<float>& average,
                       model::ModelFile& file);
// The mean over `averaged` (> 0) updates that AddAverageNetwork saved, into `average`.
Status ReadAverageNetwork(const model::ModelFile& file, int64_t averaged,
                          const nn::PolicyNet<float>& actor, std::vector<float>& average);

// A policy file: the networks without optimizer or training state. A checkpoint's running mean
// of the actor (train.average_policy_fraction) becomes the policy file's actor.
model::ModelFile PolicyFile(model::ModelFile checkpoint);

// Whether `given` (--config of a resume) may continue a run of config `saved`: they may differ
// in train.*, dist.* and model.threads only. The error names the first difference.
Status CheckResumeConfig(const config::LocusConfig& given, const config::LocusConfig& saved);

// A checkpoint that reads, carries a training state and a valid config, and whose networks load
// and match that config. (Restoring the rest can still fail: Session::Restore.)
struct Candidate {
  model::ModelFile file;
  nn::ModelBundle bundle;
};
StatusOr<Candidate> ReadCandidate(const std::filesystem::path& path);

// The one walk over a run's checkpoints, newest first (RunDirectory's order): each that reads
// (ReadCandidate) goes to `take`, which returns OK when it takes it (the walk ends there) or an
// error: with *next set, why this one is not taken (the walk goes on to the next older one),
// else an error that ends the walk. What was passed over, and why, goes to `skipped` (a
// checkpoint that does not read too). NotFound when none was taken.
using TakeCheckpoint = std::function<Status(const std::filesystem::path&, Candidate&, bool* next)>;
Status WalkCheckpoints(const std::string& run_dir, const TakeCheckpoint& take,
                       std::vector<std::string>* skipped);

}  // namespace locus::learner
