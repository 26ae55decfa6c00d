// Episode replays: episodes read back from an episode log (`locus-eval --episode-log`, one JSON
// object per step; docs/TRAINING.md, "Evaluation") and drawn as pictures a person can read at a
// glance: the layout, the source, each agent's path, the readings it collected, the flags and how
// the episode ended. One PNG shows the whole episode, one animated GIF plays it step by step.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <istream>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"
#include "env/types.h"

namespace locus::learner {

// One agent in one step: where it was, what it did, where it is and what it read there.
struct ReplayAgentStep {
  env::Cell from;
  env::Cell cell;
  int action = 0;
  double reading_cpm = 0.0;
};

struct ReplayStep {
  int step = 0;  // 1-based, as logged
  std::vector<ReplayAgentStep> agents;
  double reward = 0.0;
  bool done = false;
  bool timeout = false;
  bool success = false;                     // meaningful when done
  std::optional<env::Scenario> wrong_flag;  // the scenario a wrong majority flag claimed
};

struct EpisodeReplay {
  int64_t episode = 0;
  env::Scenario scenario = env::Scenario::kReachable;
  int height = 0;
  int width = 0;
  double cell_size_m = 0.0;
  std::optional<env::Cell> source;
  double strength = 0.0;
  std::vector<env::Cell> obstacles;
  std::string episode_seed;
  std::vector<ReplayStep> steps;  // never empty; the last one is done

  int num_agents() const { return static_cast<int>(steps.front().agents.size()); }
  const ReplayStep& last() const { return steps.back(); }
  bool failed() const { return !last().success; }
  // "success", "timeout", "wrong-absent" or "wrong-unreachable".
  std::string OutcomeKey() const;
  // A sentence: "found the source at step 17", "time-out at step 100", ...
  std::string OutcomeText() const;
  // The file name stem of its pictures: "episode-000012-reachable-timeout".
  std::string FileStem() const;
};

// Reads an episode log and calls `visit` with each complete episode, in order; stops at the first
// error `visit` returns. A malformed record is an error that names the file (`name`), the line
// and the field, as is a log that ends inside an episode.
Status ForEachLoggedEpisode(std::istream& in, std::string_view name,
                            const std::function<Status(EpisodeReplay&&)>& visit);

// Which episodes to draw: the given indices, or by default the first episode of each scenario and
// the first failed episode of each scenario (at most six).
class ReplaySelection {
 public:
  ReplaySelection() = default;
  explicit ReplaySelection(std::set<int64_t> episodes) : explicit_(std::move(episodes)) {}
  // True when `episode` is to be drawn; call once per episode, in log order.
  bool Take(const EpisodeReplay& episode);
  // With explicit indices: those not (yet) taken.
  std::set<int64_t> Missing() const;

 private:
  std::optional<std::set<int64_t>> explicit_;
  std::set<int64_t> taken_;
  bool first_[env::kNumScenarios] = {};
  bool first_failure_[env::kNumScenarios] = {};
};

struct RenderOptions {
  int cell_px = 0;           // 0: chosen from the grid (about 480 px across)
  int frame_delay_ms = 300;  // between the GIF's steps
  int last_frame_delay_ms = 3000;
  bool gif = true;
};

// Writes DIR/<stem>.png (the whole episode) and, with options.gif, DIR/<stem>.gif (its start and
// one frame per step, played once more after a pause). Appends the paths written to `written`.
Status RenderEpisode(const EpisodeReplay& episode, const std::filesystem::path& dir,
                     const RenderOptions& options, std::vector<std::filesystem::path>* written);

// Reads the episode log at `log` and renders the episodes `selection` takes into `dir`. With
// explicit indices, an index the log does not hold is an error that names it.
StatusOr<std::vector<std::filesystem::path>> RenderLoggedEpisodes(const std::filesystem::path& log,
                                                                  const std::filesystem::path& dir,
                                                                  ReplaySelection selection,
                                                                  const RenderOptions& options);

}  // namespace locus::learner
