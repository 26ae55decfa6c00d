// locus.Policy: a model file's actor as locus-eval plays it, on numpy observation batches.
//
// A decision is GreedyModelPolicy's (learner/model_policy.h): the layout encoder's embedding of
// the env's layout, the actor on each agent's observation and that embedding, the env's action
// mask narrowed by the model's own flag rule (model.flag_belief_threshold,
// env::Game::MaskFlagsByBelief), then the masked argmax, or with sample_seed a draw from the
// masked softmax (one draw per agent, in row order, from Rng(sample_seed)). The observations must
// be encoded as the model was trained to see them: make the env from `Policy.env_config`
// (env::ObservedAs of the problem's config and the model's saved one).
#include <cmath>
#include <cstring>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <pybind11/stl.h>

#include "common/config.h"
#include "common/nn/losses.h"
#include "common/nn/model_bundle.h"
#include "common/nn/model_io.h"
#include "common/nn/threads.h"
#include "common/rng.h"
#include "deploy/python/bindings.h"
#include "env/game.h"
#include "learner/eval/ddqn_policy.h"
#include "learner/eval/model_policy.h"

namespace locus::python {
namespace {

class PyPolicy {
 public:
  PyPolicy(const std::string& path, const std::optional<std::string>& problem,
           std::optional<uint64_t> sample_seed, int threads)
      : path_(path) {
    if (threads < 1 || threads > 256)
      throw py::value_error(fmt::format("threads = {}: must be in 1..256", threads));
    model::ModelFile file = ValueOrThrow(nn::ReadModelFile(path));
    if (learner::IsDdqnModelFile(file))
      throw py::value_error(path +
                            ": a DDQN baseline's model (one Q network over joint actions); "
                            "locus.Policy plays actor models (locus-eval --model plays both)");
    if (!problem && !file.has_config())
      throw py::value_error(path + " carries no config: give config=");
    config_ = problem ? LoadConfigArg(*problem) : file.config();
    config::EnvConfig env = config_.env();
    if (file.has_config() && file.config().has_env()) {
      auto observed = env::ObservedAs(env, file.config().env());
      if (!observed.ok())
        throw py::value_error(path + "'s saved config: " + observed.status().message());
      env = *observed;
    }
    *config_.mutable_env() = env;
    game_ = ValueOrThrow(env::Game::Create(env));
    model_ = ValueOrThrow(nn::ModelBundle::FromFile(file, path));
    ThrowIfError(learner::CheckModelFitsGame(model_, *game_, env, path));
    threshold_ = config_.model().flag_belief_threshold();
    if (sample_seed) sampler_.emplace(*sample_seed);
    nn::SetNumThreads(threads);
  }

  int embedding_dim() const { return model_.actor->spec().embedding_dim; }
  const env::Game& game() const { return *game_; }
  const config::LocusConfig& config() const { return config_; }
  const nn::ModelBundle& model() const { return model_; }

  py::array_t<float> Embed(const py::handle& layout_arg) {
    const env::Game& g = *game_;
    auto layout = FloatArray(layout_arg, "layout", {-1, g.height(), g.width()});
    const py::ssize_t b = layout.shape(0), dim = embedding_dim();
    auto out = NewArray<float>({b, dim});
    if (dim == 0) return out;
    // One layout at a time, as locus-eval embeds each episode's: the same bits whatever the batch.
    for (py::ssize_t i = 0; i < b; ++i) {
      const float* e = model_.encoder->Forward(layout.data() + i * g.layout_size(), 1);
      std::memcpy(out.mutable_data() + i * dim, e, dim * sizeof(float));
    }
    return out;
  }

  // The actor's forward pass on obs [B, N, C, n, n]; returns B * N. Fills masks_ from `mask` with
  // the model's flag rule applied.
  int Forward(const py::handle& obs_arg, const py::handle& mask_arg, const py::handle& layout,
              const py::handle& embedding) {
    const env::Game& g = *game_;
    const int n = g.num_agents(), w = g.window(), dim = embedding_dim();
    auto obs = FloatArray(obs_arg, "obs", {-1, n, g.actor_channels(), w, w});
    const py::ssize_t b = obs.shape(0);
    auto mask = MaskArray(mask_arg, "action_mask", {b, n, env::kNumActions});
    const int rows = static_cast<int>(b * n);
    row_emb_.assign(static_cast<size_t>(rows) * dim, 0.0f);
    if (dim > 0) {
      py::array_t<float> emb;
      if (!embedding.is_none()) {
        emb = FloatArray(embedding, "embedding", {b, dim});
      } else if (!layout.is_none()) {
        emb = Embed(layout);
        if (emb.shape(0) != b)
          throw py::value_error(
              fmt::format("layout: {} layouts for {} observations", emb.shape(0), b));
      } else {
        throw py::value_error("this model embeds the layout: give layout= or embedding=");
      }
      for (int r = 0; r < rows; ++r)
        std::memcpy(row_emb_.data() + static_cast<size_t>(r) * dim, emb.data() + (r / n) * dim,
                    dim * sizeof(float));
    }
    masks_.assign(mask.data(), mask.data() + static_cast<size_t>(rows) * env::kNumActions);
    for (int r = 0; r < rows; ++r) {
      uint8_t* m = masks_.data() + static_cast<size_t>(r) * env::kNumActions;
      bool any = false;
      for (int i = 0; i < env::kNumActions; ++i) any = any || m[i];
      if (!any)
        throw py::value_error(fmt::format("action_mask: row {} (env {}, agent {}) allows no action",
                                          r, r / n, r % n));
      env::Game::MaskFlagsByBelief(
          g.config(), obs.data() + static_cast<size_t>(r) * g.actor_obs_size(), m, threshold_);
    }
    obs_ = obs;
    model_.actor->Forward(obs.data(), row_emb_.data(), rows);
    return rows;
  }

  py::array_t<int32_t> Act(const py::handle& obs, const py::handle& mask, const py::handle& layout,
                           const py::handle& embedding) {
    const int rows = Forward(obs, mask, layout, embedding);
    const int n = game_->num_agents(), A = env::kNumActions;
    nn::PolicyNet<float>& actor = *model_.actor;
    const float* logits = actor.head_output(actor.head_index("action"));
    auto out = NewArray<int32_t>({rows / n, n});
    log_probs_.resize(static_cast<size_t>(rows) * A);
    if (sampler_) nn::MaskedLogSoftmax(logits, masks_.data(), rows, A, log_probs_.data());
    for (int r = 0; r < rows; ++r) {
      const size_t at = static_cast<size_t>(r) * A;
      out.mutable_data()[r] = sampler_ ? nn::SampleCategorical(log_probs_.data() + at, A, *sampler_)
                                       : nn::MaskedArgmax(logits + at, masks_.data() + at, A);
    }
    return out;
  }

  py::array_t<float> Probs(const py::handle& obs, const py::handle& mask, const py::handle& layout,
                           const py::handle& embedding) {
    const int rows = Forward(obs, mask, layout, embedding);
    const int n = game_->num_agents(), A = env::kNumActions;
    nn::PolicyNet<float>& actor = *model_.actor;
    const float* logits = actor.head_output(actor.head_index("action"));
    log_probs_.resize(static_cast<size_t>(rows) * A);
    nn::MaskedLogSoftmax(logits, masks_.data(), rows, A, log_probs_.data());
    auto out = NewArray<float>({rows / n, n, A});
    for (size_t i = 0; i < log_probs_.size(); ++i) out.mutable_data()[i] = std::exp(log_probs_[i]);
    return out;
  }

  py::array_t<float> Estimate(const py::handle& obs_arg, const py::handle& layout,
                              const py::handle& embedding) {
    nn::PolicyNet<float>* net = model_.estimate_net();
    if (net == nullptr)
      throw py::value_error(path_ + " has no estimate head (a deployed.pb from fit-estimator has)");
    const env::Game& g = *game_;
    const int n = g.num_agents();
    auto obs = FloatArray(obs_arg, "obs", {-1, n, g.actor_channels(), g.window(), g.window()});
    // Masks do not matter to the estimate: all legal.
    std::vector<uint8_t> all(static_cast<size_t>(obs.shape(0)) * n * env::kNumActions, 1);
    py::array_t<uint8_t> mask(
        {obs.shape(0), static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(env::kNumActions)},
        all.data());
    const int rows = Forward(obs, mask, layout, embedding);
    if (net != model_.actor.get()) net->Forward(obs.data(), row_emb_.data(), rows);
    const float* e = net->head_output(net->head_index("estimate"));
    auto out = NewArray<float>({rows / n, n, 2});
    for (int r = 0; r < rows; ++r) {
      out.mutable_data()[2 * r] = e[2 * r] * static_cast<float>(g.width());
      out.mutable_data()[2 * r + 1] = e[2 * r + 1] * static_cast<float>(g.height());
    }
    return out;
  }

 private:
  std::string path_;
  config::LocusConfig config_;
  std::shared_ptr<const env::Game> game_;
  nn::ModelBundle model_;
  double threshold_ = 0.0;
  std::optional<Rng> sampler_;
  py::array_t<float, py::array::c_style> obs_;  // keeps the last forward pass's input alive
  std::vector<float> row_emb_, log_probs_;
  std::vector<uint8_t> masks_;
};

}  // namespace

void BindPolicy(py::module_& m) {
  py::class_<PyPolicy>(m, "Policy", R"doc(
A model file's actor (policy.pb, or a deployed.pb with its estimator) deciding as locus-eval does.

config: the problem (a path or text); default the model's saved config. The observations the
policy reads must be encoded as the model was trained to see them: make the env from
Policy.env_config. sample_seed: sample each action from the masked softmax with an Rng of that
seed (as `locus-eval --sample`); default greedy. threads: the NN kernels' threads (process-wide).)doc")
      .def(py::init<const std::string&, const std::optional<std::string>&, std::optional<uint64_t>,
                    int>(),
           py::arg("path"), py::arg("config") = py::none(), py::arg("sample_seed") = py::none(),
           py::arg("threads") = 1)
      .def("act", &PyPolicy::Act, py::arg("obs"), py::arg("action_mask"),
           py::arg("layout") = py::none(), py::arg("embedding") = py::none(),
           "Team actions [B, N] int32 for obs [B, N, C, n, n] and action_mask [B, N, 11], with "
           "each env's layout [B, h, w] (or its embedding [B, D] from embed()).")
      .def("probs", &PyPolicy::Probs, py::arg("obs"), py::arg("action_mask"),
           py::arg("layout") = py::none(), py::arg("embedding") = py::none(),
           "The masked action probabilities [B, N, 11] act() decides from.")
      .def("embed", &PyPolicy::Embed, py::arg("layout"),
           "The layout encoder's embeddings [B, D] of layouts [B, h, w].")
      .def("estimate", &PyPolicy::Estimate, py::arg("obs"), py::arg("layout") = py::none(),
           py::arg("embedding") = py::none(),
           "The estimate head's source estimate [B, N, 2] per agent, as (x, y) in cells (cell "
           "(i, j) spans [i, i + 1) x [j, j + 1)).")
      .def_property_readonly("env_config",
                             [](const PyPolicy& p) { return ConfigToText(p.config()); })
      .def_property_readonly("obs_shape",
                             [](const PyPolicy& p) {
                               const env::Game& g = p.game();
                               return py::make_tuple(g.actor_channels(), g.window(), g.window());
                             })
      .def_property_readonly("num_agents", [](const PyPolicy& p) { return p.game().num_agents(); })
      .def_property_readonly("embedding_dim", &PyPolicy::embedding_dim)
      .def_property_readonly("has_estimate",
                             [](const PyPolicy& p) { return p.model().estimate_net() != nullptr; })
      .def_property_readonly("policy_version",
                             [](const PyPolicy& p) { return p.model().policy_version; });
}

}  // namespace locus::python
