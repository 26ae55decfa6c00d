#include "learner/training/rank_share.h"

#include <array>
#include <vector>

#include <fmt/format.h>

#include "learner/training/ppo.h"

namespace locus::learner {
namespace {

// What rank 0 tells the others before the rollout itself.
constexpr double kCollected = 0, kStopped = 1, kFailed = 2;  // the outcome
enum Header : int {
  kOutcome,
  kSteps,
  kStreams,
  kActorObs,
  kCriticObs,
  kEmbedding,
  kActions,
  kHasScenario,
  kEnvSteps,
  kActors,
  kChunks,
  kStale,
  kRejected,
  kLagMean,
  kLagMax,
  kEpisodes,
  kSuccesses,
  kLength,
  kCost,
  kReturn,
  kWrongAbsent,
  kWrongUnreachable,
  kTimeouts,
  kHeaderSize
};

// Rank 0's `values` on every rank (its copy holds them; the others pass zeros to the sum).
void BroadcastDoubles(Collective* ranks, std::span<double> values) {
  if (ranks->rank() != 0) std::fill(values.begin(), values.end(), 0.0);
  ranks->Sum(values);
}

void BroadcastFloats(Collective* ranks, std::vector<float>& v) { ranks->Broadcast(v, 0); }

// Small integers travel as floats (exact below 2^24).
template <typename T>
void BroadcastInts(Collective* ranks, std::vector<T>& v) {
  std::vector<float> f(v.begin(), v.end());
  ranks->Broadcast(f, 0);
  for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<T>(f[i]);
}

}  // namespace

RankShareSource::RankShareSource(Collective* ranks, ExperienceSource* leader_source)
    : ranks_(ranks), source_(leader_source) {}

Status RankShareSource::Attach(spdlog::logger* log, const std::string& run_id,
                               const config::LocusConfig& config) {
  return leader() ? source_->Attach(log, run_id, config) : Status::Ok();
}

StatusOr<bool> RankShareSource::Collect(const model::ModelFile& weights, actor::RolloutBuffer& out,
                                        ScenarioSummary& episodes, CollectStats& stats) {
  std::array<double, kHeaderSize> h{};
  Status failed = Status::Ok();
  if (leader()) {
    auto collected = source_->Collect(weights, whole_, episodes, stats);
    if (!collected.ok()) failed = collected.status();
    h[kOutcome] = !collected.ok() ? kFailed : (*collected ? kCollected : kStopped);
    const actor::RolloutBuffer& b = whole_;
    h[kSteps] = b.steps;
    h[kStreams] = b.streams;
    h[kActorObs] = b.actor_obs_size;
    h[kCriticObs] = b.critic_obs_size;
    h[kEmbedding] = b.embedding_dim;
    h[kActions] = b.actions;
    h[kHasScenario] = b.scenario.empty() ? 0 : 1;
    h[kEnvSteps] = static_cast<double>(stats.env_steps);
    h[kActors] = stats.actors;
    h[kChunks] = stats.chunks;
    h[kStale] = static_cast<double>(stats.stale);
    h[kRejected] = static_cast<double>(stats.rejected);
    h[kLagMean] = stats.lag_mean;
    h[kLagMax] = stats.lag_max;
    h[kEpisodes] = static_cast<double>(episodes.episodes);
    h[kSuccesses] = static_cast<double>(episodes.successes);
    h[kLength] = episodes.total_length;
    h[kCost] = episodes.total_cost;
    h[kReturn] = episodes.total_return;
    h[kWrongAbsent] = static_cast<double>(episodes.wrong_absent_flags);
    h[kWrongUnreachable] = static_cast<double>(episodes.wrong_unreachable_flags);
    h[kTimeouts] = static_cast<double>(episodes.timeouts);
  }
  BroadcastDoubles(ranks_, h);
  if (h[kOutcome] == kFailed)
    return leader() ? failed
                    : Status(StatusCode::kUnavailable,
                             "learner rank 0 could not collect the update's experience (its log "
                             "says why)");
  if (h[kOutcome] == kStopped) return false;
  const int streams = static_cast<int>(h[kStreams]);
  if (streams < ranks_->size())
    return InvalidArgument(fmt::format(
        "the update's rollout has {} streams (actors x envs x agents), fewer than the {} learner "
        "ranks: run fewer ranks or more envs",
        streams, ranks_->size()));
  if (!leader()) {
    whole_.Resize(static_cast<int>(h[kSteps]), streams, static_cast<int>(h[kActorObs]),
                  static_cast<int>(h[kCriticObs]), static_cast<int>(h[kEmbedding]),
                  static_cast<int>(h[kActions]));
    whole_.scenario.assign(h[kHasScenario] != 0 ? whole_.size() : 0, 0);
    stats.env_steps = static_cast<int64_t>(h[kEnvSteps]);
    stats.actors = static_cast<int>(h[kActors]);
    stats.chunks = static_cast<int>(h[kChunks]);
    stats.stale = static_cast<int64_t>(h[kStale]);
    stats.rejected = static_cast<int64_t>(h[kRejected]);
    stats.lag_mean = h[kLagMean];
    stats.lag_max = static_cast<int>(h[kLagMax]);
    episodes.episodes = static_cast<int64_t>(h[kEpisodes]);
    episodes.successes = static_cast<int64_t>(h[kSuccesses]);
    episodes.total_length = h[kLength];
    episodes.total_cost = h[kCost];
    episodes.total_return = h[kReturn];
    episodes.wrong_absent_flags = static_cast<int64_t>(h[kWrongAbsent]);
    episodes.wrong_unreachable_flags = static_cast<int64_t>(h[kWrongUnreachable]);
    episodes.timeouts = static_cast<int64_t>(h[kTimeouts]);
  }
  actor::RolloutBuffer& b = whole_;
  for (std::vector<float>* v : {&b.actor_obs, &b.critic_obs, &b.embedding, &b.log_probs, &b.values,
                                &b.rewards, &b.next_values})
    BroadcastFloats(ranks_, *v);
  BroadcastInts(ranks_, b.masks);
  BroadcastInts(ranks_, b.taken);
  BroadcastInts(ranks_, b.terminal);
  BroadcastInts(ranks_, b.episode_end);
  if (!b.scenario.empty()) BroadcastInts(ranks_, b.scenario);
  const int r = ranks_->rank(), n = ranks_->size();
  const int first = streams * r / n;
  out = SliceStreams(b, first, streams * (r + 1) / n - first);
  return true;
}

Status RankShareSource::Publish(const model::ModelFile& weights) {
  return leader() ? source_->Publish(weights) : Status::Ok();
}

void RankShareSource::Report(const LearnerProgress& progress) {
  if (leader()) source_->Report(progress);
}

std::string RankShareSource::Summary() const { return leader() ? source_->Summary() : ""; }

}  // namespace locus::learner
