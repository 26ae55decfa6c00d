#include "common/nn/model_bundle.h"

#include <fmt/format.h>

namespace locus::nn {

StatusOr<ModelBundle> ModelBundle::FromFile(const model::ModelFile& file, std::string_view source) {
  ModelBundle b;
  b.policy_version = file.policy_version();
  auto fail = [&](const Status& s) {
    return InvalidArgument(fmt::format("{}: {}", source, s.message()));
  };
  const model::Network* actor = FindNetwork(file, "actor");
  if (actor == nullptr) return InvalidArgument(fmt::format("{}: no network named 'actor'", source));
  auto a = LoadPolicyNet(*actor);
  if (!a.ok()) return fail(a.status());
  b.actor = std::move(a).value();
  if (b.actor->head_index("action") < 0)
    return InvalidArgument(fmt::format("{}: the actor has no 'action' head", source));
  const int estimate = b.actor->head_index("estimate");
  if (estimate >= 0 && b.actor->spec().heads[estimate].outputs != 2)
    return InvalidArgument(fmt::format("{}: the 'estimate' head has {} outputs, expected 2 (x, y)",
                                       source, b.actor->spec().heads[estimate].outputs));
  if (const model::Network* critic = FindNetwork(file, "critic")) {
    auto c = LoadPolicyNet(*critic);
    if (!c.ok()) return fail(c.status());
    b.critic = std::move(c).value();
    const int value = b.critic->head_index("value");
    if (value < 0 || b.critic->spec().heads[value].outputs != 1)
      return InvalidArgument(
          fmt::format("{}: the critic needs a 'value' head with 1 output", source));
    if (b.critic->spec().window != b.actor->spec().window ||
        b.critic->spec().embedding_dim != b.actor->spec().embedding_dim)
      return InvalidArgument(fmt::format(
          "{}: critic (window {}, embedding {}) does not match the actor (window {}, embedding {})",
          source, b.critic->spec().window, b.critic->spec().embedding_dim, b.actor->spec().window,
          b.actor->spec().embedding_dim));
  }
  if (const model::Network* estimator = FindNetwork(file, "estimator")) {
    auto e = LoadPolicyNet(*estimator);
    if (!e.ok()) return fail(e.status());
    b.estimator = std::move(e).value();
    const auto& heads = b.estimator->spec().heads;
    if (heads.size() != 1 || heads[0].name != "estimate" || heads[0].outputs != 2)
      return InvalidArgument(fmt::format(
          "{}: the estimator needs exactly one head, 'estimate' with 2 outputs (x, y)", source));
    if (b.estimator->obs_size() != b.actor->obs_size() ||
        b.estimator->spec().window != b.actor->spec().window ||
        b.estimator->spec().embedding_dim != b.actor->spec().embedding_dim)
      return InvalidArgument(fmt::format(
          "{}: estimator (input {}, window {}, embedding {}) does not match the actor (input {}, "
          "window {}, embedding {})",
          source, b.estimator->obs_size(), b.estimator->spec().window,
          b.estimator->spec().embedding_dim, b.actor->obs_size(), b.actor->spec().window,
          b.actor->spec().embedding_dim));
  }
  const int emb = b.actor->spec().embedding_dim;
  const model::Network* encoder = FindNetwork(file, "layout_encoder");
  if (emb > 0 && encoder == nullptr)
    return InvalidArgument(
        fmt::format("{}: the actor takes a {}-d layout embedding but there is no 'layout_encoder'",
                    source, emb));
  if (encoder != nullptr) {
    auto e = LoadLayoutCoder(*encoder);
    if (!e.ok()) return fail(e.status());
    b.encoder = std::move(e).value();
    if (b.encoder->part() != LayoutCoder<float>::Part::kEncoder)
      return InvalidArgument(fmt::format("{}: 'layout_encoder' is a decoder", source));
    if (b.encoder->out_size() != emb)
      return InvalidArgument(fmt::format("{}: the encoder embeds to {} values, the actor takes {}",
                                         source, b.encoder->out_size(), emb));
  }
  return b;
}

StatusOr<ModelBundle> ModelBundle::Load(const std::string& path) {
  auto file = ReadModelFile(path);
  if (!file.ok()) return file.status();
  return FromFile(*file, path);
}

PolicyNet<float>* ModelBundle::estimate_net() const {
  if (estimator) return estimator.get();
  return actor && actor->head_index("estimate") >= 0 ? actor.get() : nullptr;
}

model::ModelFile ModelBundle::ToFile() const {
  model::ModelFile file;
  file.set_policy_version(policy_version);
  *file.add_networks() = ExportNetwork("actor", *actor);
  if (critic) *file.add_networks() = ExportNetwork("critic", *critic);
  if (estimator) *file.add_networks() = ExportNetwork("estimator", *estimator);
  if (encoder) *file.add_networks() = ExportNetwork("layout_encoder", *encoder);
  return file;
}

}  // namespace locus::nn
