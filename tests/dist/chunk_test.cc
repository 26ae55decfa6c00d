// Trajectory chunks: an actor's rollout survives the trip through a chunk and the learner's
// concatenation, and every kind of malformed chunk is rejected with its reason.
#include "learner/dist/chunk.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "actor/chunk_writer.h"
#include "common/rng.h"
#include "idl/topics.h"
#include "tests/dist/test_buffers.h"

namespace locus::learner {
namespace {

using locus::testing::MakeBuffer;

ChunkExpectation Expect() {
  ChunkExpectation e;
  e.run_id = "run-a";
  e.steps = 4;
  e.agents = 2;
  e.actor_obs_size = 6;
  e.critic_obs_size = 7;
  e.embedding_dim = 3;
  e.actions = env::kNumActions;
  return e;
}

idl::TrajectoryChunk MakeChunk(uint32_t actor, int streams, uint64_t seed) {
  env::EpisodeStats ep;
  ep.scenario = env::Scenario::kAbsent;
  ep.length = 3;
  ep.cost = 2;
  ep.episode_return = -4;
  ep.success = true;
  idl::TrajectoryChunk c;
  actor::ToChunk(MakeBuffer(4, streams, seed), {ep}, actor::ChunkMeta{actor, "run-a", 0, 5}, &c);
  return c;
}

TEST(ChunkTest, ConvertsAndCombinesSideBySide) {
  const actor::RolloutBuffer a = MakeBuffer(4, 2, 1), b = MakeBuffer(4, 4, 2);
  idl::TrajectoryChunk ca, cb;
  actor::ToChunk(a, {}, actor::ChunkMeta{1, "run-a", 3, 5}, &ca);
  actor::ToChunk(b, {}, actor::ChunkMeta{2, "run-a", 0, 5}, &cb);
  EXPECT_EQ(ca.schema_version(), idl::kSchemaVersion);
  EXPECT_EQ(ca.chunk_seq(), 3u);
  EXPECT_FALSE(ValidateChunk(ca, Expect()).has_value());
  EXPECT_FALSE(ValidateChunk(cb, Expect()).has_value());
  EXPECT_EQ(ChunkEnvSteps(cb, 2), 8);
  actor::RolloutBuffer out;
  ScenarioSummary episodes;
  CombineChunks({&ca, &cb}, &out, &episodes);
  ASSERT_EQ(out.steps, 4);
  ASSERT_EQ(out.streams, 6);
  for (int t = 0; t < 4; ++t)
    for (int s = 0; s < 6; ++s) {
      const actor::RolloutBuffer& src = s < 2 ? a : b;
      const int ss = s < 2 ? s : s - 2;
      const size_t i = static_cast<size_t>(t) * 6 + s,
                   j = static_cast<size_t>(t) * src.streams + ss;
      EXPECT_EQ(out.taken[i], src.taken[j]);
      EXPECT_EQ(out.log_probs[i], src.log_probs[j]);
      EXPECT_EQ(out.next_values[i], src.next_values[j]);
      EXPECT_EQ(out.episode_end[i], src.episode_end[j]);
      EXPECT_EQ(out.terminal[i], src.terminal[j]);
      for (int k = 0; k < 6; ++k) EXPECT_EQ(out.actor_obs[i * 6 + k], src.actor_obs[j * 6 + k]);
      for (int k = 0; k < 7; ++k) EXPECT_EQ(out.critic_obs[i * 7 + k], src.critic_obs[j * 7 + k]);
      for (int k = 0; k < 3; ++k) EXPECT_EQ(out.embedding[i * 3 + k], src.embedding[j * 3 + k]);
      for (int k = 0; k < env::kNumActions; ++k)
        EXPECT_EQ(out.masks[i * env::kNumActions + k], src.masks[j * env::kNumActions + k]);
    }
  EXPECT_EQ(episodes.episodes, 0);
  idl::TrajectoryChunk with_episode = MakeChunk(3, 2, 3);
  CombineChunks({&with_episode}, &out, &episodes);
  EXPECT_EQ(episodes.episodes, 1);
  EXPECT_EQ(episodes.successes, 1);
  EXPECT_DOUBLE_EQ(episodes.total_return, -4.0);
}

TEST(ChunkTest, RejectsEveryKindOfDefectWithItsReason) {
  struct Case {
    const char* what;
    std::function<void(idl::TrajectoryChunk&)> spoil;
    ChunkReject reason;
  };
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<Case> cases = {
      {"unknown schema", [](auto& c) { c.schema_version(idl::kSchemaVersion + 1); },
       ChunkReject::kSchema},
      {"another run", [](auto& c) { c.run_id("run-b"); }, ChunkReject::kRunId},
      {"wrong steps", [](auto& c) { c.steps(5); }, ChunkReject::kShape},
      {"wrong obs size", [](auto& c) { c.actor_obs_size(5); }, ChunkReject::kShape},
      {"streams not a multiple of agents", [](auto& c) { c.streams(3); }, ChunkReject::kShape},
      {"short array", [](auto& c) { c.rewards().pop_back(); }, ChunkReject::kShape},
      {"huge streams", [](auto& c) { c.streams(1 << 20); }, ChunkReject::kShape},
      {"NaN reward", [nan](auto& c) { c.rewards()[3] = nan; }, ChunkReject::kNonFinite},
      {"Inf observation",
       [](auto& c) { c.critic_obs()[0] = std::numeric_limits<float>::infinity(); },
       ChunkReject::kNonFinite},
      {"positive log-prob", [](auto& c) { c.log_probs()[1] = 0.5f; }, ChunkReject::kNonFinite},
      {"masked action", [](auto& c) { c.taken()[2] = 1; }, ChunkReject::kInvalidAction},
      {"action out of range", [](auto& c) { c.taken()[2] = 11; }, ChunkReject::kInvalidAction},
      {"negative action", [](auto& c) { c.taken()[0] = -1; }, ChunkReject::kInvalidAction},
      {"mask not 0/1", [](auto& c) { c.masks()[0] = 7; }, ChunkReject::kInvalidAction},
      {"empty mask",
       [](auto& c) {
         for (int a = 0; a < env::kNumActions; ++a) c.masks()[a] = 0;
       },
       ChunkReject::kInvalidAction},
      {"terminal without episode end",
       [](auto& c) {
         c.terminal()[1] = 1;
         c.episode_end()[1] = 0;
       },
       ChunkReject::kBadFlags},
      {"flag not 0/1", [](auto& c) { c.episode_end()[0] = 2; }, ChunkReject::kBadFlags},
      {"ragged episode records", [](auto& c) { c.episode_lengths().push_back(3); },
       ChunkReject::kBadFlags},
      {"impossible scenario", [](auto& c) { c.episode_scenario()[0] = 9; }, ChunkReject::kBadFlags},
  };
  for (const Case& k : cases) {
    idl::TrajectoryChunk c = MakeChunk(1, 2, 4);
    ASSERT_FALSE(ValidateChunk(c, Expect()).has_value());
    k.spoil(c);
    const auto err = ValidateChunk(c, Expect());
    ASSERT_TRUE(err.has_value()) << k.what;
    EXPECT_EQ(err->reason, k.reason) << k.what << ": " << err->message;
    EXPECT_FALSE(err->message.empty());
  }
}

}  // namespace
}  // namespace locus::learner
