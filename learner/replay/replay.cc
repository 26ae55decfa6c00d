#include "learner/replay/replay.h"

#include <cairo.h>
#include <fcntl.h>
#include <gif_lib.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <memory>
#include <system_error>
#include <utility>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace locus::learner {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr int kMaxGrid = 256;
constexpr int kMaxAgents = 16;

bool IsFlag(int action) {
  return action == env::kActionFlagNoTarget || action == env::kActionFlagUnreachable;
}

// ---------------------------------------------------------------------------------------------
// Reading the log

// The fields of one record, with errors that name the file, the line and the field.
class Record {
 public:
  Record(const json& object, std::string_view name, int64_t line)
      : object_(object), name_(name), line_(line) {}

  Status Error(std::string_view field, std::string_view what) const {
    return InvalidArgument(fmt::format("{}:{}: '{}' {}", name_, line_, field, what));
  }
  Status Int(const json& in, const char* key, std::string_view path, int64_t lo, int64_t hi,
             int64_t* out) const {
    auto it = in.find(key);
    if (it == in.end()) return Error(path, "is missing");
    if (!it->is_number_integer()) return Error(path, "is not an integer");
    const int64_t v = it->get<int64_t>();
    if (v < lo || v > hi)
      return Error(path, fmt::format("= {} is out of range [{}, {}]", v, lo, hi));
    *out = v;
    return Status::Ok();
  }
  Status Number(const json& in, const char* key, std::string_view path, double lo,
                double* out) const {
    auto it = in.find(key);
    if (it == in.end()) return Error(path, "is missing");
    if (!it->is_number()) return Error(path, "is not a number");
    const double v = it->get<double>();
    if (!std::isfinite(v) || v < lo)
      return Error(path, fmt::format("= {} is not a finite number >= {}", v, lo));
    *out = v;
    return Status::Ok();
  }
  Status Bool(const json& in, const char* key, std::string_view path, bool* out) const {
    auto it = in.find(key);
    if (it == in.end()) return Error(path, "is missing");
    if (!it->is_boolean()) return Error(path, "is not true or false");
    *out = it->get<bool>();
    return Status::Ok();
  }
  Status Cell(const json& v, std::string_view path, int height, int width, env::Cell* out) const {
    if (!v.is_array() || v.size() != 2 || !v[0].is_number_integer() || !v[1].is_number_integer())
      return Error(path, "is not a cell [x, y]");
    const int64_t x = v[0].get<int64_t>(), y = v[1].get<int64_t>();
    if (x < 0 || x >= width || y < 0 || y >= height)
      return Error(path,
                   fmt::format("= [{}, {}] is outside the {} x {} grid", x, y, height, width));
    *out = {static_cast<int>(x), static_cast<int>(y)};
    return Status::Ok();
  }
  Status Scenario(const json& v, std::string_view path, env::Scenario* out) const {
    if (!v.is_string() || !env::ParseScenario(v.get<std::string>(), out))
      return Error(path, "is not one of reachable, unreachable, absent");
    return Status::Ok();
  }
  const json& object() const { return object_; }

 private:
  const json& object_;
  std::string_view name_;
  int64_t line_;
};

// The episode-level fields of an episode's first record (step 1).
Status ReadEpisodeStart(const Record& r, EpisodeReplay* episode) {
  const json& o = r.object();
  auto scenario = o.find("scenario");
  if (scenario == o.end()) return r.Error("scenario", "is missing");
  LOCUS_RETURN_IF_ERROR(r.Scenario(*scenario, "scenario", &episode->scenario));
  auto grid = o.find("grid");
  if (grid == o.end()) return r.Error("grid", "is missing");
  if (!grid->is_array() || grid->size() != 2 || !(*grid)[0].is_number_integer() ||
      !(*grid)[1].is_number_integer())
    return r.Error("grid", "is not [height, width]");
  const int64_t height = (*grid)[0].get<int64_t>(), width = (*grid)[1].get<int64_t>();
  if (height < 1 || height > kMaxGrid || width < 1 || width > kMaxGrid)
    return r.Error("grid",
                   fmt::format("= [{}, {}] is out of range [1, {}]", height, width, kMaxGrid));
  episode->height = static_cast<int>(height);
  episode->width = static_cast<int>(width);
  LOCUS_RETURN_IF_ERROR(r.Number(o, "cell_size_m", "cell_size_m", 0.0, &episode->cell_size_m));
  LOCUS_RETURN_IF_ERROR(r.Number(o, "strength", "strength", 0.0, &episode->strength));
  auto source = o.find("source");
  if (source == o.end()) return r.Error("source", "is missing");
  if (!source->is_null()) {
    env::Cell cell;
    LOCUS_RETURN_IF_ERROR(r.Cell(*source, "source", episode->height, episode->width, &cell));
    episode->source = cell;
  }
  auto obstacles = o.find("obstacles");
  if (obstacles == o.end()) return r.Error("obstacles", "is missing (an episode's step 1 has it)");
  if (!obstacles->is_array()) return r.Error("obstacles", "is not an array of cells");
  for (size_t i = 0; i < obstacles->size(); ++i) {
    env::Cell cell;
    LOCUS_RETURN_IF_ERROR(r.Cell((*obstacles)[i], fmt::format("obstacles[{}]", i), episode->height,
                                 episode->width, &cell));
    episode->obstacles.push_back(cell);
  }
  auto seed = o.find("episode_seed");
  if (seed != o.end() && seed->is_string()) episode->episode_seed = seed->get<std::string>();
  return Status::Ok();
}

Status ReadStep(const Record& r, const EpisodeReplay& episode, ReplayStep* step) {
  const json& o = r.object();
  auto agents = o.find("agents");
  if (agents == o.end()) return r.Error("agents", "is missing");
  if (!agents->is_array() || agents->empty() || agents->size() > kMaxAgents)
    return r.Error("agents", fmt::format("is not an array of 1 to {} agents", kMaxAgents));
  if (!episode.steps.empty() && agents->size() != episode.steps.front().agents.size())
    return r.Error("agents", fmt::format("has {} agents, the episode's first step {}",
                                         agents->size(), episode.steps.front().agents.size()));
  for (size_t a = 0; a < agents->size(); ++a) {
    const json& agent = (*agents)[a];
    const std::string path = fmt::format("agents[{}]", a);
    if (!agent.is_object()) return r.Error(path, "is not an object");
    ReplayAgentStep s;
    auto from = agent.find("from");
    if (from == agent.end()) return r.Error(path + ".from", "is missing");
    LOCUS_RETURN_IF_ERROR(r.Cell(*from, path + ".from", episode.height, episode.width, &s.from));
    auto cell = agent.find("cell");
    if (cell == agent.end()) return r.Error(path + ".cell", "is missing");
    LOCUS_RETURN_IF_ERROR(r.Cell(*cell, path + ".cell", episode.height, episode.width, &s.cell));
    int64_t action = 0;
    LOCUS_RETURN_IF_ERROR(
        r.Int(agent, "action", path + ".action", 0, env::kNumActions - 1, &action));
    s.action = static_cast<int>(action);
    LOCUS_RETURN_IF_ERROR(
        r.Number(agent, "reading_cpm", path + ".reading_cpm", 0.0, &s.reading_cpm));
    step->agents.push_back(s);
  }
  auto reward = o.find("reward");
  if (reward == o.end()) return r.Error("reward", "is missing");
  if (!reward->is_number() || !std::isfinite(reward->get<double>()))
    return r.Error("reward", "is not a finite number");
  step->reward = reward->get<double>();
  LOCUS_RETURN_IF_ERROR(r.Bool(o, "done", "done", &step->done));
  LOCUS_RETURN_IF_ERROR(r.Bool(o, "timeout", "timeout", &step->timeout));
  if (step->done) {
    LOCUS_RETURN_IF_ERROR(r.Bool(o, "success", "success", &step->success));
    auto wrong = o.find("wrong_flag");
    if (wrong != o.end()) {
      env::Scenario claimed;
      LOCUS_RETURN_IF_ERROR(r.Scenario(*wrong, "wrong_flag", &claimed));
      step->wrong_flag = claimed;
    }
  }
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// Drawing

// Colours are multiples of 51 per channel (or grey), so that the GIF's fixed palette holds them
// exactly and only the anti-aliased edges are rounded.
struct Rgb {
  int r, g, b;
};
constexpr Rgb kAgentColors[] = {{0, 102, 204},  {204, 51, 0},  {0, 153, 51},
                                {153, 51, 153}, {204, 153, 0}, {0, 153, 153}};
constexpr Rgb kObstacle = {85, 85, 85};
constexpr Rgb kGridLine = {204, 204, 204};
constexpr Rgb kText = {0, 0, 0};
constexpr Rgb kDim = {119, 119, 119};
constexpr Rgb kGood = {0, 153, 51};
constexpr Rgb kBad = {204, 0, 0};
constexpr Rgb kSourceFill = {255, 204, 0};

Rgb AgentColor(int a) { return kAgentColors[a % std::size(kAgentColors)]; }

void SetColor(cairo_t* cr, Rgb c, double alpha = 1.0) {
  cairo_set_source_rgba(cr, c.r / 255.0, c.g / 255.0, c.b / 255.0, alpha);
}

void Text(cairo_t* cr, double x, double y, double size, bool bold, Rgb color,
          const std::string& text) {
  cairo_select_font_face(cr, "DejaVu Sans", CAIRO_FONT_SLANT_NORMAL,
                         bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
  SetColor(cr, color);
  cairo_move_to(cr, x, y);
  cairo_show_text(cr, text.c_str());
  cairo_new_path(cr);  // no current point left for the next path to join
}

// Text centred on (x, y).
void CentredText(cairo_t* cr, double x, double y, double size, Rgb color, const std::string& text) {
  cairo_select_font_face(cr, "DejaVu Sans", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_BOLD);
  cairo_set_font_size(cr, size);
  cairo_text_extents_t e;
  cairo_text_extents(cr, text.c_str(), &e);
  SetColor(cr, color);
  cairo_move_to(cr, x - e.width / 2 - e.x_bearing, y - e.height / 2 - e.y_bearing);
  cairo_show_text(cr, text.c_str());
  cairo_new_path(cr);  // no current point left for the next path to join
}

std::string FormatStrength(double s) {
  if (s <= 0) return "0";
  const int exponent = static_cast<int>(std::floor(std::log10(s)));
  const double mantissa = s / std::pow(10.0, exponent);
  if (std::abs(mantissa - 1.0) < 1e-9) return fmt::format("1e{}", exponent);
  return fmt::format("{:.3g}e{}", mantissa, exponent);
}

struct Geometry {
  int cell = 24;
  int margin = 14;
  int header = 58;
  int grid_x = 0, grid_y = 0;
  int panel_x = 0, panel_w = 320;
  int chart_y = 0, chart_h = 170;
  int width = 0, height = 0;
};

Geometry Layout(const EpisodeReplay& e, const RenderOptions& options) {
  Geometry g;
  g.cell =
      options.cell_px > 0 ? options.cell_px : std::clamp(480 / std::max(e.height, e.width), 8, 40);
  g.grid_x = g.margin;
  g.grid_y = g.header;
  g.panel_x = g.grid_x + e.width * g.cell + 24;
  g.chart_y = g.header + 24 + 20 * e.num_agents() + 40;
  const int panel_bottom = g.chart_y + g.chart_h + 30 + 4 * 17 + g.margin;
  g.width = g.panel_x + g.panel_w + g.margin;
  g.height = std::max(g.grid_y + e.height * g.cell + g.margin + 18, panel_bottom);
  return g;
}

// The position of agent `a` after `t` steps (t = 0: its start).
env::Cell PositionAt(const EpisodeReplay& e, int a, int t) {
  return t == 0 ? e.steps.front().agents[a].from : e.steps[t - 1].agents[a].cell;
}

void DrawTrefoil(cairo_t* cr, double cx, double cy, double r) {
  cairo_new_path(cr);
  SetColor(cr, kSourceFill);
  cairo_arc(cr, cx, cy, r, 0, 2 * M_PI);
  cairo_fill_preserve(cr);
  SetColor(cr, kText);
  cairo_set_line_width(cr, std::max(1.0, r * 0.1));
  cairo_stroke(cr);
  for (int k = 0; k < 3; ++k) {
    const double a0 = -M_PI / 2 + k * 2 * M_PI / 3 - M_PI / 6;
    cairo_new_path(cr);
    cairo_arc(cr, cx, cy, r * 0.82, a0, a0 + M_PI / 3);
    cairo_arc_negative(cr, cx, cy, r * 0.3, a0 + M_PI / 3, a0);
    cairo_close_path(cr);
    cairo_fill(cr);
  }
  cairo_new_path(cr);
  cairo_arc(cr, cx, cy, r * 0.17, 0, 2 * M_PI);
  cairo_fill(cr);
}

// Where agent `agent` of n is drawn in `cell`: the cell's centre, each agent's path offset a
// little so that shared stretches stay visible.
std::pair<double, double> AgentCentre(const Geometry& g, int n, env::Cell cell, int agent) {
  const double c = g.cell;
  const double off = n > 1 ? (agent - (n - 1) / 2.0) * c * 0.5 / n : 0.0;
  return {g.grid_x + (cell.x + 0.5) * c + off, g.grid_y + (cell.y + 0.5) * c + off};
}

// Header: what the episode is, then the step or how it ended.
void DrawHeader(cairo_t* cr, const EpisodeReplay& e, const Geometry& g, int t) {
  const int total = static_cast<int>(e.steps.size());
  Text(cr, g.margin, 22, 15, true, kText,
       fmt::format("episode {} · {} · {} · {} x {} cells of {:g} m", e.episode,
                   env::ScenarioName(e.scenario),
                   e.source ? "S = " + FormatStrength(e.strength) : std::string("no source"),
                   e.height, e.width, e.cell_size_m));
  if (t < total) {
    Text(cr, g.margin, 44, 13, false, kDim, fmt::format("step {} of {}", t, total));
  } else {
    Text(cr, g.margin, 44, 13, true, e.failed() ? kBad : kGood,
         (e.failed() ? "failed: " : "success: ") + e.OutcomeText());
  }
}

// The board: obstacles, grid lines, its border and the source.
void DrawBoard(cairo_t* cr, const EpisodeReplay& e, const Geometry& g) {
  const double c = g.cell;
  SetColor(cr, kObstacle);
  for (const env::Cell& o : e.obstacles) {
    cairo_rectangle(cr, g.grid_x + o.x * c, g.grid_y + o.y * c, c, c);
  }
  cairo_fill(cr);
  SetColor(cr, kGridLine);
  cairo_set_line_width(cr, 1);
  for (int x = 0; x <= e.width; ++x) {
    cairo_move_to(cr, g.grid_x + x * c + 0.5, g.grid_y);
    cairo_line_to(cr, g.grid_x + x * c + 0.5, g.grid_y + e.height * c);
  }
  for (int y = 0; y <= e.height; ++y) {
    cairo_move_to(cr, g.grid_x, g.grid_y + y * c + 0.5);
    cairo_line_to(cr, g.grid_x + e.width * c, g.grid_y + y * c + 0.5);
  }
  cairo_stroke(cr);
  SetColor(cr, kText);
  cairo_rectangle(cr, g.grid_x + 0.5, g.grid_y + 0.5, e.width * c, e.height * c);
  cairo_stroke(cr);
  if (e.source) {
    DrawTrefoil(cr, g.grid_x + (e.source->x + 0.5) * c, g.grid_y + (e.source->y + 0.5) * c,
                c * 0.45);
  }
}

// The paths so far, each start cell (a hollow square) and the flags raised.
void DrawPaths(cairo_t* cr, const EpisodeReplay& e, const Geometry& g, int t) {
  const int n = e.num_agents();
  const double c = g.cell;
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
  cairo_set_line_join(cr, CAIRO_LINE_JOIN_ROUND);
  for (int a = 0; a < n; ++a) {
    const Rgb color = AgentColor(a);
    auto [sx, sy] = AgentCentre(g, n, PositionAt(e, a, 0), a);
    SetColor(cr, color);
    cairo_set_line_width(cr, std::max(1.5, c * 0.1));
    cairo_rectangle(cr, sx - c * 0.28, sy - c * 0.28, c * 0.56, c * 0.56);
    cairo_stroke(cr);
    cairo_move_to(cr, sx, sy);
    for (int k = 1; k <= t; ++k) {
      auto [x, y] = AgentCentre(g, n, PositionAt(e, a, k), a);
      cairo_line_to(cr, x, y);
    }
    cairo_set_line_width(cr, std::max(1.5, c * 0.12));
    cairo_stroke(cr);
  }
  for (int k = 1; k <= t; ++k) {
    for (int a = 0; a < n; ++a) {
      const ReplayAgentStep& s = e.steps[k - 1].agents[a];
      if (!IsFlag(s.action)) continue;
      auto [x, y] = AgentCentre(g, n, s.cell, a);
      SetColor(cr, AgentColor(a));
      cairo_rectangle(cr, x - c * 0.3, y - c * 0.95, c * 0.6, c * 0.6);
      cairo_fill(cr);
      CentredText(cr, x, y - c * 0.65, c * 0.45, {255, 255, 255},
                  s.action == env::kActionFlagNoTarget ? "A" : "U");
    }
  }
}

// Where each agent is now: a disc with its number.
void DrawAgents(cairo_t* cr, const EpisodeReplay& e, const Geometry& g, int t) {
  const int n = e.num_agents();
  const double c = g.cell;
  for (int a = 0; a < n; ++a) {
    auto [x, y] = AgentCentre(g, n, PositionAt(e, a, t), a);
    SetColor(cr, AgentColor(a));
    cairo_new_path(cr);
    cairo_arc(cr, x, y, c * 0.34, 0, 2 * M_PI);
    cairo_fill_preserve(cr);
    cairo_set_source_rgb(cr, 1, 1, 1);
    cairo_set_line_width(cr, 1.5);
    cairo_stroke(cr);
    CentredText(cr, x, y, c * 0.42, {255, 255, 255}, std::to_string(a));
  }
}

// The panel: one line per agent (moves, idle steps, flags, its last reading), then the team's.
void DrawAgentPanel(cairo_t* cr, const EpisodeReplay& e, const Geometry& g, int t) {
  const int n = e.num_agents();
  const double px = g.panel_x;
  double y = g.header + 8;
  Text(cr, px, y, 13, true, kText, "agents: moves, idle steps, flags, reading");
  y += 22;
  double team_return = 0.0;
  for (int k = 1; k <= t; ++k) team_return += e.steps[k - 1].reward;
  int team_moves = 0;
  for (int a = 0; a < n; ++a) {
    int moves = 0, idle = 0, absent_flags = 0, unreachable_flags = 0;
    for (int k = 1; k <= t; ++k) {
      const ReplayAgentStep& s = e.steps[k - 1].agents[a];
      if (s.action < env::kNumMoves && !(s.cell == s.from)) ++moves;
      if (s.action == env::kActionIdle) ++idle;
      if (s.action == env::kActionFlagNoTarget) ++absent_flags;
      if (s.action == env::kActionFlagUnreachable) ++unreachable_flags;
    }
    std::string flags;
    if (absent_flags > 0) flags += fmt::format(", {} A", absent_flags);
    if (unreachable_flags > 0) flags += fmt::format(", {} U", unreachable_flags);
    team_moves += moves;
    SetColor(cr, AgentColor(a));
    cairo_rectangle(cr, px, y - 11, 12, 12);
    cairo_fill(cr);
    const std::string reading =
        t > 0 ? fmt::format("{:.0f} CPM", e.steps[t - 1].agents[a].reading_cpm) : "-";
    Text(cr, px + 18, y, 12, false, kText,
         fmt::format("{}: {} moves, {} idle{}, {}", a, moves, idle, flags, reading));
    y += 20;
  }
  Text(cr, px, y + 4, 12, false, kText,
       fmt::format("team: {} moves, return {:.1f}", team_moves, team_return));
}

// The readings chart: each agent's CPM per step, log scale, over the whole episode's range.
void DrawReadingsChart(cairo_t* cr, const EpisodeReplay& e, const Geometry& g, int t) {
  const int total = static_cast<int>(e.steps.size());
  const int n = e.num_agents();
  const double px = g.panel_x;
  double lo = 1e300, hi = 0.0;
  for (const ReplayStep& s : e.steps)
    for (const ReplayAgentStep& a : s.agents) {
      lo = std::min(lo, std::max(a.reading_cpm, 1.0));
      hi = std::max(hi, std::max(a.reading_cpm, 1.0));
    }
  const int decade_lo = static_cast<int>(std::floor(std::log10(lo)));
  int decade_hi = static_cast<int>(std::ceil(std::log10(hi)));
  if (decade_hi <= decade_lo) decade_hi = decade_lo + 1;
  const double cx0 = px + 44, cx1 = px + g.panel_w - 8;
  const double cy0 = g.chart_y + 18, cy1 = g.chart_y + g.chart_h;
  Text(cr, px, g.chart_y + 6, 13, true, kText, "readings (CPM, log scale) by step");
  auto chart_x = [&](int step) { return cx0 + (cx1 - cx0) * step / std::max(1, total); };
  auto chart_y = [&](double cpm) {
    const double v = (std::log10(std::max(cpm, 1.0)) - decade_lo) / (decade_hi - decade_lo);
    return cy1 - (cy1 - cy0) * v;
  };
  cairo_set_line_width(cr, 1);
  for (int d = decade_lo; d <= decade_hi; ++d) {
    const double yy = std::round(chart_y(std::pow(10.0, d))) + 0.5;
    SetColor(cr, kGridLine);
    cairo_move_to(cr, cx0, yy);
    cairo_line_to(cr, cx1, yy);
    cairo_stroke(cr);
    Text(cr, px, yy + 4, 10, false, kDim, fmt::format("1e{}", d));
  }
  SetColor(cr, kText);
  cairo_rectangle(cr, cx0 + 0.5, cy0 + 0.5, cx1 - cx0, cy1 - cy0);
  cairo_stroke(cr);
  Text(cr, cx0 - 3, cy1 + 14, 10, false, kDim, "1");
  Text(cr, cx1 - 14, cy1 + 14, 10, false, kDim, std::to_string(total));
  for (int a = 0; a < n && t > 0; ++a) {
    SetColor(cr, AgentColor(a));
    cairo_set_line_width(cr, 1.8);
    for (int k = 1; k <= t; ++k) {
      const double xx = chart_x(k - 1) + (cx1 - cx0) / std::max(1, total) / 2;
      const double yy = chart_y(e.steps[k - 1].agents[a].reading_cpm);
      if (k == 1)
        cairo_move_to(cr, xx, yy);
      else
        cairo_line_to(cr, xx, yy);
    }
    if (t == 1) cairo_rel_line_to(cr, 1, 0);
    cairo_stroke(cr);
  }
}

// The key, under the readings chart.
void DrawKey(cairo_t* cr, const Geometry& g) {
  const double px = g.panel_x;
  const double cy1 = g.chart_y + g.chart_h;
  double ky = cy1 + 34;
  const char* key[] = {"hollow square: start · disc: where the agent is",
                       "A: flag 'no target' (absent) · U: flag 'unreachable'",
                       "yellow trefoil: the source · dark cells: obstacles",
                       "a majority of flags ends the episode"};
  for (const char* line : key) {
    Text(cr, px, ky, 11, false, kDim, line);
    ky += 17;
  }
}

// The episode after `t` of its steps: the board, the paths so far, the panel. The layers in
// drawing order; the round line caps and joins that DrawPaths sets hold for the layers after it.
void DrawFrame(cairo_t* cr, const EpisodeReplay& e, const Geometry& g, int t) {
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_paint(cr);
  DrawHeader(cr, e, g, t);
  DrawBoard(cr, e, g);
  DrawPaths(cr, e, g, t);
  DrawAgents(cr, e, g, t);
  DrawAgentPanel(cr, e, g, t);
  DrawReadingsChart(cr, e, g, t);
  DrawKey(cr, g);
}

// ---------------------------------------------------------------------------------------------
// GIF output: a fixed palette of a 6 x 6 x 6 colour cube and 39 greys, index 255 transparent.
// Each frame after the first holds only the rectangle that changed, with the unchanged pixels
// transparent, so a replay of 100 steps stays small.

constexpr int kTransparent = 255;

uint8_t PaletteIndex(uint32_t pixel) {
  const int r = (pixel >> 16) & 255, g = (pixel >> 8) & 255, b = pixel & 255;
  const int hi = std::max({r, g, b}), lo = std::min({r, g, b});
  if (hi - lo <= 12) return static_cast<uint8_t>(216 + ((r + g + b) * 38 + 382) / 765);
  return static_cast<uint8_t>(((r + 25) / 51) * 36 + ((g + 25) / 51) * 6 + (b + 25) / 51);
}

class GifWriter {
 public:
  ~GifWriter() {
    if (gif_ != nullptr) {
      int error = 0;
      EGifCloseFile(gif_, &error);
    }
  }

  Status Open(const fs::path& path, int width, int height) {
    width_ = width;
    height_ = height;
    path_ = path;
    // Opened here rather than by EGifOpenFileName, which creates the file mode 0600.
    const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0)
      return Internal(fmt::format("cannot write {}: {}", path.string(), std::strerror(errno)));
    int error = 0;
    gif_ = EGifOpenFileHandle(fd, &error);
    if (gif_ == nullptr) {
      ::close(fd);
      return Fail(error);
    }
    EGifSetGifVersion(gif_, true);
    GifColorType colors[256];
    for (int i = 0; i < 216; ++i)
      colors[i] = {static_cast<GifByteType>(i / 36 * 51), static_cast<GifByteType>(i / 6 % 6 * 51),
                   static_cast<GifByteType>(i % 6 * 51)};
    for (int i = 0; i < 39; ++i) {
      const auto v = static_cast<GifByteType>((i * 255 + 19) / 38);
      colors[216 + i] = {v, v, v};
    }
    colors[kTransparent] = {255, 0, 255};
    ColorMapObject* map = GifMakeMapObject(256, colors);
    const int put = EGifPutScreenDesc(gif_, width, height, 8, 0, map);
    GifFreeMapObject(map);
    if (put == GIF_ERROR) return Fail(gif_->Error);
    // Play once more after the last frame's pause, for ever (the NETSCAPE2.0 loop extension).
    const GifByteType loop[3] = {1, 0, 0};
    if (EGifPutExtensionLeader(gif_, APPLICATION_EXT_FUNC_CODE) == GIF_ERROR ||
        EGifPutExtensionBlock(gif_, 11, "NETSCAPE2.0") == GIF_ERROR ||
        EGifPutExtensionBlock(gif_, 3, loop) == GIF_ERROR ||
        EGifPutExtensionTrailer(gif_) == GIF_ERROR)
      return Fail(gif_->Error);
    previous_.assign(static_cast<size_t>(width) * height, 0);
    return Status::Ok();
  }

  Status AddFrame(const unsigned char* data, int stride, int delay_ms) {
    std::vector<uint8_t> index(static_cast<size_t>(width_) * height_);
    for (int y = 0; y < height_; ++y) {
      const auto* row = reinterpret_cast<const uint32_t*>(data + static_cast<size_t>(y) * stride);
      for (int x = 0; x < width_; ++x)
        index[static_cast<size_t>(y) * width_ + x] = PaletteIndex(row[x]);
    }
    int x0 = 0, y0 = 0, x1 = width_ - 1, y1 = height_ - 1;
    if (frames_ > 0) {
      x0 = width_, y0 = height_, x1 = -1, y1 = -1;
      for (int y = 0; y < height_; ++y)
        for (int x = 0; x < width_; ++x) {
          const size_t i = static_cast<size_t>(y) * width_ + x;
          if (index[i] == previous_[i]) continue;
          x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
        }
      if (x1 < 0) x0 = x1 = y0 = y1 = 0;  // nothing changed: one transparent pixel
    }
    GraphicsControlBlock gcb;
    gcb.DisposalMode = DISPOSE_DO_NOT;
    gcb.UserInputFlag = false;
    gcb.DelayTime = std::max(1, delay_ms / 10);
    gcb.TransparentColor = frames_ > 0 ? kTransparent : NO_TRANSPARENT_COLOR;
    GifByteType extension[4];
    EGifGCBToExtension(&gcb, extension);
    if (EGifPutExtension(gif_, GRAPHICS_EXT_FUNC_CODE, 4, extension) == GIF_ERROR)
      return Fail(gif_->Error);
    const int w = x1 - x0 + 1, h = y1 - y0 + 1;
    if (EGifPutImageDesc(gif_, x0, y0, w, h, false, nullptr) == GIF_ERROR) return Fail(gif_->Error);
    std::vector<GifPixelType> line(w);
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x) {
        const size_t i = static_cast<size_t>(y) * width_ + x;
        line[x - x0] = frames_ > 0 && index[i] == previous_[i] ? kTransparent : index[i];
      }
      if (EGifPutLine(gif_, line.data(), w) == GIF_ERROR) return Fail(gif_->Error);
    }
    previous_ = std::move(index);
    ++frames_;
    return Status::Ok();
  }

  Status Close() {
    int error = 0;
    GifFileType* gif = gif_;
    gif_ = nullptr;
    if (EGifCloseFile(gif, &error) == GIF_ERROR) return Fail(error);
    return Status::Ok();
  }

 private:
  Status Fail(int error) const {
    const char* what = GifErrorString(error);
    return Internal(fmt::format("writing {}: {}", path_.string(), what ? what : "GIF error"));
  }

  GifFileType* gif_ = nullptr;
  int width_ = 0, height_ = 0, frames_ = 0;
  fs::path path_;
  std::vector<uint8_t> previous_;
};

struct SurfaceDeleter {
  void operator()(cairo_surface_t* s) const { cairo_surface_destroy(s); }
};
struct ContextDeleter {
  void operator()(cairo_t* c) const { cairo_destroy(c); }
};

}  // namespace

std::string EpisodeReplay::OutcomeKey() const {
  if (last().success) return "success";
  if (last().wrong_flag)
    return std::string("wrong-") + std::string(env::ScenarioName(*last().wrong_flag));
  if (last().timeout) return "timeout";
  return "ended";
}

std::string EpisodeReplay::OutcomeText() const {
  const int steps_taken = last().step;
  if (last().success) {
    switch (scenario) {
      case env::Scenario::kReachable:
        return fmt::format("an agent reached the source at step {}", steps_taken);
      case env::Scenario::kUnreachable:
        return fmt::format("the team flagged 'unreachable' at step {}", steps_taken);
      case env::Scenario::kAbsent:
        return fmt::format("the team flagged 'no target' at step {}", steps_taken);
    }
  }
  if (last().wrong_flag)
    return fmt::format("wrong flag '{}' at step {}",
                       *last().wrong_flag == env::Scenario::kAbsent ? "no target" : "unreachable",
                       steps_taken);
  if (last().timeout) return fmt::format("time-out at step {}", steps_taken);
  return fmt::format("ended at step {}", steps_taken);
}

std::string EpisodeReplay::FileStem() const {
  return fmt::format("episode-{:06d}-{}-{}", episode, env::ScenarioName(scenario), OutcomeKey());
}

Status ForEachLoggedEpisode(std::istream& in, std::string_view name,
                            const std::function<Status(EpisodeReplay&&)>& visit) {
  std::optional<EpisodeReplay> current;
  std::string text;
  int64_t line = 0;
  while (std::getline(in, text)) {
    ++line;
    if (text.find_first_not_of(" \t\r") == std::string::npos) continue;
    const json object = json::parse(text, nullptr, /*allow_exceptions=*/false);
    if (object.is_discarded() || !object.is_object())
      return InvalidArgument(fmt::format("{}:{}: not a JSON object", name, line));
    const Record r(object, name, line);
    int64_t episode = 0, step = 0;
    LOCUS_RETURN_IF_ERROR(r.Int(object, "episode", "episode", 0, INT64_MAX, &episode));
    LOCUS_RETURN_IF_ERROR(r.Int(object, "step", "step", 1, 1000000, &step));
    if (!current) {
      if (step != 1)
        return r.Error("step",
                       fmt::format("= {}: episode {} has no step 1 before it", step, episode));
      current.emplace();
      current->episode = episode;
      LOCUS_RETURN_IF_ERROR(ReadEpisodeStart(r, &*current));
    } else if (episode != current->episode) {
      return r.Error("episode", fmt::format("= {} starts before episode {} is done (at step {})",
                                            episode, current->episode, current->last().step));
    } else if (step != current->last().step + 1) {
      return r.Error("step", fmt::format("= {} follows step {} of episode {}", step,
                                         current->last().step, episode));
    }
    ReplayStep s;
    s.step = static_cast<int>(step);
    LOCUS_RETURN_IF_ERROR(ReadStep(r, *current, &s));
    const bool done = s.done;
    current->steps.push_back(std::move(s));
    if (done) {
      LOCUS_RETURN_IF_ERROR(visit(std::move(*current)));
      current.reset();
    }
  }
  if (in.bad()) return DataLoss(fmt::format("{}: read error after line {}", name, line));
  if (current)
    return InvalidArgument(fmt::format("{}: the log ends inside episode {} (step {} is not done)",
                                       name, current->episode, current->last().step));
  return Status::Ok();
}

bool ReplaySelection::Take(const EpisodeReplay& episode) {
  bool take = false;
  if (explicit_) {
    take = explicit_->contains(episode.episode);
  } else {
    const int s = static_cast<int>(episode.scenario);
    if (!first_[s]) take = first_[s] = true;
    if (episode.failed() && !first_failure_[s]) take = first_failure_[s] = true;
  }
  if (take) taken_.insert(episode.episode);
  return take;
}

std::set<int64_t> ReplaySelection::Missing() const {
  std::set<int64_t> missing;
  if (!explicit_) return missing;
  for (int64_t e : *explicit_)
    if (!taken_.contains(e)) missing.insert(e);
  return missing;
}

Status RenderEpisode(const EpisodeReplay& episode, const fs::path& dir,
                     const RenderOptions& options, std::vector<fs::path>* written) {
  if (episode.steps.empty()) return InvalidArgument("an episode without steps");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Internal(fmt::format("cannot create {}: {}", dir.string(), ec.message()));
  const Geometry g = Layout(episode, options);
  std::unique_ptr<cairo_surface_t, SurfaceDeleter> surface(
      cairo_image_surface_create(CAIRO_FORMAT_RGB24, g.width, g.height));
  if (cairo_surface_status(surface.get()) != CAIRO_STATUS_SUCCESS)
    return Internal(
        fmt::format("cairo: {}", cairo_status_to_string(cairo_surface_status(surface.get()))));
  std::unique_ptr<cairo_t, ContextDeleter> cr(cairo_create(surface.get()));
  const int total = static_cast<int>(episode.steps.size());
  const fs::path stem = dir / episode.FileStem();

  if (options.gif) {
    GifWriter gif;
    const fs::path path = fs::path(stem).concat(".gif");
    LOCUS_RETURN_IF_ERROR(gif.Open(path, g.width, g.height));
    for (int t = 0; t <= total; ++t) {
      DrawFrame(cr.get(), episode, g, t);
      cairo_surface_flush(surface.get());
      LOCUS_RETURN_IF_ERROR(
          gif.AddFrame(cairo_image_surface_get_data(surface.get()),
                       cairo_image_surface_get_stride(surface.get()),
                       t == total ? options.last_frame_delay_ms : options.frame_delay_ms));
    }
    LOCUS_RETURN_IF_ERROR(gif.Close());
    if (written) written->push_back(path);
  }
  DrawFrame(cr.get(), episode, g, total);
  cairo_surface_flush(surface.get());
  const fs::path png = fs::path(stem).concat(".png");
  const cairo_status_t status = cairo_surface_write_to_png(surface.get(), png.c_str());
  if (status != CAIRO_STATUS_SUCCESS)
    return Internal(fmt::format("writing {}: {}", png.string(), cairo_status_to_string(status)));
  if (written) written->push_back(png);
  return Status::Ok();
}

StatusOr<std::vector<fs::path>> RenderLoggedEpisodes(const fs::path& log, const fs::path& dir,
                                                     ReplaySelection selection,
                                                     const RenderOptions& options) {
  std::ifstream in(log);
  if (!in) return NotFound(fmt::format("cannot read episode log {}", log.string()));
  std::vector<fs::path> written;
  int64_t episodes = 0;
  LOCUS_RETURN_IF_ERROR(ForEachLoggedEpisode(in, log.string(), [&](EpisodeReplay&& episode) {
    ++episodes;
    if (!selection.Take(episode)) return Status::Ok();
    return RenderEpisode(episode, dir, options, &written);
  }));
  const std::set<int64_t> missing = selection.Missing();
  if (!missing.empty())
    return InvalidArgument(fmt::format("{} holds {} episodes; it has no episode {}", log.string(),
                                       episodes, fmt::join(missing, ", ")));
  return written;
}

}  // namespace locus::learner
