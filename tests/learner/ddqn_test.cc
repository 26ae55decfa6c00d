// The DDQN baseline (learner/ddqn_policy.h, learner/ddqn.h): the joint action code, the masked
// joint argmax, the team observation, the network's size per team size, the double-DQN target,
// and a tiny training run whose policy file plays through Evaluate, with clear refusals.
#include "learner/ddqn/ddqn.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "common/rng.h"
#include "env/game.h"
#include "env/state.h"
#include "learner/eval/ddqn_policy.h"
#include "learner/eval/evaluate.h"
#include "learner/training/run_dir.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

TEST(DdqnTest, JointActionsEncodeAgentZeroAsTheLowDigitAndRoundTrip) {
  EXPECT_EQ(JointActionCount(1), 11);
  EXPECT_EQ(JointActionCount(4), 14641);
  const std::vector<int> a = {3, 5};
  EXPECT_EQ(EncodeJointAction(a), 3 + 5 * 11);
  std::vector<int> back(3);
  for (int64_t j = 0; j < JointActionCount(3); ++j) {
    DecodeJointAction(j, back);
    ASSERT_EQ(EncodeJointAction(back), j);
    for (int x : back) ASSERT_TRUE(x >= 0 && x < 11);
  }
}

TEST(DdqnTest, MaskedJointArgmaxIsTheBestJointActionWhoseEveryPartIsLegal) {
  Rng rng(3);
  const int agents = 3;
  std::vector<float> q(JointActionCount(agents));
  std::vector<uint8_t> masks(agents * 11);
  std::vector<int> parts(agents);
  for (int trial = 0; trial < 20; ++trial) {
    for (float& v : q) v = static_cast<float>(rng.Uniform(-1, 1));
    for (uint8_t& m : masks) m = rng.Bernoulli(0.5) ? 1 : 0;
    for (int i = 0; i < agents; ++i) masks[i * 11 + 8] = 1;  // idle is always legal
    int64_t want = -1;
    for (int64_t j = 0; j < static_cast<int64_t>(q.size()); ++j) {
      DecodeJointAction(j, parts);
      bool legal = true;
      for (int i = 0; i < agents; ++i) legal = legal && masks[i * 11 + parts[i]];
      if (legal && (want < 0 || q[j] > q[want])) want = j;
    }
    ASSERT_EQ(MaskedJointArgmax(q, masks, agents), want) << "trial " << trial;
  }
  // Of equal maxima the lowest legal index wins, as in a scan: here 8 + 11 x 8 + 121 x 8 with
  // agent 0 allowed idle alone, agent 1 idle and 9, agent 2 everything but 0..7.
  std::fill(q.begin(), q.end(), 1.0f);
  std::fill(masks.begin(), masks.end(), 0);
  masks[8] = 1;
  masks[11 + 8] = masks[11 + 9] = 1;
  for (int a = 8; a < 11; ++a) masks[22 + a] = 1;
  EXPECT_EQ(MaskedJointArgmax(q, masks, agents), 8 + 11 * 8 + 121 * 8);
  q[8 + 11 * 9 + 121 * 10] = 2.0f;
  EXPECT_EQ(MaskedJointArgmax(q, masks, agents), 8 + 11 * 9 + 121 * 10);
  q[9 + 11 * 9 + 121 * 10] = 3.0f;  // agent 0's 9 is illegal
  EXPECT_EQ(MaskedJointArgmax(q, masks, agents), 8 + 11 * 9 + 121 * 10);
}

TEST(DdqnTest, TheTeamObservationIsAgentZerosMapsAndEveryAgentsLocation) {
  config::LocusConfig config = TinyConfig();
  config.mutable_env()->set_num_agents(3);
  auto game = env::Game::Create(config.env());
  ASSERT_TRUE(game.ok());
  env::State state(*game);
  state.Reset(11);
  const int n = (*game)->window(), nn = n * n, agents = 3;
  std::vector<float> out(CentralChannels(agents) * nn), scratch;
  CentralObservation(state, out, scratch);
  std::vector<float> obs((*game)->actor_obs_size());
  state.ObservationTensor(0, obs);
  for (int k = 0; k < 7 * nn; ++k) ASSERT_EQ(out[k], obs[2 * nn + k]) << k;
  const env::Cell c0 = state.agent_cell(0);
  for (int i = 0; i < agents; ++i) {
    state.ObservationTensor(i, obs);
    const float* local = out.data() + (7 + 2 * i) * nn;
    for (int k = 0; k < nn; ++k) ASSERT_EQ(local[nn + k], obs[nn + k]) << "loc_global of " << i;
    const env::Cell c = state.agent_cell(i);
    const int a = c.y - c0.y + n / 2, b = c.x - c0.x + n / 2;
    float sum = 0;
    for (int k = 0; k < nn; ++k) sum += local[k];
    if (a >= 0 && a < n && b >= 0 && b < n) {
      EXPECT_EQ(local[a * n + b], 1.0f) << "agent " << i;
      EXPECT_EQ(sum, 1.0f);
    } else {
      EXPECT_EQ(sum, 0.0f);
    }
  }
  EXPECT_EQ(out[(7 + 0) * nn + (n / 2) * n + n / 2], 1.0f);  // agent 0 at the window's centre
}

TEST(DdqnTest, TheNetworkScoresEveryJointActionAndGrowsWithTheTeam) {
  config::LocusConfig config;  // the SPEC problem
  int64_t last = 0;
  for (int agents = 2; agents <= 5; ++agents) {
    config.mutable_env()->set_num_agents(agents);
    auto spec = DdqnNetSpec(config);
    ASSERT_TRUE(spec.ok()) << spec.status().ToString();
    EXPECT_EQ(spec->in_channels, 2 * agents + 7);
    EXPECT_EQ(spec->embedding_dim, 0);
    EXPECT_EQ(spec->heads.at(0).outputs, JointActionCount(agents));
    EXPECT_EQ(spec->hidden, (std::vector<int>{512, 48}));
    EXPECT_GT(spec->ParamCount(), last);
    last = spec->ParamCount();
  }
  EXPECT_GT(last, 7'800'000);  // N = 5: 161,051 x 49 in the head alone
  config.mutable_env()->set_num_agents(6);
  auto six = DdqnNetSpec(config);
  ASSERT_FALSE(six.ok());
  EXPECT_THAT(six.status().message(), HasSubstr("env.num_agents = 6"));
}

TEST(DdqnTest, TheDoubleTargetTakesTheOnlineArgmaxOverLegalActionsAndTheTargetsValue) {
  // One agent (11 joint actions), two transitions.
  std::vector<float> online(22, 0.0f), target(22, 0.0f);
  online[0 * 11 + 2] = 5.0f;  // the best, but illegal in s'
  online[0 * 11 + 4] = 3.0f;  // the best legal one
  target[0 * 11 + 4] = 10.0f;
  target[0 * 11 + 2] = 100.0f;
  std::vector<uint8_t> masks(22, 1);
  masks[2] = 0;
  const std::vector<float> rewards = {1.0f, -2.0f};
  const std::vector<uint8_t> terminal = {0, 1};
  std::vector<float> out(2);
  int asked = 0;
  DoubleQTargets(
      online,
      [&](size_t b, int64_t a) {
        ++asked;
        return target[b * 11 + a];
      },
      masks, rewards, terminal, 0.5, 1, out);
  EXPECT_EQ(asked, 1);  // the terminal transition needs no target value
  EXPECT_FLOAT_EQ(out[0], 1.0f + 0.5f * 10.0f);
  EXPECT_FLOAT_EQ(out[1], -2.0f);  // terminal: no bootstrap
}

TEST(DdqnTest, TheHeadReadOneActionAtATimeGivesTheDenseValuesAndGradients) {
  // The update's sparse path (ForwardTrunk, QHeadRows, BackwardTrunk) against the dense one
  // (Forward, a one-hot gradient over all 11^N outputs, Backward), on a 2-agent network.
  config::LocusConfig config = TinyConfig();
  config.mutable_env()->set_num_agents(2);
  config.mutable_ddqn()->mutable_net()->add_hidden(24);
  config.mutable_ddqn()->mutable_net()->add_hidden(12);
  auto spec = DdqnNetSpec(config);
  ASSERT_TRUE(spec.ok()) << spec.status().ToString();
  nn::PolicyNet<float> dense(*spec), sparse(*spec);
  Rng rng(5);
  dense.Init(rng);
  for (size_t k = 0; k < dense.params().size(); k += 7)  // a head bias that is not all zeros
    dense.params()[k] += static_cast<float>(rng.Uniform(-0.1, 0.1));
  std::copy(dense.params().begin(), dense.params().end(), sparse.params().begin());
  const int batch = 5, actions = static_cast<int>(JointActionCount(2));
  std::vector<float> obs(static_cast<size_t>(batch) * dense.obs_size());
  for (float& v : obs) v = static_cast<float>(rng.Uniform(0, 1));
  const std::vector<int64_t> chosen = {0, 120, 37, 37, 64};  // a repeated action adds up
  const std::vector<float> g = {0.5f, -1.0f, 0.25f, 2.0f, -0.75f};

  dense.Forward(obs.data(), nullptr, batch);
  std::vector<float> d_q(static_cast<size_t>(batch) * actions, 0.0f);
  for (int b = 0; b < batch; ++b) d_q[b * actions + chosen[b]] = g[b];
  dense.ZeroGrad();
  const float* heads[1] = {d_q.data()};
  dense.Backward(heads, batch);

  sparse.ForwardTrunk(obs.data(), nullptr, batch);
  QHeadRows rows(sparse);
  sparse.ZeroGrad();
  std::vector<float> d_features(static_cast<size_t>(batch) * sparse.feature_size());
  for (int b = 0; b < batch; ++b) {
    EXPECT_NEAR(rows.Value(b, chosen[b]), dense.head_output(0)[b * actions + chosen[b]], 1e-5)
        << "sample " << b;
    rows.Backward(b, chosen[b], g[b], d_features.data() + b * sparse.feature_size());
  }
  sparse.BackwardTrunk(d_features.data(), batch);
  double max_grad = 0;
  for (size_t k = 0; k < dense.grads().size(); ++k) {
    ASSERT_NEAR(sparse.grads()[k], dense.grads()[k], 1e-5) << "parameter " << k;
    max_grad = std::max(max_grad, static_cast<double>(std::abs(dense.grads()[k])));
  }
  EXPECT_GT(max_grad, 1e-3);  // the gradients compared are not all zero
}

TEST(DdqnTest, TheShippedDdqnPlaysAnotherConfigsBoardsAsItWasTrainedToSeeThem) {
  // models/ddqn was trained on the SPEC observations; the default team's config is the same
  // problem observed otherwise (readings above background, visits of moves only, more
  // channels). locus-eval --config takes the boards from the config and the encoding from the
  // model (env::ObservedAs), so both play alike. Fed the default's encoding, this team won
  // 13% of these reachable boards instead of 58%.
  const std::string root = LOCUS_SOURCE_DIR;
  const std::string model = root + "/models/ddqn/policy.pb";
  std::vector<std::string> common = {LOCUS_EVAL_BIN, "--model",    model,      "--scenario",
                                     "reachable",    "--strength", "1e9",      "--episodes",
                                     "30",           "--seed",     "20261217", "--json"};
  std::vector<std::string> other = common;
  other.insert(other.end(), {"--config", root + "/models/default/config.textproto"});
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_ddqn_obs_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  locus::testing::Child own = locus::testing::Spawn(common, dir, "own");
  ASSERT_EQ(locus::testing::Wait(own), 0) << locus::testing::Slurp(own.err);
  locus::testing::Child theirs = locus::testing::Spawn(other, dir, "theirs");
  ASSERT_EQ(locus::testing::Wait(theirs), 0) << locus::testing::Slurp(theirs.err);
  const std::string a = locus::testing::Slurp(own.out), b = locus::testing::Slurp(theirs.out);
  const size_t at = a.find("\"overall\""), bt = b.find("\"overall\"");
  ASSERT_NE(at, std::string::npos) << a;
  ASSERT_NE(bt, std::string::npos) << b;
  // The summary from "overall" on (the config path before it differs).
  EXPECT_EQ(a.substr(at), b.substr(bt));
  EXPECT_THAT(a, HasSubstr("\"episodes\": 30"));
  fs::remove_all(dir);
}

class DdqnRunTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_ddqn_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    config_ = TinyConfig();
    config_.mutable_train()->set_total_env_steps(2000);
    config_.mutable_eval()->set_interval_env_steps(500);
    auto* d = config_.mutable_ddqn();
    d->set_num_envs(4);
    d->set_replay_capacity(1000);
    d->set_learning_starts_env_steps(200);
    d->set_target_update_env_steps(400);
    d->mutable_net()->add_hidden(32);
    d->mutable_net()->add_hidden(16);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
  config::LocusConfig config_;
};

TEST_F(DdqnRunTest, ATinyRunWritesItsCurvesAndAPolicyThatPlays) {
  DdqnOptions options;
  options.run_dir = (dir_ / "run").string();
  options.log_to_stderr = false;
  auto result = TrainDdqn(&config_, options);
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_EQ(result->env_steps, 2000);
  // A PPO run's directory: checkpoints/ckpt-UUUUUUUU.pb by update, CSVs whose first column is
  // the update, run_id and the lock.
  const auto checkpoints = ListCheckpoints((dir_ / "run").string());
  ASSERT_FALSE(checkpoints.empty());
  EXPECT_EQ(checkpoints.front().filename(), CheckpointName(451));
  EXPECT_TRUE(fs::exists(dir_ / "run" / "run_id"));
  EXPECT_FALSE(fs::exists(dir_ / "run" / "checkpoint.pb"));
  // One update per 4 env steps from the batch of 4 envs that reaches 200 on: 1 + 1800 / 4.
  EXPECT_EQ(result->updates, 451);
  // The evaluation before training and one per 500 env steps.
  EXPECT_EQ(locus::testing::CsvRows(dir_ / "run" / "eval.csv"), 5);
  EXPECT_EQ(locus::testing::CsvRows(dir_ / "run" / "train.csv"), 4);
  auto file = nn::ReadModelFile((dir_ / "run" / "policy.pb").string());
  ASSERT_TRUE(file.ok());
  ASSERT_TRUE(IsDdqnModelFile(*file));
  auto model = LoadDdqnModel(*file, "policy.pb");
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_EQ(model->env_steps, 2000);
  auto game = env::Game::Create(model->config.env());
  ASSERT_TRUE(game.ok());
  DdqnPolicy policy(model->net.get());
  EvalOptions eo;
  eo.episodes = 10;
  const EvalSummary summary = Evaluate(*game, policy, eo);  // every action legal, or it aborts
  EXPECT_EQ(summary.overall.episodes, 10);
  // Another team size does not fit the network.
  config::EnvConfig three = model->config.env();
  three.set_num_agents(3);
  EXPECT_THAT(CheckDdqnFitsEnv(*model->net, three, "policy.pb").message(),
              HasSubstr("the config's env has 3 agents"));

  // locus-eval plays it like any model file; a DDQN has no stochastic policy to sample.
  const std::string policy_path = (dir_ / "run" / "policy.pb").string();
  locus::testing::Child eval = locus::testing::Spawn(
      {LOCUS_EVAL_BIN, "--model", policy_path, "--episodes", "3", "--json"}, dir_, "eval");
  EXPECT_EQ(locus::testing::Wait(eval), 0) << locus::testing::Slurp(eval.err);
  EXPECT_THAT(locus::testing::Slurp(eval.out), HasSubstr("\"policy\": \"ddqn (2000 env steps)\""));
  locus::testing::Child sampled = locus::testing::Spawn(
      {LOCUS_EVAL_BIN, "--model", policy_path, "--episodes", "3", "--sample"}, dir_, "sampled");
  EXPECT_EQ(locus::testing::Wait(sampled), 2);
  EXPECT_THAT(locus::testing::Slurp(sampled.err), HasSubstr("no stochastic policy"));

  // A new run is not started on it; a resumed one continues from its newest checkpoint to a new
  // budget, its replay buffer refilled first, and keeps its curves.
  auto again = TrainDdqn(&config_, options);
  ASSERT_FALSE(again.ok());
  EXPECT_THAT(again.status().message(), HasSubstr("resume it with --resume"));
  config::LocusConfig longer = config_;
  longer.mutable_train()->set_total_env_steps(3000);
  options.resume = true;
  auto resumed = TrainDdqn(&longer, options);
  ASSERT_TRUE(resumed.ok()) << resumed.status().ToString();
  EXPECT_EQ(resumed->env_steps, 3000);
  // 451 before; after the resume, none until 200 transitions are back, then one per 4.
  EXPECT_EQ(resumed->updates, 451 + 1 + 800 / 4);
  EXPECT_EQ(locus::testing::CsvRows(dir_ / "run" / "eval.csv"), 7);
  auto policy_after = nn::ReadModelFile(policy_path);
  ASSERT_TRUE(policy_after.ok());
  EXPECT_EQ(policy_after->policy_version(), 3000);
  // Another problem is refused by name.
  config::LocusConfig other = longer;
  other.mutable_env()->set_max_steps(30);
  auto refused = TrainDdqn(&other, options);
  ASSERT_FALSE(refused.ok());
  EXPECT_THAT(refused.status().message(), HasSubstr("outside `train`"));
}

// Untried joint actions: the Q head starts with zero weights and a pessimistic bias, so that
// before any update every joint action scores that constant in every state (no max of noise).
TEST_F(DdqnRunTest, EveryJointActionStartsAtThePessimisticQWhateverTheState) {
  config::LocusConfig spec;  // SPEC defaults: N = 4, T = 100, gamma 0.99, reward scale 0.01
  spec.mutable_env()->set_num_agents(4);
  spec.mutable_env()->set_max_steps(100);
  EXPECT_NEAR(DdqnInitialQ(spec), -5 * 0.01 * (1 - std::pow(0.99, 100)) / 0.01, 1e-9);
  EXPECT_NEAR(DdqnInitialQ(spec), -3.1698, 1e-4);
  spec.mutable_ddqn()->set_q_init(-7.5);
  EXPECT_EQ(DdqnInitialQ(spec), -7.5);

  config::LocusConfig c = config_;
  c.mutable_train()->set_total_env_steps(40);
  c.mutable_ddqn()->set_learning_starts_env_steps(1000);  // no update in this run
  DdqnOptions options;
  options.run_dir = (dir_ / "fresh").string();
  options.log_to_stderr = false;
  auto result = TrainDdqn(&c, options);
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_EQ(result->updates, 0);
  auto file = nn::ReadModelFile((dir_ / "fresh" / "policy.pb").string());
  ASSERT_TRUE(file.ok());
  auto model = LoadDdqnModel(*file, "policy.pb");
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  auto game = env::Game::Create(c.env());
  ASSERT_TRUE(game.ok());
  const float expected = static_cast<float>(DdqnInitialQ(c));
  const int actions = static_cast<int>(JointActionCount(c.env().num_agents()));
  std::vector<float> obs(model->net->obs_size()), scratch;
  for (uint64_t seed : {1, 2, 3}) {
    env::State state(*game);
    state.Reset(seed);
    CentralObservation(state, obs, scratch);
    model->net->Forward(obs.data(), nullptr, 1);
    const float* q = model->net->head_output(0);
    for (int a = 0; a < actions; ++a) ASSERT_EQ(q[a], expected) << "joint action " << a;
  }
}

TEST_F(DdqnRunTest, AStoppedRunCheckpointsWhereItStoppedAndResumesThere) {
  // The stop comes once the evaluation at 500 env steps is in train.csv: the run stops then or a
  // few steps later, and its checkpoint is where it stopped, not the evaluation's.
  std::atomic<bool> stop{false};
  DdqnOptions options;
  options.run_dir = (dir_ / "stopped").string();
  options.log_to_stderr = false;
  options.stop = &stop;
  config::LocusConfig c = config_;
  std::thread stopper([&] {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (locus::testing::CsvRows(dir_ / "stopped" / "train.csv") < 1 &&
           std::chrono::steady_clock::now() < deadline)
      std::this_thread::yield();
    stop = true;
  });
  auto result = TrainDdqn(&c, options);
  stopper.join();
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->interrupted);
  const auto checkpoints = ListCheckpoints((dir_ / "stopped").string());
  ASSERT_FALSE(checkpoints.empty());
  auto file = nn::ReadModelFile(checkpoints.front().string());
  ASSERT_TRUE(file.ok());
  EXPECT_EQ(file->training().env_steps(), result->env_steps);
  EXPECT_EQ(file->training().update(), result->updates);
  options.resume = true;
  options.stop = nullptr;
  auto resumed = TrainDdqn(nullptr, options);
  ASSERT_TRUE(resumed.ok()) << resumed.status().ToString();
  EXPECT_EQ(resumed->env_steps, 2000);
  EXPECT_FALSE(resumed->interrupted);
}

// A directory of the DDQN layout before RunDirectory (checkpoint.pb, train.csv by env steps) is
// neither resumed nor overwritten: the refusal names the file, and nothing in it changes.
TEST_F(DdqnRunTest, ARunDirectoryOfTheOldLayoutIsRefusedByNameAndLeftAsItWas) {
  const fs::path old = dir_ / "old";
  fs::create_directories(old);
  const std::string train = "env_steps,updates,epsilon\n500,76,0.5\n";
  ASSERT_TRUE(WriteFileAtomic((old / "train.csv").string(), train).ok());
  ASSERT_TRUE(WriteFileAtomic((old / "checkpoint.pb").string(), "old checkpoint").ok());
  DdqnOptions options;
  options.run_dir = old.string();
  options.log_to_stderr = false;
  for (bool resume : {true, false}) {
    options.resume = resume;
    auto result = TrainDdqn(&config_, options);
    ASSERT_FALSE(result.ok());
    EXPECT_THAT(result.status().message(), HasSubstr("older locus"));
    EXPECT_THAT(result.status().message(), HasSubstr((old / "checkpoint.pb").string()));
  }
  EXPECT_EQ(*ReadFile((old / "train.csv").string()), train);
  EXPECT_EQ(*ReadFile((old / "checkpoint.pb").string()), "old checkpoint");
  EXPECT_FALSE(fs::exists(old / "checkpoints"));
}

TEST_F(DdqnRunTest, BadSettingsAreRefusedByName) {
  DdqnOptions options;
  options.run_dir = (dir_ / "bad").string();
  options.log_to_stderr = false;
  config::LocusConfig c = config_;
  c.mutable_ddqn()->set_batch_size(0);
  EXPECT_THAT(TrainDdqn(&c, options).status().message(), HasSubstr("ddqn.batch_size = 0"));
  c = config_;
  c.mutable_ddqn()->set_epsilon_end(1.5);
  EXPECT_THAT(ValidateConfig(c).message(), HasSubstr("ddqn.epsilon_end"));
  c = config_;
  auto* stage = c.mutable_train()->add_curriculum();
  stage->set_until_env_steps(1000);
  EXPECT_THAT(TrainDdqn(&c, options).status().message(), HasSubstr("train.curriculum"));
  EXPECT_FALSE(fs::exists(dir_ / "bad" / "policy.pb"));
}

}  // namespace
}  // namespace locus::learner
