// locus-report (learner/report.h): the eval.csv reader, the env steps to a success, a whole
// report of a tiny problem (its benchmark equal to a direct evaluation, its figures PNGs, its
// training runs trained and then resumed rather than retrained), and clear errors for bad input.
#include "learner/report/report.h"

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "actor/model_factory.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "env/game.h"
#include "learner/ddqn/ddqn.h"
#include "learner/eval/ddqn_policy.h"
#include "learner/eval/evaluate.h"
#include "learner/eval/model_policy.h"
#include "learner/training/trainer.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;

// gnuplot draws the figures; without it (not installed by the set-up) the tests that need them
// skip, with the reason.
bool HaveGnuplot() { return std::system("gnuplot --version > /dev/null 2>&1") == 0; }

class ReportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_report_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // A freshly initialised model of the tiny config, with the config saved in it.
  std::string TinyModel(bool flag_actions = true) {
    config::LocusConfig config = TinyConfig();
    config.mutable_env()->set_flag_actions(flag_actions);
    nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
    model::ModelFile file = bundle.ToFile();
    *file.mutable_config() = config;
    const std::string path = (dir_ / "tiny_model.pb").string();
    EXPECT_TRUE(nn::WriteModelFile(path, file).ok());
    return path;
  }
  void WriteEvalCsv(const fs::path& run, const std::string& rows) {
    fs::create_directories(run);
    ASSERT_TRUE(WriteFileAtomic((run / "eval.csv").string(),
                                "update,env_steps,episodes,return,length,cost,success\n" + rows)
                    .ok());
  }
  ReportOptions Options(const std::string& model) {
    ReportOptions o;
    o.out = dir_ / "report";
    o.methods = {{"tiny", model}};
    o.episodes = 6;
    o.timed_decisions = 50;
    o.team_sizes = {2, 3};
    o.log_progress = false;
    return o;
  }
  fs::path dir_;
};

TEST_F(ReportTest, ReadsTheEvalCurveByColumnNameAndNamesABadLine) {
  // Columns in another order, and one more: found by name.
  ASSERT_TRUE(WriteFileAtomic((dir_ / "a.csv").string(),
                              "success,extra,env_steps,cost,length,return\n"
                              "0.25,9,100,3,4,-5\n0.5,9,200,2,3,-4\n")
                  .ok());
  auto curve = ReadEvalCurve(dir_ / "a.csv");
  ASSERT_TRUE(curve.ok()) << curve.status().ToString();
  ASSERT_EQ(curve->size(), 2u);
  EXPECT_EQ((*curve)[1].env_steps, 200);
  EXPECT_DOUBLE_EQ((*curve)[1].success, 0.5);
  EXPECT_DOUBLE_EQ((*curve)[0].ret, -5);
  EXPECT_DOUBLE_EQ((*curve)[0].length, 4);
  EXPECT_DOUBLE_EQ((*curve)[0].cost, 3);
  EXPECT_EQ(EnvStepsToReach(*curve, 0.5), 200);
  EXPECT_EQ(EnvStepsToReach(*curve, 0.2), 100);
  EXPECT_EQ(EnvStepsToReach(*curve, 0.6), std::nullopt);

  ASSERT_TRUE(WriteFileAtomic((dir_ / "b.csv").string(),
                              "env_steps,return,length,cost,success\n1,2,3,4,5\n7,x,3,4,5\n")
                  .ok());
  auto bad = ReadEvalCurve(dir_ / "b.csv");
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.status().message(), HasSubstr("b.csv: line 3: column 'return' is not a number"));
  ASSERT_TRUE(WriteFileAtomic((dir_ / "c.csv").string(), "env_steps,return,length,cost\n").ok());
  auto missing = ReadEvalCurve(dir_ / "c.csv");
  ASSERT_FALSE(missing.ok());
  EXPECT_THAT(missing.status().message(), HasSubstr("no column 'success'"));
  ASSERT_TRUE(
      WriteFileAtomic((dir_ / "d.csv").string(), "env_steps,return,length,cost,success\n").ok());
  EXPECT_THAT(ReadEvalCurve(dir_ / "d.csv").status().message(), HasSubstr("no evaluation rows"));
}

TEST_F(ReportTest, TakesEachEvaluationsTrainingHoursFromTrainCsv) {
  ASSERT_TRUE(WriteFileAtomic((dir_ / "eval.csv").string(),
                              "update,env_steps,return,length,cost,success\n"
                              "0,0,-5,4,3,0.1\n2,200,-4,3,2,0.5\n5,500,-3,2,1,0.9\n")
                  .ok());
  // Two legs of a run (a resume): `seconds` goes on from the first leg's.
  ASSERT_TRUE(WriteFileAtomic((dir_ / "train.csv").string(),
                              "update,env_steps,samples,policy_version,seconds\n"
                              "1,100,1,1,1800\n2,200,1,2,3600\n3,300,1,3,5400\n")
                  .ok());
  auto curve = ReadEvalCurve(dir_ / "eval.csv");
  ASSERT_TRUE(curve.ok()) << curve.status().ToString();
  EXPECT_EQ((*curve)[1].update, 2);
  ASSERT_TRUE(AddTrainingHours(dir_ / "train.csv", &*curve).ok());
  EXPECT_DOUBLE_EQ((*curve)[0].hours, 0.0);  // update 0: before any training
  EXPECT_DOUBLE_EQ((*curve)[1].hours, 1.0);
  EXPECT_DOUBLE_EQ((*curve)[2].hours, -1.0);  // update 5 is not in train.csv
  ASSERT_TRUE(WriteFileAtomic((dir_ / "bad.csv").string(), "update,seconds\n1,10\n2,ten\n").ok());
  EXPECT_THAT(AddTrainingHours(dir_ / "bad.csv", &*curve).message(),
              HasSubstr("bad.csv: line 3: column 'seconds' is not a number"));
  EXPECT_THAT(AddTrainingHours(dir_ / "eval.csv", &*curve).message(),
              HasSubstr("no column 'seconds'"));
}

TEST_F(ReportTest, WritesTheBenchmarkCurvesComplexityAndEstimatorOfATinyProblem) {
  if (!HaveGnuplot()) GTEST_SKIP() << "gnuplot is not installed (deploy/install-deps.sh)";
  const std::string model = TinyModel();
  ReportOptions o = Options(model);
  o.train_config = TinyConfig();
  o.train_config_source = "tiny";
  o.train_agents = {2, 3};
  o.train_env_steps = 192;
  WriteEvalCsv(dir_ / "given", "0,0,10,-3,12,4,0.1\n1,96,10,-2,11,3,0.6\n");
  o.runs = {{"given", dir_ / "given"}};
  ASSERT_TRUE(WriteFileAtomic((dir_ / "fit.json").string(),
                              R"({"model": "m.pb", "curve_csv": "elsewhere/fit.pb.estimator.csv",
                                  "variants": [{"variant": "transfer", "mean_error_m": 47.5},
                                               {"variant": "scratch", "mean_error_m": 34.31}]})")
                  .ok());
  // Found beside the JSON when it is not where the JSON says.
  ASSERT_TRUE(WriteFileAtomic((dir_ / "fit.pb.estimator.csv").string(),
                              "variant,epoch,train_mse,validation_mse\ntransfer,1,0.5,0.6\n"
                              "transfer,2,0.4,0.5\nscratch,1,0.3,0.4\nscratch,2,0.2,0.3\n")
                  .ok());
  o.estimator_json = dir_ / "fit.json";
  // A DDQN baseline of the same problem, trained briefly.
  config::LocusConfig dq = TinyConfig();
  dq.mutable_train()->set_total_env_steps(400);
  dq.mutable_ddqn()->set_learning_starts_env_steps(100);
  dq.mutable_ddqn()->mutable_net()->add_hidden(16);
  DdqnOptions dopt;
  dopt.run_dir = (dir_ / "ddqn").string();
  dopt.log_to_stderr = false;
  ASSERT_TRUE(TrainDdqn(&dq, dopt).ok());
  o.methods.push_back({"ddqn", (dir_ / "ddqn" / "policy.pb").string()});
  auto result = WriteReport(o);
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  const std::string md = locus::testing::Slurp(result->report);
  for (const char* section : {"## Benchmark", "## Against `bayes`", "## Training curves",
                              "## Complexity", "## Estimator"})
    EXPECT_THAT(md, HasSubstr(section));
  // Every learned method, cell by cell against bayes; the scripted ones are not in it.
  EXPECT_THAT(md, HasSubstr("- **tiny** matches `bayes` in "));
  EXPECT_THAT(md, HasSubstr("- **ddqn** matches `bayes` in "));
  EXPECT_THAT(md, Not(HasSubstr("- **uniform** matches")));
  // The baselines are known by what their models are: the DDQN is, ODMTL (a model without the
  // flag actions) is not given.
  EXPECT_THAT(md, HasSubstr("The paper's ODMTL (a model without the flag actions) is not in "
                            "this report"));
  EXPECT_THAT(md, Not(HasSubstr("DDQN (a `train-ddqn` model)")));
  EXPECT_THAT(md, HasSubstr("trained for 400 of its config's 400 env steps"));
  EXPECT_THAT(md, HasSubstr("the centralized DDQN"));
  EXPECT_THAT(md, HasSubstr("| scratch | - | - | - | 34.3 | - |"));
  // The trained runs have train.csv: the curves against the training wall time too.
  EXPECT_THAT(md, HasSubstr("![curves against wall time](curves_hours.png)"));
  // gnuplot's logs and the check script are gone once the figures are drawn.
  for (const char* left : {"benchmark.log", "curves.log", "gnuplot_check.gp", "gnuplot_check.log"})
    EXPECT_FALSE(fs::exists(o.out / left)) << left;
  for (const char* png : {"benchmark.png", "curves.png", "curves_hours.png", "estimator.png"}) {
    const std::string bytes = locus::testing::Slurp(o.out / png);
    ASSERT_GT(bytes.size(), 1000u) << png;
    EXPECT_EQ(bytes.substr(1, 3), "PNG") << png;
  }
  // A replay of each learned method's first board of each scenario at the largest S, linked
  // from REPORT.md by its path in the folder; the episode logs they were drawn from are gone.
  EXPECT_THAT(md, HasSubstr("## Replays"));
  for (const char* method : {"tiny", "ddqn"}) {
    const fs::path dir = o.out / "replays" / method;
    int pictures = 0;
    for (const char* scenario : {"reachable", "unreachable", "absent"}) {
      const std::string prefix = fmt::format("episode-000000-{}-", scenario);
      for (const auto& entry : fs::directory_iterator(dir)) {
        const std::string name = entry.path().filename().string();
        if (name.rfind(prefix, 0) != 0) continue;
        ++pictures;
        EXPECT_EQ(entry.path().extension(), ".png") << name;
        EXPECT_EQ(locus::testing::Slurp(entry.path()).substr(1, 3), "PNG") << name;
        EXPECT_THAT(md, HasSubstr(fmt::format("(replays/{}/{})", method, name)));
      }
    }
    EXPECT_EQ(pictures, 3) << method;
    EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 3) << method;
  }
  EXPECT_FALSE(fs::exists(o.out / "replays" / "uniform"));
  // The folder can move: its scripts name their data and figures by file name, so a copy
  // elsewhere redraws each figure from its own CSVs.
  const fs::path moved = dir_ / "moved";
  fs::copy(o.out, moved, fs::copy_options::recursive);
  for (const char* name : {"benchmark", "curves", "estimator"}) {
    const std::string script = locus::testing::Slurp(moved / (std::string(name) + ".gp"));
    EXPECT_THAT(script, Not(HasSubstr(o.out.string()))) << name;
    fs::remove(moved / (std::string(name) + ".png"));
    ASSERT_EQ(
        std::system(
            fmt::format("cd '{}' && gnuplot {}.gp > /dev/null 2>&1", moved.string(), name).c_str()),
        0)
        << name;
    EXPECT_GT(fs::file_size(moved / (std::string(name) + ".png")), 1000u) << name;
  }

  // The benchmark's uniform rows are what a direct evaluation of the same boards gives.
  const config::LocusConfig config = TinyConfig();
  auto env = RestrictEnv(config.env(), env::Scenario::kReachable, 5e8);
  ASSERT_TRUE(env.ok());
  auto game = env::Game::Create(*env);
  ASSERT_TRUE(game.ok());
  UniformPolicy uniform;
  EvalOptions eo;
  eo.episodes = o.episodes;
  eo.seed = o.seed;
  const ScenarioSummary direct = Evaluate(*game, uniform, eo).per_scenario[0];
  const std::string bench = locus::testing::Slurp(o.out / "benchmark.csv");
  EXPECT_THAT(bench, HasSubstr(fmt::format("uniform,5e+08,reachable,6,{:.6g},{:.6g},{:.6g},",
                                           direct.success_rate(), direct.mean_length(),
                                           direct.mean_cost())));
  // So are the Bayesian searcher's; the oracle succeeds everywhere.
  BayesPolicy bayes;
  const ScenarioSummary searched = Evaluate(*game, bayes, eo).per_scenario[0];
  EXPECT_THAT(bench, HasSubstr(fmt::format("bayes,5e+08,reachable,6,{:.6g},{:.6g},{:.6g},",
                                           searched.success_rate(), searched.mean_length(),
                                           searched.mean_cost())));
  for (const char* sc : {"reachable", "unreachable", "absent"})
    EXPECT_THAT(bench, HasSubstr(fmt::format("oracle,5e+08,{},6,1,", sc)));
  // 5 methods (uniform, bayes, oracle, tiny, ddqn) x 3 strengths x (3 scenarios + overall),
  // and the header.
  EXPECT_EQ(std::count(bench.begin(), bench.end(), '\n'), 1 + 5 * 3 * 4);

  // The complexity rows: the model's networks at each team size, with timed decisions.
  const std::string complexity = locus::testing::Slurp(o.out / "complexity.csv");
  const nn::ModelBundle tiny = actor::NewModelBundle(config, nullptr);
  const double mflops3 = 2.0 * 3 * tiny.actor->MacsPerSample() / 1e6;
  EXPECT_THAT(complexity, HasSubstr(fmt::format("tiny,3,{},{},{},{:.4f},", tiny.actor->num_params(),
                                                tiny.critic->num_params(),
                                                tiny.encoder->num_params(), mflops3)));
  EXPECT_THAT(complexity, HasSubstr("uniform,2,0,0,0,0.0000,"));
  // The DDQN's one Q network per team size: 11^N outputs.
  config::LocusConfig dq3 = dq;
  dq3.mutable_env()->set_num_agents(3);
  auto spec3 = DdqnNetSpec(dq3);
  ASSERT_TRUE(spec3.ok());
  const nn::PolicyNet<float> q3(*spec3);
  EXPECT_THAT(complexity, HasSubstr(fmt::format("ddqn,3,{},0,0,{:.4f},", spec3->ParamCount(),
                                                2.0 * q3.MacsPerSample() / 1e6)));
  // The networks alone are timed for every method with networks (the last column), not for
  // the scripted ones.
  EXPECT_THAT(md, HasSubstr("networks alone (us)"));
  std::stringstream complexity_rows(complexity);
  std::string line;
  std::getline(complexity_rows, line);
  EXPECT_THAT(line, ::testing::EndsWith(",network_us"));
  int timed = 0;
  while (std::getline(complexity_rows, line)) {
    const double network_us = std::atof(line.substr(line.rfind(',') + 1).c_str());
    if (line.rfind("uniform,", 0) == 0 || line.rfind("bayes,", 0) == 0 ||
        line.rfind("oracle,", 0) == 0) {
      EXPECT_EQ(network_us, 0.0) << line;
    } else {
      EXPECT_GT(network_us, 0.0) << line;
      ++timed;
    }
  }
  EXPECT_EQ(timed, 4);  // tiny and ddqn at N = 2, 3

  // The two trained runs (N = 2, 3) and the given one, each in the curves table.
  EXPECT_THAT(md, HasSubstr("| given ("));
  // 0.6 < 0.9; no train.csv: no hours.
  EXPECT_THAT(md, HasSubstr("| 2 | 96 | - | 60.0% | 60.0% | not reached | - |"));
  for (int n : {2, 3}) {
    const fs::path run = o.out / "train" / fmt::format("n{}", n);
    EXPECT_TRUE(fs::exists(run / "policy.pb")) << run;
    EXPECT_THAT(md, HasSubstr(fmt::format("| N={} (", n)));
  }
  // A second report resumes the finished runs instead of training them again.
  const int64_t rows = locus::testing::CsvRows(o.out / "train" / "n2" / "train.csv");
  auto again = WriteReport(o);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(locus::testing::CsvRows(o.out / "train" / "n2" / "train.csv"), rows);
}

// A stop signal while the report trains: the run checkpoints, the report stops with an
// error that says so and writes no REPORT.md; the same options again resume the run to its end.
TEST_F(ReportTest, AStopCheckpointsTheRunItTrainsAndTheSameCommandResumesIt) {
  if (!HaveGnuplot()) GTEST_SKIP() << "gnuplot is not installed (deploy/install-deps.sh)";
  ReportOptions o = Options(TinyModel(/*flag_actions=*/false));  // an ODMTL model
  o.train_config = TinyConfig();
  o.train_config_source = "tiny";
  o.train_agents = {2};
  o.train_env_steps = 4800;  // 100 updates of 48 env steps
  const fs::path train_csv = o.out / "train" / "n2" / "train.csv";
  std::atomic<bool> stop{false};
  o.stop = &stop;
  // The "signal" comes once the first update is logged.
  std::thread signal([&] {
    const bool trained = locus::testing::WaitFor(
        [&] { return fs::exists(train_csv) && locus::testing::CsvRows(train_csv) >= 1; },
        std::chrono::seconds(60));
    EXPECT_TRUE(trained);
    stop = true;
  });
  auto stopped = WriteReport(o);
  signal.join();
  ASSERT_FALSE(stopped.ok());
  EXPECT_THAT(stopped.status().message(), HasSubstr("stopped by a signal"));
  EXPECT_THAT(stopped.status().message(), HasSubstr("training N = 2 checkpointed in"));
  EXPECT_FALSE(fs::exists(o.out / "REPORT.md"));
  ASSERT_TRUE(FindLatestCheckpoint((o.out / "train" / "n2").string()).ok());
  const int64_t rows_at_stop = locus::testing::CsvRows(train_csv);
  EXPECT_LT(rows_at_stop, 100);
  stop = false;
  auto done = WriteReport(o);
  ASSERT_TRUE(done.ok()) << done.status().ToString();
  const std::string md = locus::testing::Slurp(done->report);
  EXPECT_THAT(md, HasSubstr("## Training curves"));
  EXPECT_EQ(locus::testing::CsvRows(train_csv), 100);
  // Its one method is known as the paper's ODMTL by its model, whatever its name.
  EXPECT_THAT(md, HasSubstr("greedy (masked argmax), without the flag actions (ODMTL)"));
  EXPECT_THAT(md, HasSubstr("The paper's DDQN (a `train-ddqn` model) is not in this report"));
}

TEST_F(ReportTest, BadInputGetsAnErrorNamingIt) {
  const std::string model = TinyModel();
  {
    ReportOptions o = Options(model);
    o.gnuplot = (dir_ / "no-gnuplot").string();
    auto r = WriteReport(o);
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("the figures need gnuplot"));
  }
  if (!HaveGnuplot()) GTEST_SKIP() << "gnuplot is not installed (deploy/install-deps.sh)";
  {
    ReportOptions o = Options((dir_ / "missing.pb").string());
    auto r = WriteReport(o);
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("method tiny:"));
    EXPECT_THAT(r.status().message(), HasSubstr("missing.pb"));
  }
  {
    ReportOptions o = Options(model);
    o.methods.push_back({"uniform", model});
    EXPECT_THAT(WriteReport(o).status().message(), HasSubstr("'uniform' is given twice"));
  }
  {
    ReportOptions o = Options(model);
    o.runs = {{"nowhere", dir_ / "nowhere"}};
    auto r = WriteReport(o);
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("run nowhere:"));
    EXPECT_THAT(r.status().message(), HasSubstr("eval.csv"));
  }
  {
    ReportOptions o = Options(model);
    ASSERT_TRUE(WriteFileAtomic((dir_ / "bad.json").string(), R"({"variants": 3})").ok());
    o.estimator_json = dir_ / "bad.json";
    EXPECT_THAT(WriteReport(o).status().message(), HasSubstr("not fit-estimator's JSON output"));
  }
  {
    // A model of another grid than the benchmark's config.
    ReportOptions o = Options(model);
    config::LocusConfig other = TinyConfig();
    other.mutable_env()->set_height(12);
    other.mutable_env()->set_width(12);
    o.config = other;
    EXPECT_THAT(WriteReport(o).status().message(), HasSubstr("the encoder embeds 10 x 10"));
  }
  // The command line: a method without its model file.
  locus::testing::Child c = locus::testing::Spawn(
      {LOCUS_REPORT_BIN, "--out", (dir_ / "r").string(), "--method", "tiny"}, dir_, "cli");
  EXPECT_EQ(locus::testing::Wait(c), 2);
  EXPECT_THAT(locus::testing::Slurp(c.err), HasSubstr("--method tiny: give NAME=MODEL_FILE"));
}

}  // namespace
}  // namespace locus::learner
