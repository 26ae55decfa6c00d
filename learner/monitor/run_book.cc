#include "learner/monitor/run_book.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <utility>

#include <fmt/format.h>

#include "idl/dds.h"
#include "idl/topics.h"
#include "learner/dist/chunk_ingest.h"

namespace locus::monitor {
namespace {

constexpr size_t kMaxHost = 255, kMaxReason = 200, kMaxState = 16;

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// a - b, saturated: versions and updates off the wire may be anything.
int64_t Minus(int64_t a, int64_t b) {
  int64_t out = 0;
  if (__builtin_sub_overflow(a, b, &out)) return b < 0 ? INT64_MAX : INT64_MIN;
  return out;
}

std::string Cut(const std::string& s, size_t n) { return s.size() <= n ? s : s.substr(0, n); }

// The status as kept: strings cut, at most kMaxActorReports actors.
idl::v2::LearnerStatus Bound(const idl::v2::LearnerStatus& in) {
  idl::v2::LearnerStatus s = in;
  s.host(Cut(s.host(), kMaxHost));
  s.state(Cut(s.state(), kMaxState));
  s.run_id(Cut(s.run_id(), 64));
  if (s.actors().size() > learner::ChunkIngest::kMaxActorReports)
    s.actors().resize(learner::ChunkIngest::kMaxActorReports);
  for (auto& a : s.actors()) {
    a.host(Cut(a.host(), kMaxHost));
    a.last_reject(Cut(a.last_reject(), kMaxReason));
  }
  return s;
}

CurvePoint PointOf(const idl::v2::LearnerStatus& s) {
  CurvePoint p;
  p.update = s.update();
  p.env_steps = static_cast<int64_t>(s.env_steps());
  p.wall_s = s.wall_s();
  p.env_steps_per_s = s.env_steps_per_s();
  p.train_return = s.train_return();
  p.train_length = s.train_length();
  p.train_success = s.train_success();
  p.entropy = s.entropy();
  p.approx_kl = s.approx_kl();
  p.clip_fraction = s.clip_fraction();
  p.eval_env_steps = s.eval_env_steps();
  p.eval_success = s.eval_success();
  for (size_t k = 0; k < s.eval_success_by_scenario().size(); ++k) {
    p.eval_success_by_scenario[k] = s.eval_success_by_scenario()[k];
    p.eval_length_by_scenario[k] = s.eval_length_by_scenario()[k];
  }
  return p;
}

// A JSON number, or null for what JSON cannot hold (NaN, infinities).
nlohmann::json Num(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

}  // namespace

RunBook::RunBook(const Options& options) : options_(options) {
  options_.max_runs = std::max<size_t>(1, options_.max_runs);
  options_.max_points = std::max<size_t>(2, options_.max_points & ~size_t{1});
}

bool RunBook::Refuse(std::string why) {
  ++rejected_;
  last_rejection_ = std::move(why);
  return false;
}

RunBook::RunState& RunBook::RunNamed(const std::string& name, Clock::time_point now) {
  auto it = runs_.find(name);
  if (it != runs_.end()) return it->second;
  if (runs_.size() >= options_.max_runs) {
    // The run heard of least recently goes (a run loaded from its directory counts as now).
    auto oldest = std::min_element(runs_.begin(), runs_.end(), [](const auto& a, const auto& b) {
      return a.second.heard < b.second.heard;
    });
    std::erase_if(name_of_id_, [&](const auto& kv) { return kv.second == oldest->first; });
    runs_.erase(oldest);
  }
  RunState& run = runs_[name];
  run.heard = now;
  return run;
}

void RunBook::AddPoint(RunState& run, const CurvePoint& point) {
  if (!run.curve.empty() && point.update <= run.curve.back().update) return;
  if (run.curve.size() >= options_.max_points) {
    std::deque<CurvePoint> half;
    for (size_t i = 0; i < run.curve.size(); i += 2) half.push_back(run.curve[i]);
    run.curve = std::move(half);
  }
  run.curve.push_back(point);
}

bool RunBook::AddStatus(const idl::v2::LearnerStatus& status, Clock::time_point now) {
  if (status.schema_version() != idl::kStatusSchemaVersion)
    return Refuse(fmt::format("learner status of schema {} (this monitor reads {})",
                              status.schema_version(), idl::kStatusSchemaVersion));
  if (Status name = dds::CheckRunName(status.run(), "learner status run"); !name.ok())
    return Refuse(name.message());
  const size_t n = status.eval_success_by_scenario().size();
  if ((n != 0 && n != env::kNumScenarios) || status.eval_length_by_scenario().size() != n ||
      status.eval_return_by_scenario().size() != n)
    return Refuse(fmt::format("learner status of run {}: {} evaluation scenarios (0 or {})",
                              status.run(), n, env::kNumScenarios));
  RunState& run = RunNamed(status.run(), now);
  run.status = Bound(status);
  run.heard = now;
  name_of_id_[run.status->run_id()] = status.run();
  for (const auto& a : run.status->actors()) {
    auto& [count, since] = run.rejects_seen[a.actor_id()];
    if (a.chunks_rejected() > count) since = status.update();
    count = a.chunks_rejected();
  }
  if (run.rejects_seen.size() > 2 * learner::ChunkIngest::kMaxActorReports)
    run.rejects_seen.clear();
  AddPoint(run, PointOf(*run.status));
  ++accepted_;
  return true;
}

bool RunBook::AddHeartbeat(const idl::v2::ActorHeartbeat& heartbeat, Clock::time_point now) {
  if (heartbeat.schema_version() != idl::kStatusSchemaVersion)
    return Refuse(fmt::format("actor heartbeat of schema {} (this monitor reads {})",
                              heartbeat.schema_version(), idl::kStatusSchemaVersion));
  auto name = name_of_id_.find(heartbeat.run_id());
  if (name == name_of_id_.end()) return true;  // not (yet) a run this monitor knows
  RunState& run = runs_.at(name->second);
  if (run.actor_heard.size() < learner::ChunkIngest::kMaxActorReports ||
      run.actor_heard.count(heartbeat.actor_id()))
    run.actor_heard[heartbeat.actor_id()] = now;
  ++accepted_;
  return true;
}

std::vector<RunRow> RunBook::Runs(Clock::time_point now) const {
  std::vector<RunRow> out;
  for (const auto& [name, run] : runs_) out.push_back(*Run(name, now));
  return out;
}

std::optional<RunRow> RunBook::Run(const std::string& name, Clock::time_point now) const {
  auto it = runs_.find(name);
  if (it == runs_.end()) return std::nullopt;
  const RunState& run = it->second;
  RunRow r;
  r.name = name;
  r.points = run.curve.size();
  r.from_run_dir = run.from_run_dir;
  if (!run.status) {
    // Known from its directory only: its newest curve point.
    r.state = "finished";
    if (!run.curve.empty()) {
      const CurvePoint& p = run.curve.back();
      r.update = p.update;
      r.env_steps = static_cast<uint64_t>(p.env_steps);
      r.wall_s = p.wall_s;
      r.env_steps_per_s = p.env_steps_per_s;
      r.eval_success = p.eval_success;
      r.eval_success_by_scenario = p.eval_success_by_scenario;
    }
    return r;
  }
  const idl::v2::LearnerStatus& s = *run.status;
  r.run_id = s.run_id();
  r.host = s.host();
  r.pid = s.pid();
  r.state = s.state();
  r.last_update_age_s = Seconds(now - run.heard);
  if (r.state == "training" && r.last_update_age_s > options_.silent_run_s) r.state = "silent";
  r.update = s.update();
  r.policy_version = s.policy_version();
  r.env_steps = s.env_steps();
  r.total_env_steps = s.total_env_steps();
  r.percent = s.total_env_steps() > 0 ? 100.0 * static_cast<double>(s.env_steps()) /
                                            static_cast<double>(s.total_env_steps())
                                      : 0.0;
  r.env_steps_per_s = s.env_steps_per_s();
  r.eta_s = s.eta_s();
  r.wall_s = s.wall_s();
  r.live_actors = s.live_actors();
  r.chunks_used = s.chunks_used();
  r.chunks_stale = s.chunks_stale();
  r.chunks_rejected = s.chunks_rejected();
  r.eval_success = s.eval_success();
  for (size_t k = 0; k < s.eval_success_by_scenario().size(); ++k)
    r.eval_success_by_scenario[k] = s.eval_success_by_scenario()[k];
  return r;
}

std::vector<CurvePoint> RunBook::Curve(const std::string& name) const {
  auto it = runs_.find(name);
  if (it == runs_.end()) return {};
  return {it->second.curve.begin(), it->second.curve.end()};
}

std::vector<ActorRow> RunBook::Actors(const std::string& name, Clock::time_point now) const {
  auto it = runs_.find(name);
  if (it == runs_.end() || !it->second.status) return {};
  const RunState& run = it->second;
  std::vector<ActorRow> out;
  for (const auto& a : run.status->actors()) {
    ActorRow r;
    r.id = a.actor_id();
    r.host = a.host();
    r.pid = a.pid();
    r.envs = a.envs();
    r.policy_version = a.policy_version();
    r.policy_lag = Minus(run.status->policy_version(), a.policy_version());
    r.env_steps = a.env_steps();
    r.env_steps_per_s = a.env_steps_per_s();
    r.chunks_sent = a.chunks_sent();
    r.chunks_used = a.chunks_used();
    r.chunks_stale = a.chunks_stale();
    r.chunks_rejected = a.chunks_rejected();
    r.last_reject = a.last_reject();
    // How long ago the actor was heard of: the learner's figure aged by the time since the
    // status came, or the monitor's own heartbeat, whichever is newer.
    double ago = a.heard_s_ago() >= 0 ? a.heard_s_ago() + Seconds(now - run.heard) : -1;
    if (auto h = run.actor_heard.find(a.actor_id()); h != run.actor_heard.end())
      ago = ago < 0 ? Seconds(now - h->second) : std::min(ago, Seconds(now - h->second));
    r.heard_s_ago = ago;
    const bool finished = run.status->state() != "training";
    if (!a.live())
      r.state = "lost";
    else if (a.hung())
      r.state = "hung";
    else if (!finished && (ago < 0 || ago > options_.stale_actor_s))
      r.state = "silent";
    else
      r.state = "live";
    r.stale = r.state != "live";
    if (auto s = run.rejects_seen.find(a.actor_id()); s != run.rejects_seen.end())
      r.rejecting = s->second.first > 0 &&
                    Minus(run.status->update(), s->second.second) < options_.reject_window;
    out.push_back(std::move(r));
  }
  return out;
}

namespace {

// The columns of a CSV file's header, by name.
struct Csv {
  std::map<std::string, size_t> columns;
  std::vector<std::vector<std::string>> rows;
};

std::vector<std::string> Split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream in(line);
  std::string cell;
  while (std::getline(in, cell, ',')) out.push_back(cell);
  return out;
}

StatusOr<Csv> ReadCsv(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return NotFound(fmt::format("{}: cannot be read", path.string()));
  Csv csv;
  std::string line;
  if (!std::getline(in, line)) return InvalidArgument(fmt::format("{}: empty", path.string()));
  const std::vector<std::string> header = Split(line);
  for (size_t i = 0; i < header.size(); ++i) csv.columns[header[i]] = i;
  for (int n = 2; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    std::vector<std::string> row = Split(line);
    if (row.size() != header.size())
      return InvalidArgument(fmt::format("{}:{}: {} values, the header has {}", path.string(), n,
                                         row.size(), header.size()));
    csv.rows.push_back(std::move(row));
  }
  return csv;
}

// The number in column `name` of `row`, or `fallback` when there is no such column.
StatusOr<double> Cell(const Csv& csv, const std::vector<std::string>& row, const std::string& name,
                      double fallback, const std::string& where) {
  auto it = csv.columns.find(name);
  if (it == csv.columns.end()) return fallback;
  const std::string& text = row[it->second];
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  // Beyond +-2^53 a count is no longer exact, and past int64 its cast would overflow.
  if (text.empty() || end != text.c_str() + text.size() || !(std::fabs(v) <= 9.007199254740992e15))
    return InvalidArgument(
        fmt::format("{}: column {} = '{}' is not a number", where, name, text.substr(0, 40)));
  return v;
}

}  // namespace

Status RunBook::LoadRunDir(const std::string& dir, const std::string& name) {
  LOCUS_RETURN_IF_ERROR(dds::CheckRunName(name, "--run-dir's run name"));
  const std::filesystem::path root(dir);
  auto train = ReadCsv(root / "train.csv");
  if (!train.ok()) return train.status();
  auto eval = ReadCsv(root / "eval.csv");
  if (!eval.ok()) return eval.status();
  // The evaluations by env steps, to attach the newest to each update's point.
  struct Eval {
    int64_t env_steps;
    double success;
    std::array<double, env::kNumScenarios> by_scenario, length;
  };
  std::vector<Eval> evals;
  const std::string eval_where = (root / "eval.csv").string();
  for (size_t i = 0; i < eval->rows.size(); ++i) {
    const auto& row = eval->rows[i];
    const std::string where = fmt::format("{}:{}", eval_where, i + 2);
    Eval e{};
    auto steps = Cell(*eval, row, "env_steps", 0, where);
    auto success = Cell(*eval, row, "success", -1, where);
    if (!steps.ok()) return steps.status();
    if (!success.ok()) return success.status();
    e.env_steps = static_cast<int64_t>(*steps);
    e.success = *success;
    for (int k = 0; k < env::kNumScenarios; ++k) {
      const std::string sc(env::ScenarioName(static_cast<env::Scenario>(k)));
      auto episodes = Cell(*eval, row, sc + "_episodes", 0, where);
      auto s = Cell(*eval, row, sc + "_success", -1, where);
      auto l = Cell(*eval, row, sc + "_length", -1, where);
      if (!episodes.ok() || !s.ok() || !l.ok())
        return !episodes.ok() ? episodes.status() : (!s.ok() ? s.status() : l.status());
      e.by_scenario[k] = *episodes > 0 ? *s : -1;
      e.length[k] = *episodes > 0 ? *l : -1;
    }
    evals.push_back(e);
  }
  RunState& run = RunNamed(name, Clock::now());
  run.from_run_dir = true;
  run.curve.clear();
  const std::string train_where = (root / "train.csv").string();
  size_t next_eval = 0;
  CurvePoint p;
  for (size_t i = 0; i < train->rows.size(); ++i) {
    const auto& row = train->rows[i];
    const std::string where = fmt::format("{}:{}", train_where, i + 2);
    const std::pair<const char*, double*> fields[] = {{"env_steps_per_s", &p.env_steps_per_s},
                                                      {"train_return", &p.train_return},
                                                      {"train_length", &p.train_length},
                                                      {"train_success", &p.train_success},
                                                      {"entropy", &p.entropy},
                                                      {"approx_kl", &p.approx_kl},
                                                      {"clip_fraction", &p.clip_fraction},
                                                      {"seconds", &p.wall_s}};
    auto update = Cell(*train, row, "update", 0, where);
    auto steps = Cell(*train, row, "env_steps", 0, where);
    if (!update.ok()) return update.status();
    if (!steps.ok()) return steps.status();
    p.update = static_cast<int64_t>(*update);
    p.env_steps = static_cast<int64_t>(*steps);
    for (const auto& [column, out] : fields) {
      auto v = Cell(*train, row, column, 0, where);
      if (!v.ok()) return v.status();
      *out = *v;
    }
    while (next_eval < evals.size() && evals[next_eval].env_steps <= p.env_steps) {
      p.eval_env_steps = evals[next_eval].env_steps;
      p.eval_success = evals[next_eval].success;
      p.eval_success_by_scenario = evals[next_eval].by_scenario;
      p.eval_length_by_scenario = evals[next_eval].length;
      ++next_eval;
    }
    AddPoint(run, p);
  }
  return Status::Ok();
}

nlohmann::json ToJson(const RunRow& r) {
  nlohmann::json by_scenario = nlohmann::json::object();
  for (int k = 0; k < env::kNumScenarios; ++k)
    by_scenario[std::string(env::ScenarioName(static_cast<env::Scenario>(k)))] =
        Num(r.eval_success_by_scenario[k]);
  return {{"name", r.name},
          {"run_id", r.run_id},
          {"host", r.host},
          {"pid", r.pid},
          {"state", r.state},
          {"update", r.update},
          {"policy_version", r.policy_version},
          {"env_steps", r.env_steps},
          {"total_env_steps", r.total_env_steps},
          {"percent", Num(r.percent)},
          {"env_steps_per_s", Num(r.env_steps_per_s)},
          {"eta_s", Num(r.eta_s)},
          {"wall_s", Num(r.wall_s)},
          {"last_update_age_s", Num(r.last_update_age_s)},
          {"live_actors", r.live_actors},
          {"chunks_used", r.chunks_used},
          {"chunks_stale", r.chunks_stale},
          {"chunks_rejected", r.chunks_rejected},
          {"eval_success", Num(r.eval_success)},
          {"eval_success_by_scenario", by_scenario},
          {"points", r.points},
          {"from_run_dir", r.from_run_dir}};
}

nlohmann::json ToJson(const std::vector<CurvePoint>& curve) {
  // Columns, one array per series: compact for thousands of points.
  nlohmann::json out = {
      {"update", nlohmann::json::array()},         {"env_steps", nlohmann::json::array()},
      {"wall_s", nlohmann::json::array()},         {"env_steps_per_s", nlohmann::json::array()},
      {"train_return", nlohmann::json::array()},   {"train_length", nlohmann::json::array()},
      {"train_success", nlohmann::json::array()},  {"entropy", nlohmann::json::array()},
      {"approx_kl", nlohmann::json::array()},      {"clip_fraction", nlohmann::json::array()},
      {"eval_env_steps", nlohmann::json::array()}, {"eval_success", nlohmann::json::array()}};
  for (int k = 0; k < env::kNumScenarios; ++k) {
    const std::string sc(env::ScenarioName(static_cast<env::Scenario>(k)));
    out["eval_success_" + sc] = nlohmann::json::array();
    out["eval_length_" + sc] = nlohmann::json::array();
  }
  const auto rate = [](double v) { return v < 0 ? nlohmann::json() : Num(v); };
  for (const CurvePoint& p : curve) {
    out["update"].push_back(p.update);
    out["env_steps"].push_back(p.env_steps);
    out["wall_s"].push_back(Num(p.wall_s));
    out["env_steps_per_s"].push_back(Num(p.env_steps_per_s));
    out["train_return"].push_back(Num(p.train_return));
    out["train_length"].push_back(Num(p.train_length));
    out["train_success"].push_back(rate(p.train_success));
    out["entropy"].push_back(Num(p.entropy));
    out["approx_kl"].push_back(Num(p.approx_kl));
    out["clip_fraction"].push_back(Num(p.clip_fraction));
    out["eval_env_steps"].push_back(p.eval_env_steps);
    out["eval_success"].push_back(rate(p.eval_success));
    for (int k = 0; k < env::kNumScenarios; ++k) {
      const std::string sc(env::ScenarioName(static_cast<env::Scenario>(k)));
      out["eval_success_" + sc].push_back(rate(p.eval_success_by_scenario[k]));
      out["eval_length_" + sc].push_back(rate(p.eval_length_by_scenario[k]));
    }
  }
  out["points"] = curve.size();
  return out;
}

nlohmann::json ToJson(const std::vector<ActorRow>& actors) {
  nlohmann::json out = nlohmann::json::array();
  for (const ActorRow& a : actors)
    out.push_back({{"id", a.id},
                   {"host", a.host},
                   {"pid", a.pid},
                   {"envs", a.envs},
                   {"state", a.state},
                   {"policy_version", a.policy_version},
                   {"policy_lag", a.policy_lag},
                   {"env_steps", a.env_steps},
                   {"env_steps_per_s", Num(a.env_steps_per_s)},
                   {"chunks_sent", a.chunks_sent},
                   {"chunks_used", a.chunks_used},
                   {"chunks_stale", a.chunks_stale},
                   {"chunks_rejected", a.chunks_rejected},
                   {"last_reject", a.last_reject},
                   {"heard_s_ago", Num(a.heard_s_ago)},
                   {"stale", a.stale},
                   {"rejecting", a.rejecting}});
  return out;
}

}  // namespace locus::monitor
