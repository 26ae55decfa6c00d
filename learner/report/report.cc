#include "learner/report/report.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>

#include "actor/model_factory.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_bundle.h"
#include "common/nn/threads.h"
#include "common/rng.h"
#include "env/game.h"
#include "learner/eval/ddqn_policy.h"
#include "learner/eval/evaluate.h"
#include "learner/eval/model_policy.h"
#include "learner/replay/replay.h"
#include "learner/training/trainer.h"

extern char** environ;

namespace locus::learner {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

// The numeric columns `wanted` of a CSV file with a header, by name (columns added later do not
// move them), row by row; `optional` columns may be absent (NaN). Errors name the file, the
// line and the column.
StatusOr<std::vector<std::vector<double>>> ReadCsvColumns(const fs::path& path,
                                                          const std::vector<std::string>& wanted,
                                                          const std::set<std::string>& optional) {
  auto text = ReadFile(path.string());
  if (!text.ok()) return text.status();
  std::istringstream in(*text);
  std::string line;
  if (!std::getline(in, line)) return InvalidArgument(path.string() + ": empty, no header");
  std::map<std::string, int> index;
  {
    std::istringstream header(line);
    std::string name;
    for (int i = 0; std::getline(header, name, ','); ++i) index[name] = i;
  }
  std::vector<int> col(wanted.size(), -1);
  for (size_t i = 0; i < wanted.size(); ++i) {
    auto it = index.find(wanted[i]);
    if (it != index.end())
      col[i] = it->second;
    else if (!optional.count(wanted[i]))
      return InvalidArgument(
          fmt::format("{}: no column '{}' in the header", path.string(), wanted[i]));
  }
  std::vector<std::vector<double>> rows;
  for (int row = 2; std::getline(in, line); ++row) {
    if (line.empty()) continue;
    std::vector<std::string> cells;
    std::istringstream cs(line);
    for (std::string cell; std::getline(cs, cell, ',');) cells.push_back(cell);
    std::vector<double> v(wanted.size(), std::nan(""));
    for (size_t i = 0; i < wanted.size(); ++i) {
      if (col[i] < 0) continue;
      const size_t c = static_cast<size_t>(col[i]);
      char* end = nullptr;
      if (c < cells.size()) v[i] = std::strtod(cells[c].c_str(), &end);
      if (c >= cells.size() || end == cells[c].c_str() || *end != '\0' || !std::isfinite(v[i]))
        return InvalidArgument(
            fmt::format("{}: line {}: column '{}' is not a number", path.string(), row, wanted[i]));
    }
    rows.push_back(std::move(v));
  }
  return rows;
}

}  // namespace

StatusOr<std::vector<CurvePoint>> ReadEvalCurve(const fs::path& eval_csv) {
  auto rows = ReadCsvColumns(
      eval_csv, {"env_steps", "return", "length", "cost", "success", "update"}, {"update"});
  if (!rows.ok()) return rows.status();
  std::vector<CurvePoint> curve;
  for (const std::vector<double>& v : *rows)
    curve.push_back({static_cast<int64_t>(v[0]), v[1], v[2], v[3], v[4],
                     std::isnan(v[5]) ? -1 : static_cast<int64_t>(v[5])});
  if (curve.empty()) return InvalidArgument(eval_csv.string() + ": no evaluation rows");
  return curve;
}

Status AddTrainingHours(const fs::path& train_csv, std::vector<CurvePoint>* curve) {
  auto rows = ReadCsvColumns(train_csv, {"update", "seconds"}, {});
  if (!rows.ok()) return rows.status();
  std::map<int64_t, double> seconds = {{0, 0.0}};
  for (const std::vector<double>& v : *rows) seconds[static_cast<int64_t>(v[0])] = v[1];
  for (CurvePoint& p : *curve) {
    auto it = seconds.find(p.update);
    if (it != seconds.end()) p.hours = it->second / 3600.0;
  }
  return Status::Ok();
}

std::optional<int64_t> EnvStepsToReach(const std::vector<CurvePoint>& curve, double target) {
  for (const CurvePoint& p : curve)
    if (p.success >= target) return p.env_steps;
  return std::nullopt;
}

namespace {

constexpr std::array<env::Scenario, env::kNumScenarios> kScenarios = {
    env::Scenario::kReachable, env::Scenario::kUnreachable, env::Scenario::kAbsent};

// Times the team decisions of the policy it wraps.
class TimedPolicy : public TeamPolicy {
 public:
  explicit TimedPolicy(TeamPolicy* inner) : inner_(inner) {}
  std::string name() const override { return inner_->name(); }
  void BeginEpisode(const env::State& state) override { inner_->BeginEpisode(state); }
  void Act(const env::State& state, std::span<int> actions) override {
    const auto t0 = Clock::now();
    inner_->Act(state, actions);
    seconds_ += std::chrono::duration<double>(Clock::now() - t0).count();
    ++decisions_;
  }
  int64_t decisions() const { return decisions_; }
  double mean_us() const { return decisions_ ? 1e6 * seconds_ / decisions_ : 0.0; }

 private:
  TeamPolicy* inner_;
  double seconds_ = 0;
  int64_t decisions_ = 0;
};

// A method of the benchmark, loaded: a scripted one (no model: uniform, bayes, oracle), a model
// file's networks (an actor), or a DDQN baseline's network.
// The methods every benchmark has, before the ones given (Report::methods_).
constexpr size_t kScripted = 3;

struct Method {
  std::string name;
  std::string model_path;
  std::optional<nn::ModelBundle> model;
  config::LocusConfig config;  // the model's saved config (its architecture)
  std::shared_ptr<nn::PolicyNet<float>> ddqn;
  int64_t ddqn_env_steps = 0;  // what the DDQN trained for

  bool learned() const { return model || ddqn; }
  // The paper's ODMTL: a learned team without the two flag actions.
  bool odmtl() const { return model && !config.env().flag_actions(); }
  std::unique_ptr<TeamPolicy> MakePolicy(nn::ModelBundle* bundle, double threshold,
                                         nn::PolicyNet<float>* q = nullptr) const {
    if (q != nullptr) return std::make_unique<DdqnPolicy>(q, name);
    if (bundle == nullptr) {
      if (name == "bayes") return std::make_unique<BayesPolicy>();
      if (name == "oracle") return std::make_unique<OraclePolicy>();
      return std::make_unique<UniformPolicy>();
    }
    auto p = std::make_unique<GreedyModelPolicy>(bundle, name);
    p->set_flag_belief_threshold(threshold);
    return p;
  }
};

void Merge(ScenarioSummary& into, const ScenarioSummary& s) {
  into.episodes += s.episodes;
  into.successes += s.successes;
  into.total_length += s.total_length;
  into.total_cost += s.total_cost;
  into.total_return += s.total_return;
  into.wrong_absent_flags += s.wrong_absent_flags;
  into.wrong_unreachable_flags += s.wrong_unreachable_flags;
  into.timeouts += s.timeouts;
}

struct BenchRow {
  std::string method;
  double strength = 0;
  std::string scenario;  // or "overall"
  ScenarioSummary summary;
};

struct ComplexityRow {
  std::string method;
  int agents = 0;
  int64_t actor_params = 0, critic_params = 0, encoder_params = 0;
  double mflops_per_decision = 0;  // the team's: N actor passes (multiply-add = 2 FLOPs)
  double decision_us = 0;
  int64_t decisions = 0;
  // The networks alone, per team decision: N passes of batch 1 (each agent's own, as deployed)
  // of the actor, or one pass of the DDQN's Q network.
  double network_us = 0;
};

std::string Sci(double s) { return fmt::format("{:.0e}", s); }

// Runs `gnuplot script` in the script's directory (the scripts name their data and PNGs by
// file name, so that a report's folder can move and its figures still redraw), its output into
// script.log, removed when it succeeds; an error with the log's tail.
Status RunGnuplot(const std::string& gnuplot, const fs::path& script) {
  const fs::path log = fs::path(script).replace_extension(".log");
  const fs::path dir = script.has_parent_path() ? script.parent_path() : fs::path(".");
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  posix_spawn_file_actions_addchdir_np(&actions, dir.c_str());
  std::string script_arg = script.filename().string();
  std::string program = gnuplot;
  char* argv[] = {program.data(), script_arg.data(), nullptr};
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, gnuplot.c_str(), &actions, nullptr, argv, environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0)
    return FailedPrecondition(
        fmt::format("cannot run '{}' ({}): the figures need gnuplot "
                    "(deploy/install-deps.sh installs gnuplot-nox)",
                    gnuplot, std::strerror(rc)));
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    auto text = ReadFile(log.string());
    std::string tail = text.ok() ? *text : "";
    if (tail.size() > 600) tail = tail.substr(tail.size() - 600);
    return Internal(fmt::format("gnuplot failed on {}: {}", script.string(), tail));
  }
  std::error_code ec;
  fs::remove(log, ec);  // nothing to read in it
  return Status::Ok();
}

std::string Quoted(const fs::path& p) {
  std::string s = p.string(), out = "'";
  for (char c : s) out += c == '\'' ? std::string("''") : std::string(1, c);
  return out + "'";
}

class Report {
 public:
  explicit Report(const ReportOptions& options) : o_(options) {}

  StatusOr<ReportResult> Write() {
    LOCUS_RETURN_IF_ERROR(Check());
    LOCUS_RETURN_IF_ERROR(Train());
    LOCUS_RETURN_IF_ERROR(Benchmark());
    LOCUS_RETURN_IF_ERROR(Replays());
    LOCUS_RETURN_IF_ERROR(Curves());
    LOCUS_RETURN_IF_ERROR(Complexity());
    LOCUS_RETURN_IF_ERROR(Estimator());
    const fs::path report = o_.out / "REPORT.md";
    LOCUS_RETURN_IF_ERROR(WriteFileAtomic(report.string(), Markdown()));
    return ReportResult{report, files_};
  }

 private:
  bool Stopped() const { return o_.stop != nullptr && o_.stop->load(); }
  Status StoppedError(const std::string& where) const {
    return FailedPrecondition(
        fmt::format("stopped by a signal ({}); no REPORT.md written: the same command resumes "
                    "the runs it trains from their checkpoints",
                    where));
  }

  void Log(const std::string& line) const {
    if (o_.log_progress) std::fprintf(stderr, "locus-report: %s\n", line.c_str());
  }

  Status Put(const std::string& name, const std::string& text) {
    const fs::path p = o_.out / name;
    LOCUS_RETURN_IF_ERROR(WriteFileAtomic(p.string(), text));
    files_.push_back(p);
    return Status::Ok();
  }

  // Writes NAME.gp and runs it; the PNG it draws is NAME.png.
  Status Plot(const std::string& name, int height, const std::string& body) {
    const std::string script = fmt::format(
        "set datafile separator ','\nset terminal pngcairo noenhanced size 1400,{} font "
        "'sans,10'\nset output {}\nset grid\n{}",
        height, Quoted(name + ".png"), body);
    LOCUS_RETURN_IF_ERROR(Put(name + ".gp", script));
    LOCUS_RETURN_IF_ERROR(RunGnuplot(o_.gnuplot, o_.out / (name + ".gp")));
    files_.push_back(o_.out / (name + ".png"));
    return Status::Ok();
  }

  Status Check() {
    std::error_code ec;
    fs::create_directories(o_.out, ec);
    if (ec) return InvalidArgument(fmt::format("--out {}: {}", o_.out.string(), ec.message()));
    if (o_.episodes < 1) return InvalidArgument("episodes must be >= 1");
    if (o_.strengths.empty()) return InvalidArgument("no source strength to benchmark");
    for (double s : o_.strengths)
      if (!(s > 0)) return InvalidArgument(fmt::format("strength {} is not > 0", s));
    for (int n : o_.team_sizes)
      if (n < 1 || n > 64) return InvalidArgument(fmt::format("team size {} is not 1..64", n));
    if (!(o_.target_success > 0 && o_.target_success <= 1))
      return InvalidArgument(fmt::format("target success {} is not in (0, 1]", o_.target_success));
    // gnuplot first: everything else takes time.
    LOCUS_RETURN_IF_ERROR(Put("gnuplot_check.gp", "print 'ok'\n"));
    LOCUS_RETURN_IF_ERROR(RunGnuplot(o_.gnuplot, o_.out / "gnuplot_check.gp"));
    std::error_code removed;
    fs::remove(o_.out / "gnuplot_check.gp", removed);
    // The scripted methods (kScripted of them, first): the lawnmower, the Bayesian searcher and
    // the bound.
    for (const char* scripted : {"uniform", "bayes", "oracle"})
      methods_.push_back({scripted, "", std::nullopt, {}, nullptr});
    std::set<std::string> names = {"uniform", "bayes", "oracle"};
    for (const ReportMethod& m : o_.methods) {
      if (m.name.empty() || m.name.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQR"
                                                     "STUVWXYZ0123456789_-") != std::string::npos)
        return InvalidArgument(
            fmt::format("method name '{}': use letters, digits, _ and -", m.name));
      if (!names.insert(m.name).second)
        return InvalidArgument(fmt::format(
            "method '{}' is given twice (uniform, bayes and oracle are built in)", m.name));
      auto file = nn::ReadModelFile(m.model_path);
      if (!file.ok()) return InvalidArgument("method " + m.name + ": " + file.status().message());
      if (IsDdqnModelFile(*file)) {
        auto loaded = LoadDdqnModel(*file, m.model_path);
        if (!loaded.ok())
          return InvalidArgument("method " + m.name + ": " + loaded.status().message());
        Method method{m.name, m.model_path, std::nullopt, loaded->config, nullptr};
        method.ddqn = std::move(loaded->net);
        method.ddqn_env_steps = loaded->env_steps;
        methods_.push_back(std::move(method));
        continue;
      }
      auto bundle = nn::ModelBundle::FromFile(*file, m.model_path);
      if (!bundle.ok())
        return InvalidArgument("method " + m.name + ": " + bundle.status().message());
      if (!file->has_config())
        return InvalidArgument(
            fmt::format("method {}: {} carries no config", m.name, m.model_path));
      methods_.push_back(
          {m.name, m.model_path, std::move(bundle).value(), file->config(), nullptr});
    }
    if (o_.config) {
      config_ = *o_.config;
      config_source_ = o_.config_source;
    } else if (methods_.size() > kScripted) {
      config_ = methods_[kScripted].config;
      config_source_ = methods_[kScripted].model_path + " (its saved config)";
    } else {
      return InvalidArgument("give a config, or a method whose model file carries one");
    }
    for (Method& m : methods_) {
      auto env_config = MethodEnv(m);
      if (!env_config.ok()) return env_config.status();
      if (m.ddqn) LOCUS_RETURN_IF_ERROR(CheckDdqnFitsEnv(*m.ddqn, *env_config, m.model_path));
      if (!m.model) continue;
      auto game = env::Game::Create(*env_config);
      if (!game.ok()) return game.status();
      LOCUS_RETURN_IF_ERROR(CheckModelFitsGame(*m.model, **game, *env_config, m.model_path));
    }
    for (const ReportRun& r : o_.runs) {
      auto curve = ReadEvalCurve(r.dir / "eval.csv");
      if (!curve.ok()) return InvalidArgument("run " + r.label + ": " + curve.status().message());
      if (fs::exists(r.dir / "train.csv"))
        if (Status hours = AddTrainingHours(r.dir / "train.csv", &*curve); !hours.ok())
          return InvalidArgument("run " + r.label + ": " + hours.message());
      runs_.push_back({r.label, r.dir.string(), std::move(curve).value()});
    }
    if (o_.train_env_steps > 0) {
      if (!o_.train_config) return InvalidArgument("training the curves needs a training config");
      for (int n : o_.train_agents)
        if (n < 1 || n > 64) return InvalidArgument(fmt::format("team size {} is not 1..64", n));
    }
    if (!o_.estimator_json.empty()) {
      auto text = ReadFile(o_.estimator_json.string());
      if (!text.ok()) return InvalidArgument("estimator: " + text.status().message());
      estimator_ = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
      // models/*/estimator.json keeps fit-estimator's output under "fit_estimator".
      if (estimator_.is_object() && estimator_.contains("fit_estimator"))
        estimator_ = nlohmann::json(estimator_["fit_estimator"]);
      if (estimator_.is_discarded() || !estimator_.is_object() ||
          !estimator_.contains("variants") || !estimator_["variants"].is_array())
        return InvalidArgument(o_.estimator_json.string() +
                               ": not fit-estimator's JSON output (no \"variants\" array)");
      for (const auto& v : estimator_["variants"])
        if (!v.is_object() || !v.contains("variant") || !v["variant"].is_string() ||
            !v.contains("mean_error_m") || !v["mean_error_m"].is_number())
          return InvalidArgument(o_.estimator_json.string() +
                                 ": a variant without \"variant\" and \"mean_error_m\"");
    }
    return Status::Ok();
  }

  // One serial run per team size, S = 1e9, trained or resumed into DIR/train/nN.
  Status Train() {
    if (o_.train_env_steps <= 0) return Status::Ok();
    for (int n : o_.train_agents) {
      config::LocusConfig c = *o_.train_config;
      c.mutable_env()->set_num_agents(n);
      c.mutable_env()->clear_strength_range();
      c.mutable_env()->clear_strength_values();
      c.mutable_env()->add_strength_values(1e9);
      for (auto& stage : *c.mutable_train()->mutable_curriculum())
        if (stage.strength_values_size() > 0) {
          stage.clear_strength_values();
          stage.add_strength_values(1e9);
        }
      c.mutable_train()->set_total_env_steps(o_.train_env_steps);
      // A curriculum cut to the budget: the stage the budget ends in lasts to the end.
      auto* stages = c.mutable_train()->mutable_curriculum();
      for (int i = 0; i < stages->size(); ++i)
        if (stages->Get(i).until_env_steps() >= o_.train_env_steps) {
          stages->Mutable(i)->set_until_env_steps(o_.train_env_steps);
          while (stages->size() > i + 1) stages->RemoveLast();
          curriculum_cut_ = true;
          break;
        }
      // The layout encoder: the config's, else the first method's (frozen, as in training), so
      // that no run pre-trains its own.
      if (c.train().encoder_file().empty() && c.train().init_from().empty() &&
          methods_.size() > kScripted && methods_[kScripted].model &&
          methods_[kScripted].model->encoder &&
          actor::LoadLayoutEncoder(methods_[kScripted].model_path, c).ok()) {
        c.mutable_train()->set_encoder_file(methods_[kScripted].model_path);
        train_encoder_ = methods_[kScripted].model_path;
      }
      LOCUS_RETURN_IF_ERROR(ValidateConfig(c));
      const fs::path dir = o_.out / "train" / fmt::format("n{}", n);
      TrainerOptions t;
      t.run_dir = dir.string();
      t.resume = FindLatestCheckpoint(t.run_dir).ok();
      t.log_to_stderr = false;
      t.stop = o_.stop;
      Log(fmt::format("training N = {} to {} env steps in {}{}", n, o_.train_env_steps,
                      dir.string(), t.resume ? " (resumed)" : ""));
      auto result = TrainSerial(&c, t);
      if (!result.ok())
        return Internal(fmt::format("training N = {}: {}", n, result.status().message()));
      if (result->interrupted || Stopped())
        return StoppedError(fmt::format("training N = {} checkpointed in {}", n, dir.string()));
      auto curve = ReadEvalCurve(dir / "eval.csv");
      if (!curve.ok()) return curve.status();
      LOCUS_RETURN_IF_ERROR(AddTrainingHours(dir / "train.csv", &*curve));
      runs_.push_back({fmt::format("N={}", n), dir.string(), std::move(curve).value()});
      trained_.push_back(n);
    }
    return Status::Ok();
  }

  // The benchmark's problem as method m observes it: a learned method sees the boards encoded
  // as in its training (env::ObservedAs), whatever the problem's config says.
  StatusOr<config::EnvConfig> MethodEnv(const Method& m) const {
    if (!m.learned()) return config_.env();
    auto observed = env::ObservedAs(config_.env(), m.config.env());
    if (!observed.ok())
      return InvalidArgument(m.model_path + "'s saved config: " + observed.status().message());
    return observed;
  }
  // The benchmark's cell (scenario, strength) as method m plays it.
  StatusOr<std::shared_ptr<const env::Game>> MethodGame(const Method& m, env::Scenario sc,
                                                        double s) const {
    auto observed = MethodEnv(m);
    if (!observed.ok()) return observed.status();
    auto env_config = RestrictEnv(*observed, sc, s);
    if (!env_config.ok()) return env_config.status();
    return env::Game::Create(*env_config);
  }

  Status Benchmark() {
    const double threshold = config_.model().flag_belief_threshold();
    std::string csv =
        "method,strength,scenario,episodes,success,mean_length,mean_cost,mean_return,timeouts,"
        "wrong_absent_flags,wrong_unreachable_flags\n";
    for (Method& m : methods_) {
      nn::SetNumThreads(1);  // batch-N decisions: one thread is fastest
      for (double s : o_.strengths) {
        if (Stopped()) return StoppedError("in the benchmark, before " + m.name);
        ScenarioSummary overall;
        for (env::Scenario sc : kScenarios) {
          auto game = MethodGame(m, sc, s);
          if (!game.ok()) return game.status();
          auto policy = m.MakePolicy(m.model ? &*m.model : nullptr, threshold, m.ddqn.get());
          EvalOptions eo;
          eo.episodes = o_.episodes;
          eo.seed = o_.seed;
          const EvalSummary summary = Evaluate(*game, *policy, eo);
          const ScenarioSummary& ss = summary.per_scenario[static_cast<int>(sc)];
          if (m.name == "bayes" && !m.learned() && sc == env::Scenario::kUnreachable)
            localization_.push_back({m.name, s,
                                     static_cast<const BayesPolicy&>(*policy).localization().ToJson(
                                         config_.env().cell_size_m())});
          if (m.model && m.model->estimate_net() != nullptr && sc == env::Scenario::kUnreachable)
            localization_.push_back(
                {m.name, s,
                 static_cast<const GreedyModelPolicy&>(*policy).localization().ToJson(
                     config_.env().cell_size_m())});
          Merge(overall, ss);
          bench_.push_back({m.name, s, std::string(env::ScenarioName(sc)), ss});
        }
        bench_.push_back({m.name, s, "overall", overall});
        Log(fmt::format("benchmark {} S = {}: success {:.1f}%, length {:.2f}, cost {:.2f}", m.name,
                        Sci(s), 100 * overall.success_rate(), overall.mean_length(),
                        overall.mean_cost()));
      }
    }
    for (const BenchRow& r : bench_)
      csv += fmt::format("{},{},{},{},{:.6g},{:.6g},{:.6g},{:.6g},{},{},{}\n", r.method,
                         Sci(r.strength), r.scenario, r.summary.episodes, r.summary.success_rate(),
                         r.summary.mean_length(), r.summary.mean_cost(), r.summary.mean_return(),
                         r.summary.timeouts, r.summary.wrong_absent_flags,
                         r.summary.wrong_unreachable_flags);
    LOCUS_RETURN_IF_ERROR(Put("benchmark.csv", csv));
    // The figure's data: a block per method and scenario (gnuplot's `index`), S ascending.
    const std::array<const char*, 4> panels = {"overall", "reachable", "unreachable", "absent"};
    std::string blocks;
    for (const Method& m : methods_)
      for (const char* sc : panels) {
        blocks += fmt::format("# {} {}\n", m.name, sc);
        std::vector<const BenchRow*> rows;
        for (const BenchRow& r : bench_)
          if (r.method == m.name && r.scenario == sc) rows.push_back(&r);
        std::sort(rows.begin(), rows.end(),
                  [](const BenchRow* a, const BenchRow* b) { return a->strength < b->strength; });
        for (const BenchRow* r : rows)
          blocks += fmt::format("{},{:.6g},{:.6g},{:.6g}\n", r->strength, r->summary.mean_length(),
                                r->summary.mean_cost(), r->summary.success_rate());
        blocks += "\n\n";
      }
    LOCUS_RETURN_IF_ERROR(Put("benchmark_plot.csv", blocks));
    // Length and cost (rows) against S, one panel per scenario and overall (columns).
    std::string gp = "set multiplot layout 2,4 title 'benchmark: greedy team, " +
                     std::to_string(config_.env().num_agents()) + " agents, " +
                     std::to_string(o_.episodes) +
                     " episodes per method, S and scenario'\nset logscale x\nset xrange [" +
                     Sci(o_.strengths.front() / 2) + ":" + Sci(o_.strengths.back() * 2) +
                     "]\nset xlabel 'source strength S'\nset key center right\n";
    const std::array<std::pair<const char*, int>, 2> rows = {
        {{"mean episode length", 2}, {"mean cost (agent moves)", 3}}};
    for (const auto& [label, col] : rows)
      for (size_t j = 0; j < panels.size(); ++j) {
        gp += fmt::format("set title '{}: {}'\nset ylabel '{}'\nplot ", panels[j], label, label);
        for (size_t i = 0; i < methods_.size(); ++i)
          gp += fmt::format("{}{} index {} using 1:{} with linespoints lw 2 pt 7 title '{}'",
                            i ? ", " : "", i ? "''" : Quoted("benchmark_plot.csv"),
                            i * panels.size() + j, col, methods_[i].name);
        gp += "\n";
      }
    gp += "unset multiplot\n";
    return Plot("benchmark", 800, gp);
  }

  // Each learned method's first benchmark board of each scenario at the largest S (episode 0 of
  // the benchmark's seed), played again with its episode log and drawn from it as a PNG:
  // replays/METHOD/episode-000000-SCENARIO-OUTCOME.png.
  Status Replays() {
    const double s = *std::max_element(o_.strengths.begin(), o_.strengths.end());
    const double threshold = config_.model().flag_belief_threshold();
    for (Method& m : methods_) {
      if (!m.learned()) continue;
      const fs::path dir = o_.out / "replays" / m.name;
      std::error_code ec;
      fs::create_directories(dir, ec);
      if (ec) return Internal(fmt::format("cannot create {}: {}", dir.string(), ec.message()));
      nn::SetNumThreads(1);
      for (env::Scenario sc : kScenarios) {
        if (Stopped()) return StoppedError("in the replays, before " + m.name);
        auto game = MethodGame(m, sc, s);
        if (!game.ok()) return game.status();
        auto policy = m.MakePolicy(m.model ? &*m.model : nullptr, threshold, m.ddqn.get());
        const fs::path log = dir / fmt::format("{}.jsonl", env::ScenarioName(sc));
        {
          std::ofstream out(log);
          EvalOptions eo;
          eo.episodes = 1;
          eo.seed = o_.seed;
          eo.episode_log = &out;
          Evaluate(*game, *policy, eo);
          out.close();
          if (!out) return Internal("writing the episode log " + log.string() + " failed");
        }
        RenderOptions ro;
        ro.gif = false;  // `locus-eval --render` draws the animated GIF too
        auto written = RenderLoggedEpisodes(log, dir, ReplaySelection(std::set<int64_t>{0}), ro);
        fs::remove(log, ec);  // the picture is the product; the log is one `locus-eval` away
        if (!written.ok()) return written.status();
        if (written->size() != 1)
          return Internal(
              fmt::format("rendering {} wrote {} files", log.string(), written->size()));
        files_.push_back(written->front());
        replays_.push_back({m.name, sc, fs::relative(written->front(), o_.out).string()});
      }
    }
    replay_strength_ = s;
    return Status::Ok();
  }

  Status Curves() {
    if (runs_.empty()) return Status::Ok();
    // Each run's curve beside the figure (the report does not depend on the run directories).
    std::string gp =
        "set multiplot layout 2,2 title 'training curves: greedy evaluations during "
        "training'\nset xlabel 'training env steps'\nset format x '%.1s%c'\n"
        "set key bottom right\n";
    for (size_t i = 0; i < runs_.size(); ++i) {
      // hours: -1 where the run's train.csv does not say (gnuplot skips those points).
      std::string csv = "env_steps,return,length,cost,success,hours\n";
      for (const CurvePoint& p : runs_[i].curve)
        csv += fmt::format("{},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g}\n", p.env_steps, p.ret, p.length,
                           p.cost, p.success, p.hours);
      LOCUS_RETURN_IF_ERROR(Put(fmt::format("curve_{}.csv", i + 1), csv));
    }
    const std::array<std::pair<const char*, int>, 4> panels = {
        {{"return", 2}, {"episode length", 3}, {"cost", 4}, {"success", 5}}};
    // The same panels against env steps, and against the training wall time when some run's
    // train.csv gives it (curves_hours.png).
    const auto panels_against = [&](const std::string& x) {
      std::string plots;
      for (const auto& [label, col] : panels) {
        plots += fmt::format("set title 'mean {}'\n", label);
        plots += std::string(label) == "success" ? "set yrange [0:1]\n" : "set autoscale y\n";
        plots += "plot ";
        for (size_t i = 0; i < runs_.size(); ++i)
          plots += fmt::format("{}{} using {}:{} skip 1 with lines lw 2 title '{}'", i ? ", " : "",
                               Quoted(fmt::format("curve_{}.csv", i + 1)), x, col, runs_[i].label);
        plots += "\n";
      }
      return plots + "unset multiplot\n";
    };
    LOCUS_RETURN_IF_ERROR(Plot("curves", 900, gp + panels_against("1")));
    if (!HaveHours()) return Status::Ok();
    return Plot("curves_hours", 900,
                "set multiplot layout 2,2 title 'training curves against the training wall "
                "time'\nset xlabel 'training wall time (hours)'\nset key bottom right\n" +
                    panels_against("($6 < 0 ? NaN : $6)"));
  }

  bool HaveHours() const {
    for (const Run& r : runs_)
      for (const CurvePoint& p : r.curve)
        if (p.hours >= 0) return true;
    return false;
  }

  // Mean microseconds of `passes` forward passes of batch 1 (zero inputs: the time does not
  // depend on them), over at least timed_decisions x passes passes, 1 thread.
  double NetworkPassUs(nn::PolicyNet<float>* net, int passes) const {
    std::vector<float> obs(net->obs_size(), 0.0f), embedding(net->spec().embedding_dim, 0.0f);
    const float* emb = net->spec().embedding_dim > 0 ? embedding.data() : nullptr;
    net->Forward(obs.data(), emb, 1);  // warm-up
    const int64_t total = std::max<int64_t>(1, o_.timed_decisions) * passes;
    const auto start = Clock::now();
    for (int64_t i = 0; i < total; ++i) net->Forward(obs.data(), emb, 1);
    const double us =
        std::chrono::duration<double, std::micro>(Clock::now() - start).count() / total;
    return us * passes;
  }

  Status Complexity() {
    const int64_t per_batch = 8;  // episodes
    for (Method& m : methods_) {
      for (int n : o_.team_sizes) {
        config::LocusConfig c = m.learned() ? m.config : config_;
        c.mutable_env()->set_num_agents(n);
        auto game = env::Game::Create(c.env());
        if (!game.ok())
          return InvalidArgument(
              fmt::format("complexity of {} at N = {}: {}", m.name, n, game.status().message()));
        ComplexityRow row{m.name, n};
        std::optional<nn::ModelBundle> fresh;
        if (m.model) {
          fresh = actor::NewModelBundle(c, nullptr);
          row.actor_params = fresh->actor->num_params();
          row.critic_params = fresh->critic ? fresh->critic->num_params() : 0;
          row.encoder_params = fresh->encoder ? fresh->encoder->num_params() : 0;
          row.mflops_per_decision = 2.0 * n * fresh->actor->MacsPerSample() / 1e6;
        }
        std::unique_ptr<nn::PolicyNet<float>> q;
        if (m.ddqn) {
          auto spec = DdqnNetSpec(c);
          if (!spec.ok())
            return InvalidArgument(
                fmt::format("complexity of {} at N = {}: {}", m.name, n, spec.status().message()));
          q = std::make_unique<nn::PolicyNet<float>>(*spec);
          Rng init(1);
          q->Init(init);
          row.actor_params = q->num_params();
          row.mflops_per_decision = 2.0 * q->MacsPerSample() / 1e6;  // one pass for the team
        }
        auto policy =
            m.MakePolicy(fresh ? &*fresh : nullptr, c.model().flag_belief_threshold(), q.get());
        TimedPolicy timed(policy.get());
        nn::SetNumThreads(1);
        EvalOptions eo;
        eo.episodes = per_batch;
        for (uint64_t batch = 0; timed.decisions() < o_.timed_decisions; ++batch) {
          eo.seed = DeriveSeed(o_.seed, {0xC0, batch});
          Evaluate(*game, timed, eo);
        }
        row.decision_us = timed.mean_us();
        row.decisions = timed.decisions();
        if (q || fresh) row.network_us = NetworkPassUs(q ? q.get() : fresh->actor.get(), q ? 1 : n);
        complexity_.push_back(row);
      }
      Log(fmt::format("complexity of {} timed at N = {}", m.name, fmt::join(o_.team_sizes, ", ")));
    }
    std::string csv =
        "method,agents,policy_params,critic_params,encoder_params,mflops_per_team_decision,"
        "decision_us,decisions_timed,network_us\n";
    for (const ComplexityRow& r : complexity_)
      csv += fmt::format("{},{},{},{},{},{:.4f},{:.2f},{},{:.2f}\n", r.method, r.agents,
                         r.actor_params, r.critic_params, r.encoder_params, r.mflops_per_decision,
                         r.decision_us, r.decisions, r.network_us);
    return Put("complexity.csv", csv);
  }

  Status Estimator() {
    if (estimator_.is_null()) return Status::Ok();
    // The loss curve, when fit-estimator's CSV is where its JSON says (or beside the JSON).
    if (estimator_.contains("curve_csv") && estimator_["curve_csv"].is_string()) {
      const fs::path named = estimator_["curve_csv"].get<std::string>();
      for (const fs::path& p : {named, o_.estimator_json.parent_path() / named.filename()}) {
        if (!fs::is_regular_file(p)) continue;
        auto text = ReadFile(p.string());
        if (!text.ok()) return text.status();
        if (text->rfind("variant,epoch,train_mse,validation_mse", 0) != 0)
          return InvalidArgument(p.string() +
                                 ": not fit-estimator's curve CSV (its header is "
                                 "variant,epoch,train_mse,validation_mse)");
        LOCUS_RETURN_IF_ERROR(Put("estimator_curve.csv", *text));
        estimator_curve_ = true;
        break;
      }
    }
    if (!estimator_curve_) return Status::Ok();
    std::string gp =
        "set multiplot layout 1,2 title 'estimator: mean squared error of the normalised "
        "source position'\nset logscale y\nset xlabel 'epoch'\nset key top right\n";
    std::set<std::string> variants;
    for (const auto& v : estimator_["variants"]) variants.insert(v["variant"].get<std::string>());
    for (const auto& [title, col] :
         std::array<std::pair<const char*, int>, 2>{{{"training", 3}, {"validation", 4}}}) {
      gp += fmt::format("set title '{} loss'\nplot ", title);
      bool first = true;
      for (const std::string& v : variants) {
        gp += fmt::format(
            "{}{} using (strcol(1) eq '{}' ? $2 : NaN):{} skip 1 with lines lw 2 "
            "title '{}'",
            first ? "" : ", ", first ? Quoted("estimator_curve.csv") : "''", v, col, v);
        first = false;
      }
      gp += "\n";
    }
    gp += "unset multiplot\n";
    return Plot("estimator", 500, gp);
  }

  // REPORT.md: the heading and the methods, then a section per part of the report.
  std::string Markdown() const {
    return IntroMarkdown() + BenchmarkMarkdown() + AgainstBayesMarkdown() + ReplaysMarkdown() +
           CurvesMarkdown() + ComplexityMarkdown() + EstimatorMarkdown();
  }

  // The title, the command, the benchmark's problem, the methods and the paper's baselines that
  // are missing.
  std::string IntroMarkdown() const {
    std::string md = "# locus report: the paper's comparisons\n\n";
    if (!o_.command.empty()) md += fmt::format("```\n{}\n```\n\n", o_.command);
    md += fmt::format(
        "Written by `locus-report`. The benchmark's problem: `{}` ({} x {} cells of {} m, N = {} "
        "agents, up to {} obstacle pieces, {} steps at most). Evaluation seed {}; every method "
        "plays the same boards.\n\n",
        config_source_, config_.env().height(), config_.env().width(), config_.env().cell_size_m(),
        config_.env().num_agents(), config_.env().max_obstacles(), config_.env().max_steps(),
        o_.seed);
    md += "Methods:\n";
    for (const Method& m : methods_) md += MethodLine(m);
    // The paper's baselines, known by what the models are, whatever they are called.
    std::vector<std::string> missing;
    if (std::none_of(methods_.begin(), methods_.end(), [](const Method& m) { return m.odmtl(); }))
      missing.push_back("ODMTL (a model without the flag actions)");
    if (std::none_of(methods_.begin(), methods_.end(), [](const Method& m) { return !!m.ddqn; }))
      missing.push_back("DDQN (a `train-ddqn` model)");
    if (!missing.empty())
      md += fmt::format(
          "\nThe paper's {} {} not in this report: no model was given for {} (`--method "
          "NAME=MODEL_FILE`).\n",
          fmt::join(missing, " and "), missing.size() > 1 ? "are" : "is",
          missing.size() > 1 ? "them" : "it");
    return md;
  }

  // The list item that says what method m is.
  static std::string MethodLine(const Method& m) {
    if (m.ddqn)
      return fmt::format(
          "- **{}**: `{}`, the centralized DDQN, greedy (the legal joint "
          "action of highest Q), trained for {} of its config's {} env steps\n",
          m.name, m.model_path, m.ddqn_env_steps, m.config.train().total_env_steps());
    if (m.model)
      return fmt::format("- **{}**: `{}` (policy version {}), greedy (masked argmax){}\n", m.name,
                         m.model_path, m.model->policy_version,
                         m.odmtl() ? ", without the flag actions (ODMTL)" : "");
    if (m.name == "bayes")
      return fmt::format(
          "- **bayes**: the Bayesian searcher, no learning: the exact posterior of the source "
          "from every reading; every agent flags when P(no source) or P(in a pocket) reaches "
          "{}, else the agent nearest to the most likely reachable cell walks a shortest path "
          "to it and the others stay idle (`env/bayes_search.h`)\n",
          env::BayesSearch::Options{}.flag_threshold);
    if (m.name == "oracle")
      return "- **oracle**: knows the board: the nearest agent walks a shortest path to a "
             "reachable source, the others stay idle; unreachable and absent flagged at the "
             "first step. The lowest length and cost any policy can have "
             "(`env/bayes_search.h`)\n";
    return "- **uniform**: the lawnmower sweep (`env/uniform_policy.h`)\n";
  }

  std::string BenchmarkMarkdown() const {
    std::string md = fmt::format(
        "\n## Benchmark\n\nGreedy episodes per method, strength S and scenario: {}. Mean episode "
        "length in steps, mean cost in agent moves, success rate; `overall` pools the three "
        "scenarios equally. `uniform` never reads the detector, so its rows are the same at every "
        "S; `oracle` knows the board, so its rows are the bound. Data: "
        "`benchmark.csv`.\n\n![benchmark](benchmark.png)\n\n",
        o_.episodes);
    md +=
        "| method | S | scenario | success | length | cost | time-outs | wrong flags |\n"
        "|---|---|---|---|---|---|---|---|\n";
    for (const BenchRow& r : bench_)
      md += fmt::format("| {} | {} | {} | {:.1f}% | {:.2f} | {:.2f} | {} | {} |\n", r.method,
                        Sci(r.strength), r.scenario, 100 * r.summary.success_rate(),
                        r.summary.mean_length(), r.summary.mean_cost(), r.summary.timeouts,
                        r.summary.wrong_absent_flags + r.summary.wrong_unreachable_flags);
    return md;
  }

  // Each learned method cell by cell against `bayes` on the same boards, with the bar of
  // issue 40: success within 1 point of bayes's in every cell, and on reachable boards a mean
  // length within 10% and a mean cost within 20% of its. Cells that miss it say by what.
  std::string AgainstBayesMarkdown() const {
    std::map<std::pair<double, std::string>, const ScenarioSummary*> bayes;
    for (const BenchRow& r : bench_)
      if (r.method == "bayes" && r.scenario != "overall")
        bayes[{r.strength, r.scenario}] = &r.summary;
    std::string md =
        "\n## Against `bayes`\n\nEach learned method against the Bayesian searcher on the "
        "same boards, cell by cell: the difference in success (points), the ratio of mean "
        "length and of mean cost, and the time-outs and wrong flags of both (method / bayes), "
        "which say where the episodes that fail went. A cell **matches** when the success is "
        "within 1 point of bayes's and, on reachable boards, the length within 10% and the cost "
        "within 20% of its (elsewhere bayes flags within a few steps and idles, so length and "
        "cost are not held to it).\n\n"
        "| method | S | scenario | success (bayes) | difference | length ratio | cost ratio | "
        "time-outs | wrong flags | matches |\n|---|---|---|---|---|---|---|---|---|---|\n";
    std::map<std::string, std::pair<int, int>> matched;  // method: (cells matched, cells)
    std::vector<std::string> order;
    for (const BenchRow& r : bench_) {
      const auto b = bayes.find({r.strength, r.scenario});
      if (b == bayes.end() || !IsLearned(r.method)) continue;
      const ScenarioSummary& m = r.summary;
      const ScenarioSummary& y = *b->second;
      const double diff = 100 * (m.success_rate() - y.success_rate());
      const auto ratio = [](double a, double c) { return c > 0 ? a / c : 0.0; };
      const double len = ratio(m.mean_length(), y.mean_length());
      const double cost = ratio(m.mean_cost(), y.mean_cost());
      const bool reachable = r.scenario == "reachable";
      std::vector<std::string> misses;
      if (diff < -1.0) misses.push_back(fmt::format("success {:.1f} points", diff));
      if (reachable && len > 1.10)
        misses.push_back(fmt::format("length +{:.0f}%", 100 * (len - 1)));
      if (reachable && cost > 1.20)
        misses.push_back(fmt::format("cost +{:.0f}%", 100 * (cost - 1)));
      if (!matched.count(r.method)) order.push_back(r.method);
      auto& [yes, all] = matched[r.method];
      ++all;
      yes += misses.empty();
      md += fmt::format(
          "| {} | {} | {} | {:.1f}% ({:.1f}%) | {:+.1f} | {:.2f} | {:.2f} | {} / {} | {} / {} | {} "
          "|\n",
          r.method, Sci(r.strength), r.scenario, 100 * m.success_rate(), 100 * y.success_rate(),
          diff, len, cost, m.timeouts, y.timeouts, m.wrong_absent_flags + m.wrong_unreachable_flags,
          y.wrong_absent_flags + y.wrong_unreachable_flags,
          misses.empty() ? std::string("yes")
                         : "no: " + fmt::format("{}", fmt::join(misses, ", ")));
    }
    if (order.empty()) return md + "\nNo learned method was given.\n";
    md += "\n";
    for (const std::string& name : order)
      md += fmt::format("- **{}** matches `bayes` in {} of {} cells.\n", name, matched[name].first,
                        matched[name].second);
    return md;
  }

  bool IsLearned(const std::string& name) const {
    for (const Method& m : methods_)
      if (m.name == name) return m.learned();
    return false;
  }

  // Empty when no learned method was drawn.
  std::string ReplaysMarkdown() const {
    if (replays_.empty()) return "";
    std::string md = fmt::format(
        "\n## Replays\n\nEach learned method's first board of each scenario at S = {} "
        "(episode 0 of the benchmark's seed, so every method plays the same three boards), "
        "drawn from its episode log: the layout, the source, each agent's path, the readings "
        "collected, the flags and how it ended (`docs/EPISODE_LOG.md`, \"Replays\"; "
        "`locus-eval --model FILE --render DIR` draws any episode, and an animated GIF of "
        "it).\n\n| method | reachable | unreachable | absent |\n|---|---|---|---|\n",
        Sci(replay_strength_));
    for (size_t i = 0; i + env::kNumScenarios <= replays_.size(); i += env::kNumScenarios) {
      md += "| " + replays_[i].method;
      for (int k = 0; k < env::kNumScenarios; ++k) {
        const ReplayPicture& r = replays_[i + k];
        md += fmt::format(" | ![{} {}]({})", r.method, env::ScenarioName(r.scenario), r.png);
      }
      md += " |\n";
    }
    return md;
  }

  std::string CurvesMarkdown() const {
    std::string md = "\n## Training curves\n\n";
    if (runs_.empty()) {
      md +=
          "No run was given or trained (`--run LABEL=RUN_DIR`, or `--train-env-steps B` to "
          "train one run per team size).\n";
      return md;
    }
    if (!trained_.empty())
      md += fmt::format(
          "Trained by this report from `{}` with S = 1e9 and {} env steps each, for N = {} "
          "(serial, `DIR/train/nN`){}.\n\n",
          o_.train_config_source, o_.train_env_steps, fmt::join(trained_, ", "),
          train_encoder_.empty()
              ? std::string()
              : fmt::format(", with the layout encoder of `{}`", train_encoder_));
    if (curriculum_cut_)
      md +=
          "The config's curriculum was cut to the budget: the stage the budget ends in "
          "lasts to the end of each run (evaluations always play the full problem).\n\n";
    md += fmt::format(
        "Greedy evaluations during training (`eval.csv` of each run; copied as `curve_K.csv` in "
        "the "
        "table's order). \"To {:.0f}%\": the env steps of the first evaluation with at least "
        "that "
        "overall success.\n\n"
        "![curves](curves.png)\n\n",
        100 * o_.target_success);
    if (HaveHours())
      md +=
          "The same curves against the training wall time (`train.csv`'s `seconds` at each "
          "evaluation's update, summed over a run's legs; the encoder's pre-training and "
          "stopped time not counted):\n\n![curves against wall time](curves_hours.png)\n\n";
    md += fmt::format(
        "| run | evaluations | env steps | training hours | last success | best success | to "
        "{:.0f}% (env steps) | to {:.0f}% (hours) |\n|---|---|---|---|---|---|---|---|\n",
        100 * o_.target_success, 100 * o_.target_success);
    const auto hours = [](double h) { return h < 0 ? std::string("-") : fmt::format("{:.2f}", h); };
    for (const auto& r : runs_) {
      double best = 0;
      const CurvePoint* reached = nullptr;
      for (const CurvePoint& p : r.curve) {
        best = std::max(best, p.success);
        if (!reached && p.success >= o_.target_success) reached = &p;
      }
      md += fmt::format("| {} (`{}`) | {} | {} | {} | {:.1f}% | {:.1f}% | {} | {} |\n", r.label,
                        r.dir, r.curve.size(), r.curve.back().env_steps,
                        hours(r.curve.back().hours), 100 * r.curve.back().success, 100 * best,
                        reached ? std::to_string(reached->env_steps) : "not reached",
                        reached ? hours(reached->hours) : "-");
    }
    return md;
  }

  std::string ComplexityMarkdown() const {
    std::string md = fmt::format(
        "\n## Complexity\n\nPer team size N: the parameters of each network (the policy network "
        "is the actor every agent runs, or the DDQN's Q network that decides for the team; the "
        "critic trains only; the layout encoder runs once per episode), the MFLOPs of one team "
        "decision (N actor passes, or one Q pass; a multiply-add counted as 2 FLOPs; the "
        "encoder's once-per-episode pass is not in it), and two measured times of one team "
        "decision on this machine (1 thread, networks of the method's architecture): the whole "
        "decision as the benchmark makes it (observations built, the N agents' passes batched, "
        "actions chosen; mean of at least {} decisions), and the networks alone as deployed "
        "agents run them (N actor passes of batch 1, or one Q pass). Data: "
        "`complexity.csv`.\n\n",
        o_.timed_decisions);
    md +=
        "| method | N | policy network params | critic params | encoder params | MFLOPs / agent "
        "decision | MFLOPs / team decision | team decision time (us) | networks alone (us) |\n"
        "|---|---|---|---|---|---|---|---|---|\n";
    for (const ComplexityRow& r : complexity_)
      md += fmt::format("| {} | {} | {} | {} | {} | {:.3f} | {:.3f} | {:.1f} | {} |\n", r.method,
                        r.agents, r.actor_params, r.critic_params, r.encoder_params,
                        r.mflops_per_decision / r.agents, r.mflops_per_decision, r.decision_us,
                        r.network_us > 0 ? fmt::format("{:.1f}", r.network_us) : "-");
    md +=
        "\nThe paper's figures (its Table of trainable parameters and its FLOPs text): the "
        "proposed method and ODMTL about 350k trainable parameters and about 1 MFLOP whatever "
        "N, and under 1 ms per agent decision on the paper's machine; the centralized DDQN "
        "359k, 442k, 1195k and 7966k parameters for N = 2, 3, 4, 5, from about 1 MFLOP at N = 2 "
        "to 41 MFLOPs at N = 5.\n";
    return md;
  }

  // The benchmark's localization errors, then fit-estimator's results.
  std::string EstimatorMarkdown() const {
    return "\n## Estimator\n\n" + LocalizationMarkdown() + EstimatorFitMarkdown();
  }

  // The benchmark's localization table; empty when no method estimates.
  std::string LocalizationMarkdown() const {
    if (localization_.empty()) return "";
    std::string md =
        "The source estimate of the methods whose model estimates (an estimate head or a "
        "separate estimator) and of `bayes` (its posterior's mean over the pocket cells), "
        "measured in the benchmark's unreachable episodes: the error of the team's estimate "
        "(the mean of its agents') when a strict majority rightly flags \"unreachable\".\n\n| "
        "method | S | right flags | mean error (m) | median (m) "
        "| 90% within (m) | within one cell |\n|---|---|---|---|---|---|---|\n";
    for (const Localization& l : localization_) {
      if (l.stats.empty()) {
        md += fmt::format("| {} | {} | 0 | - | - | - | - |\n", l.method, Sci(l.strength));
        continue;
      }
      md += fmt::format(
          "| {} | {} | {} | {:.1f} | {:.1f} | {:.1f} | {:.1f}% |\n", l.method, Sci(l.strength),
          l.stats["flags"].get<int64_t>(), l.stats["mean_error_m"].get<double>(),
          l.stats["median_error_m"].get<double>(), l.stats["p90_error_m"].get<double>(),
          100 * l.stats["within_one_cell"].get<double>());
    }
    md += "\n";
    return md;
  }

  // fit-estimator's output: where it came from, its figure and its variants' table.
  std::string EstimatorFitMarkdown() const {
    if (estimator_.is_null())
      return "No estimator fit was given (`--estimator FILE.json`, the JSON `locus-learner "
             "fit-estimator` prints).\n";
    std::string md = fmt::format("From `{}`", o_.estimator_json.string());
    if (estimator_.contains("model") && estimator_["model"].is_string())
      md += fmt::format(" (policy `{}`", estimator_["model"].get<std::string>()) +
            (estimator_.contains("episodes") && estimator_["episodes"].is_number()
                 ? fmt::format(", {} episodes", estimator_["episodes"].dump())
                 : std::string()) +
            ")";
    md +=
        ". The localization error is the distance in metres between the team's estimate "
        "and the source on held-out episodes.\n\n";
    if (estimator_curve_)
      md += "![estimator](estimator.png)\n\nData: `estimator_curve.csv`.\n\n";
    else
      md += "Its loss curve CSV was not found, so there is no figure.\n\n";
    md +=
        "| variant | trained params | train MSE | validation MSE | mean error (m) | median "
        "error (m) |\n|---|---|---|---|---|---|\n";
    auto num = [](const nlohmann::json& v, const char* k, const char* f) {
      return v.contains(k) && v[k].is_number() ? fmt::format(fmt::runtime(f), v[k].get<double>())
                                               : std::string("-");
    };
    for (const auto& v : estimator_["variants"])
      md += fmt::format("| {} | {} | {} | {} | {} | {} |\n", v["variant"].get<std::string>(),
                        num(v, "trained_params", "{:.0f}"), num(v, "train_mse", "{:.4g}"),
                        num(v, "validation_mse", "{:.4g}"), num(v, "mean_error_m", "{:.1f}"),
                        num(v, "median_error_m", "{:.1f}"));
    if (estimator_.contains("deployed_variant") && estimator_["deployed_variant"].is_string())
      md += fmt::format("\nDeployed variant: `{}`.\n",
                        estimator_["deployed_variant"].get<std::string>());
    return md;
  }

  struct Run {
    std::string label, dir;
    std::vector<CurvePoint> curve;
  };

  const ReportOptions& o_;
  std::vector<Method> methods_;
  config::LocusConfig config_;
  std::string config_source_;
  std::vector<Run> runs_;
  std::vector<int> trained_;
  bool curriculum_cut_ = false;  // the training config's curriculum ended at the budget
  std::string train_encoder_;    // the method model whose encoder the trained runs use, if any
  std::vector<BenchRow> bench_;
  struct ReplayPicture {
    std::string method;
    env::Scenario scenario;
    std::string png;  // relative to the report's folder
  };
  std::vector<ReplayPicture> replays_;  // per learned method, its scenarios in kScenarios order
  double replay_strength_ = 0;
  std::vector<ComplexityRow> complexity_;
  struct Localization {
    std::string method;
    double strength;
    nlohmann::json stats;  // LocalizationStats::ToJson
  };
  std::vector<Localization> localization_;
  nlohmann::json estimator_;
  bool estimator_curve_ = false;
  std::vector<fs::path> files_;
};

}  // namespace

StatusOr<ReportResult> WriteReport(const ReportOptions& options) { return Report(options).Write(); }

}  // namespace locus::learner
