#include "learner/eval/model_forward.h"

#include <cmath>
#include <vector>

#include <fmt/format.h>

#include "common/nn/losses.h"

namespace locus::learner {
namespace {

using nlohmann::json;

// Flattens a (possibly nested) JSON array of numbers; false on a non-number or non-finite value.
bool FlattenNumbers(const json& j, std::vector<float>& out, int depth = 0) {
  if (j.is_array()) {
    if (depth >= 4) return false;  // [c][y][x] is the deepest nesting that makes sense
    for (const json& e : j)
      if (!FlattenNumbers(e, out, depth + 1)) return false;
    return true;
  }
  if (!j.is_number()) return false;
  const double v = j.get<double>();
  if (!std::isfinite(v) || std::fabs(v) > 1e30) return false;  // must stay finite as a float
  out.push_back(static_cast<float>(v));
  return true;
}

Status ReadField(const json& obs, size_t index, const char* field, size_t expected,
                 std::vector<float>& out) {
  out.clear();
  if (!FlattenNumbers(obs.at(field), out))
    return InvalidArgument(fmt::format(
        "observations[{}].{}: not an array (nested at most 4 deep) of finite numbers below 1e30",
        index, field));
  if (out.size() != expected)
    return InvalidArgument(fmt::format("observations[{}].{} has {} values, expected {}", index,
                                       field, out.size(), expected));
  return Status::Ok();
}

}  // namespace

StatusOr<json> ModelForward(nn::ModelBundle& model, const json& input) {
  if (!input.is_object() || !input.contains("observations") || !input["observations"].is_array())
    return InvalidArgument("input: expected an object with an \"observations\" array");
  const json& observations = input["observations"];
  nn::PolicyNet<float>& actor = *model.actor;
  const int actions = actor.spec().heads[actor.head_index("action")].outputs;
  const int action_head = actor.head_index("action");
  const size_t emb_dim = actor.spec().embedding_dim;
  json outputs = json::array();
  std::vector<float> obs, critic_obs, layout, embedding, values, logp(actions);
  std::vector<uint8_t> mask(actions);
  for (size_t i = 0; i < observations.size(); ++i) {
    const json& o = observations[i];
    if (!o.is_object() || !o.contains("actor"))
      return InvalidArgument(fmt::format("observations[{}]: missing \"actor\"", i));
    LOCUS_RETURN_IF_ERROR(ReadField(o, i, "actor", actor.obs_size(), obs));
    for (float v : obs)
      if (v < 0.0f || v > 1.0f)
        return InvalidArgument(fmt::format("observations[{}].actor: values must be in [0, 1]", i));
    std::fill(mask.begin(), mask.end(), 1);
    if (o.contains("mask")) {
      LOCUS_RETURN_IF_ERROR(ReadField(o, i, "mask", actions, values));
      bool any = false;
      for (int a = 0; a < actions; ++a) {
        if (values[a] != 0.0f && values[a] != 1.0f)
          return InvalidArgument(fmt::format("observations[{}].mask: entries must be 0 or 1", i));
        mask[a] = values[a] != 0.0f;
        any = any || mask[a];
      }
      if (!any) return InvalidArgument(fmt::format("observations[{}].mask: no legal action", i));
    }
    embedding.assign(emb_dim, 0.0f);
    if (emb_dim > 0) {
      if (o.contains("embedding")) {
        LOCUS_RETURN_IF_ERROR(ReadField(o, i, "embedding", emb_dim, embedding));
      } else if (o.contains("layout")) {
        LOCUS_RETURN_IF_ERROR(ReadField(o, i, "layout", model.encoder->in_size(), layout));
        const float* e = model.encoder->Forward(layout.data(), 1);
        std::copy_n(e, emb_dim, embedding.begin());
      } else {
        return InvalidArgument(fmt::format(
            "observations[{}]: needs \"layout\" (h*w) or \"embedding\" ({})", i, emb_dim));
      }
    }
    actor.Forward(obs.data(), embedding.data(), 1);
    const float* logits = actor.head_output(action_head);
    for (int a = 0; a < actions; ++a)
      if (!std::isfinite(logits[a]))
        return InvalidArgument(
            fmt::format("observations[{}]: the actor's logits are not finite for this input", i));
    nn::MaskedLogSoftmax(logits, mask.data(), 1, actions, logp.data());
    json probs = json::array(), logits_json = json::array();
    for (int a = 0; a < actions; ++a) {
      logits_json.push_back(logits[a]);
      probs.push_back(mask[a] ? std::exp(logp[a]) : 0.0);
    }
    json out = {{"logits", logits_json},
                {"probs", probs},
                {"greedy_action", nn::MaskedArgmax(logits, mask.data(), actions)}};
    if (emb_dim > 0) out["embedding"] = embedding;
    if (nn::PolicyNet<float>* net = model.estimate_net()) {
      if (net != &actor) net->Forward(obs.data(), embedding.data(), 1);
      const float* e = net->head_output(net->head_index("estimate"));
      out["estimate"] = {e[0], e[1]};
    }
    if (o.contains("critic")) {
      if (!model.critic)
        return InvalidArgument(
            fmt::format("observations[{}].critic given but the model has no critic", i));
      LOCUS_RETURN_IF_ERROR(ReadField(o, i, "critic", model.critic->obs_size(), critic_obs));
      model.critic->Forward(critic_obs.data(), embedding.data(), 1);
      out["value"] = model.critic->head_output(model.critic->head_index("value"))[0];
    }
    outputs.push_back(std::move(out));
  }
  return json{{"policy_version", model.policy_version}, {"outputs", outputs}};
}

}  // namespace locus::learner
