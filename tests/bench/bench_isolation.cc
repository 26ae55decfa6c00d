#include "tests/bench/bench_isolation.h"

#include <sched.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "env/game.h"
#include "learner/pretrain/cae_pretrain.h"
#include "tests/bench/bench_transport.h"

namespace locus::bench {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

// Column `name` of every row of a CSV (empty when the file is not there yet).
std::vector<double> CsvColumn(const fs::path& path, const std::string& name) {
  std::ifstream in(path);
  std::string line;
  if (!std::getline(in, line)) return {};
  int col = -1, i = 0;
  std::stringstream hs(line);
  for (std::string h; std::getline(hs, h, ','); ++i)
    if (h == name) col = i;
  std::vector<double> out;
  while (col >= 0 && std::getline(in, line)) {
    std::stringstream ls(line);
    std::string cell;
    for (int k = 0; k <= col && std::getline(ls, cell, ','); ++k) {
    }
    out.push_back(std::stod(cell));
  }
  return out;
}

std::string Text(const fs::path& path) {
  StatusOr<std::string> text = ReadFile(path.string());
  return text.ok() ? *std::move(text) : std::string();
}

// Starts `args` pinned to `core` (its children inherit the affinity).
pid_t SpawnOn(int core, const std::vector<std::string>& args, const fs::path& log) {
  cpu_set_t all, one;
  sched_getaffinity(0, sizeof all, &all);
  CPU_ZERO(&one);
  CPU_SET(core, &one);
  sched_setaffinity(0, sizeof one, &one);
  const pid_t pid = SpawnProcess(args, log.string());
  sched_setaffinity(0, sizeof all, &all);
  return pid;
}

// Waits for `pid` up to `timeout`; its exit status, or -1 (then it is killed).
int WaitExit(pid_t pid, std::chrono::seconds timeout) {
  const auto end = Clock::now() + timeout;
  int status = 0;
  while (Clock::now() < end) {
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -1;
}

// One timed run of `name` (run "alpha"): updates per minute over updates 3..N of its
// train.csv's training seconds, and what its log says of the chunks it used and rejected.
StatusOr<json> TimedRun(const IsolationBenchOptions& o, const std::vector<std::string>& base,
                        const fs::path& dir, const std::string& name) {
  std::vector<std::string> args = base;
  const fs::path run = dir / name;
  args.insert(args.end(), {"--out", run.string(), "--run", "alpha", "--spawn-actors", "1",
                           "--stop-after-updates", std::to_string(o.updates)});
  const pid_t pid = SpawnOn(o.this_core, args, dir / (name + ".err"));
  if (pid <= 0) return Internal("cannot start the learner");
  const int rc = WaitExit(pid, std::chrono::seconds(600));
  if (rc != 0)
    return Internal(fmt::format("run {} ended with {}: {}", name, rc,
                                Text(dir / (name + ".err")).substr(0, 2000)));
  const std::vector<double> seconds = CsvColumn(run / "train.csv", "seconds");
  const std::vector<double> rejected = CsvColumn(run / "train.csv", "rejected_chunks");
  if (static_cast<int>(seconds.size()) != o.updates)
    return Internal(fmt::format("run {} logged {} updates", name, seconds.size()));
  const double timed_s = seconds.back() - seconds[1];
  double rejects = 0;
  for (double r : rejected) rejects += r;
  const std::string log = Text(run / "learner.log");
  const size_t at = log.find("chunks used per actor:");
  return json{
      {"updates_timed", o.updates - 2},
      {"seconds", timed_s},
      {"updates_per_min", 60.0 * (o.updates - 2) / timed_s},
      {"rejected_chunks", rejects},
      {"chunks_line", at == std::string::npos ? "" : log.substr(at, log.find('\n', at) - at)}};
}

}  // namespace

StatusOr<json> BenchIsolation(const IsolationBenchOptions& o) {
  auto loaded = LoadConfigFile(o.config_path);
  if (!loaded.ok()) return loaded.status();
  config::LocusConfig config = *loaded;
  config.mutable_model()->set_threads(1);
  config.mutable_train()->set_total_env_steps(1'000'000'000'000LL);
  config.mutable_eval()->set_interval_env_steps(1'000'000'000'000LL);  // no evaluations
  const fs::path dir =
      fs::temp_directory_path() / fmt::format("locus_bench_isolation_{}", ::getpid());
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir);
  // One layout encoder for every run, pre-trained here.
  auto game = env::Game::Create(config.env());
  if (!game.ok()) return game.status();
  auto cae = learner::PretrainAutoencoder(config, *game, nullptr);
  if (!cae.ok()) return cae.status();
  model::ModelFile enc;
  *enc.add_networks() = nn::ExportNetwork("layout_encoder", *cae->encoder);
  *enc.mutable_config() = config;
  LOCUS_RETURN_IF_ERROR(nn::WriteModelFile((dir / "encoder.pb").string(), enc));
  config.mutable_train()->set_encoder_file((dir / "encoder.pb").string());
  const fs::path config_file = dir / "isolation.textproto";
  LOCUS_RETURN_IF_ERROR(WriteFileAtomic(config_file.string(), config.DebugString()));
  const std::vector<std::string> base = {LOCUS_LEARNER_BIN, "--config", config_file.string(),
                                         "--domain", std::to_string(o.domain)};

  json out = {{"benchmark", "isolation"},
              {"config", o.config_path},
              {"domain", o.domain},
              {"cores", {{"this_run", o.this_core}, {"other_run", o.other_core}}}};
  auto alone = TimedRun(o, base, dir, "alone");
  if (!alone.ok()) return alone.status();
  // The other run: a learner of run "beta" with its actor, on the other core, training; first on
  // another DDS domain (the control: what a neighbour on the other core costs by itself), then
  // on this run's domain.
  const auto with_other = [&](const std::string& name, int domain) -> StatusOr<json> {
    std::vector<std::string> other = {LOCUS_LEARNER_BIN,
                                      "--config",
                                      config_file.string(),
                                      "--domain",
                                      std::to_string(domain),
                                      "--out",
                                      (dir / ("other_" + name)).string(),
                                      "--run",
                                      "beta",
                                      "--spawn-actors",
                                      "1"};
    const pid_t other_pid = SpawnOn(o.other_core, other, dir / ("other_" + name + ".err"));
    if (other_pid <= 0) return Internal("cannot start the other run's learner");
    const fs::path other_csv = dir / ("other_" + name) / "train.csv";
    const auto other_rows = [&] { return CsvColumn(other_csv, "seconds").size(); };
    const auto started = Clock::now();
    while (other_rows() < 2 && Clock::now() - started < std::chrono::seconds(300))
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    const size_t before = other_rows();
    auto timed = TimedRun(o, base, dir, name);
    const size_t after = other_rows();
    kill(other_pid, SIGINT);
    WaitExit(other_pid, std::chrono::seconds(60));
    if (!timed.ok()) return timed.status();
    json j = *timed;
    j["other_run_domain"] = domain;
    j["other_run_updates_meanwhile"] = static_cast<int64_t>(after - before);
    j["updates_per_min_vs_alone"] =
        j["updates_per_min"].get<double>() / (*alone)["updates_per_min"].get<double>();
    return j;
  };
  auto elsewhere = with_other("other_run_on_another_domain", o.domain + 1);
  if (!elsewhere.ok()) return elsewhere.status();
  auto same = with_other("other_run_on_this_domain", o.domain);
  if (!same.ok()) return same.status();
  out["alone"] = *alone;
  out["other_run_on_another_domain"] = *elsewhere;
  out["other_run_on_this_domain"] = *same;
  // What sharing the domain costs beyond having the neighbour at all.
  out["this_domain_vs_another"] =
      (*same)["updates_per_min"].get<double>() / (*elsewhere)["updates_per_min"].get<double>();
  fs::remove_all(dir, ec);
  return out;
}

}  // namespace locus::bench
