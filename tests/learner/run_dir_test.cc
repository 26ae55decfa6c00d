// Tests of the run directory and the metrics rows: each CSV's header has a column per field of
// its rows and the fields read back as given, checkpoint retention, the rewinding of the CSVs
// on resume, and the guard rails of a new and a resumed run.
#include "learner/training/run_dir.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/file_util.h"
#include "common/proto/model.pb.h"
#include "learner/training/metrics.h"
#include "tests/learner/tiny_config.h"

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::string FreshRunDir(const std::string& name) {
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_run_dir_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  return dir.string();
}

std::vector<std::string> Split(const std::string& line) {
  std::vector<std::string> cells;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

// A row by its header's column names.
std::map<std::string, std::string> ByName(const CsvRow& row) {
  const std::vector<std::string> names = Split(row.header()), values = Split(row.row());
  EXPECT_EQ(names.size(), values.size()) << row.header() << "\n" << row.row();
  std::map<std::string, std::string> out;
  for (size_t i = 0; i < names.size() && i < values.size(); ++i) out[names[i]] = values[i];
  return out;
}

std::vector<std::string> Lines(const fs::path& path) {
  std::vector<std::string> lines;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) lines.push_back(line);
  return lines;
}

UpdateRecord SomeUpdate() {
  UpdateRecord r;
  r.update = 12;
  r.env_steps = 24576;
  r.policy_version = 12;
  r.seconds = 17.23456;
  r.env_steps_per_s = 1460.04;
  r.rollout_s = 0.1774;
  r.update_s = 1.2251;
  r.ppo.gae_s = 0.0042;
  r.ppo.epochs_s = 1.1;
  r.publish_s = 0.0213;
  r.eval_s = 0.35;
  r.update_gflops = 42.1271;
  r.ppo.learning_rate = 5e-4;
  r.ppo.policy_loss = -0.00545974123;
  r.ppo.explained_variance = -8.6576712e-05;
  r.ppo.epochs = 4;
  r.ppo.minibatches = 32;
  r.ppo.skipped = 1;
  r.ppo.samples = 4096;
  r.value_scale = {-35.753012, 39.5544};
  r.episodes.episodes = 4;
  r.episodes.successes = 1;
  r.episodes.total_return = -470;
  r.collect = {.env_steps = 2048,
               .actors = 2,
               .chunks = 6,
               .stale = 3,
               .rejected = 1,
               .lag_mean = 0.8333333,
               .lag_max = 2};
  return r;
}

TEST(RunDirTest, TrainHeaderIsTheColumnsOfARow) {
  const CsvRow row = TrainRow(SomeUpdate());
  EXPECT_EQ(Split(row.header()).size(), 58u);
  EXPECT_EQ(Split(row.row()).size(), Split(row.header()).size());
  EXPECT_EQ(TrainHeader(), row.header());
  // The column names and order of docs/TRAINING.md (what scripts that read train.csv expect).
  EXPECT_EQ(TrainHeader(),
            "update,env_steps,samples,policy_version,seconds,env_steps_per_s,rollout_s,update_s,"
            "learning_rate,policy_loss,value_loss,entropy,approx_kl,clip_fraction,"
            "explained_variance,actor_grad_norm,critic_grad_norm,epochs,minibatches,skipped,"
            "value_norm_mean,value_norm_std,train_episodes,train_return,train_length,"
            "train_success,actors,chunks,stale_chunks,rejected_chunks,lag_mean,lag_max,gae_s,"
            "epochs_s,publish_s,eval_s,update_gflops,train_wrong_flags,train_timeouts,"
            "kl_first_epoch,kl_last_epoch,clip_first_epoch,clip_last_epoch,reachable_samples,"
            "reachable_adv_mean,reachable_adv_std,reachable_return_mean,unreachable_samples,"
            "unreachable_adv_mean,unreachable_adv_std,unreachable_return_mean,absent_samples,"
            "absent_adv_mean,absent_adv_std,absent_return_mean,imitation_coef,imitation_loss,"
            "expert_agreement");
}

TEST(RunDirTest, TrainRowFieldsReadBackAsGiven) {
  auto f = ByName(TrainRow(SomeUpdate()));
  EXPECT_EQ(f["update"], "12");
  EXPECT_EQ(f["env_steps"], "24576");
  EXPECT_EQ(f["samples"], "4096");
  EXPECT_EQ(f["seconds"], "17.235");          // {:.3f}
  EXPECT_EQ(f["env_steps_per_s"], "1460.0");  // {:.1f}
  EXPECT_EQ(f["rollout_s"], "0.177");
  EXPECT_EQ(f["update_s"], "1.225");
  EXPECT_EQ(f["learning_rate"], "0.0005");  // {:.6g}
  EXPECT_EQ(f["policy_loss"], "-0.00545974");
  EXPECT_EQ(f["explained_variance"], "-8.65767e-05");
  EXPECT_EQ(f["epochs"], "4");
  EXPECT_EQ(f["minibatches"], "32");
  EXPECT_EQ(f["skipped"], "1");
  EXPECT_EQ(f["value_norm_mean"], "-35.753");
  EXPECT_EQ(f["value_norm_std"], "39.5544");
  EXPECT_EQ(f["train_episodes"], "4");
  EXPECT_EQ(f["train_return"], "-117.5");
  EXPECT_EQ(f["train_success"], "0.25");
  EXPECT_EQ(f["actors"], "2");
  EXPECT_EQ(f["chunks"], "6");
  EXPECT_EQ(f["stale_chunks"], "3");
  EXPECT_EQ(f["rejected_chunks"], "1");
  EXPECT_EQ(f["lag_mean"], "0.8333");  // {:.4g}
  EXPECT_EQ(f["lag_max"], "2");
  EXPECT_EQ(f["gae_s"], "0.004");  // {:.3f}
  EXPECT_EQ(f["epochs_s"], "1.100");
  EXPECT_EQ(f["publish_s"], "0.021");
  EXPECT_EQ(f["eval_s"], "0.350");
  EXPECT_EQ(f["update_gflops"], "42.13");  // {:.4g}
}

TEST(RunDirTest, DurationsReadAsAPersonWritesThem) {
  EXPECT_EQ(FormatDuration(0), "0s");
  EXPECT_EQ(FormatDuration(42.4), "42s");
  EXPECT_EQ(FormatDuration(185), "3m05s");
  EXPECT_EQ(FormatDuration(3725), "1h02m");
  EXPECT_EQ(FormatDuration(40 * 3600 + 59), "40h00m");
  EXPECT_EQ(FormatDuration(-5), "0s");
}

TEST(RunDirTest, UpdateLogLineShowsProgressAndTimeLeft) {
  UpdateRecord r = SomeUpdate();
  r.done = 0.1234;
  r.eta_s = 3725;
  EXPECT_THAT(UpdateLogLine(r, false, -1), HasSubstr("24576 env steps 12.3% ETA 1h02m |"));
  r.eta_s = -1;  // no rate yet
  EXPECT_THAT(UpdateLogLine(r, false, -1), HasSubstr("24576 env steps 12.3% |"));
}

TEST(RunDirTest, EvalRowHasAColumnPerHeaderName) {
  EvalSummary e;
  e.overall = {
      .episodes = 3, .successes = 2, .total_length = 40, .total_cost = 9, .total_return = -10};
  e.per_scenario[1] = {.episodes = 2, .successes = 2, .total_length = 20};
  const CsvRow row = EvalRow(10, 20480, e);
  EXPECT_EQ(row.header(), EvalHeader());
  EXPECT_EQ(Split(row.header()).size(), 7u + 5u * env::kNumScenarios);
  EXPECT_THAT(Split(row.header()), ::testing::IsSupersetOf({"reachable_episodes",
                                                            "unreachable_success", "absent_cost"}));
  auto f = ByName(row);
  EXPECT_EQ(f["update"], "10");
  EXPECT_EQ(f["env_steps"], "20480");
  EXPECT_EQ(f["episodes"], "3");
  EXPECT_EQ(f["return"], "-3.33333");
  EXPECT_EQ(f["length"], "13.3333");
  EXPECT_EQ(f["cost"], "3");
  EXPECT_EQ(f["success"], "0.666667");
  EXPECT_EQ(f["reachable_episodes"], "0");
  EXPECT_EQ(f["unreachable_episodes"], "2");
  EXPECT_EQ(f["unreachable_length"], "10");
  EXPECT_EQ(f["unreachable_success"], "1");
}

TEST(RunDirTest, RetentionKeepsTheNewestCheckpoints) {
  const std::string dir = FreshRunDir("keep");
  auto run = RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false);
  ASSERT_TRUE(run.ok()) << run.status().ToString();
  config::LocusConfig config = TinyConfig();
  config.mutable_train()->set_keep_checkpoints(3);
  ASSERT_TRUE(run->Begin(config, 0).ok());
  for (int64_t update : {1, 2, 3, 4, 5, 9, 10}) {
    model::ModelFile file;
    file.mutable_training()->set_update(update);
    ASSERT_TRUE(run->WriteCheckpoint(file).ok());
  }
  const fs::path ckpts = fs::path(dir) / "checkpoints";
  std::vector<std::string> kept;
  for (const fs::path& p : run->Checkpoints()) kept.push_back(p.string());
  EXPECT_THAT(kept, ElementsAre((ckpts / "ckpt-00000010.pb").string(),
                                (ckpts / "ckpt-00000009.pb").string(),
                                (ckpts / "ckpt-00000005.pb").string()));
  EXPECT_EQ(run->CheckpointPath(9), (ckpts / "ckpt-00000009.pb").string());
  EXPECT_EQ(ReadFile((fs::path(dir) / "train.csv").string()).value(), TrainHeader() + "\n");
  fs::remove_all(dir);
}

TEST(RunDirTest, TruncateCsvKeepsRowsUpToTheUpdateAndDropsATornLine) {
  const std::string dir = FreshRunDir("truncate");
  fs::create_directories(dir);
  const fs::path csv = fs::path(dir) / "train.csv";
  ASSERT_TRUE(WriteFileAtomic(csv.string(), "old,header\n1,a\n2,b\n3,c\n4,d\n5").ok());
  ASSERT_TRUE(TruncateCsv(csv, "update,x", 3).ok());
  EXPECT_THAT(Lines(csv), ElementsAre("update,x", "1,a", "2,b", "3,c"));
  // A torn line that is not a number where the update goes is dropped too.
  ASSERT_TRUE(WriteFileAtomic(csv.string(), "update,x\n1,a\n2,b\n2.").ok());
  ASSERT_TRUE(TruncateCsv(csv, "update,x", 9).ok());
  EXPECT_THAT(Lines(csv), ElementsAre("update,x", "1,a", "2,b"));
  // A new run's file is its header.
  const fs::path fresh = fs::path(dir) / "eval.csv";
  ASSERT_TRUE(TruncateCsv(fresh, "update,y", 0).ok());
  EXPECT_THAT(Lines(fresh), ElementsAre("update,y"));
  fs::remove_all(dir);
}

TEST(RunDirTest, ASecondNewRunIsRefusedNamingResume) {
  const std::string dir = FreshRunDir("second");
  // Nothing to resume: refused, and the directory is not created.
  auto none = RunDirectory::Open(dir, /*resume=*/true, /*log_to_stderr=*/false);
  ASSERT_FALSE(none.ok());
  EXPECT_THAT(none.status().message(), HasSubstr("no checkpoint to resume"));
  EXPECT_FALSE(fs::exists(dir));

  {
    auto first = RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false);
    ASSERT_TRUE(first.ok()) << first.status().ToString();
    EXPECT_TRUE(fs::is_directory(fs::path(dir) / "checkpoints"));
    ASSERT_TRUE(first->Begin(TinyConfig(), 0).ok());
    model::ModelFile file;
    file.mutable_training()->set_update(1);
    ASSERT_TRUE(first->WriteCheckpoint(file).ok());
  }
  // Without a checkpoint the directory holds no run yet: a new run may still start there.
  const std::string empty = FreshRunDir("second_empty");
  {
    auto run = RunDirectory::Open(empty, /*resume=*/false, /*log_to_stderr=*/false);
    ASSERT_TRUE(run.ok()) << run.status().ToString();
  }
  EXPECT_TRUE(RunDirectory::Open(empty, /*resume=*/false, /*log_to_stderr=*/false).ok());
  fs::remove_all(empty);

  auto second = RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(second.status().message(), HasSubstr("already holds a training run"));
  EXPECT_THAT(second.status().message(), HasSubstr("--resume " + dir));
  EXPECT_TRUE(RunDirectory::Open(dir, /*resume=*/true, /*log_to_stderr=*/false).ok());
  fs::remove_all(dir);
}

TEST(RunDirTest, ASecondLearnerOnTheDirectoryIsRefusedNamingTheHolder) {
  const std::string dir = FreshRunDir("lock");
  {
    auto first = RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false);
    ASSERT_TRUE(first.ok()) << first.status().ToString();
    for (const bool resume : {false, true}) {
      auto second = RunDirectory::Open(dir, resume, /*log_to_stderr=*/false);
      if (resume) {  // nothing to resume yet: that is said first
        EXPECT_FALSE(second.ok());
        continue;
      }
      ASSERT_FALSE(second.ok());
      EXPECT_EQ(second.status().code(), StatusCode::kFailedPrecondition);
      EXPECT_THAT(second.status().message(), HasSubstr("in use by another learner"));
      EXPECT_THAT(second.status().message(), HasSubstr(fmt::format("pid {} on host", ::getpid())));
      EXPECT_THAT(second.status().message(), HasSubstr((fs::path(dir) / "lock").string()));
    }
    // The moved-to directory holds the lock.
    RunDirectory moved = std::move(first).value();
    EXPECT_FALSE(RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false).ok());
  }
  // Released with the directory (and with the process, however it ends: it is an flock).
  EXPECT_TRUE(RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false).ok());
  fs::remove_all(dir);
}

TEST(RunDirTest, RunIdSurvivesARestart) {
  const std::string dir = FreshRunDir("run_id");
  std::string id;
  {
    auto run = RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false);
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    ASSERT_TRUE(run->Begin(TinyConfig(), 0).ok());
    id = run->run_id();
    EXPECT_EQ(id.size(), 16u);
    run->AppendTrain("1,x");
  }
  auto again = RunDirectory::Open(dir, /*resume=*/false, /*log_to_stderr=*/false);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  ASSERT_TRUE(again->Begin(TinyConfig(), 0).ok());
  EXPECT_EQ(again->run_id(), id);
  // Begin at update 0 dropped the row of update 1.
  EXPECT_THAT(Lines(fs::path(dir) / "train.csv"), ElementsAre(TrainHeader()));
  EXPECT_TRUE(fs::exists(fs::path(dir) / "config.textproto"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace locus::learner
