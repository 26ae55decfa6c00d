#include "tests/bench/bench_soak.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/status.h"
#include "tests/bench/bench_transport.h"

namespace locus::bench {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

// VmRSS of /proc/PID/status in MiB; -1 when the process is gone.
double RssMib(pid_t pid) {
  std::ifstream in(fmt::format("/proc/{}/status", pid));
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return -1;
}

// The learner's live actors, from its log: the last "actor I started (pid N)" of each id.
std::map<int, pid_t> ActorPids(const fs::path& log) {
  std::ifstream in(log);
  std::map<int, pid_t> pids;
  for (std::string line; std::getline(in, line);) {
    const size_t at = line.find("] actor ");
    if (at == std::string::npos) continue;
    int id = -1;
    pid_t pid = 0;
    if (std::sscanf(line.c_str() + at, "] actor %d started (pid %d)", &id, &pid) == 2)
      pids[id] = pid;
  }
  return pids;
}

int64_t Rows(const fs::path& csv) {
  std::ifstream in(csv);
  int64_t n = 0;
  for (std::string line; std::getline(in, line);) ++n;
  return std::max<int64_t>(0, n - 1);
}

// The file's text; empty when it cannot be read (a run directory not written yet).
std::string ReadAll(const fs::path& path) {
  StatusOr<std::string> text = ReadFile(path.string());
  return text.ok() ? *std::move(text) : std::string();
}

Clock::time_point After(Clock::time_point t, double seconds) {
  return t + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

// Least-squares slope of y over x.
double Slope(const std::vector<double>& x, const std::vector<double>& y) {
  const size_t n = x.size();
  if (n < 2) return 0;
  double mx = 0, my = 0;
  for (size_t i = 0; i < n; ++i) mx += x[i] / n, my += y[i] / n;
  double sxy = 0, sxx = 0;
  for (size_t i = 0; i < n; ++i) sxy += (x[i] - mx) * (y[i] - my), sxx += (x[i] - mx) * (x[i] - mx);
  return sxx > 0 ? sxy / sxx : 0;
}

}  // namespace

StatusOr<json> BenchSoak(const SoakBenchOptions& options) {
  auto loaded = LoadConfigFile(options.config_path);
  if (!loaded.ok()) return loaded.status();
  config::LocusConfig config = *loaded;
  config.mutable_train()->set_total_env_steps(1'000'000'000'000LL);
  const fs::path dir = fs::temp_directory_path() / fmt::format("locus_bench_soak_{}", ::getpid());
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir);
  const fs::path config_file = dir / "soak.textproto", run = dir / "run";
  LOCUS_RETURN_IF_ERROR(WriteFileAtomic(config_file.string(), config.DebugString()));

  const std::string learner = LOCUS_LEARNER_BIN, domain = std::to_string(options.domain);
  const std::vector<std::string> args = {learner, "--config",       config_file.string(),
                                         "--out", run.string(),     "--domain",
                                         domain,  "--spawn-actors", std::to_string(options.actors)};
  pid_t pid = SpawnProcess(args, (dir / "learner.err").string());
  if (pid <= 0) return Internal(fmt::format("cannot start {}", learner));

  std::mt19937_64 rng(options.seed);
  std::exponential_distribution<double> gap(1.0 / options.kill_every_s);
  const auto start = Clock::now();
  const auto end = After(start, options.minutes * 60.0);
  auto next_kill = After(start, 60.0 + gap(rng));  // after the warm-up
  auto next_sample = start;
  json samples = json::array();
  int kills = 0;
  std::string failure;
  while (Clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) {
      failure = fmt::format("the learner exited (status {}): {}", status,
                            ReadAll(dir / "learner.err").substr(0, 2000));
      pid = 0;
      break;
    }
    const auto now = Clock::now();
    const std::map<int, pid_t> actors = ActorPids(run / "learner.log");
    if (now >= next_kill && !actors.empty()) {
      auto it = actors.begin();
      std::advance(it, std::uniform_int_distribution<size_t>(0, actors.size() - 1)(rng));
      if (kill(it->second, SIGKILL) == 0) ++kills;
      next_kill = After(now, gap(rng));
    }
    if (now >= next_sample) {
      json actor_rss = json::array();
      for (const auto& [id, apid] : actors) actor_rss.push_back(RssMib(apid));
      samples.push_back({{"t_s", std::chrono::duration<double>(now - start).count()},
                         {"learner_rss_mib", RssMib(pid)},
                         {"actors_rss_mib", actor_rss},
                         {"updates", Rows(run / "train.csv")}});
      next_sample = After(now, options.sample_every_s);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  const std::string log = ReadAll(run / "learner.log");
  int restarts = 0;
  for (size_t at = log.find(" died: "); at != std::string::npos; at = log.find(" died: ", at + 1))
    ++restarts;
  if (pid > 0) {
    kill(pid, SIGINT);
    int status = 0;
    waitpid(pid, &status, 0);
  }
  const int64_t updates = Rows(run / "train.csv");
  fs::remove_all(dir, ec);
  if (!failure.empty()) return Internal(failure);

  std::vector<double> t, rss;
  double first = -1, last = -1, max_learner = 0, max_actor = 0;
  // The longest time without an update, from the samples after the first minute.
  double longest_stall = 0, since = -1;
  int64_t seen = -1;
  for (const json& s : samples) {
    const double at = s["t_s"].get<double>();
    const int64_t u = s["updates"].get<int64_t>();
    if (at < 60.0) continue;
    if (u != seen) {
      seen = u;
      since = at;
    }
    longest_stall = std::max(longest_stall, at - since);
  }
  for (const json& s : samples) {
    const double r = s["learner_rss_mib"].get<double>();
    if (r < 0 || s["t_s"].get<double>() < 60.0) continue;  // the first minute: start-up
    if (first < 0) first = r;
    last = r;
    max_learner = std::max(max_learner, r);
    for (const json& a : s["actors_rss_mib"]) max_actor = std::max(max_actor, a.get<double>());
    if (s["t_s"].get<double>() >= options.minutes * 30.0) {
      t.push_back(s["t_s"].get<double>() / 60.0);
      rss.push_back(r);
    }
  }
  return json{{"benchmark", "soak"},
              {"config", options.config_path},
              {"minutes", options.minutes},
              {"actors", options.actors},
              {"kill_every_s", options.kill_every_s},
              {"kills", kills},
              {"actor_deaths_logged", restarts},
              {"updates", updates},
              {"longest_stall_s", longest_stall},
              {"learner",
               {{"first_rss_mib", first},
                {"last_rss_mib", last},
                {"max_rss_mib", max_learner},
                {"second_half_slope_mib_per_min", Slope(t, rss)}}},
              {"actors_max_rss_mib", max_actor},
              {"samples", samples}};
}

}  // namespace locus::bench
