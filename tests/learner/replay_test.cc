// Episode replays: an episode log reads back into the episodes Evaluate played, a malformed log
// gets an error that names the line and the field, the default selection takes each scenario's
// first episode and first failure, and a rendered GIF played to its end is the rendered PNG.
#include "learner/replay/replay.h"

#include <cairo.h>
#include <gif_lib.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/rng.h"
#include "env/game.h"
#include "env/state.h"
#include "learner/eval/evaluate.h"

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::HasSubstr;

std::shared_ptr<const env::Game> SmallGame() {
  config::EnvConfig env;
  env.set_height(10);
  env.set_width(10);
  env.set_num_agents(3);
  env.set_window(5);
  env.set_max_steps(25);
  return env::Game::Create(env).value();
}

std::string UniformLog(const std::shared_ptr<const env::Game>& game, int64_t episodes,
                       uint64_t seed, EvalSummary* summary = nullptr) {
  UniformPolicy policy;
  std::ostringstream log;
  EvalOptions options;
  options.episodes = episodes;
  options.seed = seed;
  options.episode_log = &log;
  const EvalSummary s = Evaluate(game, policy, options);
  if (summary) *summary = s;
  return log.str();
}

std::vector<EpisodeReplay> ReadAll(const std::string& text, Status* status) {
  std::istringstream in(text);
  std::vector<EpisodeReplay> episodes;
  *status = ForEachLoggedEpisode(in, "test.jsonl", [&](EpisodeReplay&& e) {
    episodes.push_back(std::move(e));
    return Status::Ok();
  });
  return episodes;
}

TEST(ReplayTest, ReadsBackTheEpisodesEvaluatePlayed) {
  auto game = SmallGame();
  EvalSummary summary;
  const std::string log = UniformLog(game, 12, 3, &summary);
  Status status;
  const std::vector<EpisodeReplay> episodes = ReadAll(log, &status);
  ASSERT_TRUE(status.ok()) << status.ToString();
  ASSERT_EQ(episodes.size(), 12u);
  int64_t steps = 0, successes = 0;
  env::State state(game);
  for (size_t i = 0; i < episodes.size(); ++i) {
    const EpisodeReplay& e = episodes[i];
    EXPECT_EQ(e.episode, static_cast<int64_t>(i));
    EXPECT_EQ(e.num_agents(), 3);
    EXPECT_EQ(e.height, 10);
    EXPECT_EQ(e.width, 10);
    steps += static_cast<int64_t>(e.steps.size());
    successes += e.failed() ? 0 : 1;
    EXPECT_TRUE(e.last().done);
    // The board is the one the evaluation's seed draws.
    state.Reset(DeriveSeed(3, {static_cast<uint64_t>(i)}));
    const env::Board& board = state.board();
    EXPECT_EQ(e.scenario, board.scenario);
    EXPECT_EQ(e.source.has_value(), board.has_source());
    if (e.source) {
      EXPECT_EQ(*e.source, board.source);
    }
    int obstacles = 0;
    for (int y = 0; y < board.height; ++y)
      for (int x = 0; x < board.width; ++x) obstacles += board.is_obstacle(x, y) ? 1 : 0;
    EXPECT_EQ(static_cast<int>(e.obstacles.size()), obstacles);
    for (int a = 0; a < 3; ++a) EXPECT_EQ(e.steps.front().agents[a].from, state.agent_cell(a));
    // Each step starts where the last one ended.
    for (size_t k = 1; k < e.steps.size(); ++k)
      for (int a = 0; a < 3; ++a)
        EXPECT_EQ(e.steps[k].agents[a].from, e.steps[k - 1].agents[a].cell);
  }
  EXPECT_EQ(steps, summary.env_steps);
  EXPECT_EQ(successes, summary.overall.successes);
}

TEST(ReplayTest, AMalformedLogNamesTheLineAndTheField) {
  auto game = SmallGame();
  const std::string log = UniformLog(game, 2, 5);
  std::vector<std::string> lines;
  std::istringstream in(log);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  ASSERT_GE(lines.size(), 4u);
  auto join = [](const std::vector<std::string>& ls) {
    std::string text;
    for (const auto& l : ls) text += l + "\n";
    return text;
  };
  auto edit = [&](size_t line, const std::function<void(json&)>& change) {
    std::vector<std::string> copy = lines;
    json record = json::parse(copy[line]);
    change(record);
    copy[line] = record.dump();
    return join(copy);
  };
  struct Case {
    std::string text;
    std::string message;
  };
  const std::vector<Case> cases = {
      {join({lines[0], "{not json", lines[1]}), "test.jsonl:2: not a JSON object"},
      {edit(1, [](json& r) { r.erase("agents"); }), "test.jsonl:2: 'agents' is missing"},
      {edit(1,
            [](json& r) {
              r["agents"][1]["cell"] = {3, 10};
            }),
       "'agents[1].cell' = [3, 10] is outside the 10 x 10 grid"},
      {edit(0, [](json& r) { r["agents"][0]["action"] = 11; }),
       "'agents[0].action' = 11 is out of range [0, 10]"},
      {edit(0, [](json& r) { r["agents"][2]["reading_cpm"] = -1; }), "'agents[2].reading_cpm'"},
      {edit(0, [](json& r) { r["scenario"] = "nowhere"; }), "'scenario' is not one of"},
      {edit(0, [](json& r) { r["obstacles"][0] = "x"; }), "'obstacles[0]' is not a cell"},
      {edit(0, [](json& r) { r.erase("obstacles"); }), "test.jsonl:1: 'obstacles' is missing"},
      {edit(1, [](json& r) { r["step"] = 5; }), "test.jsonl:2: 'step' = 5 follows step 1"},
      {edit(1, [](json& r) { r["agents"].erase(2); }), "has 2 agents, the episode's first step 3"},
      {join(std::vector<std::string>(lines.begin(), lines.begin() + 2)),
       "the log ends inside episode 0 (step 2 is not done)"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    Status status;
    ReadAll(cases[i].text, &status);
    EXPECT_FALSE(status.ok()) << "case " << i;
    EXPECT_THAT(status.message(), HasSubstr(cases[i].message)) << "case " << i;
  }
}

EpisodeReplay Fake(int64_t index, env::Scenario scenario, bool success) {
  EpisodeReplay e;
  e.episode = index;
  e.scenario = scenario;
  ReplayStep s;
  s.step = 1;
  s.agents.resize(1);
  s.done = true;
  s.success = success;
  s.timeout = !success;
  e.steps.push_back(s);
  return e;
}

TEST(ReplayTest, TheDefaultSelectionTakesEachScenariosFirstEpisodeAndFirstFailure) {
  using env::Scenario;
  ReplaySelection selection;
  const std::vector<std::pair<EpisodeReplay, bool>> sequence = {
      {Fake(0, Scenario::kReachable, true), true},     // first reachable
      {Fake(1, Scenario::kReachable, true), false},    //
      {Fake(2, Scenario::kAbsent, false), true},       // first absent, and its first failure
      {Fake(3, Scenario::kReachable, false), true},    // first reachable failure
      {Fake(4, Scenario::kReachable, false), false},   //
      {Fake(5, Scenario::kAbsent, false), false},      //
      {Fake(6, Scenario::kUnreachable, true), true},   // first unreachable
      {Fake(7, Scenario::kUnreachable, false), true},  // its first failure
  };
  for (const auto& [episode, expected] : sequence)
    EXPECT_EQ(selection.Take(episode), expected) << "episode " << episode.episode;
  EXPECT_TRUE(selection.Missing().empty());

  ReplaySelection chosen(std::set<int64_t>{1, 4, 40});
  for (const auto& [episode, unused] : sequence)
    EXPECT_EQ(chosen.Take(episode), episode.episode == 1 || episode.episode == 4);
  EXPECT_EQ(chosen.Missing(), std::set<int64_t>{40});
  EXPECT_EQ(Fake(3, Scenario::kReachable, false).FileStem(), "episode-000003-reachable-timeout");
}

// The GIF's frames composed in order, as a viewer shows its last frame: RGB per pixel.
std::vector<uint32_t> ComposeGif(const fs::path& path, int* width, int* height, int* frames,
                                 bool* loops) {
  int error = 0;
  GifFileType* gif = DGifOpenFileName(path.c_str(), &error);
  EXPECT_NE(gif, nullptr) << GifErrorString(error);
  if (gif == nullptr) return {};
  EXPECT_EQ(DGifSlurp(gif), GIF_OK) << GifErrorString(gif->Error);
  *width = gif->SWidth;
  *height = gif->SHeight;
  *frames = gif->ImageCount;
  *loops = false;
  // DGifSlurp keeps the extensions before an image with that image.
  for (int i = 0; gif->ImageCount > 0 && i < gif->SavedImages[0].ExtensionBlockCount; ++i) {
    const ExtensionBlock& b = gif->SavedImages[0].ExtensionBlocks[i];
    if (b.Function == APPLICATION_EXT_FUNC_CODE && b.ByteCount == 11 &&
        std::string(reinterpret_cast<const char*>(b.Bytes), 11) == "NETSCAPE2.0")
      *loops = true;
  }
  std::vector<int> canvas(static_cast<size_t>(*width) * *height, -1);
  for (int i = 0; i < gif->ImageCount; ++i) {
    const SavedImage& image = gif->SavedImages[i];
    GraphicsControlBlock gcb;
    EXPECT_EQ(DGifSavedExtensionToGCB(gif, i, &gcb), GIF_OK);
    const GifImageDesc& d = image.ImageDesc;
    for (int y = 0; y < d.Height; ++y)
      for (int x = 0; x < d.Width; ++x) {
        const int v = image.RasterBits[y * d.Width + x];
        if (v != gcb.TransparentColor) canvas[(d.Top + y) * *width + d.Left + x] = v;
      }
  }
  std::vector<uint32_t> rgb(canvas.size());
  for (size_t i = 0; i < canvas.size(); ++i) {
    EXPECT_GE(canvas[i], 0) << "pixel " << i << " never drawn";
    if (canvas[i] < 0) continue;
    const GifColorType c = gif->SColorMap->Colors[canvas[i]];
    rgb[i] = (uint32_t{c.Red} << 16) | (uint32_t{c.Green} << 8) | c.Blue;
  }
  DGifCloseFile(gif, &error);
  return rgb;
}

TEST(ReplayTest, TheGifPlayedToItsEndIsThePngAndObstaclesAreDrawnWhereTheyAre) {
  auto game = SmallGame();
  Status status;
  std::vector<EpisodeReplay> episodes = ReadAll(UniformLog(game, 6, 8), &status);
  ASSERT_TRUE(status.ok()) << status.ToString();
  // An episode with obstacles and several steps.
  const EpisodeReplay* episode = nullptr;
  for (const EpisodeReplay& e : episodes)
    if (!e.obstacles.empty() && e.steps.size() >= 3) episode = &e;
  ASSERT_NE(episode, nullptr);

  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_replay_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  RenderOptions options;
  options.cell_px = 20;
  std::vector<fs::path> written;
  ASSERT_TRUE(RenderEpisode(*episode, dir / "out", options, &written).ok());
  ASSERT_EQ(written.size(), 2u);
  EXPECT_EQ(written[0], dir / "out" / (episode->FileStem() + ".gif"));
  EXPECT_EQ(written[1], dir / "out" / (episode->FileStem() + ".png"));
  EXPECT_EQ(fs::status(written[0]).permissions() & fs::perms::others_read, fs::perms::others_read);

  cairo_surface_t* png = cairo_image_surface_create_from_png(written[1].c_str());
  ASSERT_EQ(cairo_surface_status(png), CAIRO_STATUS_SUCCESS);
  const int w = cairo_image_surface_get_width(png), h = cairo_image_surface_get_height(png);
  EXPECT_GT(w, 10 * 20);
  EXPECT_GT(h, 10 * 20);
  const unsigned char* data = cairo_image_surface_get_data(png);
  const int stride = cairo_image_surface_get_stride(png);
  auto pixel = [&](int x, int y) {
    return *reinterpret_cast<const uint32_t*>(data + static_cast<size_t>(y) * stride + x * 4) &
           0xFFFFFFu;
  };

  // Obstacle cells are dark where no path or marker is drawn over them: a corner of the cell.
  int dark = 0;
  for (const env::Cell& o : episode->obstacles) {
    const uint32_t p = pixel(14 + o.x * 20 + 4, 58 + o.y * 20 + 4);
    dark += ((p >> 16) & 255) < 120 && ((p >> 8) & 255) < 120 && (p & 255) < 120 ? 1 : 0;
  }
  EXPECT_GE(dark, static_cast<int>(episode->obstacles.size()) * 3 / 4);

  int gw = 0, gh = 0, frames = 0;
  bool loops = false;
  const std::vector<uint32_t> gif = ComposeGif(written[0], &gw, &gh, &frames, &loops);
  EXPECT_EQ(gw, w);
  EXPECT_EQ(gh, h);
  EXPECT_EQ(frames, static_cast<int>(episode->steps.size()) + 1);
  EXPECT_TRUE(loops);
  ASSERT_EQ(gif.size(), static_cast<size_t>(w) * h);
  // The palette rounds each channel by at most half a step of the 6-level cube.
  int worst = 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const uint32_t a = pixel(x, y), b = gif[static_cast<size_t>(y) * w + x];
      for (int shift : {0, 8, 16})
        worst = std::max(worst, std::abs(static_cast<int>((a >> shift) & 255) -
                                         static_cast<int>((b >> shift) & 255)));
    }
  EXPECT_LE(worst, 26);
  cairo_surface_destroy(png);
  fs::remove_all(dir);
}

TEST(ReplayTest, RenderLoggedEpisodesNamesAnEpisodeTheLogDoesNotHold) {
  auto game = SmallGame();
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_replay_log_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path log = dir / "episodes.jsonl";
  {
    std::ofstream out(log);
    out << UniformLog(game, 3, 2);
  }
  auto written = RenderLoggedEpisodes(log, dir / "pictures", ReplaySelection({1}), {});
  ASSERT_TRUE(written.ok()) << written.status().ToString();
  ASSERT_EQ(written->size(), 2u);
  EXPECT_THAT((*written)[0].filename().string(), HasSubstr("episode-000001-"));
  auto missing = RenderLoggedEpisodes(log, dir / "pictures", ReplaySelection({1, 7}), {});
  ASSERT_FALSE(missing.ok());
  EXPECT_THAT(missing.status().message(), HasSubstr("holds 3 episodes; it has no episode 7"));
  auto absent = RenderLoggedEpisodes(dir / "nope.jsonl", dir / "pictures", {}, {});
  ASSERT_FALSE(absent.ok());
  EXPECT_THAT(absent.status().message(), HasSubstr("nope.jsonl"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace locus::learner
