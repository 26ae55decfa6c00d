#include "learner/training/warm_start.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "common/nn/model_io.h"
#include "env/game.h"

namespace locus::learner {
namespace {

std::string Shape(std::span<const int64_t> shape) {
  return fmt::format("[{}]", fmt::join(shape, ", "));
}

// The weights of `net` (named `name` in `from`) with the file's tensors in place: same-named,
// same-shaped tensors copied; the first conv's weight remapped by channel name.
StatusOr<std::vector<float>> Transfer(const model::Network& from, std::string_view source,
                                      const std::vector<std::string>& from_channels,
                                      const std::vector<std::string>& to_channels,
                                      const nn::PolicyNet<float>& net,
                                      std::vector<std::string>* new_channels) {
  const std::string where = fmt::format("{}: network '{}'", source, from.name());
  if (!from.has_policy_net()) return InvalidArgument(where + " is not a policy network");
  const int from_in = from.policy_net().in_channels();
  const int to_in = net.spec().in_channels;
  std::unordered_map<std::string, const model::Tensor*> by_name;
  for (const model::Tensor& t : from.tensors()) by_name.emplace(t.name(), &t);
  std::vector<float> params(net.params().begin(), net.params().end());
  bool first_conv = true;
  for (const nn::TensorSlot& slot : net.slots()) {
    auto it = by_name.find(slot.name);
    if (it == by_name.end())
      return InvalidArgument(fmt::format("{} has no tensor '{}'", where, slot.name));
    const model::Tensor& t = *it->second;
    std::vector<int64_t> shape(t.shape().begin(), t.shape().end());
    int64_t size = 1;
    for (int64_t d : shape) size *= d;
    if (size != t.data_size())
      return InvalidArgument(fmt::format("{}: tensor '{}' has {} values for shape {}", where,
                                         slot.name, t.data_size(), Shape(shape)));
    float* out = params.data() + slot.offset;
    const bool input_conv = first_conv && slot.shape.size() == 4;
    if (slot.shape.size() == 4) first_conv = false;
    if (shape == slot.shape) {
      std::copy(t.data().begin(), t.data().end(), out);
      continue;
    }
    // [out, in, kh, kw]: the input channels may differ, matched by name.
    if (!input_conv || shape.size() != 4 || shape[0] != slot.shape[0] ||
        shape[2] != slot.shape[2] || shape[3] != slot.shape[3] || shape[1] != from_in ||
        slot.shape[1] != to_in)
      return InvalidArgument(fmt::format("{}: tensor '{}' has shape {}, the new run's is {}", where,
                                         slot.name, Shape(shape), Shape(slot.shape)));
    if (static_cast<int>(from_channels.size()) != from_in)
      return InvalidArgument(fmt::format("{} takes {} input channels, its config names {}", where,
                                         from_in, from_channels.size()));
    for (const std::string& name : from_channels)
      if (std::find(to_channels.begin(), to_channels.end(), name) == to_channels.end())
        return InvalidArgument(fmt::format(
            "{} observes channel '{}', which the new run's config does not have", where, name));
    const int64_t k = shape[2] * shape[3];
    std::fill(out, out + slot.size(), 0.0f);
    new_channels->clear();
    for (int c = 0; c < to_in; ++c) {
      const auto found = std::find(from_channels.begin(), from_channels.end(), to_channels[c]);
      if (found == from_channels.end()) {
        new_channels->push_back(to_channels[c]);
        continue;
      }
      const int64_t j = found - from_channels.begin();
      for (int64_t o = 0; o < shape[0]; ++o)
        std::copy_n(t.data().data() + (o * from_in + j) * k, k, out + (o * to_in + c) * k);
    }
  }
  for (float v : params)
    if (!std::isfinite(v)) return InvalidArgument(where + " has a non-finite weight");
  return params;
}

}  // namespace

StatusOr<WarmStartReport> WarmStart(const model::ModelFile& from, std::string_view source,
                                    const config::LocusConfig& to, nn::ModelBundle& bundle) {
  const model::Network* actor = nn::FindNetwork(from, "actor");
  if (actor == nullptr) return InvalidArgument(fmt::format("{}: no network named 'actor'", source));
  const config::EnvConfig& from_env = from.config().env();
  WarmStartReport report;
  std::vector<std::string> critic_new;
  auto actor_params =
      Transfer(*actor, source, env::Game::ActorChannelNames(from_env),
               env::Game::ActorChannelNames(to.env()), *bundle.actor, &report.new_channels);
  if (!actor_params.ok()) return actor_params.status();
  std::vector<float> critic_params;
  const model::Network* critic = nn::FindNetwork(from, "critic");
  if (critic != nullptr && bundle.critic != nullptr) {
    auto params = Transfer(*critic, source, env::Game::CriticChannelNames(from_env),
                           env::Game::CriticChannelNames(to.env()), *bundle.critic, &critic_new);
    if (!params.ok()) return params.status();
    critic_params = std::move(params).value();
    report.critic = true;
  }
  std::copy(actor_params->begin(), actor_params->end(), bundle.actor->params().begin());
  if (report.critic)
    std::copy(critic_params.begin(), critic_params.end(), bundle.critic->params().begin());
  return report;
}

}  // namespace locus::learner
