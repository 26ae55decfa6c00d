#include "actor/chunk_writer.h"

#include "idl/topics.h"

namespace locus::actor {

void ToChunk(const RolloutBuffer& b, const std::vector<env::EpisodeStats>& episodes,
             const ChunkMeta& meta, idl::TrajectoryChunk* c) {
  c->actor_id(meta.actor_id);
  c->schema_version(idl::kSchemaVersion);
  c->run_id(meta.run_id);
  c->chunk_seq(meta.chunk_seq);
  c->policy_version(meta.policy_version);
  c->steps(b.steps);
  c->streams(b.streams);
  c->actor_obs_size(b.actor_obs_size);
  c->critic_obs_size(b.critic_obs_size);
  c->embedding_dim(b.embedding_dim);
  c->actions(b.actions);
  c->actor_obs(b.actor_obs);
  c->critic_obs(b.critic_obs);
  c->embedding(b.embedding);
  c->masks(b.masks);
  c->taken(b.taken);
  c->log_probs(b.log_probs);
  c->values(b.values);
  c->rewards(b.rewards);
  c->next_values(b.next_values);
  c->terminal(b.terminal);
  c->episode_end(b.episode_end);
  auto& ret = c->episode_returns();
  auto& len = c->episode_lengths();
  auto& cost = c->episode_costs();
  auto& ok = c->episode_success();
  auto& scen = c->episode_scenario();
  ret.clear(), len.clear(), cost.clear(), ok.clear(), scen.clear();
  for (const env::EpisodeStats& e : episodes) {
    ret.push_back(static_cast<float>(e.episode_return));
    len.push_back(e.length);
    cost.push_back(static_cast<int32_t>(e.cost));
    ok.push_back(e.success ? 1 : 0);
    scen.push_back(static_cast<uint8_t>(e.scenario));
  }
}

}  // namespace locus::actor
