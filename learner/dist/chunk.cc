#include "learner/dist/chunk.h"

#include <cmath>

#include <fmt/format.h>

#include "common/check.h"
#include "idl/topics.h"

namespace locus::learner {

std::string_view ChunkRejectName(ChunkReject reason) {
  switch (reason) {
    case ChunkReject::kSchema:
      return "schema_version";
    case ChunkReject::kRunId:
      return "run_id";
    case ChunkReject::kShape:
      return "shape";
    case ChunkReject::kNonFinite:
      return "non_finite";
    case ChunkReject::kInvalidAction:
      return "invalid_action";
    case ChunkReject::kBadFlags:
      return "bad_flags";
    case ChunkReject::kFutureVersion:
      return "future_version";
    case ChunkReject::kOutOfOrder:
      return "out_of_order";
    case ChunkReject::kCount:
      break;
  }
  return "?";
}

namespace {

template <typename T>
bool AllFinite(const std::vector<T>& v, size_t* where) {
  for (size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i])) {
      *where = i;
      return false;
    }
  return true;
}

}  // namespace

std::optional<ChunkError> ValidateChunk(const idl::TrajectoryChunk& c, const ChunkExpectation& e) {
  auto fail = [&](ChunkReject r, std::string m) {
    return std::optional<ChunkError>(ChunkError{r, std::move(m)});
  };
  if (c.schema_version() != idl::kSchemaVersion)
    return fail(ChunkReject::kSchema, fmt::format("schema_version {} (this learner reads {})",
                                                  c.schema_version(), idl::kSchemaVersion));
  if (c.run_id() != e.run_id)
    return fail(ChunkReject::kRunId, fmt::format("run_id '{}' is not this run's '{}'",
                                                 c.run_id().substr(0, 64), e.run_id));
  auto shape = [&](std::string_view field, int64_t got, int64_t want) {
    return fail(ChunkReject::kShape, fmt::format("{} = {}, the run's is {}", field, got, want));
  };
  if (c.steps() != e.steps) return shape("steps", c.steps(), e.steps);
  if (c.actor_obs_size() != e.actor_obs_size)
    return shape("actor_obs_size", c.actor_obs_size(), e.actor_obs_size);
  if (c.critic_obs_size() != e.critic_obs_size)
    return shape("critic_obs_size", c.critic_obs_size(), e.critic_obs_size);
  if (c.embedding_dim() != e.embedding_dim)
    return shape("embedding_dim", c.embedding_dim(), e.embedding_dim);
  if (c.actions() != e.actions) return shape("actions", c.actions(), e.actions);
  if (c.streams() <= 0 || c.streams() > e.max_streams || c.streams() % e.agents != 0)
    return fail(ChunkReject::kShape,
                fmt::format("streams = {}: not a positive multiple of {} agents up to {}",
                            c.streams(), e.agents, e.max_streams));
  const size_t n = static_cast<size_t>(c.steps()) * static_cast<size_t>(c.streams());
  struct Size {
    const char* name;
    size_t got, want;
  };
  const Size sizes[] = {{"actor_obs", c.actor_obs().size(), n * e.actor_obs_size},
                        {"critic_obs", c.critic_obs().size(), n * e.critic_obs_size},
                        {"embedding", c.embedding().size(), n * e.embedding_dim},
                        {"masks", c.masks().size(), n * e.actions},
                        {"taken", c.taken().size(), n},
                        {"log_probs", c.log_probs().size(), n},
                        {"values", c.values().size(), n},
                        {"rewards", c.rewards().size(), n},
                        {"next_values", c.next_values().size(), n},
                        {"terminal", c.terminal().size(), n},
                        {"episode_end", c.episode_end().size(), n}};
  for (const Size& s : sizes)
    if (s.got != s.want)
      return fail(ChunkReject::kShape, fmt::format("{} has {} entries, {} x {} streams needs {}",
                                                   s.name, s.got, c.steps(), c.streams(), s.want));
  const size_t k = c.episode_returns().size();
  if (c.episode_lengths().size() != k || c.episode_costs().size() != k ||
      c.episode_success().size() != k || c.episode_scenario().size() != k || k > n)
    return fail(ChunkReject::kBadFlags,
                "the episode records have different lengths (or more episodes than steps)");
  size_t at = 0;
  struct Floats {
    const char* name;
    const std::vector<float>* v;
  };
  for (const Floats& f :
       {Floats{"actor_obs", &c.actor_obs()}, Floats{"critic_obs", &c.critic_obs()},
        Floats{"embedding", &c.embedding()}, Floats{"log_probs", &c.log_probs()},
        Floats{"values", &c.values()}, Floats{"rewards", &c.rewards()},
        Floats{"next_values", &c.next_values()}, Floats{"episode_returns", &c.episode_returns()}})
    if (!AllFinite(*f.v, &at))
      return fail(ChunkReject::kNonFinite, fmt::format("{}[{}] = {}", f.name, at, (*f.v)[at]));
  for (size_t i = 0; i < n; ++i) {
    if (c.log_probs()[i] > 1e-3f)
      return fail(ChunkReject::kNonFinite,
                  fmt::format("log_probs[{}] = {} > 0", i, c.log_probs()[i]));
    const uint8_t* mask = c.masks().data() + i * e.actions;
    bool any = false;
    for (int a = 0; a < e.actions; ++a) {
      if (mask[a] > 1)
        return fail(ChunkReject::kInvalidAction,
                    fmt::format("masks[{}] = {} (not 0/1)", i * e.actions + a, mask[a]));
      any |= mask[a] != 0;
    }
    if (!any)
      return fail(ChunkReject::kInvalidAction, fmt::format("sample {} has no valid action", i));
    const int32_t a = c.taken()[i];
    if (a < 0 || a >= e.actions)
      return fail(ChunkReject::kInvalidAction,
                  fmt::format("taken[{}] = {} (actions 0..{})", i, a, e.actions - 1));
    if (mask[a] == 0)
      return fail(ChunkReject::kInvalidAction, fmt::format("taken[{}] = {} is masked", i, a));
    if (c.terminal()[i] > 1 || c.episode_end()[i] > 1 || (c.terminal()[i] && !c.episode_end()[i]))
      return fail(ChunkReject::kBadFlags, fmt::format("sample {}: terminal {} episode_end {}", i,
                                                      c.terminal()[i], c.episode_end()[i]));
  }
  for (size_t j = 0; j < k; ++j)
    if (c.episode_lengths()[j] < 1 || c.episode_costs()[j] < 0 || c.episode_success()[j] > 1 ||
        c.episode_scenario()[j] >= env::kNumScenarios)
      return fail(ChunkReject::kBadFlags, fmt::format("episode record {} is impossible", j));
  return std::nullopt;
}

int64_t ChunkEnvSteps(const idl::TrajectoryChunk& c, int agents) {
  return int64_t{c.steps()} * (c.streams() / agents);
}

int64_t ChunkBytesPerEnvStep(const ChunkExpectation& e) {
  // floats: observations, embedding, log-prob, value, reward, next value; int32: the action
  // taken; bytes: the mask, terminal and episode-end flags.
  const int64_t per_sample =
      4 * (int64_t{e.actor_obs_size} + e.critic_obs_size + e.embedding_dim + 4) + 4 + e.actions + 2;
  return per_sample * e.agents;
}

void CombineChunks(const std::vector<const idl::TrajectoryChunk*>& chunks,
                   actor::RolloutBuffer* out, ScenarioSummary* episodes) {
  LOCUS_CHECK(!chunks.empty());
  const idl::TrajectoryChunk& first = *chunks.front();
  int streams = 0;
  for (const auto* c : chunks) {
    LOCUS_CHECK(c->steps() == first.steps());
    streams += c->streams();
  }
  const int T = first.steps();
  out->Resize(T, streams, first.actor_obs_size(), first.critic_obs_size(), first.embedding_dim(),
              first.actions());
  int offset = 0;  // stream offset of the current chunk
  for (const auto* c : chunks) {
    const int S = c->streams();
    for (int t = 0; t < T; ++t) {
      const size_t src = static_cast<size_t>(t) * S,
                   dst = static_cast<size_t>(t) * streams + offset;
      auto copy = [&](const auto& from, auto& to, size_t width) {
        std::copy_n(from.begin() + src * width, S * width, to.begin() + dst * width);
      };
      copy(c->actor_obs(), out->actor_obs, c->actor_obs_size());
      copy(c->critic_obs(), out->critic_obs, c->critic_obs_size());
      copy(c->embedding(), out->embedding, c->embedding_dim());
      copy(c->masks(), out->masks, c->actions());
      copy(c->taken(), out->taken, 1);
      copy(c->log_probs(), out->log_probs, 1);
      copy(c->values(), out->values, 1);
      copy(c->rewards(), out->rewards, 1);
      copy(c->next_values(), out->next_values, 1);
      copy(c->terminal(), out->terminal, 1);
      copy(c->episode_end(), out->episode_end, 1);
    }
    offset += S;
    for (size_t j = 0; j < c->episode_returns().size(); ++j) {
      env::EpisodeStats e;
      e.episode_return = c->episode_returns()[j];
      e.length = c->episode_lengths()[j];
      e.cost = c->episode_costs()[j];
      e.success = c->episode_success()[j] != 0;
      e.scenario = static_cast<env::Scenario>(c->episode_scenario()[j]);
      episodes->Add(e);
    }
  }
}

}  // namespace locus::learner
