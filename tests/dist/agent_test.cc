// Live agents: the decision rule against the in-process greedy policy and the estimate head,
// malformed observations, and a simulated deployment: two locus-agent processes drive a team
// through full episodes, the test process playing the environment and talking to them only
// over DDS, with a weight update mid-run. The Bayesian searcher as a live agent (--policy bayes):
// each agent's part of the in-process searcher's joint action, refusals, and a team of
// locus-agent processes driving episodes over DDS.
#include "actor/agent.h"

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <set>

#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <gmock/gmock.h>
#include <google/protobuf/text_format.h>
#include <gtest/gtest.h>

#include "actor/model_factory.h"
#include "common/nn/losses.h"
#include "common/nn/model_io.h"
#include "common/rng.h"
#include "env/bayes_search.h"
#include "env/game.h"
#include "env/state.h"
#include "idl/dds.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "learner/eval/model_policy.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

namespace locus::actor {
namespace {

using namespace locus::testing;  // NOLINT
using namespace std::chrono_literals;
using ::testing::HasSubstr;

// A tiny model whose actor has the action and estimate heads; `flag_bias` pushes it to flag.
model::ModelFile TwoHeadModel(uint64_t seed, float flag_bias, int64_t version) {
  const config::LocusConfig config = learner::TinyConfig();
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  nn::PolicyNetSpec spec = bundle.actor->spec();
  spec.heads.push_back(nn::EstimateHead());
  auto actor = std::make_unique<nn::PolicyNet<float>>(spec);
  Rng rng(seed);
  actor->Init(rng);
  for (const auto& s : actor->slots())
    if (s.name == "head.action.bias")
      actor->params()[s.offset + env::kActionFlagUnreachable] += flag_bias;
  bundle.actor = std::move(actor);
  bundle.policy_version = version;
  model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = config;
  return file;
}

idl::Weights WeightsOf(const model::ModelFile& file) {
  idl::Weights w;
  w.schema_version(idl::kSchemaVersion);
  w.run_id("agent-test");
  w.policy_version(file.policy_version());
  const std::string bytes = nn::SerializeModelFile(file);
  w.model().assign(bytes.begin(), bytes.end());
  return w;
}

idl::AgentObservation Observe(const env::State& s, int agent, uint64_t decision, bool with_layout) {
  const env::Game& g = s.game();
  idl::AgentObservation o;
  o.team_id(0);
  o.agent_id(static_cast<uint32_t>(agent));
  o.schema_version(idl::kSchemaVersion);
  o.decision_id(decision);
  o.window(g.window());
  o.obs().resize(g.actor_obs_size());
  s.ObservationTensor(agent, o.obs());
  o.mask().resize(env::kNumActions);
  s.LegalActionMask(agent, o.mask());
  o.height(g.height());
  o.width(g.width());
  if (with_layout) {
    o.layout().resize(g.layout_size());
    s.LayoutTensor(o.layout());
  }
  return o;
}

// A problem where the searcher both walks and flags within its steps: 3 agents on 12 x 12.
config::LocusConfig BayesConfig() {
  auto config = ParseConfigText(
      "seed: 3 env { height: 12 width: 12 num_agents: 3 max_obstacles: 3 max_steps: 60 }", "bayes");
  EXPECT_TRUE(config.ok()) << config.status().ToString();
  return *config;
}

// What agent `agent`'s controller sends of the team: every cell, reading and mask; the map at
// the episode's first step.
idl::TeamObservation TeamObserve(const env::State& s, int agent, uint64_t episode,
                                 uint64_t decision) {
  const env::Game& g = s.game();
  const int n = g.num_agents();
  idl::TeamObservation o;
  o.team_id(0);
  o.agent_id(static_cast<uint32_t>(agent));
  o.schema_version(idl::kSchemaVersion);
  o.decision_id(decision);
  o.episode_id(episode);
  o.step(s.step());
  o.height(g.height());
  o.width(g.width());
  if (s.step() == 0) o.obstacles().assign(s.agents_map().begin(), s.agents_map().end());
  o.masks().resize(static_cast<size_t>(n) * env::kNumActions);
  for (int a = 0; a < n; ++a) {
    o.cell_x().push_back(s.agent_cell(a).x);
    o.cell_y().push_back(s.agent_cell(a).y);
    o.readings().push_back(s.last_reading(a));
    s.LegalActionMask(
        a, std::span<uint8_t>(o.masks()).subspan(a * env::kNumActions, env::kNumActions));
  }
  return o;
}

TEST(BayesAgentPolicyTest, EachAgentAnswersItsPartOfTheSearchersJointAction) {
  const config::LocusConfig config = BayesConfig();
  auto game = env::Game::Create(config.env());
  ASSERT_TRUE(game.ok());
  const int n = (*game)->num_agents();
  std::vector<std::unique_ptr<BayesAgentPolicy>> agents;
  for (int a = 0; a < n; ++a) {
    auto p = BayesAgentPolicy::Create(config);
    ASSERT_TRUE(p.ok()) << p.status().ToString();
    agents.push_back(std::move(*p));
  }
  env::State s(*game);
  env::BayesSearch reference;
  std::map<int, int> moves, flags, estimates;
  uint64_t decision = 0;
  for (uint64_t ep = 0; ep < 12; ++ep) {
    s.Reset(500 + ep);
    reference.Reset(s);
    while (!s.done()) {
      std::vector<int> expected(n), actions(n);
      reference.Act(s, expected);
      ++decision;
      for (int a = 0; a < n; ++a) {
        const idl::AgentAction got = agents[a]->Decide(TeamObserve(s, a, ep, decision));
        ASSERT_EQ(got.error(), "") << "episode " << ep << " step " << s.step();
        EXPECT_EQ(got.policy_version(), -1);
        EXPECT_EQ(got.decision_id(), decision);
        ASSERT_EQ(got.action(), expected[a])
            << "episode " << ep << " step " << s.step() << " agent " << a;
        actions[a] = got.action();
        if (got.action() < env::kNumMoves) ++moves[a];
        if (got.action() >= env::kActionFlagNoTarget) ++flags[a];
        if (got.action() == env::kActionFlagUnreachable) {
          double x = 0, y = 0;
          ASSERT_EQ(got.has_estimate(), reference.belief().PocketMean(&x, &y));
          if (got.has_estimate()) {
            EXPECT_DOUBLE_EQ(got.estimate_x_m(), x * config.env().cell_size_m());
            EXPECT_DOUBLE_EQ(got.estimate_y_m(), y * config.env().cell_size_m());
            ++estimates[a];
          }
        }
      }
      s.ApplyActions(actions);
    }
  }
  // The episodes exercised both walking and flagging, and the unreachable estimate.
  int moved = 0, flagged = 0, estimated = 0;
  for (int a = 0; a < n; ++a) moved += moves[a], flagged += flags[a], estimated += estimates[a];
  EXPECT_GT(moved, 0);
  EXPECT_GT(flagged, 0);
  EXPECT_GT(estimated, 0);
}

TEST(BayesAgentPolicyTest, RefusesMalformedTeamObservationsWithTheReasonAndKeepsItsPosterior) {
  const config::LocusConfig config = BayesConfig();
  auto game = env::Game::Create(config.env());
  ASSERT_TRUE(game.ok());
  auto policy = BayesAgentPolicy::Create(config);
  ASSERT_TRUE(policy.ok());
  // A board where the searcher is still searching after 3 steps.
  uint64_t seed = 41;
  for (;; ++seed) {
    ASSERT_LT(seed, 141u) << "no board of 100 keeps the searcher busy for 3 steps";
    env::State t(*game);
    t.Reset(seed);
    env::BayesSearch b;
    b.Reset(t);
    std::vector<int> actions(3);
    for (int step = 0; step < 3 && !t.done(); ++step) {
      b.Act(t, actions);
      t.ApplyActions(actions);
    }
    if (!t.done()) break;
  }
  env::State s(*game);
  s.Reset(seed);
  const auto refused = [&](idl::TeamObservation o) {
    const idl::AgentAction a = (*policy)->Decide(o);
    EXPECT_EQ(a.action(), -1);
    return a.error();
  };
  idl::TeamObservation o = TeamObserve(s, 0, 1, 1);
  o.obstacles().clear();
  EXPECT_THAT(refused(o), HasSubstr("starts without its obstacles map"));
  o = TeamObserve(s, 0, 1, 1);
  o.agent_id(3);
  EXPECT_THAT(refused(o), HasSubstr("agent_id 3 (the team has 3 agents)"));
  o = TeamObserve(s, 0, 1, 1);
  o.width(11);
  EXPECT_THAT(refused(o), HasSubstr("area 12 x 11"));
  o = TeamObserve(s, 0, 1, 1);
  o.readings().pop_back();
  EXPECT_THAT(refused(o), HasSubstr("readings has 2 entries, 3 needed"));
  o = TeamObserve(s, 0, 1, 1);
  o.cell_x()[1] = 12;
  EXPECT_THAT(refused(o), HasSubstr("agent 1's cell (12,"));
  o = TeamObserve(s, 0, 1, 1);
  o.readings()[2] = -5;
  EXPECT_THAT(refused(o), HasSubstr("agent 2's reading -5 is negative"));
  o = TeamObserve(s, 0, 1, 1);
  o.masks()[4] = 2;
  EXPECT_THAT(refused(o), HasSubstr("not 0 or 1"));
  o = TeamObserve(s, 0, 1, 1);
  std::fill_n(o.masks().begin() + env::kNumActions, env::kNumActions, 0);
  EXPECT_THAT(refused(o), HasSubstr("agent 1's allows no action"));
  o = TeamObserve(s, 0, 1, 1);
  o.obstacles()[0] = 7;
  EXPECT_THAT(refused(o), HasSubstr("obstacles entries must be 0 or 1"));
  o = TeamObserve(s, 0, 1, 1);
  o.schema_version(99);
  EXPECT_THAT(refused(o), HasSubstr("schema_version 99"));
  // After the refusals, the episode is decided as the in-process searcher decides it; then a
  // step back, or another map, within the episode is refused and changes nothing.
  env::BayesSearch reference;
  reference.Reset(s);
  for (int step = 0; step < 3 && !s.done(); ++step) {
    std::vector<int> expected(3), actions(3);
    reference.Act(s, expected);
    for (int a = 0; a < 3; ++a) {
      const idl::AgentAction got = (*policy)->Decide(TeamObserve(s, a, 1, 10 + step));
      ASSERT_EQ(got.error(), "");
      ASSERT_EQ(got.action(), expected[a]);
      actions[a] = got.action();
    }
    s.ApplyActions(actions);
  }
  ASSERT_FALSE(s.done());
  o = TeamObserve(s, 0, 1, 20);
  o.step(1);
  EXPECT_THAT(refused(o), HasSubstr("step 1 after step 2 of episode 1"));
  o = TeamObserve(s, 0, 1, 20);
  o.obstacles().assign(s.agents_map().begin(), s.agents_map().end());
  o.obstacles()[o.obstacles()[0] ? 1 : 0] ^= 1;
  EXPECT_THAT(refused(o), HasSubstr("the obstacles map changed within episode 1"));
  std::vector<int> expected(3);
  reference.Act(s, expected);
  for (int a = 0; a < 3; ++a)
    EXPECT_EQ((*policy)->Decide(TeamObserve(s, a, 1, 21)).action(), expected[a]);
}

TEST(AgentPolicyTest, DecidesLikeTheInProcessGreedyPolicyAndEstimatesWithItsHead) {
  const model::ModelFile file = TwoHeadModel(5, 0.0f, 3);
  AgentPolicy policy;
  ASSERT_TRUE(policy.Load(WeightsOf(file)).ok());
  EXPECT_EQ(policy.version(), 3);
  EXPECT_TRUE(policy.has_estimate_head());
  auto bundle = nn::ModelBundle::FromFile(file, "test");
  ASSERT_TRUE(bundle.ok());
  learner::GreedyModelPolicy greedy(&*bundle);
  auto game = env::Game::Create(learner::TinyConfig().env());
  env::State s(*game);
  int compared = 0;
  for (uint64_t ep = 0; ep < 5; ++ep) {
    s.Reset(ep);
    greedy.BeginEpisode(s);
    std::vector<float> layout((*game)->layout_size());
    s.LayoutTensor(layout);
    const float* emb = bundle->encoder->Forward(layout.data(), 1);
    const std::vector<float> embedding(emb, emb + bundle->actor->spec().embedding_dim);
    while (!s.done()) {
      std::vector<int> expected(s.num_agents()), actions(s.num_agents());
      greedy.Act(s, expected);
      for (int a = 0; a < s.num_agents(); ++a) {
        idl::AgentObservation o = Observe(s, a, compared, s.step() == 0);
        o.estimate_requested(true);
        idl::AgentAction act = policy.Decide(o);
        ASSERT_EQ(act.error(), "");
        EXPECT_EQ(act.action(), expected[a]);
        actions[a] = act.action();
        ASSERT_TRUE(act.has_estimate());
        // The estimate head's output, as a fraction of the area, in metres.
        bundle->actor->Forward(o.obs().data(), embedding.data(), 1);
        const float* e = bundle->actor->head_output(bundle->actor->head_index("estimate"));
        const config::LocusConfig tiny = learner::TinyConfig();
        const auto& env_cfg = tiny.env();
        EXPECT_NEAR(act.estimate_x_m(), e[0] * env_cfg.width() * env_cfg.cell_size_m(), 1e-3);
        EXPECT_NEAR(act.estimate_y_m(), e[1] * env_cfg.height() * env_cfg.cell_size_m(), 1e-3);
        ++compared;
      }
      s.ApplyActions(actions);
    }
  }
  EXPECT_GT(compared, 20);
}

// A deployed model whose estimate comes from a separate network (fit-estimator's choice when one
// of its own localizes best): the agent acts with the actor and estimates with the estimator.
TEST(AgentPolicyTest, EstimatesWithASeparateEstimatorWhenTheModelHasOne) {
  const config::LocusConfig config = learner::TinyConfig();
  nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
  nn::PolicyNetSpec spec = bundle.actor->spec();
  spec.heads = {nn::EstimateHead()};
  bundle.estimator = std::make_unique<nn::PolicyNet<float>>(spec);
  Rng rng(9);
  bundle.estimator->Init(rng);
  bundle.policy_version = 4;
  model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = config;
  AgentPolicy policy;
  ASSERT_TRUE(policy.Load(WeightsOf(file)).ok());
  EXPECT_TRUE(policy.has_estimate_head());
  auto game = env::Game::Create(config.env());
  env::State s(*game);
  s.Reset(1);
  std::vector<float> layout((*game)->layout_size());
  s.LayoutTensor(layout);
  const float* emb = bundle.encoder->Forward(layout.data(), 1);
  const std::vector<float> embedding(emb, emb + bundle.actor->spec().embedding_dim);
  idl::AgentObservation o = Observe(s, 0, 0, true);
  o.estimate_requested(true);
  const idl::AgentAction act = policy.Decide(o);
  ASSERT_EQ(act.error(), "");
  ASSERT_TRUE(act.has_estimate());
  bundle.estimator->Forward(o.obs().data(), embedding.data(), 1);
  const float* e = bundle.estimator->head_output(0);
  const auto& env_cfg = config.env();
  EXPECT_NEAR(act.estimate_x_m(), e[0] * env_cfg.width() * env_cfg.cell_size_m(), 1e-3);
  EXPECT_NEAR(act.estimate_y_m(), e[1] * env_cfg.height() * env_cfg.cell_size_m(), 1e-3);
  // The action is still the actor's.
  bundle.actor->Forward(o.obs().data(), embedding.data(), 1);
  EXPECT_EQ(act.action(),
            nn::MaskedArgmax(bundle.actor->head_output(0), o.mask().data(), env::kNumActions));
}

TEST(AgentPolicyTest, RefusesMalformedObservationsWithTheReason) {
  AgentPolicy policy;
  auto game = env::Game::Create(learner::TinyConfig().env());
  env::State s(*game);
  s.Reset(1);
  EXPECT_THAT(policy.Decide(Observe(s, 0, 0, true)).error(), HasSubstr("no weights yet"));
  ASSERT_TRUE(policy.Load(WeightsOf(TwoHeadModel(5, 0.0f, 1))).ok());
  struct Case {
    std::function<void(idl::AgentObservation&)> spoil;
    std::string reason;
  };
  const std::vector<Case> cases = {
      {[](auto& o) { o.window(7); }, "window 7"},
      {[](auto& o) { o.obs().pop_back(); }, "obs has"},
      {[](auto& o) { o.obs()[3] = std::nanf(""); }, "obs[3] is not finite"},
      {[](auto& o) { o.mask().assign(env::kNumActions, 0); }, "allows no action"},
      {[](auto& o) { o.mask()[0] = 9; }, "0 or 1"},
      {[](auto& o) { o.layout().resize(3); }, "layout"},
      {[](auto& o) { o.layout().clear(); }, "no layout yet"},
      {[](auto& o) { o.schema_version(99); }, "schema_version 99"},
  };
  for (const Case& c : cases) {
    idl::AgentObservation o = Observe(s, 0, 0, true);
    c.spoil(o);
    const idl::AgentAction a = policy.Decide(o);
    EXPECT_EQ(a.action(), -1);
    EXPECT_THAT(a.error(), HasSubstr(c.reason));
  }
  // Invalid weights are refused and the policy kept.
  idl::Weights bad = WeightsOf(TwoHeadModel(6, 0.0f, 9));
  bad.model().resize(100);
  EXPECT_FALSE(policy.Load(bad).ok());
  EXPECT_EQ(policy.version(), 1);
}

// The deployment: the test is the environment (and the weight source); the agents are processes.
TEST(AgentDeploymentTest, AgentsDriveFullEpisodesOverDdsAndSwapWeightsBetweenDecisions) {
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_agent_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string domain = std::to_string(TestDomain());
  const config::LocusConfig config = learner::TinyConfig();
  const int n = config.env().num_agents();
  std::vector<Child> agents;
  for (int a = 0; a < n; ++a)
    agents.push_back(Spawn({LOCUS_AGENT_BIN, "--agent-id", std::to_string(a), "--domain", domain},
                           dir, "agent" + std::to_string(a)));
  // The agents have no --run: they take the weights of the domain's only run, the test's.
  dds::TransportOptions opt;
  opt.domain = TestDomain();
  opt.run = "agents-test";
  auto p = dds::Participant::Create(opt);
  ASSERT_TRUE(p.ok());
  auto wt = (*p)->Topic<idl::WeightsPubSubType>(idl::kWeightsTopic);
  auto ot = (*p)->Topic<idl::AgentObservationPubSubType>(idl::kAgentObservationTopic);
  auto at = (*p)->Topic<idl::AgentActionPubSubType>(idl::kAgentActionTopic);
  auto wwriter = (*p)->Writer(*wt, dds::kWeightsWriterProfile);
  auto owriter = (*p)->Writer(*ot, dds::kAgentWriterProfile);
  auto areader = (*p)->Reader(*at, dds::kAgentReaderProfile);
  ASSERT_TRUE(wwriter.ok() && owriter.ok() && areader.ok());
  // Version 1 moves around; version 2 always flags "unreachable" (so estimates are produced).
  std::map<int64_t, model::ModelFile> files = {{1, TwoHeadModel(11, 0.0f, 1)},
                                               {2, TwoHeadModel(12, 100.0f, 2)}};
  std::map<int64_t, nn::ModelBundle> bundles;
  for (auto& [v, f] : files)
    bundles.emplace(v, std::move(nn::ModelBundle::FromFile(f, "test")).value());
  idl::Weights w1 = WeightsOf(files[1]);
  ASSERT_TRUE((*wwriter)->write(&w1));
  ASSERT_TRUE(dds::WaitUntil(
      [&] { return dds::MatchedReaders(*owriter) >= n && dds::MatchedWriters(*areader) >= n; },
      30s));
  for (int a = 0; a < n; ++a)
    ASSERT_TRUE(WaitFor(
        [&] {
          return Slurp(dir / ("agent" + std::to_string(a) + ".err")).find("policy v1") !=
                 std::string::npos;
        },
        30s))
        << "agent " << a << " never got the weights";

  auto game = env::Game::Create(config.env());
  env::State s(*game);
  uint64_t decision = 0;
  int64_t swapped_at = -1, estimates = 0, episodes = 0, v2_decisions = 0;
  idl::AgentAction act;
  dds::fdds::SampleInfo info;
  for (uint64_t ep = 0; ep < 6; ++ep, ++episodes) {
    s.Reset(100 + ep);
    std::map<int64_t, learner::GreedyModelPolicy> greedy;
    for (auto& [v, b] : bundles) greedy.emplace(v, learner::GreedyModelPolicy(&b));
    for (auto& [v, g] : greedy) g.BeginEpisode(s);
    while (!s.done()) {
      if (ep == 3 && swapped_at < 0) {  // the weight update, mid-run
        idl::Weights w2 = WeightsOf(files[2]);
        ASSERT_TRUE((*wwriter)->write(&w2));
        swapped_at = static_cast<int64_t>(decision);
      }
      ++decision;
      for (int a = 0; a < n; ++a) {
        idl::AgentObservation o = Observe(s, a, decision, true);
        ASSERT_TRUE((*owriter)->write(&o));
      }
      std::map<uint32_t, idl::AgentAction> got;
      ASSERT_TRUE(WaitFor(
          [&] {
            while ((*areader)->take_next_sample(&act, &info) == ReturnCode_t::RETCODE_OK)
              if (info.valid_data && act.decision_id() == decision) got[act.agent_id()] = act;
            return static_cast<int>(got.size()) == n;
          },
          10s))
          << "decision " << decision << ": " << got.size() << " of " << n << " answers";
      std::vector<int> actions(n);
      for (auto& [id, a] : got) {
        ASSERT_EQ(a.error(), "");
        ASSERT_TRUE(bundles.count(a.policy_version())) << a.policy_version();
        std::vector<int> expected(n);
        greedy.at(a.policy_version()).Act(s, expected);
        EXPECT_EQ(a.action(), expected[id]) << "decision " << decision << " agent " << id;
        actions[id] = a.action();
        if (a.policy_version() == 2) ++v2_decisions;
        if (a.action() == env::kActionFlagUnreachable) {
          EXPECT_TRUE(a.has_estimate());
          EXPECT_TRUE(std::isfinite(a.estimate_x_m()) && std::isfinite(a.estimate_y_m()));
          ++estimates;
        }
      }
      s.ApplyActions(actions);
    }
  }
  EXPECT_GT(v2_decisions, 0) << "the agents never used the new weights";
  EXPECT_GT(estimates, 0) << "no estimate when the team flagged unreachable";
  for (Child& c : agents) {
    kill(c.pid, SIGTERM);
    EXPECT_EQ(Wait(c, 20s), 0) << Slurp(c.err);
  }
  EXPECT_THAT(Slurp(dir / "agent0.err"), HasSubstr("policy v2"));
  fs::remove_all(dir);
}

TEST(WeightServerTest, ServesAFixedModelToLateJoinersAndRefusesACorruptOne) {
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_serve_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const model::ModelFile file = TwoHeadModel(21, 0.0f, 17);
  ASSERT_TRUE(nn::WriteModelFile((dir / "deployed.pb").string(), file).ok());
  const std::string domain = std::to_string(TestDomain());
  Child server = Spawn({LOCUS_LEARNER_BIN, "serve-weights", "--model",
                        (dir / "deployed.pb").string(), "--domain", domain},
                       dir, "serve");
  ASSERT_TRUE(
      WaitFor([&] { return Slurp(server.err).find("on locus/weights") != std::string::npos; }, 30s))
      << Slurp(server.err);
  // A reader that joins afterwards gets the model at once, in the server's run.
  dds::TransportOptions opt;
  opt.domain = TestDomain();
  opt.run = "serve-deployed";
  auto p = dds::Participant::Create(opt);
  ASSERT_TRUE(p.ok());
  auto wt = (*p)->Topic<idl::WeightsPubSubType>(idl::kWeightsTopic);
  auto reader = (*p)->Reader(*wt, dds::kWeightsReaderProfile);
  ASSERT_TRUE(reader.ok());
  idl::Weights w;
  dds::fdds::SampleInfo info;
  ASSERT_TRUE(WaitFor(
      [&] {
        return (*reader)->take_next_sample(&w, &info) == ReturnCode_t::RETCODE_OK &&
               info.valid_data;
      },
      30s));
  EXPECT_EQ(w.run_id(), "serve:deployed.pb");
  EXPECT_EQ(w.policy_version(), 17);
  AgentPolicy policy;
  ASSERT_TRUE(policy.Load(w).ok());
  EXPECT_TRUE(policy.has_estimate_head());
  // The server holds no reader of chunks or heartbeats: writers of both, made after its
  // weights arrived (so discovery with it is done), match nothing within 3 s.
  auto tt = (*p)->Topic<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic);
  auto ht = (*p)->Topic<idl::v2::ActorHeartbeatPubSubType>(idl::kActorStatusTopic);
  auto chunks = (*p)->Writer(*tt, dds::kTrajectoryWriterProfile);
  auto beats = (*p)->Writer(*ht, dds::kHeartbeatWriterProfile);
  ASSERT_TRUE(chunks.ok() && beats.ok());
  EXPECT_FALSE(dds::WaitUntil(
      [&] { return dds::MatchedReaders(*chunks) + dds::MatchedReaders(*beats) > 0; }, 3s));
  kill(server.pid, SIGTERM);
  EXPECT_EQ(Wait(server, 20s), 0) << Slurp(server.err);
  // A corrupt model is refused with the reason; nothing is served.
  std::string bytes = Slurp(dir / "deployed.pb");
  bytes[bytes.size() / 2] ^= 0x55;
  ASSERT_TRUE(WriteFileAtomic((dir / "corrupt.pb").string(), bytes).ok());
  Child bad = Spawn({LOCUS_LEARNER_BIN, "serve-weights", "--model", (dir / "corrupt.pb").string(),
                     "--domain", domain},
                    dir, "bad");
  EXPECT_EQ(Wait(bad, 30s), 2);
  EXPECT_THAT(Slurp(bad.err), HasSubstr("corrupt.pb"));
  fs::remove_all(dir);
}

// A team of locus-agent --policy bayes processes plays full episodes over DDS: every answer is
// the in-process searcher's, and a malformed observation is answered with its reason.
TEST(AgentDeploymentTest, BayesAgentsDriveFullEpisodesOverDds) {
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_bayes_agent_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const config::LocusConfig config = BayesConfig();
  std::string text;
  ASSERT_TRUE(google::protobuf::TextFormat::PrintToString(config, &text));
  const fs::path config_path = dir / "bayes.textproto";
  { std::ofstream(config_path) << text; }
  const std::string domain = std::to_string(TestDomain());
  const int n = config.env().num_agents();
  std::vector<Child> agents;
  for (int a = 0; a < n; ++a)
    agents.push_back(Spawn({LOCUS_AGENT_BIN, "--agent-id", std::to_string(a), "--domain", domain,
                            "--policy", "bayes", "--config", config_path.string()},
                           dir, "agent" + std::to_string(a)));
  dds::TransportOptions opt;
  opt.domain = TestDomain();
  auto p = dds::Participant::Create(opt);
  ASSERT_TRUE(p.ok());
  auto ot = (*p)->Topic<idl::TeamObservationPubSubType>(idl::kTeamObservationTopic);
  auto at = (*p)->Topic<idl::AgentActionPubSubType>(idl::kAgentActionTopic);
  auto owriter = (*p)->Writer(*ot, dds::kAgentWriterProfile);
  auto areader = (*p)->Reader(*at, dds::kAgentReaderProfile);
  ASSERT_TRUE(owriter.ok() && areader.ok());
  ASSERT_TRUE(dds::WaitUntil(
      [&] { return dds::MatchedReaders(*owriter) >= n && dds::MatchedWriters(*areader) >= n; },
      30s));
  auto game = env::Game::Create(config.env());
  env::State s(*game);
  env::BayesSearch reference;
  idl::AgentAction act;
  dds::fdds::SampleInfo info;
  // Our writer matching an agent's reader does not mean that reader has matched our writer (a
  // sample sent before it has is lost to it): until every agent has answered, send each a
  // sample of an unknown schema, which it refuses without touching its posterior.
  {
    std::set<uint32_t> answered;
    uint64_t ping = 1'000'000;
    ASSERT_TRUE(WaitFor(
        [&] {
          if (ping++ % 10 == 0)  // every 10th poll: 200 ms
            for (int a = 0; a < n; ++a) {
              idl::TeamObservation o;
              o.agent_id(static_cast<uint32_t>(a));
              o.schema_version(0);
              o.decision_id(ping);
              (*owriter)->write(&o);
            }
          while ((*areader)->take_next_sample(&act, &info) == ReturnCode_t::RETCODE_OK)
            if (info.valid_data && act.action() == -1) answered.insert(act.agent_id());
          return static_cast<int>(answered.size()) == n;
        },
        30s))
        << answered.size() << " of " << n << " agents answered";
  }
  uint64_t decision = 0;
  const auto answers = [&](uint64_t id) {
    std::map<uint32_t, idl::AgentAction> got;
    EXPECT_TRUE(WaitFor(
        [&] {
          while ((*areader)->take_next_sample(&act, &info) == ReturnCode_t::RETCODE_OK)
            if (info.valid_data && act.decision_id() == id) got[act.agent_id()] = act;
          return static_cast<int>(got.size()) == n;
        },
        10s))
        << "decision " << id << ": " << got.size() << " of " << n << " answers";
    return got;
  };
  int successes = 0;
  for (uint64_t ep = 0; ep < 4; ++ep) {
    s.Reset(700 + ep);
    reference.Reset(s);
    while (!s.done()) {
      ++decision;
      for (int a = 0; a < n; ++a) {
        idl::TeamObservation o = TeamObserve(s, a, ep, decision);
        ASSERT_TRUE((*owriter)->write(&o));
      }
      std::vector<int> expected(n), actions(n);
      reference.Act(s, expected);
      std::map<uint32_t, idl::AgentAction> got = answers(decision);
      ASSERT_EQ(static_cast<int>(got.size()), n);
      for (auto& [id, a] : got) {
        ASSERT_EQ(a.error(), "");
        EXPECT_EQ(a.action(), expected[id]) << "decision " << decision << " agent " << id;
        actions[id] = a.action();
      }
      s.ApplyActions(actions);
    }
    successes += s.success();
  }
  EXPECT_GT(successes, 0);
  // A hostile sample: refused with the reason; the agent goes on serving.
  idl::TeamObservation bad = TeamObserve(s, 0, 99, ++decision);
  bad.readings().clear();
  ASSERT_TRUE((*owriter)->write(&bad));
  std::map<uint32_t, idl::AgentAction> got;
  ASSERT_TRUE(WaitFor(
      [&] {
        while ((*areader)->take_next_sample(&act, &info) == ReturnCode_t::RETCODE_OK)
          if (info.valid_data && act.decision_id() == decision) got[act.agent_id()] = act;
        return got.count(0) > 0;
      },
      10s));
  EXPECT_EQ(got[0].action(), -1);
  EXPECT_THAT(got[0].error(), HasSubstr("readings has 0 entries"));
  for (Child& c : agents) {
    kill(c.pid, SIGTERM);
    EXPECT_EQ(Wait(c, 20s), 0) << Slurp(c.err);
  }
  EXPECT_THAT(Slurp(dir / "agent0.err"), HasSubstr("the Bayesian searcher"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace locus::actor
