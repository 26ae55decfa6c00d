#include "learner/pretrain/estimator.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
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
#include "learner/eval/evaluate.h"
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
  size_t validation_episodes = 0;          // the episodes held out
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

// Splits the rows by episode: a shuffled validation_fraction of the flagged episodes (at least
// one) is held out.
Split SplitByEpisode(const EstimatorData& d, const EstimatorOptions& options) {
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
  split.validation_episodes = n_val;
  for (size_t r = 0; r < d.episode.size(); ++r)
    (val_eps.count(d.episode[r]) ? split.validation : split.train)
        .push_back(static_cast<int64_t>(r));
  return split;
}

// The area in metres, to turn the fractions of the area into distances.
struct Area {
  double width_m = 0, height_m = 0;
};

bool IsScratch(Variant v) { return v == Variant::kScratch || v == Variant::kScratchOnCentroid; }
// On the centroid: the network learns the correction to the geometric estimate.
bool IsOnCentroid(Variant v) {
  return v == Variant::kTransferOnCentroid || v == Variant::kScratchOnCentroid;
}

// Variant v's network of `spec` (the action and estimate heads), initialised from its own seed,
// with the policy actor's tensors it starts from and the parts it does not train frozen.
std::unique_ptr<Net> NewVariantNet(Variant v, const nn::PolicyNetSpec& spec, const Net& actor,
                                   uint64_t seed) {
  auto net = std::make_unique<Net>(spec);
  Rng init(DeriveSeed(seed, {0xE5719, static_cast<uint64_t>(v)}));
  net->Init(init);
  if (v == Variant::kTransfer || v == Variant::kTransferOnCentroid)
    CopyMatchingTensors(actor, *net);
  if (v == Variant::kPolicyConvTrainedFc) CopyMatchingTensors(actor, *net, "conv.");
  net->SetHeadFrozen(net->head_index("action"), true);
  // Frozen: the whole trunk, except from scratch (all of it trains) and on the policy's
  // convolutions (the fully connected layers train, on its conv features and the embedding).
  net->SetTrunkFrozen(!IsScratch(v) && v != Variant::kPolicyConvTrainedFc);
  if (v == Variant::kPolicyConvTrainedFc) net->SetConvFrozen(true);
  return net;
}

// A variant's network and its minibatches: rows of the data gathered batch_size at a time, the
// targets less the geometric estimate when the network learns the correction to the centroid.
class VariantTrainer {
 public:
  VariantTrainer(const EstimatorData& d, Net* net, int batch_size, bool on_centroid)
      : d_(d),
        net_(net),
        B_(batch_size),
        on_centroid_(on_centroid),
        estimate_(net->head_index("estimate")),
        obs_(static_cast<size_t>(B_) * d.obs_size),
        emb_(static_cast<size_t>(B_) * d.embedding_dim),
        tgt_(2 * B_),
        d_est_(2 * B_) {}

  // One epoch over `order` (one Adam step per minibatch); the loss summed over the rows.
  double TrainEpoch(const std::vector<int64_t>& order, nn::Adam<float>& adam) {
    double sum = 0;
    for (size_t at = 0; at < order.size(); at += B_) {
      const int count = static_cast<int>(std::min<size_t>(B_, order.size() - at));
      Gather(order, at, count);
      net_->ZeroGrad();
      net_->Forward(obs_.data(), emb_.data(), count);
      sum +=
          nn::MseLoss(net_->head_output(estimate_), tgt_.data(), 2 * count, d_est_.data()) * count;
      std::vector<const float*> d_heads(2, nullptr);
      d_heads[estimate_] = d_est_.data();
      net_->Backward(d_heads, count);
      adam.Step(net_->params(), net_->grads());
    }
    return sum;
  }

  // MSE over `rows` (and the predictions, for the localization error).
  double Evaluate(const std::vector<int64_t>& rows, std::vector<float>* preds) {
    double sum = 0;
    for (size_t at = 0; at < rows.size(); at += B_) {
      const int count = static_cast<int>(std::min<size_t>(B_, rows.size() - at));
      Gather(rows, at, count);
      net_->Forward(obs_.data(), emb_.data(), count);
      const float* p = net_->head_output(estimate_);
      for (int i = 0; i < 2 * count; ++i) sum += (p[i] - tgt_[i]) * (p[i] - tgt_[i]);
      if (preds)
        for (int i = 0; i < count; ++i) {
          const int64_t r = rows[at + i];
          preds->push_back(p[2 * i] + (on_centroid_ ? d_.geometric[2 * r] : 0.0f));
          preds->push_back(p[2 * i + 1] + (on_centroid_ ? d_.geometric[2 * r + 1] : 0.0f));
        }
    }
    return rows.empty() ? 0.0 : sum / (2.0 * rows.size());
  }

 private:
  void Gather(const std::vector<int64_t>& rows, size_t from, int count) {
    const int size = d_.obs_size, dim = d_.embedding_dim;
    for (int i = 0; i < count; ++i) {
      const int64_t r = rows[from + i];
      std::copy_n(d_.obs.begin() + r * size, size, obs_.begin() + static_cast<size_t>(i) * size);
      std::copy_n(d_.embedding.begin() + r * dim, dim, emb_.begin() + static_cast<size_t>(i) * dim);
      tgt_[2 * i] = d_.target[2 * r] - (on_centroid_ ? d_.geometric[2 * r] : 0.0f);
      tgt_[2 * i + 1] = d_.target[2 * r + 1] - (on_centroid_ ? d_.geometric[2 * r + 1] : 0.0f);
    }
  }

  const EstimatorData& d_;
  Net* net_;
  const int B_;
  const bool on_centroid_;
  const int estimate_;
  std::vector<float> obs_, emb_, tgt_, d_est_;
};

// The team's estimate: the mean of its agents' estimates, per held-out episode; its error in
// metres, one per episode.
std::vector<double> TeamErrors(const EstimatorData& d, const Split& split,
                               const std::vector<float>& preds, const Area& area) {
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
    errors.push_back(
        std::hypot((t[0] / t[2] - t[3]) * area.width_m, (t[1] / t[2] - t[4]) * area.height_m));
  return errors;
}

// The parameters variant v trains: the estimate head, and from scratch everything but the action
// head, or on the policy's convolutions the fully connected layers.
int64_t TrainedParams(const Net& net, Variant v) {
  int64_t trained = 0;
  for (const auto& s : net.slots()) {
    const bool head_est = s.name.find("estimate") != std::string::npos;
    const bool head_act = s.name.find("action") != std::string::npos;
    const bool fc = s.name.starts_with("mlp.");
    if (head_est || (IsScratch(v) && !head_act) || (v == Variant::kPolicyConvTrainedFc && fc))
      trained += s.size();
  }
  return trained;
}

// Trains variant v's estimate: its curve joins result->curve and its scores result->variants.
// Returns the trained network.
std::unique_ptr<Net> FitVariant(Variant v, const nn::PolicyNetSpec& spec, const Net& actor,
                                const EstimatorData& d, const Split& split, const Area& area,
                                const EstimatorOptions& options, EstimatorResult* result) {
  const auto start = std::chrono::steady_clock::now();
  std::unique_ptr<Net> net = NewVariantNet(v, spec, actor, options.seed);
  nn::AdamOptions ao;
  ao.learning_rate = options.learning_rate;
  nn::Adam<float> adam(net->num_params(), ao);
  EstimatorVariantResult vr;
  vr.variant = VariantName(v);
  VariantTrainer trainer(d, net.get(), options.batch_size, IsOnCentroid(v));
  std::vector<int64_t> order = split.train;
  Rng shuffle(DeriveSeed(options.seed, {0xE571A, static_cast<uint64_t>(v)}));
  for (int epoch = 1; epoch <= options.epochs; ++epoch) {
    for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[shuffle.UniformInt(i)]);
    const double sum = trainer.TrainEpoch(order, adam);
    result->curve.push_back(
        {vr.variant, epoch, sum / order.size(), trainer.Evaluate(split.validation, nullptr)});
  }
  vr.train_mse = trainer.Evaluate(split.train, nullptr);
  std::vector<float> preds;
  vr.validation_mse = trainer.Evaluate(split.validation, &preds);
  SetErrors(TeamErrors(d, split, preds, area), &vr);
  vr.trained_params = TrainedParams(*net, v);
  vr.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result->variants.push_back(vr);
  return net;
}

// An untrained baseline, scored like the heads: a fixed estimate per held-out row.
template <typename Estimate>
EstimatorVariantResult ScoreUntrained(const char* name, const Estimate& estimate,
                                      const EstimatorData& d, const Split& split,
                                      const Area& area) {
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
    errors.push_back(std::hypot((t[0] - t[2]) * area.width_m, (t[1] - t[3]) * area.height_m));
  EstimatorVariantResult base;
  base.variant = name;
  base.validation_mse =
      split.validation.empty() ? 0 : mse / static_cast<double>(split.validation.size());
  SetErrors(std::move(errors), &base);
  return base;
}

// The untrained baselines: the training set's mean source position and the enclosure centroid.
void ScoreBaselines(const EstimatorData& d, const Split& split, const Area& area,
                    EstimatorResult* result) {
  // For scale: always the training set's mean source position.
  double mx = 0, my = 0;
  for (int64_t r : split.train) {
    mx += d.target[2 * r];
    my += d.target[2 * r + 1];
  }
  mx /= static_cast<double>(split.train.size());
  my /= static_cast<double>(split.train.size());
  result->variants.push_back(ScoreUntrained(
      "mean_baseline",
      [&](int64_t) {
        return std::pair<double, double>{mx, my};
      },
      d, split, area));
  // The geometric baseline: the centroid of the free cells no agent can reach.
  result->variants.push_back(ScoreUntrained(
      "enclosure_centroid",
      [&](int64_t r) {
        return std::pair<double, double>{d.geometric[2 * r], d.geometric[2 * r + 1]};
      },
      d, split, area));
}

// The deployed model: the policy file with the deployable variant of the lowest mean error on
// the held-out episodes. The transfer head joins the actor (two heads; its action head and
// trunk are the policy's, bit for bit); any other is a separate "estimator" network with the
// estimate head alone, and the actor stays the policy's.
void Deploy(const model::ModelFile& policy_file, const nn::PolicyNetSpec& spec,
            const std::map<std::string, std::unique_ptr<Net>>& deployable,
            EstimatorResult* result) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& vr : result->variants)  // transfer first: it wins ties
    if (deployable.contains(vr.variant) && vr.mean_error_m < best) {
      best = vr.mean_error_m;
      result->deployed_variant = vr.variant;
    }
  result->deployed = policy_file;
  result->deployed.clear_training();
  const Net& chosen = *deployable.at(result->deployed_variant);
  if (result->deployed_variant == "transfer") {
    for (auto& net : *result->deployed.mutable_networks())
      if (net.name() == "actor") net = nn::ExportNetwork("actor", chosen);
  } else {
    nn::PolicyNetSpec alone = spec;
    alone.heads = {nn::EstimateHead()};
    Net estimator(alone);
    CopyMatchingTensors(chosen, estimator);
    *result->deployed.add_networks() = nn::ExportNetwork("estimator", estimator);
  }
}

}  // namespace

StatusOr<EstimatorData> CollectEstimatorData(nn::ModelBundle& policy,
                                             const config::LocusConfig& config,
                                             const EstimatorOptions& options) {
  // Unreachable boards only, the belief not told so (RestrictEnv: it keeps the problem's
  // scenario weights, as a deployed team's would).
  config::LocusConfig c = config;
  auto restricted = RestrictEnv(c.env(), env::Scenario::kUnreachable, std::nullopt);
  if (!restricted.ok()) return restricted.status();
  *c.mutable_env() = *restricted;
  auto game = env::Game::Create(c.env());
  if (!game.ok()) return game.status();
  if (policy.actor->obs_size() != (*game)->actor_obs_size())
    return InvalidArgument(fmt::format(
        "the policy's actor takes {} observation values, the config's environment gives {}",
        policy.actor->obs_size(), (*game)->actor_obs_size()));
  // The layout encoder must fit the grid too (another grid's encoder is refused by name).
  LOCUS_RETURN_IF_ERROR(CheckModelFitsGame(policy, **game, c.env(), "--model"));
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

  const Split split = SplitByEpisode(d, options);
  if (split.train.empty())
    return FailedPrecondition("no training rows after the split (more --episodes)");
  result.train_rows = static_cast<int64_t>(split.train.size());
  result.validation_rows = static_cast<int64_t>(split.validation.size());
  result.validation_episodes = static_cast<int64_t>(split.validation_episodes);

  nn::PolicyNetSpec spec = bundle->actor->spec();
  spec.heads = {nn::ActionHead(spec.heads.front().outputs), nn::EstimateHead()};
  const Area area{config.env().width() * config.env().cell_size_m(),
                  config.env().height() * config.env().cell_size_m()};

  std::vector<Variant> variants = {Variant::kTransfer};
  if (options.comparisons)
    variants.insert(variants.end(),
                    {Variant::kRandomFrozenTrunk, Variant::kScratch, Variant::kPolicyConvTrainedFc,
                     Variant::kTransferOnCentroid, Variant::kScratchOnCentroid});
  // The trained networks that a deployed agent can run on its own inputs (the corrections to the
  // centroid need the team's positions, which an agent is not sent).
  std::map<std::string, std::unique_ptr<Net>> deployable;
  for (Variant v : variants) {
    std::unique_ptr<Net> net =
        FitVariant(v, spec, *bundle->actor, d, split, area, options, &result);
    if (!IsOnCentroid(v)) deployable[VariantName(v)] = std::move(net);
  }
  ScoreBaselines(d, split, area, &result);
  Deploy(policy_file, spec, deployable, &result);
  return result;
}

}  // namespace locus::learner
