#include "learner/pretrain/estimator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <set>

#include <fmt/format.h>

#include "common/check.h"
#include "common/nn/losses.h"
#include "common/nn/model_io.h"
#include "common/nn/optim.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/grid.h"
#include "env/state.h"
#include "learner/eval/model_policy.h"

namespace locus::learner {
namespace {

constexpr uint64_t kEpisodeStream = 0xE5717;
constexpr uint64_t kSplitStream = 0xE5718;

enum class Variant {
  kTransfer,
  kRandomFrozenTrunk,
  kScratch,
  kPolicyConvTrainedFc,
  kTransferOnCentroid,
  kScratchOnCentroid
};
const char* VariantName(Variant v) {
  switch (v) {
    case Variant::kTransfer:
      return "transfer";
    case Variant::kRandomFrozenTrunk:
      return "random_frozen_trunk";
    case Variant::kScratch:
      return "scratch";
    case Variant::kPolicyConvTrainedFc:
      return "policy_conv_trained_fc";
    case Variant::kTransferOnCentroid:
      return "transfer_on_centroid";
    case Variant::kScratchOnCentroid:
      return "scratch_on_centroid";
  }
  return "?";
}

using Net = nn::PolicyNet<float>;

// Copies every tensor of `from` into the same-named tensor of `to` (same shape); the others
// (the new head) keep their initialisation.
// With `prefix`, only the tensors whose names start with it.
void CopyMatchingTensors(const Net& from, Net& to, const std::string& prefix = "") {
  std::map<std::string, const nn::TensorSlot*> by_name;
  for (const auto& s : from.slots()) by_name[s.name] = &s;
  auto src = from.params();
  auto dst = to.params();
  for (const auto& s : to.slots()) {
    if (!s.name.starts_with(prefix)) continue;
    auto it = by_name.find(s.name);
    if (it == by_name.end() || it->second->shape != s.shape) continue;
    std::copy_n(src.begin() + it->second->offset, s.size(), dst.begin() + s.offset);
  }
}

struct Split {
  std::vector<int64_t> train, validation;  // row indices
};

// The mean and median of the team estimates' errors (metres), one per held-out episode.
void SetErrors(std::vector<double> errors, EstimatorVariantResult* result) {
  std::sort(errors.begin(), errors.end());
  result->mean_error_m =
      errors.empty() ? 0 : std::accumulate(errors.begin(), errors.end(), 0.0) / errors.size();
  result->median_error_m = errors.empty() ? 0 : errors[errors.size() / 2];
}

// The centroid of the free cells that no agent can reach (the connected free regions without an
// agent), as a fraction of the area; the area's centre when every free cell is reachable. (The
// centroid of only the largest such region measured worse: 77 m against 68 m on the tiny test
// config, where a stray pocket is often the larger one.)
std::pair<float, float> EnclosureCentroid(const env::State& state) {
  const env::Board& board = state.board();
  std::vector<int> label, sizes, stack;
  env::ConnectedComponents(env::GridView(board.height, board.width, board.obstacle), label, sizes,
                           stack);
  std::set<int> reached;
  for (int a = 0; a < state.num_agents(); ++a) {
    const env::Cell c = state.agent_cell(a);
    reached.insert(label[c.y * board.width + c.x]);
  }
  double sx = 0, sy = 0;
  int64_t n = 0;
  for (int y = 0; y < board.height; ++y)
    for (int x = 0; x < board.width; ++x) {
      const int l = label[y * board.width + x];
      if (l < 0 || reached.contains(l)) continue;
      sx += x + 0.5;
      sy += y + 0.5;
      ++n;
    }
  if (n == 0) return {0.5f, 0.5f};
  return {static_cast<float>(sx / n / board.width), static_cast<float>(sy / n / board.height)};
}

}  // namespace

StatusOr<EstimatorData> CollectEstimatorData(nn::ModelBundle& policy,
                                             const config::LocusConfig& config,
                                             const EstimatorOptions& options) {
  config::LocusConfig c = config;
  auto* w = c.mutable_env()->mutable_scenario_weights();
  w->set_reachable(0);
  w->set_absent(0);
  w->set_unreachable(1);
  auto game = env::Game::Create(c.env());
  if (!game.ok()) return game.status();
  if (policy.actor->obs_size() != (*game)->actor_obs_size())
    return InvalidArgument(fmt::format(
        "the policy's actor takes {} observation values, the config's environment gives {}",
        policy.actor->obs_size(), (*game)->actor_obs_size()));
  GreedyModelPolicy greedy(&policy);
  greedy.set_flag_belief_threshold(c.model().flag_belief_threshold());
  env::State state(*game);
  const int n = state.num_agents(), size = (*game)->actor_obs_size();
  const int dim = policy.actor->spec().embedding_dim;
  EstimatorData d;
  d.obs_size = size;
  d.embedding_dim = dim;
  std::vector<int> actions(n);
  std::vector<float> layout((*game)->layout_size()), embedding(dim);
  for (int64_t ep = 0; ep < options.episodes; ++ep) {
    state.Reset(DeriveSeed(options.seed, {kEpisodeStream, static_cast<uint64_t>(ep)}));
    greedy.BeginEpisode(state);
    if (dim > 0) {
      state.LayoutTensor(layout);
      const float* e = policy.encoder->Forward(layout.data(), 1);
      std::copy_n(e, dim, embedding.begin());
    }
    ++d.episodes_rolled;
    while (!state.done()) {
      greedy.Act(state, actions);
      const int flags =
          static_cast<int>(std::count(actions.begin(), actions.end(), env::kActionFlagUnreachable));
      if (2 * flags > n) {
        const env::Cell s = state.board().source;
        const auto [gx, gy] = EnclosureCentroid(state);
        for (int a = 0; a < n; ++a) {
          d.geometric.push_back(gx);
          d.geometric.push_back(gy);
          const size_t at = d.obs.size();
          d.obs.resize(at + size);
          state.ObservationTensor(a, std::span<float>(d.obs).subspan(at, size));
          d.embedding.insert(d.embedding.end(), embedding.begin(), embedding.end());
          d.target.push_back(static_cast<float>((s.x + 0.5) / state.board().width));
          d.target.push_back(static_cast<float>((s.y + 0.5) / state.board().height));
          d.episode.push_back(ep);
        }
        ++d.episodes_flagged;
      }
      state.ApplyActions(actions);
    }
  }
  return d;
}

StatusOr<EstimatorResult> FitEstimator(const model::ModelFile& policy_file,
                                       const config::LocusConfig& config,
                                       const EstimatorOptions& options) {
  auto bundle = nn::ModelBundle::FromFile(policy_file, "--model");
  if (!bundle.ok()) return bundle.status();
  if (bundle->actor->head_index("action") < 0)
    return InvalidArgument("--model: the actor has no action head");
  auto data = CollectEstimatorData(*bundle, config, options);
  if (!data.ok()) return data.status();
  EstimatorResult result;
  result.data = std::move(data).value();
  const EstimatorData& d = result.data;
  if (d.episodes_flagged < 5)
    return FailedPrecondition(
        fmt::format("the policy flagged 'unreachable' in only {} of {} unreachable episodes; an "
                    "estimator needs a "
                    "policy that flags (train it longer)",
                    d.episodes_flagged, d.episodes_rolled));

  // Split by episode.
  std::vector<int64_t> episodes;
  for (int64_t e : d.episode)
    if (episodes.empty() || episodes.back() != e) episodes.push_back(e);
  Rng split_rng(DeriveSeed(options.seed, {kSplitStream}));
  for (size_t i = episodes.size(); i > 1; --i)
    std::swap(episodes[i - 1], episodes[split_rng.UniformInt(i)]);
  const size_t n_val =
      std::max<size_t>(1, static_cast<size_t>(options.validation_fraction * episodes.size()));
  std::set<int64_t> val_eps(episodes.begin(),
                            episodes.begin() + static_cast<std::ptrdiff_t>(n_val));
  Split split;
  for (size_t r = 0; r < d.episode.size(); ++r)
    (val_eps.count(d.episode[r]) ? split.validation : split.train)
        .push_back(static_cast<int64_t>(r));
  if (split.train.empty())
    return FailedPrecondition("no training rows after the split (more --episodes)");
  result.train_rows = static_cast<int64_t>(split.train.size());
  result.validation_rows = static_cast<int64_t>(split.validation.size());
  result.validation_episodes = static_cast<int64_t>(n_val);

  nn::PolicyNetSpec spec = bundle->actor->spec();
  spec.heads = {nn::ActionHead(spec.heads.front().outputs), nn::EstimateHead()};
  const int dim = d.embedding_dim, size = d.obs_size;
  const double width_m = config.env().width() * config.env().cell_size_m();
  const double height_m = config.env().height() * config.env().cell_size_m();

  std::vector<Variant> variants = {Variant::kTransfer};
  if (options.comparisons)
    variants.insert(variants.end(),
                    {Variant::kRandomFrozenTrunk, Variant::kScratch, Variant::kPolicyConvTrainedFc,
                     Variant::kTransferOnCentroid, Variant::kScratchOnCentroid});
  // The trained networks that a deployed agent can run on its own inputs (the corrections to the
  // centroid need the team's positions, which an agent is not sent).
  std::map<std::string, std::unique_ptr<Net>> deployable;
  for (Variant v : variants) {
    const auto start = std::chrono::steady_clock::now();
    auto net = std::make_unique<Net>(spec);
    Rng init(DeriveSeed(options.seed, {0xE5719, static_cast<uint64_t>(v)}));
    net->Init(init);
    if (v == Variant::kTransfer || v == Variant::kTransferOnCentroid)
      CopyMatchingTensors(*bundle->actor, *net);
    if (v == Variant::kPolicyConvTrainedFc) CopyMatchingTensors(*bundle->actor, *net, "conv.");
    const int action = net->head_index("action"), estimate = net->head_index("estimate");
    net->SetHeadFrozen(action, true);
    // Frozen: the whole trunk, except from scratch (all of it trains) and on the policy's
    // convolutions (the fully connected layers train, on its conv features and the embedding).
    const bool scratch = v == Variant::kScratch || v == Variant::kScratchOnCentroid;
    net->SetTrunkFrozen(!scratch && v != Variant::kPolicyConvTrainedFc);
    if (v == Variant::kPolicyConvTrainedFc) net->SetConvFrozen(true);
    // On the centroid: the network learns the correction to the geometric estimate.
    const bool on_centroid = v == Variant::kTransferOnCentroid || v == Variant::kScratchOnCentroid;
    nn::AdamOptions ao;
    ao.learning_rate = options.learning_rate;
    nn::Adam<float> adam(net->num_params(), ao);
    EstimatorVariantResult vr;
    vr.variant = VariantName(v);
    const int B = options.batch_size;
    std::vector<float> obs(static_cast<size_t>(B) * size), emb(static_cast<size_t>(B) * dim),
        tgt(2 * B), d_est(2 * B);
    auto gather = [&](const std::vector<int64_t>& rows, size_t from, int count) {
      for (int i = 0; i < count; ++i) {
        const int64_t r = rows[from + i];
        std::copy_n(d.obs.begin() + r * size, size, obs.begin() + static_cast<size_t>(i) * size);
        std::copy_n(d.embedding.begin() + r * dim, dim, emb.begin() + static_cast<size_t>(i) * dim);
        tgt[2 * i] = d.target[2 * r] - (on_centroid ? d.geometric[2 * r] : 0.0f);
        tgt[2 * i + 1] = d.target[2 * r + 1] - (on_centroid ? d.geometric[2 * r + 1] : 0.0f);
      }
    };
    // MSE over `rows` (and the predictions, for the localization error).
    auto evaluate = [&](const std::vector<int64_t>& rows, std::vector<float>* preds) {
      double sum = 0;
      for (size_t at = 0; at < rows.size(); at += B) {
        const int count = static_cast<int>(std::min<size_t>(B, rows.size() - at));
        gather(rows, at, count);
        net->Forward(obs.data(), emb.data(), count);
        const float* p = net->head_output(estimate);
        for (int i = 0; i < 2 * count; ++i) sum += (p[i] - tgt[i]) * (p[i] - tgt[i]);
        if (preds)
          for (int i = 0; i < count; ++i) {
            const int64_t r = rows[at + i];
            preds->push_back(p[2 * i] + (on_centroid ? d.geometric[2 * r] : 0.0f));
            preds->push_back(p[2 * i + 1] + (on_centroid ? d.geometric[2 * r + 1] : 0.0f));
          }
      }
      return rows.empty() ? 0.0 : sum / (2.0 * rows.size());
    };
    std::vector<int64_t> order = split.train;
    Rng shuffle(DeriveSeed(options.seed, {0xE571A, static_cast<uint64_t>(v)}));
    for (int epoch = 1; epoch <= options.epochs; ++epoch) {
      for (size_t i = order.size(); i > 1; --i)
        std::swap(order[i - 1], order[shuffle.UniformInt(i)]);
      double sum = 0;
      for (size_t at = 0; at < order.size(); at += B) {
        const int count = static_cast<int>(std::min<size_t>(B, order.size() - at));
        gather(order, at, count);
        net->ZeroGrad();
        net->Forward(obs.data(), emb.data(), count);
        sum += nn::MseLoss(net->head_output(estimate), tgt.data(), 2 * count, d_est.data()) * count;
        std::vector<const float*> d_heads(2, nullptr);
        d_heads[estimate] = d_est.data();
        net->Backward(d_heads, count);
        adam.Step(net->params(), net->grads());
      }
      result.curve.push_back(
          {vr.variant, epoch, sum / order.size(), evaluate(split.validation, nullptr)});
    }
    vr.train_mse = evaluate(split.train, nullptr);
    std::vector<float> preds;
    vr.validation_mse = evaluate(split.validation, &preds);
    // The team's estimate: the mean of its agents' estimates, per held-out episode.
    std::map<int64_t, std::array<double, 5>> team;  // sum x, sum y, count, target x, target y
    for (size_t i = 0; i < split.validation.size(); ++i) {
      const int64_t r = split.validation[i];
      auto& t = team[d.episode[r]];
      t[0] += preds[2 * i];
      t[1] += preds[2 * i + 1];
      t[2] += 1;
      t[3] = d.target[2 * r];
      t[4] = d.target[2 * r + 1];
    }
    std::vector<double> errors;
    for (const auto& [ep, t] : team)
      errors.push_back(std::hypot((t[0] / t[2] - t[3]) * width_m, (t[1] / t[2] - t[4]) * height_m));
    SetErrors(std::move(errors), &vr);
    int64_t trained = 0;
    for (const auto& s : net->slots()) {
      const bool head_est = s.name.find("estimate") != std::string::npos;
      const bool head_act = s.name.find("action") != std::string::npos;
      const bool fc = s.name.starts_with("mlp.");
      if (head_est || (scratch && !head_act) || (v == Variant::kPolicyConvTrainedFc && fc))
        trained += s.size();
    }
    vr.trained_params = trained;
    vr.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    result.variants.push_back(vr);
    if (!on_centroid) deployable[vr.variant] = std::move(net);
  }
  // The untrained baselines, scored like the heads: a fixed estimate per held-out row.
  auto untrained = [&](const char* name, const auto& estimate) {
    std::map<int64_t, std::array<double, 4>> team;  // estimate x, y, target x, y
    double mse = 0;
    for (int64_t r : split.validation) {
      const auto [ex, ey] = estimate(r);
      const double tx = d.target[2 * r], ty = d.target[2 * r + 1];
      team[d.episode[r]] = {ex, ey, tx, ty};
      mse += ((tx - ex) * (tx - ex) + (ty - ey) * (ty - ey)) / 2;
    }
    std::vector<double> errors;
    for (const auto& [ep, t] : team)
      errors.push_back(std::hypot((t[0] - t[2]) * width_m, (t[1] - t[3]) * height_m));
    EstimatorVariantResult base;
    base.variant = name;
    base.validation_mse =
        split.validation.empty() ? 0 : mse / static_cast<double>(split.validation.size());
    SetErrors(std::move(errors), &base);
    result.variants.push_back(base);
  };
  // For scale: always the training set's mean source position.
  double mx = 0, my = 0;
  for (int64_t r : split.train) {
    mx += d.target[2 * r];
    my += d.target[2 * r + 1];
  }
  mx /= static_cast<double>(split.train.size());
  my /= static_cast<double>(split.train.size());
  untrained("mean_baseline", [&](int64_t) { return std::pair<double, double>{mx, my}; });
  // The geometric baseline: the centroid of the free cells no agent can reach.
  untrained("enclosure_centroid", [&](int64_t r) {
    return std::pair<double, double>{d.geometric[2 * r], d.geometric[2 * r + 1]};
  });
  // The deployed model: the policy file with the deployable variant of the lowest mean error on
  // the held-out episodes. The transfer head joins the actor (two heads; its action head and
  // trunk are the policy's, bit for bit); any other is a separate "estimator" network with the
  // estimate head alone, and the actor stays the policy's.
  double best = std::numeric_limits<double>::infinity();
  for (const auto& vr : result.variants)  // transfer first: it wins ties
    if (deployable.contains(vr.variant) && vr.mean_error_m < best) {
      best = vr.mean_error_m;
      result.deployed_variant = vr.variant;
    }
  result.deployed = policy_file;
  result.deployed.clear_training();
  const Net& chosen = *deployable.at(result.deployed_variant);
  if (result.deployed_variant == "transfer") {
    for (auto& net : *result.deployed.mutable_networks())
      if (net.name() == "actor") net = nn::ExportNetwork("actor", chosen);
  } else {
    nn::PolicyNetSpec alone = spec;
    alone.heads = {nn::EstimateHead()};
    Net estimator(alone);
    CopyMatchingTensors(chosen, estimator);
    *result.deployed.add_networks() = nn::ExportNetwork("estimator", estimator);
  }
  return result;
}

}  // namespace locus::learner
