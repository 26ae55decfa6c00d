#include "learner/training/checkpoint.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <google/protobuf/util/message_differencer.h>

#include "actor/model_factory.h"
#include "common/config.h"
#include "common/nn/model_io.h"
#include "learner/training/run_dir.h"
#include "learner/training/trainer.h"

namespace locus::learner {
namespace fs = std::filesystem;

model::RngState RngToProto(const Rng& rng) {
  model::RngState s;
  for (uint64_t w : rng.state()) s.add_words(w);
  return s;
}

std::array<uint64_t, 4> RngFromProto(const model::RngState& s) {
  std::array<uint64_t, 4> out{};
  for (int i = 0; i < 4 && i < s.words_size(); ++i) out[i] = s.words(i);
  return out;
}

void AdamToProto(nn::Adam<float>& opt, model::AdamState* out) {
  out->set_steps(opt.steps());
  out->set_learning_rate(opt.options().learning_rate);
  out->mutable_first_moment()->Assign(opt.first_moment().begin(), opt.first_moment().end());
  out->mutable_second_moment()->Assign(opt.second_moment().begin(), opt.second_moment().end());
}

Status AdamFromProto(const model::AdamState& in, std::string_view network, nn::Adam<float>& opt) {
  const auto m = opt.first_moment(), v = opt.second_moment();
  if (in.first_moment_size() != static_cast<int>(m.size()) ||
      in.second_moment_size() != static_cast<int>(v.size()))
    return InvalidArgument(
        fmt::format("{} optimizer state has {} / {} moments, the network has {} parameters",
                    network, in.first_moment_size(), in.second_moment_size(), m.size()));
  if (in.steps() < 0)
    return InvalidArgument(fmt::format("{} optimizer step count {} < 0", network, in.steps()));
  for (int i = 0; i < in.first_moment_size(); ++i)
    if (!std::isfinite(in.first_moment(i)) || !std::isfinite(in.second_moment(i)) ||
        in.second_moment(i) < 0)
      return InvalidArgument(fmt::format("{} optimizer moment {} is not finite", network, i));
  std::copy(in.first_moment().begin(), in.first_moment().end(), m.begin());
  std::copy(in.second_moment().begin(), in.second_moment().end(), v.begin());
  opt.set_steps(in.steps());
  return Status::Ok();
}

void OptimizersToProto(PpoUpdater& updater, model::ModelFile& file) {
  for (auto& net : *file.mutable_networks()) {
    if (net.name() == "actor") AdamToProto(updater.actor_optimizer(), net.mutable_adam());
    if (net.name() == "critic") AdamToProto(updater.critic_optimizer(), net.mutable_adam());
  }
}

Status OptimizersFromProto(const model::ModelFile& file, PpoUpdater& updater) {
  for (const char* name : {"actor", "critic"}) {
    const model::Network* net = nn::FindNetwork(file, name);
    if (net == nullptr || !net->has_adam())
      return InvalidArgument(fmt::format("network '{}' has no optimizer state", name));
  }
  LOCUS_RETURN_IF_ERROR(
      AdamFromProto(nn::FindNetwork(file, "actor")->adam(), "actor", updater.actor_optimizer()));
  return AdamFromProto(nn::FindNetwork(file, "critic")->adam(), "critic",
                       updater.critic_optimizer());
}

void EnvsToProto(const std::vector<env::EnvSnapshot>& envs, model::TrainingState& out) {
  for (const env::EnvSnapshot& s : envs) {
    model::EnvSnapshot* e = out.add_envs();
    for (uint64_t w : s.seed_stream) e->mutable_seed_stream()->add_words(w);
    e->set_episode_seed(s.episode_seed);
    e->mutable_actions()->Assign(s.actions.begin(), s.actions.end());
  }
}

std::vector<env::EnvSnapshot> EnvsFromProto(const model::TrainingState& t) {
  std::vector<env::EnvSnapshot> snaps(t.envs_size());
  for (int e = 0; e < t.envs_size(); ++e) {
    snaps[e].seed_stream = RngFromProto(t.envs(e).seed_stream());
    snaps[e].episode_seed = t.envs(e).episode_seed();
    snaps[e].actions.assign(t.envs(e).actions().begin(), t.envs(e).actions().end());
  }
  return snaps;
}

void AddAverageNetwork(const nn::PolicyNet<float>& actor, const std::vector<float>& average,
                       model::ModelFile& file) {
  model::Network* avg = file.add_networks();
  *avg = *nn::FindNetwork(file, "actor");
  avg->set_name(kAverageNetwork);
  avg->clear_adam();
  // ExportNetwork writes one tensor per slot, in slot order.
  const std::vector<nn::TensorSlot>& slots = actor.slots();
  for (size_t i = 0; i < slots.size(); ++i) {
    auto* data = avg->mutable_tensors(static_cast<int>(i))->mutable_data();
    std::copy_n(average.begin() + slots[i].offset, slots[i].size(), data->begin());
  }
}

Status ReadAverageNetwork(const model::ModelFile& file, int64_t averaged,
                          const nn::PolicyNet<float>& actor, std::vector<float>& average) {
  const model::Network* avg = nn::FindNetwork(file, kAverageNetwork);
  if (avg == nullptr)
    return InvalidArgument(
        fmt::format("the actor's mean over {} updates is missing (no network '{}')", averaged,
                    kAverageNetwork));
  average.resize(actor.params().size());
  return nn::ImportTensors(*avg, actor.slots(), average);
}

model::ModelFile PolicyFile(model::ModelFile checkpoint) {
  auto* nets = checkpoint.mutable_networks();
  for (int i = 0; i < nets->size(); ++i) {
    if (nets->Get(i).name() != kAverageNetwork) continue;
    for (auto& net : *nets)
      if (net.name() == "actor") *net.mutable_tensors() = nets->Get(i).tensors();
    nets->DeleteSubrange(i, 1);
    break;
  }
  // The critic's output scale stays with the policy (a reader of policy.pb gets values in
  // return units, as from a weights sample).
  if (checkpoint.training().has_value_norm())
    *checkpoint.mutable_value_norm() = checkpoint.training().value_norm();
  checkpoint.clear_training();
  for (auto& net : *nets) net.clear_adam();
  return checkpoint;
}

Status CheckResumeConfig(const config::LocusConfig& given, const config::LocusConfig& saved) {
  config::LocusConfig a = given, b = saved;
  a.clear_train();
  b.clear_train();
  a.mutable_model()->clear_threads();  // may change too (bit-identity holds at equal threads)
  b.mutable_model()->clear_threads();
  a.clear_dist();  // transport settings and the distributed mode
  b.clear_dist();
  google::protobuf::util::MessageDifferencer diff;
  std::string report;
  diff.ReportDifferencesToString(&report);
  if (diff.Compare(b, a)) return Status::Ok();
  return InvalidArgument(fmt::format(
      "--config differs from the run's config outside `train` (only train.*, dist.* and "
      "model.threads may change on resume): {}",
      report.substr(0, report.find('\n'))));
}

StatusOr<Candidate> ReadCandidate(const fs::path& path) {
  auto file = nn::ReadModelFile(path.string());
  if (!file.ok()) return file.status();
  if (!file->has_training() || !file->has_config())
    return InvalidArgument(path.string() +
                           ": not a training checkpoint (no training state or config)");
  if (Status v = ValidateConfig(file->config()); !v.ok())
    return InvalidArgument(path.string() + ": config: " + v.message());
  auto bundle = nn::ModelBundle::FromFile(*file, path.string());
  if (!bundle.ok()) return bundle.status();
  if (!bundle->critic) return InvalidArgument(path.string() + ": the checkpoint has no critic");
  if (bundle->actor->spec() != actor::ActorSpec(file->config()) ||
      bundle->critic->spec() != actor::CriticSpec(file->config()))
    return InvalidArgument(path.string() + ": the networks do not match the checkpoint's config");
  return Candidate{std::move(file).value(), std::move(bundle).value()};
}

Status WalkCheckpoints(const std::string& run_dir, const TakeCheckpoint& take,
                       std::vector<std::string>* skipped) {
  for (const fs::path& path : ListCheckpoints(run_dir)) {
    auto candidate = ReadCandidate(path);
    Status why = candidate.status();
    if (why.ok()) {
      bool next = false;
      why = take(path, *candidate, &next);
      if (why.ok() || !next) return why;
      why = Status(why.code(), path.string() + ": " + why.message());
    }
    skipped->push_back(why.message());
  }
  std::string message = fmt::format("{}: no valid checkpoint in {}", run_dir,
                                    (fs::path(run_dir) / "checkpoints").string());
  for (const std::string& s : *skipped) message += "\n  skipped " + s;
  return NotFound(message);
}

StatusOr<FoundCheckpoint> FindLatestCheckpoint(const std::string& run_dir) {
  FoundCheckpoint found;
  LOCUS_RETURN_IF_ERROR(WalkCheckpoints(
      run_dir,
      [&](const fs::path& path, Candidate& candidate, bool*) {
        found.path = path.string();
        found.file = std::move(candidate.file);
        return Status::Ok();
      },
      &found.skipped));
  return found;
}

}  // namespace locus::learner
