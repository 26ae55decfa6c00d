// End-to-end tests of the locus-learner and locus-eval command lines as real processes: SIGINT
// checkpoints and stops a training run, --resume continues it, a trained policy evaluates with
// locus-eval --model, and bad arguments get clear errors.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/file_util.h"
#include "common/nn/model_bundle.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

using namespace locus::testing;  // NOLINT: Child, Spawn, Wait, CsvRows, Slurp

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    // The tiny run, made long so that it is still running when it is interrupted.
    std::string text = kTinyConfigText;
    text.replace(text.find("total_env_steps: 192"), 20, "total_env_steps: 100000000");
    config_ = (dir_ / "tiny.textproto").string();
    ASSERT_TRUE(WriteFileAtomic(config_, text).ok());
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
  std::string config_;
  const std::string learner_ = LOCUS_LEARNER_BIN;
  const std::string eval_ = LOCUS_EVAL_BIN;
};

TEST_F(CliTest, SigintCheckpointsAndResumeContinues) {
  const fs::path run = dir_ / "run";
  Child c =
      Spawn({learner_, "--serial", "--config", config_, "--out", run.string()}, dir_, "train");
  // Interrupt once three updates are logged.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (CsvRows(run / "train.csv") < 3 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_GE(CsvRows(run / "train.csv"), 3) << Slurp(c.err);
  // A second learner on the same directory is refused while the first holds it.
  Child twin =
      Spawn({learner_, "--serial", "--config", config_, "--out", run.string()}, dir_, "twin");
  EXPECT_EQ(Wait(twin), 2);
  EXPECT_THAT(Slurp(twin.err),
              HasSubstr(fmt::format("in use by another learner (pid {} on host", c.pid)));
  ASSERT_EQ(kill(c.pid, SIGINT), 0);
  ASSERT_EQ(Wait(c), 130) << Slurp(c.err);
  const auto summary = nlohmann::json::parse(Slurp(c.out));
  EXPECT_TRUE(summary["interrupted"].get<bool>());
  const int64_t updates = summary["updates"].get<int64_t>();
  EXPECT_GE(updates, 3);
  EXPECT_EQ(CsvRows(run / "train.csv"), updates);  // the interrupted update left no row
  auto policy = nn::ModelBundle::Load((run / "policy.pb").string());
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  EXPECT_EQ(policy->policy_version, updates);
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("stopped after update"));

  Child r = Spawn({learner_, "--serial", "--resume", run.string(), "--stop-after-updates",
                   std::to_string(updates + 2)},
                  dir_, "resume");
  ASSERT_EQ(Wait(r), 0) << Slurp(r.err);
  const auto resumed = nlohmann::json::parse(Slurp(r.out));
  EXPECT_EQ(resumed["updates"].get<int64_t>(), updates + 2);
  EXPECT_EQ(CsvRows(run / "train.csv"), updates + 2);
  // Start-or-resume: the first command line again, as a scheduler requeues it, continues the run.
  Child again = Spawn({learner_, "--serial", "--config", config_, "--out", run.string(),
                       "--stop-after-updates", std::to_string(updates + 3)},
                      dir_, "again");
  ASSERT_EQ(Wait(again), 0) << Slurp(again.err);
  EXPECT_EQ(nlohmann::json::parse(Slurp(again.out))["updates"].get<int64_t>(), updates + 3);
  EXPECT_THAT(Slurp(again.err), HasSubstr("holds a run: resuming it"));
  EXPECT_EQ(CsvRows(run / "train.csv"), updates + 3);

  // The policy evaluates with locus-eval --model and the config saved in it.
  Child e = Spawn({eval_, "--model", (run / "policy.pb").string(), "--episodes", "5", "--json"},
                  dir_, "eval");
  ASSERT_EQ(Wait(e), 0) << Slurp(e.err);
  const auto eval = nlohmann::json::parse(Slurp(e.out));
  EXPECT_EQ(eval["episodes"].get<int>(), 5);
  EXPECT_EQ(eval["policy"].get<std::string>(), "model v" + std::to_string(updates + 3));

  // --strength: every episode's source has that strength (the episode log says so).
  const fs::path log = dir_ / "steps.jsonl";
  Child s = Spawn({eval_, "--model", (run / "policy.pb").string(), "--episodes", "3", "--scenario",
                   "reachable", "--strength", "5e8", "--json", "--episode-log", log.string()},
                  dir_, "eval_strength");
  ASSERT_EQ(Wait(s), 0) << Slurp(s.err);
  EXPECT_EQ(nlohmann::json::parse(Slurp(s.out))["strength"].get<double>(), 5e8);
  // --sample names the policy so.
  Child sampled = Spawn(
      {eval_, "--model", (run / "policy.pb").string(), "--episodes", "2", "--sample", "--json"},
      dir_, "eval_sampled");
  ASSERT_EQ(Wait(sampled), 0) << Slurp(sampled.err);
  EXPECT_EQ(nlohmann::json::parse(Slurp(sampled.out))["policy"].get<std::string>(),
            "model v" + std::to_string(updates + 3) + " (sampled)");
  std::ifstream steps(log);
  int records = 0;
  for (std::string line; std::getline(steps, line); ++records)
    ASSERT_EQ(nlohmann::json::parse(line)["strength"].get<double>(), 5e8) << line;
  EXPECT_GT(records, 0);

  // --render draws the chosen episodes from the log it keeps; `render` draws from that log again.
  const fs::path pictures = dir_ / "pictures";
  Child rend = Spawn({eval_, "--model", (run / "policy.pb").string(), "--episodes", "3", "--render",
                      pictures.string(), "--render-episodes", "0,2", "--json"},
                     dir_, "eval_render");
  ASSERT_EQ(Wait(rend), 0) << Slurp(rend.err);
  const auto rendered = nlohmann::json::parse(Slurp(rend.out))["rendered"];
  ASSERT_EQ(rendered.size(), 4u);  // a GIF and a PNG for each of the two
  for (const auto& file : rendered) EXPECT_GT(fs::file_size(file.get<std::string>()), 0u) << file;
  EXPECT_TRUE(fs::exists(pictures / "episodes.jsonl"));
  Child redraw = Spawn({eval_, "render", "--episode-log", (pictures / "episodes.jsonl").string(),
                        "--out", (dir_ / "again").string(), "--episodes", "1", "--json"},
                       dir_, "render_again");
  ASSERT_EQ(Wait(redraw), 0) << Slurp(redraw.err);
  const auto written = nlohmann::json::parse(Slurp(redraw.out))["written"];
  ASSERT_EQ(written.size(), 2u);
  EXPECT_THAT(written[0].get<std::string>(), HasSubstr("episode-000001-"));
}

TEST_F(CliTest, ACheckpointThatCannotBeWrittenLosesNothingSaved) {
  const fs::path run = dir_ / "run";
  Child first = Spawn({learner_, "--serial", "--config", config_, "--out", run.string(),
                       "--stop-after-updates", "2"},
                      dir_, "first");
  ASSERT_EQ(Wait(first), 0) << Slurp(first.err);
  const fs::path ckpt2 = run / "checkpoints" / "ckpt-00000002.pb";
  ASSERT_TRUE(fs::exists(ckpt2));
  const std::string saved = Slurp(ckpt2), policy = Slurp(run / "policy.pb");
  // The resumed run may write no file over 16 KiB (a checkpoint is about 48 KB): as a full disk
  // or a quota would, every checkpoint write fails. SIGXFSZ is ignored, so writes fail with
  // EFBIG instead of killing the process.
  Child full = Spawn({"/bin/bash", "-c",
                      "trap '' XFSZ; ulimit -f 16; exec \"$0\" --serial --resume \"$1\" "
                      "--stop-after-updates 8",
                      learner_, run.string()},
                     dir_, "full");
  EXPECT_EQ(Wait(full), 2);
  const std::string log = Slurp(run / "learner.log");
  for (int update : {3, 4, 5})
    EXPECT_THAT(log, HasSubstr(fmt::format("checkpoint of update {} not written", update)));
  EXPECT_THAT(log, HasSubstr("the newest checkpoint is still " + ckpt2.string()));
  EXPECT_THAT(log, ::testing::Not(HasSubstr("checkpoint of update 6 not written")));  // stopped
  EXPECT_THAT(Slurp(full.err), HasSubstr("File too large"));
  // What was saved is as it was, and no temporary file is left behind.
  EXPECT_EQ(Slurp(ckpt2), saved);
  EXPECT_EQ(Slurp(run / "policy.pb"), policy);
  for (const auto& entry : fs::directory_iterator(run / "checkpoints"))
    EXPECT_EQ(entry.path().filename().string().rfind("ckpt-", 0), 0u) << entry.path();
  // With room again, the run resumes from update 2.
  Child again = Spawn({learner_, "--serial", "--resume", run.string(), "--stop-after-updates", "3"},
                      dir_, "again");
  ASSERT_EQ(Wait(again), 0) << Slurp(again.err);
  EXPECT_EQ(nlohmann::json::parse(Slurp(again.out))["updates"].get<int64_t>(), 3);
  EXPECT_EQ(CsvRows(run / "train.csv"), 3);
}

// export-policy writes what the run would have written as policy.pb had it ended at that
// checkpoint: for the last checkpoint of a finished run, policy.pb itself, byte for byte. A
// policy file given as a checkpoint is refused by name.
TEST_F(CliTest, ExportPolicyOfTheLastCheckpointIsTheRunsPolicyFile) {
  const fs::path run = dir_ / "run", out = dir_ / "exported.pb";
  ASSERT_TRUE(WriteFileAtomic(config_, kTinyConfigText).ok());  // 192 env steps, 4 updates
  Child train =
      Spawn({learner_, "--serial", "--config", config_, "--out", run.string()}, dir_, "train");
  ASSERT_EQ(Wait(train), 0) << Slurp(train.err);
  fs::path last;
  for (const auto& e : fs::directory_iterator(run / "checkpoints"))
    if (last.empty() || e.path().filename() > last.filename()) last = e.path();
  ASSERT_FALSE(last.empty());
  Child exp =
      Spawn({learner_, "export-policy", "--checkpoint", last.string(), "--out", out.string()}, dir_,
            "export");
  ASSERT_EQ(Wait(exp), 0) << Slurp(exp.err);
  EXPECT_THAT(Slurp(exp.out), HasSubstr("\"policy_version\":4"));
  EXPECT_EQ(Slurp(out), Slurp(run / "policy.pb"));
  EXPECT_LT(fs::file_size(out), fs::file_size(last));  // no optimizer state
  // --seed: the same command, another seed, recorded in the run's config.
  const fs::path seeded = dir_ / "seeded";
  Child second = Spawn({learner_, "--serial", "--config", config_, "--out", seeded.string(),
                        "--seed", "2", "--stop-after-updates", "1"},
                       dir_, "seeded");
  ASSERT_EQ(Wait(second), 0) << Slurp(second.err);
  EXPECT_THAT(Slurp(seeded / "config.textproto"), HasSubstr("seed: 2\n"));
  EXPECT_THAT(Slurp(run / "config.textproto"), HasSubstr("seed: 7\n"));
  EXPECT_NE(Slurp(seeded / "policy.pb"), Slurp(run / "policy.pb"));
  Child again = Spawn({learner_, "export-policy", "--checkpoint", (run / "policy.pb").string(),
                       "--out", (dir_ / "x.pb").string()},
                      dir_, "export_policy");
  EXPECT_NE(Wait(again), 0);
  EXPECT_THAT(Slurp(again.err), HasSubstr("policy.pb: not a checkpoint"));
  EXPECT_FALSE(fs::exists(dir_ / "x.pb"));
}

TEST_F(CliTest, BadArgumentsNameTheProblem) {
  struct Case {
    std::vector<std::string> args;
    std::string message;
  };
  const std::string missing = (dir_ / "nope").string();
  const std::vector<Case> cases = {
      {{learner_, "--serial", "--out", (dir_ / "x").string()}, "training needs --config"},
      {{learner_, "--serial", "--config", config_}, "training needs --out"},
      {{learner_, "--serial", "--resume", missing}, "nope"},
      {{learner_, "--serial", "--spawn-actors", "2", "--config", config_, "--out",
        (dir_ / "x").string()},
       "--spawn-actors is for the distributed learner"},
      {{learner_, "--config", config_, "--out", (dir_ / "y").string(), "--discovery-server",
        "nohost"},
       "discovery server 'nohost' is not IP:PORT"},
      {{learner_, "--serial", "--resume", dir_.string()}, "no checkpoint to resume"},
      {{learner_, "--serial", "--resume", dir_.string(), "--seed", "3"}, "--seed is for a new run"},
      {{eval_, "--model", config_, "--episodes", "1"}, "tiny.textproto"},
      {{eval_, "--config", config_, "--strength", "-1"}, "--strength"},
      {{learner_, "--config", config_, "--out", (dir_ / "t").string(), "--profile", "locus_tcp"},
       "--profile locus_tcp needs --tcp-listen PORT"},
      {{learner_, "--config", config_, "--out", (dir_ / "t").string(), "--tcp-listen", "7600"},
       "--tcp-listen and --tcp-peer are for --profile locus_tcp"},
      {{eval_, "--config", config_, "--episodes", "4", "--render", (dir_ / "r").string(),
        "--render-episodes", "4"},
       "--render-episodes 4: only 4 episodes are evaluated"},
      {{eval_, "render", "--episode-log", config_, "--out", (dir_ / "r").string()},
       "tiny.textproto:2: not a JSON object"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    Child c = Spawn(cases[i].args, dir_, "bad" + std::to_string(i));
    EXPECT_NE(Wait(c), 0) << "case " << i;
    EXPECT_THAT(Slurp(c.err), HasSubstr(cases[i].message)) << "case " << i;
  }
}

// Data-parallel learner ranks: `mpirun -np 2 locus-learner --serial` trains the run as one
// process would lay it out (rank 0 alone writes the run directory), a rank that cannot start
// takes the others down with a message that names it, and a resume may change the rank count.
TEST_F(CliTest, TwoLearnerRanksTrainAndOneResumes) {
  const std::string mpirun = LOCUS_MPIEXEC;
  if (mpirun.empty()) GTEST_SKIP() << "built without MPI (LOCUS_MPI=OFF)";
  std::string text = kTinyConfigText;
  text.replace(text.find("total_env_steps: 192"), 20, "total_env_steps: 480");
  const std::string config = (dir_ / "ten_updates.textproto").string();
  ASSERT_TRUE(WriteFileAtomic(config, text).ok());
  std::vector<std::string> ranks = MpirunArgs(mpirun, 2);
  ranks.insert(ranks.end(), {learner_, "--serial"});
  const fs::path run = dir_ / "ranks";
  std::vector<std::string> train = ranks;
  train.insert(train.end(), {"--config", config, "--out", run.string()});
  Child c = Spawn(train, dir_, "ranks");
  ASSERT_EQ(Wait(c), 0) << Slurp(c.err);
  // One summary (rank 0's), ten updates, every row once, the hash check passed at update 10.
  const auto summary = nlohmann::json::parse(Slurp(c.out));
  EXPECT_EQ(summary["updates"].get<int64_t>(), 10);
  EXPECT_EQ(CsvRows(run / "train.csv"), 10);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr("data-parallel learner: MPI"));
  EXPECT_THAT(log, HasSubstr("2 ranks"));
  EXPECT_THAT(log, HasSubstr("done after update 10"));
  // Every update's episodes are both ranks' (4 envs, 12-step episodes, 48 env steps per update).
  auto policy = nn::ModelBundle::Load((run / "policy.pb").string());
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  EXPECT_EQ(policy->policy_version, 10);
  EXPECT_EQ(Slurp(c.err).find("[rank 1]"), std::string::npos) << Slurp(c.err);

  // One process resumes the two ranks' run (fresh episodes: the ranks' checkpoints hold none).
  text.replace(text.find("total_env_steps: 480"), 20, "total_env_steps: 576");
  ASSERT_TRUE(WriteFileAtomic(config, text).ok());
  Child one =
      Spawn({learner_, "--serial", "--resume", run.string(), "--config", config}, dir_, "one");
  ASSERT_EQ(Wait(one), 0) << Slurp(one.err);
  EXPECT_EQ(nlohmann::json::parse(Slurp(one.out))["updates"].get<int64_t>(), 12);
  EXPECT_EQ(CsvRows(run / "train.csv"), 12);

  // Ranks that cannot start (the run directory is in use) end together, naming the cause.
  Child holder =
      Spawn({learner_, "--serial", "--config", config_, "--out", (dir_ / "held").string()}, dir_,
            "holder");
  ASSERT_TRUE(
      WaitFor([&] { return CsvRows(dir_ / "held" / "train.csv") >= 1; }, std::chrono::seconds(120)))
      << Slurp(holder.err);
  std::vector<std::string> refused = ranks;
  refused.insert(refused.end(), {"--config", config_, "--out", (dir_ / "held").string()});
  Child r = Spawn(refused, dir_, "refused");
  EXPECT_NE(Wait(r), 0);
  EXPECT_THAT(Slurp(r.err), HasSubstr("in use by another learner"));
  EXPECT_THAT(Slurp(r.err), HasSubstr("learner rank 0 could not start the run"));
  ASSERT_EQ(kill(holder.pid, SIGINT), 0);
  EXPECT_EQ(Wait(holder), 130);
}

}  // namespace
}  // namespace locus::learner
