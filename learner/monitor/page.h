// The pages and the JSON API of locus-monitor (docs/MONITOR.md), from a RunBook: plain
// functions of the book and the time, so that they can be tested without a server. Every string
// that came off the wire is escaped where it is written: HtmlEscape in HTML text and attributes,
// JSON by nlohmann with invalid UTF-8 replaced (Dump), and run names in URLs are run names
// (RunBook refuses any other) written percent-encoded.
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "learner/monitor/run_book.h"

namespace locus::monitor {

// `text` safe inside HTML text and quoted attribute values: & < > " ' as entities, control
// characters (but tab and newline) dropped.
std::string HtmlEscape(std::string_view text);
// `text` safe as one URL path segment: every byte but A-Z a-z 0-9 - . _ ~ percent-encoded.
std::string UrlSegment(std::string_view text);
// `json` as text, with any invalid UTF-8 in its strings replaced (never throws).
std::string Dump(const nlohmann::json& json);

struct PageContext {
  int domain = 0;
  std::string title = "locus-monitor";
  bool secured = false;
};

// "/": every run seen on the domain, each row linking to its page.
std::string IndexPage(const RunBook& book, const PageContext& context, Clock::time_point now);
// "/run/NAME": the run's head, its curves (drawn by /static/monitor.js with Chart.js from
// /api/run/NAME/curve) and its actors' table; nullopt for a run the book does not know.
std::optional<std::string> RunPage(const RunBook& book, const std::string& name,
                                   const PageContext& context, Clock::time_point now);

// "/api/runs", "/api/run/NAME" (the row and its actors), "/api/run/NAME/curve".
nlohmann::json RunsApi(const RunBook& book, Clock::time_point now);
std::optional<nlohmann::json> RunApi(const RunBook& book, const std::string& name,
                                     Clock::time_point now);
std::optional<nlohmann::json> CurveApi(const RunBook& book, const std::string& name);

// The page's script (draws the curves) and Chart.js (Debian's libjs-chart.js, embedded at
// build time), served at /static/monitor.js and /static/chart.min.js.
std::string_view MonitorScript();
std::string_view ChartJs();

}  // namespace locus::monitor
