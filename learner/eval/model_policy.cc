#include "learner/eval/model_policy.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "common/check.h"
#include "common/nn/losses.h"
#include "common/nn/threads.h"
#include "env/game.h"
#include "env/types.h"
#include "env/vector_env.h"

namespace locus::learner {

Status CheckModelFitsGame(const nn::ModelBundle& model, const env::Game& game,
                          const config::EnvConfig& env, const std::string& model_path) {
  const auto& actor = *model.actor;
  if (actor.obs_size() != game.actor_obs_size())
    return InvalidArgument(
        fmt::format("{}: the actor takes {} x {} x {} observations, the config's env gives "
                    "{} channels of {} x {}",
                    model_path, actor.spec().in_channels, actor.spec().window, actor.spec().window,
                    game.actor_channels(), env.window(), env.window()));
  if (model.encoder &&
      (model.encoder->spec().height != env.height() || model.encoder->spec().width != env.width()))
    return InvalidArgument(
        fmt::format("{}: the encoder embeds {} x {} layouts, the config's grid "
                    "is {} x {}",
                    model_path, model.encoder->spec().height, model.encoder->spec().width,
                    env.height(), env.width()));
  return Status::Ok();
}

void DecisionStats::Add(int action, const float* probs) {
  std::array<double, kKinds> mass{};
  for (int i = 0; i < env::kNumActions; ++i) mass[KindOf(i)] += probs[i];
  const int kind = KindOf(action);
  ++chosen[kind];
  for (int k = 0; k < kKinds; ++k) mass_sum[kind][k] += mass[k];
  if (kind == 1 && mass[0] > mass[1]) ++idle_outweighed;
}

nlohmann::json DecisionStats::ToJson() const {
  nlohmann::json out;
  int64_t total = 0;
  for (int64_t c : chosen) total += c;
  out["decisions"] = total;
  for (int k = 0; k < kKinds; ++k) {
    nlohmann::json kind;
    kind["chosen"] = chosen[k];
    kind["share"] = total > 0 ? static_cast<double>(chosen[k]) / total : 0.0;
    nlohmann::json mass;
    for (int j = 0; j < kKinds; ++j)
      mass[kNames[j]] = chosen[k] > 0 ? mass_sum[k][j] / chosen[k] : 0.0;
    kind["mean_mass"] = mass;
    out[kNames[k]] = kind;
  }
  out["idle_outweighed_by_moves"] = idle_outweighed;
  return out;
}

GreedyModelPolicy::GreedyModelPolicy(nn::ModelBundle* model, std::string name,
                                     std::optional<uint64_t> sample_seed)
    : model_(model), name_(std::move(name)) {
  if (sample_seed) sampler_.emplace(*sample_seed);
  LOCUS_CHECK(model_ && model_->actor);
  LOCUS_CHECK(model_->actor->spec().embedding_dim == 0 || model_->encoder);
}

void GreedyModelPolicy::BeginEpisode(const env::State& state) {
  const int dim = model_->actor->spec().embedding_dim;
  embedding_.assign(static_cast<size_t>(state.num_agents()) * dim, 0.0f);
  if (dim == 0) return;
  layout_.resize(state.game().layout_size());
  state.LayoutTensor(layout_);
  const float* e = model_->encoder->Forward(layout_.data(), 1);
  for (int a = 0; a < state.num_agents(); ++a)
    std::copy_n(e, dim, embedding_.begin() + static_cast<size_t>(a) * dim);
}

void GreedyModelPolicy::Act(const env::State& state, std::span<int> actions) {
  const int n = state.num_agents(), size = state.game().actor_obs_size();
  const int A = env::kNumActions;
  obs_.resize(static_cast<size_t>(n) * size);
  masks_.resize(static_cast<size_t>(n) * A);
  for (int a = 0; a < n; ++a) {
    state.ObservationTensor(a, std::span<float>(obs_).subspan(static_cast<size_t>(a) * size, size));
    state.LegalActionMask(a, std::span<uint8_t>(masks_).subspan(static_cast<size_t>(a) * A, A));
    env::Game::MaskFlagsByBelief(state.game().config(), obs_.data() + static_cast<size_t>(a) * size,
                                 masks_.data() + static_cast<size_t>(a) * A,
                                 flag_belief_threshold_);
  }
  nn::PolicyNet<float>& actor = *model_->actor;
  actor.Forward(obs_.data(), embedding_.data(), n);
  const float* logits = actor.head_output(actor.head_index("action"));
  log_probs_.resize(static_cast<size_t>(n) * A);
  nn::MaskedLogSoftmax(logits, masks_.data(), n, A, log_probs_.data());
  probs_.resize(A);
  for (int a = 0; a < n; ++a) {
    const float* lp = log_probs_.data() + static_cast<size_t>(a) * A;
    actions[a] =
        sampler_ ? nn::SampleCategorical(lp, A, *sampler_)
                 : nn::MaskedArgmax(logits + static_cast<size_t>(a) * A, masks_.data() + a * A, A);
    for (int i = 0; i < A; ++i) probs_[i] = std::exp(lp[i]);
    decisions_.Add(actions[a], probs_.data());
  }
  Localize(state, actions);
}

void GreedyModelPolicy::Localize(const env::State& state, std::span<const int> actions) {
  const int n = state.num_agents();
  const auto flags = std::count(actions.begin(), actions.end(), env::kActionFlagUnreachable);
  if (2 * flags <= n || state.scenario() != env::Scenario::kUnreachable) return;
  nn::PolicyNet<float>* net = model_->estimate_net();
  if (net == nullptr) return;
  if (net != model_->actor.get()) net->Forward(obs_.data(), embedding_.data(), n);
  const float* e = net->head_output(net->head_index("estimate"));
  double x = 0, y = 0;
  for (int a = 0; a < n; ++a) {
    x += e[2 * a];
    y += e[2 * a + 1];
  }
  const env::Board& board = state.board();
  const double cell = state.game().config().cell_size_m();
  localization_.errors_m.push_back(
      std::hypot((x / n * board.width - (board.source.x + 0.5)) * cell,
                 (y / n * board.height - (board.source.y + 0.5)) * cell));
}

EvalSummary EvaluateGreedy(nn::ModelBundle& model, std::shared_ptr<const env::Game> game,
                           int64_t env_steps, uint64_t seed, int num_envs,
                           double flag_belief_threshold) {
  env::VectorEnv venv(game, num_envs, seed, /*stream_id=*/0);
  venv.Reset();
  nn::PolicyNet<float>& actor = *model.actor;
  const int action_head = actor.head_index("action");
  const int n = venv.num_agents(), rows = venv.rows(), A = env::kNumActions;
  const int dim = actor.spec().embedding_dim;
  const size_t hw = game->layout_size();
  std::vector<float> env_emb(static_cast<size_t>(num_envs) * dim),
      row_emb(static_cast<size_t>(rows) * dim);
  std::vector<int> actions(rows);
  std::vector<uint8_t> masks(static_cast<size_t>(rows) * A);
  const size_t obs_size = game->actor_obs_size();
  EvalSummary summary;
  // Each env has a budget of `steps`. Every episode that starts within it counts and runs to
  // its end; the ones that start after it do not. (Dropping the episodes in flight when the
  // budget runs out instead would bias the summary toward short episodes: a long one, often a
  // failure, is the likelier to be in flight.)
  const int64_t steps = (env_steps + num_envs - 1) / num_envs;
  std::vector<uint8_t> counting(num_envs, 1);
  int open = num_envs;
  for (int64_t t = 0; open > 0; ++t) {
    if (dim > 0) {
      for (int e = 0; e < num_envs; ++e) {
        if (!venv.resets()[e] && t > 0) continue;
        const float* emb = model.encoder->Forward(venv.layouts().data() + e * hw, 1);
        std::copy_n(emb, dim, env_emb.begin() + static_cast<size_t>(e) * dim);
      }
      for (int r = 0; r < rows; ++r)
        std::copy_n(env_emb.begin() + (r / n) * dim, dim,
                    row_emb.begin() + static_cast<size_t>(r) * dim);
    }
    actor.Forward(venv.actor_obs().data(), row_emb.data(), rows);
    const float* logits = actor.head_output(action_head);
    std::copy(venv.masks().begin(), venv.masks().end(), masks.begin());
    for (int r = 0; r < rows; ++r) {
      uint8_t* mask = masks.data() + static_cast<size_t>(r) * A;
      env::Game::MaskFlagsByBelief(game->config(),
                                   venv.actor_obs().data() + static_cast<size_t>(r) * obs_size,
                                   mask, flag_belief_threshold);
      actions[r] = nn::MaskedArgmax(logits + static_cast<size_t>(r) * A, mask, A);
    }
    venv.Step(actions, nn::RunHalves);  // the envs in two halves on the two threads
    // finished() holds one episode per env with resets() set, in env order.
    size_t f = 0;
    for (int e = 0; e < num_envs; ++e) {
      if (!venv.resets()[e]) continue;
      const env::EpisodeStats& stats = venv.finished()[f++];
      if (!counting[e]) continue;
      summary.Add(stats);
      if (t + 1 >= steps) {  // the next episode of this env would start after its budget
        counting[e] = 0;
        --open;
      }
    }
  }
  return summary;
}

}  // namespace locus::learner
