#include "learner/monitor/page.h"

#include <cctype>
#include <cmath>

#include <fmt/format.h>

#include "env/types.h"

namespace locus::monitor {
namespace {

std::string Duration(double seconds) {
  // Anything past a century is not a duration a run has (and would overflow the cast).
  if (!(seconds >= 0) || !(seconds < 3.2e9)) return "-";
  const int64_t s = static_cast<int64_t>(seconds + 0.5);
  if (s >= 3600) return fmt::format("{}h{:02d}m", s / 3600, (s % 3600) / 60);
  if (s >= 60) return fmt::format("{}m{:02d}s", s / 60, s % 60);
  return fmt::format("{}s", s);
}

std::string Percent(double rate) {
  return rate >= 0 && std::isfinite(rate) ? fmt::format("{:.1f}%", 100 * rate) : "-";
}

std::string Rate(double v) { return std::isfinite(v) ? fmt::format("{:.0f}", v) : "-"; }

constexpr const char* kStyle = R"css(
body { font: 14px/1.4 sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.4em; margin: 0 0 .5em; } h1 small { color: #777; font-weight: normal; }
table { border-collapse: collapse; margin: .5em 0 1em; }
th, td { border-bottom: 1px solid #ddd; padding: 3px 8px; text-align: right; }
th { background: #f3f3f3; } td:first-child, th:first-child { text-align: left; }
tr.stale td { background: #fde8e8; } tr.rejecting td { background: #fff3cd; }
.state-training { color: #1a7f37; } .state-silent, .state-stopped { color: #b42318; }
.charts { display: grid; grid-template-columns: repeat(auto-fill, minmax(420px, 1fr)); gap: 1em; }
.chart { height: 240px; } .muted { color: #777; }
)css";

std::string Head(const std::string& title, int refresh_s) {
  return fmt::format(
      "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
      "<meta http-equiv=\"refresh\" content=\"{}\"><title>{}</title><style>{}</style></head>\n",
      refresh_s, HtmlEscape(title), kStyle);
}

std::string Scenarios(const std::array<double, env::kNumScenarios>& by_scenario) {
  std::string out;
  for (int k = 0; k < env::kNumScenarios; ++k)
    out += fmt::format("{}{} {}", k ? " / " : "",
                       env::ScenarioName(static_cast<env::Scenario>(k)).substr(0, 1),
                       Percent(by_scenario[k]));
  return out;
}

}  // namespace

std::string HtmlEscape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (const char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        if (static_cast<unsigned char>(c) >= 0x20 || c == '\t' || c == '\n') out += c;
    }
  }
  return out;
}

std::string UrlSegment(std::string_view text) {
  std::string out;
  for (const char c : text) {
    const auto u = static_cast<unsigned char>(c);
    if (std::isalnum(u) || c == '-' || c == '.' || c == '_' || c == '~')
      out += c;
    else
      out += fmt::format("%{:02X}", u);
  }
  return out;
}

std::string Dump(const nlohmann::json& json) {
  return json.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::string IndexPage(const RunBook& book, const PageContext& context, Clock::time_point now) {
  std::string html = Head(fmt::format("{}: domain {}", context.title, context.domain), 5);
  html +=
      fmt::format("<body data-runs=\"{}\"><h1>locus-monitor <small>DDS domain {}{}</small></h1>\n",
                  book.Runs(now).size(), context.domain, context.secured ? ", secured" : "");
  html +=
      "<table id=\"runs\"><tr><th>run</th><th>learner host</th><th>state</th><th>policy</th>"
      "<th>env steps</th><th>done</th><th>env steps/s</th><th>ETA</th><th>last update</th>"
      "<th>live actors</th><th>greedy success (r / u / a)</th></tr>\n";
  const std::vector<RunRow> runs = book.Runs(now);
  for (const RunRow& r : runs) {
    html += fmt::format(
        "<tr class=\"run\" data-run=\"{0}\"><td><a href=\"/run/{1}\">{0}</a></td><td>{2}</td>"
        "<td class=\"state-{3}\">{3}</td><td>v{4}</td><td>{5}</td><td>{6:.1f}%</td><td>{7}</td>"
        "<td>{8}</td><td>{9}</td><td>{10}</td><td>{11}</td></tr>\n",
        HtmlEscape(r.name), UrlSegment(r.name), HtmlEscape(r.host), HtmlEscape(r.state),
        r.policy_version, r.env_steps, r.percent, Rate(r.env_steps_per_s), Duration(r.eta_s),
        r.last_update_age_s >= 0 ? Duration(r.last_update_age_s) + " ago" : "from its CSVs",
        r.live_actors, Scenarios(r.eval_success_by_scenario));
  }
  html += "</table>\n";
  if (runs.empty()) html += "<p class=\"muted\">No run seen on this domain yet.</p>\n";
  html += fmt::format(
      "<p class=\"muted\">{} status samples read, {} refused{}. JSON: <a href=\"/api/runs\">"
      "/api/runs</a>.</p></body></html>\n",
      book.accepted(), book.rejected(),
      book.last_rejection().empty() ? "" : " (last: " + HtmlEscape(book.last_rejection()) + ")");
  return html;
}

std::optional<std::string> RunPage(const RunBook& book, const std::string& name,
                                   const PageContext& context, Clock::time_point now) {
  const std::optional<RunRow> row = book.Run(name, now);
  if (!row) return std::nullopt;
  const RunRow& r = *row;
  std::string html = Head(fmt::format("{}: run {}", context.title, r.name), 10);
  html += fmt::format(
      "<body data-run=\"{0}\" data-points=\"{1}\"><p><a href=\"/\">all runs</a></p>"
      "<h1>run {0} <small class=\"state-{2}\">{2}</small></h1>\n",
      HtmlEscape(r.name), r.points, HtmlEscape(r.state));
  html += fmt::format(
      "<p id=\"head\">learner on <b>{}</b> (pid {}), update {}, policy v{}; {} of {} env steps "
      "({:.1f}%), {} env steps/s, ETA {}, training time {}, last update {}; {} live actors, "
      "chunks used {} / stale {} / rejected {}; greedy success {} ({})</p>\n",
      HtmlEscape(r.host), r.pid, r.update, r.policy_version, r.env_steps, r.total_env_steps,
      r.percent, Rate(r.env_steps_per_s), Duration(r.eta_s), Duration(r.wall_s),
      r.last_update_age_s >= 0 ? Duration(r.last_update_age_s) + " ago" : "-", r.live_actors,
      r.chunks_used, r.chunks_stale, r.chunks_rejected, Percent(r.eval_success),
      Scenarios(r.eval_success_by_scenario));
  html += fmt::format(
      "<p class=\"muted\"><span id=\"points\">{0}</span> points of history (bounded to {1} per "
      "run). JSON: <a href=\"/api/run/{2}\">/api/run/{2}</a>, <a href=\"/api/run/{2}/curve\">"
      "/api/run/{2}/curve</a>.</p>\n",
      r.points, book.options().max_points, UrlSegment(r.name));
  html += "<div class=\"charts\">";
  for (const char* id : {"success", "return", "length", "speed", "kl"})
    html += fmt::format("<div class=\"chart\"><canvas id=\"chart-{}\"></canvas></div>", id);
  html += "</div>\n";
  html +=
      "<h2>Actors</h2><table id=\"actors\"><tr><th>id</th><th>host</th><th>pid</th><th>envs</th>"
      "<th>state</th><th>policy lag</th><th>env steps/s</th><th>chunks sent</th><th>used</th>"
      "<th>stale</th><th>rejected</th><th>last reject</th><th>last heard</th></tr>\n";
  for (const ActorRow& a : book.Actors(name, now)) {
    const std::string cls = a.stale ? "stale" : (a.rejecting ? "rejecting" : "ok");
    html += fmt::format(
        "<tr class=\"actor {}\" data-state=\"{}\"><td>{}</td><td>{}</td><td>{}</td><td>{}</td>"
        "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>"
        "<td>{}</td><td>{}</td></tr>\n",
        cls, HtmlEscape(a.state), a.id, HtmlEscape(a.host), a.pid, a.envs, HtmlEscape(a.state),
        a.policy_lag, Rate(a.env_steps_per_s), a.chunks_sent, a.chunks_used, a.chunks_stale,
        a.chunks_rejected, HtmlEscape(a.last_reject),
        a.heard_s_ago >= 0 ? Duration(a.heard_s_ago) + " ago" : "-");
  }
  html += "</table>\n";
  html +=
      "<script src=\"/static/chart.min.js\"></script>"
      "<script src=\"/static/monitor.js\"></script></body></html>\n";
  return html;
}

nlohmann::json RunsApi(const RunBook& book, Clock::time_point now) {
  nlohmann::json runs = nlohmann::json::array();
  for (const RunRow& r : book.Runs(now)) runs.push_back(ToJson(r));
  return {{"runs", runs},
          {"samples_read", book.accepted()},
          {"samples_refused", book.rejected()},
          {"last_refusal", book.last_rejection()}};
}

std::optional<nlohmann::json> RunApi(const RunBook& book, const std::string& name,
                                     Clock::time_point now) {
  const std::optional<RunRow> row = book.Run(name, now);
  if (!row) return std::nullopt;
  nlohmann::json out = ToJson(*row);
  out["actors"] = ToJson(book.Actors(name, now));
  return out;
}

std::optional<nlohmann::json> CurveApi(const RunBook& book, const std::string& name) {
  if (!book.Run(name, Clock::now())) return std::nullopt;
  return ToJson(book.Curve(name));
}

}  // namespace locus::monitor
