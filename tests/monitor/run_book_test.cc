// The monitor's page model (learner/monitor/run_book.h, page.h): status samples in, runs, curve
// points and actor rows out; stale and rejecting actors; the history bound; what it refuses;
// the CSVs of a run directory; and escaping of everything that came off the wire.
#include "learner/monitor/run_book.h"

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "idl/topics.h"
#include "learner/monitor/page.h"

namespace locus::monitor {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using namespace std::chrono_literals;

idl::v2::ActorReport Actor(uint32_t id, bool live = true, uint64_t rejected = 0) {
  idl::v2::ActorReport a;
  a.actor_id(id);
  a.host("node-" + std::to_string(id));
  a.pid(1000 + id);
  a.envs(4);
  a.live(live);
  a.policy_version(9);
  a.chunks_used(5);
  a.chunks_rejected(rejected);
  if (rejected > 0) a.last_reject("shape: actor_obs has 3 floats");
  a.heard_s_ago(0.2);
  return a;
}

idl::v2::LearnerStatus Status(const std::string& run, int64_t update) {
  idl::v2::LearnerStatus s;
  s.schema_version(idl::kStatusSchemaVersion);
  s.run_id("id-" + run);
  s.run(run);
  s.host("learner-host");
  s.pid(42);
  s.state("training");
  s.update(update);
  s.policy_version(update);
  s.env_steps(static_cast<uint64_t>(update) * 100);
  s.total_env_steps(10000);
  s.env_steps_per_s(500);
  s.eta_s(60);
  s.train_return(-3.5);
  s.eval_env_steps(update * 100);
  s.eval_success(0.5);
  s.eval_success_by_scenario({0.25, 1.0, -1.0});
  s.eval_length_by_scenario({10, 1, -1});
  s.eval_return_by_scenario({-5, 1, -1});
  s.live_actors(2);
  s.actors({Actor(0), Actor(1)});
  return s;
}

const Clock::time_point t0 = Clock::time_point() + 1000s;

TEST(RunBookTest, StatusesMakeRowsCurvesAndActors) {
  RunBook book;
  for (int u = 1; u <= 5; ++u) ASSERT_TRUE(book.AddStatus(Status("alpha", u), t0 + u * 1s));
  ASSERT_TRUE(book.AddStatus(Status("beta", 2), t0 + 1s));
  const auto runs = book.Runs(t0 + 6s);
  ASSERT_EQ(runs.size(), 2u);
  const RunRow& a = runs[0];
  EXPECT_EQ(a.name, "alpha");
  EXPECT_EQ(a.update, 5);
  EXPECT_EQ(a.env_steps, 500u);
  EXPECT_DOUBLE_EQ(a.percent, 5.0);
  EXPECT_DOUBLE_EQ(a.last_update_age_s, 1.0);
  EXPECT_EQ(a.state, "training");
  EXPECT_DOUBLE_EQ(a.eval_success_by_scenario[0], 0.25);
  EXPECT_EQ(a.points, 5u);
  const auto curve = book.Curve("alpha");
  ASSERT_EQ(curve.size(), 5u);
  EXPECT_EQ(curve.front().update, 1);
  EXPECT_EQ(curve.back().env_steps, 500);
  EXPECT_DOUBLE_EQ(curve.back().eval_success_by_scenario[1], 1.0);
  // The same update again (a resumed learner) changes the newest status, not the history.
  ASSERT_TRUE(book.AddStatus(Status("alpha", 5), t0 + 7s));
  EXPECT_EQ(book.Curve("alpha").size(), 5u);
  const auto actors = book.Actors("alpha", t0 + 7s);
  ASSERT_EQ(actors.size(), 2u);
  EXPECT_EQ(actors[1].host, "node-1");
  EXPECT_EQ(actors[1].policy_lag, 5 - 9);
  EXPECT_EQ(actors[0].state, "live");
  EXPECT_FALSE(actors[0].stale);
  EXPECT_TRUE(book.Curve("gamma").empty());
  EXPECT_FALSE(book.Run("gamma", t0).has_value());
}

TEST(RunBookTest, StaleAndRejectingActorsAreMarked) {
  RunBook::Options options;
  options.stale_actor_s = 5;
  options.reject_window = 3;
  RunBook book(options);
  idl::v2::LearnerStatus s = Status("run", 10);
  s.actors({Actor(0), Actor(1, /*live=*/false), Actor(2, true, /*rejected=*/4)});
  s.actors()[0].heard_s_ago(0.5);
  ASSERT_TRUE(book.AddStatus(s, t0));
  auto rows = book.Actors("run", t0 + 1s);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].state, "live");
  EXPECT_EQ(rows[1].state, "lost");
  EXPECT_TRUE(rows[1].stale);
  EXPECT_TRUE(rows[2].rejecting);
  EXPECT_EQ(rows[2].last_reject, "shape: actor_obs has 3 floats");
  // Past the stale time without a status or a heartbeat, a live actor is "silent".
  rows = book.Actors("run", t0 + 10s);
  EXPECT_EQ(rows[0].state, "silent");
  EXPECT_TRUE(rows[0].stale);
  // ... unless the monitor heard its heartbeat.
  idl::v2::ActorHeartbeat hb;
  hb.schema_version(idl::kStatusSchemaVersion);
  hb.actor_id(0);
  hb.run_id("id-run");
  ASSERT_TRUE(book.AddHeartbeat(hb, t0 + 9s));
  rows = book.Actors("run", t0 + 10s);
  EXPECT_EQ(rows[0].state, "live");
  EXPECT_NEAR(rows[0].heard_s_ago, 1.0, 1e-9);
  // Rejects that stopped growing for reject_window updates no longer mark the actor.
  for (int u = 11; u <= 14; ++u) {
    idl::v2::LearnerStatus later = s;
    later.update(u);
    ASSERT_TRUE(book.AddStatus(later, t0 + 11s));
  }
  EXPECT_FALSE(book.Actors("run", t0 + 11s)[2].rejecting);
  // A training run whose learner went quiet is "silent"; a finished one is not.
  RunBook::Options quick;
  quick.silent_run_s = 30;
  RunBook other(quick);
  ASSERT_TRUE(other.AddStatus(Status("a", 1), t0));
  idl::v2::LearnerStatus done = Status("b", 1);
  done.state("finished");
  ASSERT_TRUE(other.AddStatus(done, t0));
  EXPECT_EQ(other.Run("a", t0 + 31s)->state, "silent");
  EXPECT_EQ(other.Run("b", t0 + 31s)->state, "finished");
}

TEST(RunBookTest, HistoryAndRunsAreBounded) {
  RunBook::Options options;
  options.max_points = 64;
  options.max_runs = 3;
  RunBook book(options);
  for (int u = 1; u <= 1000; ++u) ASSERT_TRUE(book.AddStatus(Status("long", u), t0));
  const auto curve = book.Curve("long");
  EXPECT_LE(curve.size(), 64u);
  EXPECT_GE(curve.size(), 32u);
  // Every second point dropped when full: the whole span is kept.
  EXPECT_EQ(curve.front().update, 1);
  EXPECT_EQ(curve.back().update, 1000);
  for (size_t i = 1; i < curve.size(); ++i) EXPECT_GT(curve[i].update, curve[i - 1].update);
  // Runs beyond max_runs: the one heard of least recently goes.
  ASSERT_TRUE(book.AddStatus(Status("r1", 1), t0 + 1s));
  ASSERT_TRUE(book.AddStatus(Status("r2", 1), t0 + 2s));
  ASSERT_TRUE(book.AddStatus(Status("r3", 1), t0 + 3s));
  EXPECT_EQ(book.Runs(t0 + 4s).size(), 3u);
  EXPECT_FALSE(book.Run("long", t0 + 4s).has_value());
  // Long strings are cut.
  idl::v2::LearnerStatus s = Status("r3", 2);
  s.host(std::string(100000, 'h'));
  s.actors({Actor(0)});
  s.actors()[0].last_reject(std::string(100000, 'x'));
  ASSERT_TRUE(book.AddStatus(s, t0 + 5s));
  EXPECT_LE(book.Run("r3", t0 + 5s)->host.size(), 255u);
  EXPECT_LE(book.Actors("r3", t0 + 5s)[0].last_reject.size(), 200u);
}

TEST(RunBookTest, RefusesOtherSchemasRunNamesAndShapes) {
  RunBook book;
  idl::v2::LearnerStatus s = Status("ok", 1);
  s.schema_version(1);
  EXPECT_FALSE(book.AddStatus(s, t0));
  EXPECT_THAT(book.last_rejection(), HasSubstr("schema 1"));
  s = Status("<script>alert(1)</script>", 1);
  EXPECT_FALSE(book.AddStatus(s, t0));
  EXPECT_THAT(book.last_rejection(), HasSubstr("is not a run name"));
  s = Status("ok", 1);
  s.eval_success_by_scenario({1, 2});
  EXPECT_FALSE(book.AddStatus(s, t0));
  s = Status("ok", 1);
  s.eval_length_by_scenario({});
  EXPECT_FALSE(book.AddStatus(s, t0));
  idl::v2::ActorHeartbeat hb;
  hb.schema_version(7);
  EXPECT_FALSE(book.AddHeartbeat(hb, t0));
  EXPECT_EQ(book.rejected(), 5);
  EXPECT_EQ(book.accepted(), 0);
  EXPECT_TRUE(book.Runs(t0).empty());
}

TEST(RunBookTest, ReadsARunDirectorysCsvs) {
  const std::filesystem::path dir = std::filesystem::path(::testing::TempDir()) /
                                    ("locus_monitor_csv_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "train.csv") << "update,env_steps,seconds,env_steps_per_s,train_return,"
                                      "approx_kl\n1,100,1.5,66.7,-9,0.01\n2,200,3,66.7,-7,0.02\n"
                                      "3,300,4.5,66.7,-5,0.015\n";
  std::ofstream(dir / "eval.csv")
      << "update,env_steps,episodes,success,reachable_episodes,reachable_success,"
         "reachable_length,unreachable_episodes,unreachable_success,unreachable_length,"
         "absent_episodes,absent_success,absent_length\n"
         "0,0,10,0.1,5,0.2,30,5,0,50,0,0,0\n2,200,10,0.6,5,0.4,12,5,0.8,1,0,0,0\n";
  RunBook book;
  ASSERT_TRUE(book.LoadRunDir(dir.string(), "finished-run").ok());
  const auto curve = book.Curve("finished-run");
  ASSERT_EQ(curve.size(), 3u);
  EXPECT_DOUBLE_EQ(curve[0].eval_success, 0.1);  // the evaluation before update 1
  EXPECT_DOUBLE_EQ(curve[1].eval_success, 0.6);  // the one at 200 env steps
  EXPECT_DOUBLE_EQ(curve[2].eval_success_by_scenario[1], 0.8);
  EXPECT_DOUBLE_EQ(curve[2].eval_success_by_scenario[2], -1);  // no absent episode
  EXPECT_DOUBLE_EQ(curve[2].train_return, -5);
  EXPECT_DOUBLE_EQ(curve[2].wall_s, 4.5);
  const auto row = book.Run("finished-run", t0);
  ASSERT_TRUE(row.has_value());
  EXPECT_EQ(row->state, "finished");
  EXPECT_TRUE(row->from_run_dir);
  // A bad file is named with its line.
  std::ofstream(dir / "train.csv") << "update,env_steps\n1,100\n2,oops\n";
  locus::Status bad = book.LoadRunDir(dir.string(), "finished-run");
  EXPECT_THAT(bad.message(), HasSubstr("train.csv:3: column env_steps = 'oops' is not a number"));
  std::filesystem::remove(dir / "eval.csv");
  EXPECT_THAT(book.LoadRunDir(dir.string(), "x").message(), HasSubstr("eval.csv"));
  std::filesystem::remove_all(dir);
}

TEST(PageTest, EscapesEverythingFromTheWire) {
  EXPECT_EQ(HtmlEscape("<b a=\"1\">'&'</b>"), "&lt;b a=&quot;1&quot;&gt;&#39;&amp;&#39;&lt;/b&gt;");
  EXPECT_EQ(HtmlEscape(std::string("a\x01\x1b"
                                   "b\tc",
                                   6)),
            "ab\tc");
  EXPECT_EQ(UrlSegment("run-1.a_b"), "run-1.a_b");
  EXPECT_EQ(UrlSegment("a b/<"), "a%20b%2F%3C");
  RunBook book;
  idl::v2::LearnerStatus s = Status("run", 1);
  s.host("<img src=x onerror=alert(1)>");
  s.state("<script>");
  s.actors({Actor(0, true, 1)});
  s.actors()[0].host("\"><script>alert(2)</script>");
  s.actors()[0].last_reject("</td><script>alert(3)</script>\xff\xfe");
  ASSERT_TRUE(book.AddStatus(s, t0));
  PageContext context;
  const std::string index = IndexPage(book, context, t0);
  const std::string page = *RunPage(book, "run", context, t0);
  for (const std::string& html : {index, page}) {
    EXPECT_THAT(html, Not(HasSubstr("<img src=x")));
    EXPECT_THAT(html, Not(HasSubstr("<script>alert")));
    EXPECT_THAT(html, Not(HasSubstr("class=\"state-<script>")));
  }
  EXPECT_THAT(index, HasSubstr("&lt;img src=x onerror=alert(1)&gt;"));
  EXPECT_THAT(page, HasSubstr("&lt;/td&gt;&lt;script&gt;alert(3)&lt;/script&gt;"));
  // The only scripts are the monitor's own.
  EXPECT_EQ(page.find("<script", 0), page.find("<script src=\"/static/chart.min.js\">"));
  // JSON with bytes that are not UTF-8 is written, not thrown.
  const std::string json = Dump(*RunApi(book, "run", t0));
  EXPECT_THAT(json, HasSubstr("alert(3)"));
  EXPECT_EQ(nlohmann::json::parse(json)["actors"][0]["host"], "\"><script>alert(2)</script>");
}

TEST(PageTest, PagesAndApiShowTheRuns) {
  RunBook book;
  for (int u = 1; u <= 3; ++u) ASSERT_TRUE(book.AddStatus(Status("alpha", u), t0));
  PageContext context;
  context.domain = 17;
  const std::string index = IndexPage(book, context, t0 + 2s);
  EXPECT_THAT(index, HasSubstr("DDS domain 17"));
  EXPECT_THAT(index, HasSubstr("<a href=\"/run/alpha\">alpha</a>"));
  EXPECT_THAT(index, HasSubstr("learner-host"));
  EXPECT_THAT(index, HasSubstr("r 25.0% / u 100.0% / a -"));
  const std::string page = *RunPage(book, "alpha", context, t0 + 2s);
  EXPECT_THAT(page, HasSubstr("data-points=\"3\""));
  EXPECT_THAT(page, HasSubstr("<canvas id=\"chart-success\">"));
  size_t rows = 0;
  for (size_t at = page.find("<tr class=\"actor "); at != std::string::npos;
       at = page.find("<tr class=\"actor ", at + 1))
    ++rows;
  EXPECT_EQ(rows, 2u);
  EXPECT_FALSE(RunPage(book, "nope", context, t0).has_value());
  const nlohmann::json runs = RunsApi(book, t0);
  ASSERT_EQ(runs["runs"].size(), 1u);
  EXPECT_EQ(runs["runs"][0]["update"], 3);
  const nlohmann::json curve = *CurveApi(book, "alpha");
  EXPECT_EQ(curve["points"], 3);
  EXPECT_EQ(curve["env_steps"][2], 300);
  EXPECT_TRUE(curve["eval_success_absent"][0].is_null());
  EXPECT_EQ((*RunApi(book, "alpha", t0))["actors"].size(), 2u);
  EXPECT_FALSE(MonitorScript().empty());
  EXPECT_GT(ChartJs().size(), 100000u);  // Chart.js itself, embedded
  EXPECT_THAT(std::string(ChartJs().substr(0, 200)), HasSubstr("Chart.js"));
}

}  // namespace
}  // namespace locus::monitor
