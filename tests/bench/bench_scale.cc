#include "tests/bench/bench_scale.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/stop_signal.h"

extern char** environ;

namespace locus::bench {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr const char* kShmDir = "/dev/shm";

double UnixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string ReadAll(const fs::path& path) {
  StatusOr<std::string> text = ReadFile(path.string());
  return text.ok() ? *std::move(text) : std::string();
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

int64_t CsvRows(const fs::path& csv) {
  std::ifstream in(csv);
  int64_t n = 0;
  for (std::string line; std::getline(in, line);) ++n;
  return std::max<int64_t>(0, n - 1);
}

// The time of a log line of the locus programs, "[YYYY-mm-dd HH:MM:SS.mmm] ...", local time, in
// Unix seconds; < 0 when the line has none.
double LogTime(const std::string& line) {
  std::tm tm{};
  if (line.size() < 25 || line[0] != '[') return -1;
  const char* rest = strptime(line.c_str() + 1, "%Y-%m-%d %H:%M:%S", &tm);
  if (rest == nullptr || *rest != '.') return -1;
  tm.tm_isdst = -1;
  return static_cast<double>(std::mktime(&tm)) + std::atoi(rest + 1) / 1000.0;
}

// A /proc/PID/status field in kB (VmHWM, VmRSS) or a count (Threads); -1 when gone.
double ProcStatus(pid_t pid, const std::string& key) {
  std::ifstream in(fmt::format("/proc/{}/status", pid));
  for (std::string line; std::getline(in, line);)
    if (line.rfind(key + ":", 0) == 0) return std::stod(line.substr(key.size() + 1));
  return -1;
}

// utime + stime of /proc/PID/stat, seconds; -1 when gone.
double CpuSeconds(pid_t pid) {
  const std::string text = ReadAll(fmt::format("/proc/{}/stat", pid));
  const size_t close = text.rfind(')');
  if (close == std::string::npos) return -1;
  std::stringstream rest(text.substr(close + 2));
  std::string field;
  double ticks = 0;
  for (int i = 3; i <= 15 && rest >> field; ++i)
    if (i >= 14) ticks += std::stod(field);
  return ticks / static_cast<double>(::sysconf(_SC_CLK_TCK));
}

int OpenFds(pid_t pid) {
  std::error_code ec;
  int n = 0;
  for (auto it = fs::directory_iterator(fmt::format("/proc/{}/fd", pid), ec);
       !ec && it != fs::directory_iterator(); it.increment(ec))
    ++n;
  return ec && n == 0 ? -1 : n;
}

std::set<std::string> ListShm() {
  std::set<std::string> out;
  std::error_code ec;
  for (auto it = fs::directory_iterator(kShmDir, ec); !ec && it != fs::directory_iterator();
       it.increment(ec))
    out.insert(it->path().filename().string());
  return out;
}

// The /dev/shm files `pid` has mapped (its segments, ports and their locks).
void MappedShm(pid_t pid, std::set<std::string>* names) {
  std::ifstream in(fmt::format("/proc/{}/maps", pid));
  const std::string dir = std::string(kShmDir) + "/";
  for (std::string line; std::getline(in, line);)
    if (const size_t at = line.find(dir); at != std::string::npos) {
      std::string name = line.substr(at + dir.size());
      if (const size_t del = name.find(" (deleted)"); del != std::string::npos) continue;
      names->insert(name);
    }
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return -1;
  std::sort(v.begin(), v.end());
  const double at = q * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(at)), hi = static_cast<size_t>(std::ceil(at));
  return v[lo] + (v[hi] - v[lo]) * (at - static_cast<double>(lo));
}

struct Proc {
  pid_t pid = -1;
  std::string tag;
  fs::path out, err;
};

// Starts `args` with stdout and stderr in DIR/TAG.{out,err}; the child is killed if the bench
// dies.
Proc Spawn(const std::vector<std::string>& args, const fs::path& dir, const std::string& tag) {
  Proc p;
  p.tag = tag;
  p.out = dir / (tag + ".out");
  p.err = dir / (tag + ".err");
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const std::string out = p.out.string(), err = p.err.string();
  const pid_t parent = ::getpid();
  p.pid = ::fork();
  if (p.pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(127);
    const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (o >= 0) ::dup2(o, STDOUT_FILENO);
    if (e >= 0) ::dup2(e, STDERR_FILENO);
    if (o > STDERR_FILENO) ::close(o);
    if (e > STDERR_FILENO) ::close(e);
    ::execve(argv[0], argv.data(), environ);
    ::_exit(127);
  }
  return p;
}

// Waits for `p` to exit within `timeout`; its status (128 + signal), or -1 (then killed).
int WaitExit(Proc& p, double timeout_s) {
  if (p.pid <= 0) return 0;
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  int status = 0;
  while (true) {
    const pid_t r = ::waitpid(p.pid, &status, WNOHANG);
    if (r == p.pid || r < 0) break;
    if (Clock::now() >= deadline) {
      ::kill(p.pid, SIGKILL);
      ::waitpid(p.pid, &status, 0);
      p.pid = -1;
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));  // polling for exit, deadline
  }
  p.pid = -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

bool Running(const Proc& p) {
  int status = 0;
  return p.pid > 0 && ::waitpid(p.pid, &status, WNOHANG) == 0;
}

std::string Which(const std::string& name) {
  std::stringstream path(std::getenv("PATH") ? std::getenv("PATH") : "");
  std::vector<std::string> dirs;
  for (std::string d; std::getline(path, d, ':');) dirs.push_back(d);
  for (const char* d : {"/usr/sbin", "/sbin", "/usr/bin", "/bin"}) dirs.push_back(d);
  for (const std::string& d : dirs)
    if (::access((fs::path(d) / name).c_str(), X_OK) == 0) return (fs::path(d) / name).string();
  return "";
}

// Everything the bench starts, and the network namespaces it makes; the destructor ends them
// all (SIGKILL for what is left, every process left in a namespace, then the namespaces).
class Fleet {
 public:
  explicit Fleet(fs::path dir) : dir_(std::move(dir)) {}
  ~Fleet() { Close(); }
  Fleet(const Fleet&) = delete;
  Fleet& operator=(const Fleet&) = delete;

  // H namespaces: host 0 holds a bridge with address .1, hosts 1.. a veth link to it each.
  Status MakeHosts(int hosts) {
    ip_ = Which("ip");
    if (ip_.empty()) return FailedPrecondition("unavailable: iproute2's `ip` is not installed");
    if (::geteuid() != 0) return FailedPrecondition("unavailable: network namespaces need root");
    const std::string id = std::to_string(::getpid());
    subnet_ = fmt::format("10.215.{}", ::getpid() % 250);
    for (int h = 0; h < hosts; ++h) {
      const std::string ns = fmt::format("locus_scale{}_{}", id, h);
      if (Run({ip_, "netns", "add", ns}) != 0) {
        if (h == 0) return FailedPrecondition("unavailable: ip netns add failed: " + last_err_);
        return Internal("ip netns add " + ns + ": " + last_err_);
      }
      namespaces_.push_back(ns);
    }
    const std::string& hub = namespaces_[0];
    const std::string bridge = "lsb" + id;
    std::vector<std::vector<std::string>> steps = {
        {ip_, "-n", hub, "link", "add", bridge, "type", "bridge"},
        {ip_, "-n", hub, "addr", "add", Address(0) + "/24", "dev", bridge},
        {ip_, "-n", hub, "link", "set", bridge, "up"},
    };
    for (int h = 0; h < hosts; ++h)
      steps.push_back({ip_, "-n", namespaces_[h], "link", "set", "lo", "up"});
    for (int h = 1; h < hosts; ++h) {
      const std::string a = fmt::format("ls{}v{}a", id, h), b = fmt::format("ls{}v{}b", id, h);
      for (auto s : std::vector<std::vector<std::string>>{
               {ip_, "link", "add", a, "type", "veth", "peer", "name", b},
               {ip_, "link", "set", a, "netns", namespaces_[h]},
               {ip_, "link", "set", b, "netns", hub},
               {ip_, "-n", hub, "link", "set", b, "master", bridge},
               {ip_, "-n", hub, "link", "set", b, "up"},
               {ip_, "-n", namespaces_[h], "addr", "add", Address(h) + "/24", "dev", a},
               {ip_, "-n", namespaces_[h], "link", "set", a, "up"}})
        steps.push_back(std::move(s));
    }
    for (const auto& s : steps)
      if (Run(s) != 0)
        return Internal(
            fmt::format("network setup step `{}` failed: {}", fmt::join(s, " "), last_err_));
    return Status::Ok();
  }
  int hosts() const { return std::max<int>(1, static_cast<int>(namespaces_.size())); }
  std::string Address(int host) const { return fmt::format("{}.{}", subnet_, host + 1); }

  // Starts `cmd` on `host` (in its namespace when there are several).
  Proc& Start(int host, std::vector<std::string> cmd, const std::string& tag) {
    if (!namespaces_.empty()) {
      std::vector<std::string> in = {ip_, "netns", "exec", namespaces_[host % namespaces_.size()]};
      cmd.insert(cmd.begin(), in.begin(), in.end());
    }
    procs_.push_back(std::make_unique<Proc>(Spawn(cmd, dir_, tag)));
    return *procs_.back();
  }

  void Close() {
    for (auto& p : procs_)
      if (p->pid > 0) {
        ::kill(p->pid, SIGCONT);
        ::kill(p->pid, SIGKILL);
        WaitExit(*p, 10);
      }
    for (const std::string& ns : namespaces_) {
      // What our children left in the namespace goes too (`fastdds discovery` is a wrapper
      // whose server outlives it).
      const auto deadline = Clock::now() + std::chrono::seconds(10);
      for (std::vector<pid_t> pids = PidsIn(ns); !pids.empty(); pids = PidsIn(ns)) {
        for (pid_t pid : pids) ::kill(pid, SIGKILL);
        if (Clock::now() > deadline) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));  // reaped by init, deadline
      }
      Run({ip_, "netns", "del", ns});
    }
    namespaces_.clear();
  }

 private:
  std::vector<pid_t> PidsIn(const std::string& ns) {
    std::string out;
    Run({ip_, "netns", "pids", ns}, &out);
    std::vector<pid_t> pids;
    std::stringstream in(out);
    for (long pid = 0; in >> pid;)
      if (pid > 0) pids.push_back(static_cast<pid_t>(pid));
    return pids;
  }
  int Run(const std::vector<std::string>& args, std::string* out = nullptr) {
    Proc p = Spawn(args, dir_, fmt::format("cmd{}", commands_++ % 4));
    const int rc = WaitExit(p, 30);
    last_err_ = ReadAll(p.err);
    if (out) *out = ReadAll(p.out);
    return rc;
  }

  fs::path dir_;
  std::string ip_, subnet_, last_err_;
  std::vector<std::string> namespaces_;
  std::vector<std::unique_ptr<Proc>> procs_;
  int commands_ = 0;
};

// The SIGSTOP / SIGCONT duty cycle of the slowed actors: each may run `fraction` of every
// period. Ends (every process continued) on destruction.
class DutyCycle {
 public:
  DutyCycle(std::vector<pid_t> pids, double fraction, double period_s) : pids_(std::move(pids)) {
    const auto period = std::chrono::milliseconds(static_cast<int64_t>(period_s * 1000));
    const auto on = std::chrono::duration_cast<std::chrono::milliseconds>(period * fraction);
    thread_ = std::thread([this, period, on] {
      while (!done_.load()) {
        for (pid_t p : pids_) ::kill(p, SIGCONT);
        std::this_thread::sleep_for(on);  // the duty cycle itself, not a synchronization
        for (pid_t p : pids_) ::kill(p, SIGSTOP);
        std::this_thread::sleep_for(period - on);
      }
      for (pid_t p : pids_) ::kill(p, SIGCONT);
    });
  }
  ~DutyCycle() {
    done_ = true;
    thread_.join();
  }

 private:
  std::vector<pid_t> pids_;
  std::atomic<bool> done_{false};
  std::thread thread_;
};

// The run's config: the problem and networks of the file, a rollout of the file's
// ppo.horizon_env_steps split into K x E streams of one chunk each, no evaluations, a short
// encoder pre-training, and a budget the bench never reaches (it stops the learner).
StatusOr<config::LocusConfig> ScaleConfig(const ScaleBenchOptions& o, int domain) {
  auto loaded = LoadConfigFile(o.config_path);
  if (!loaded.ok()) return loaded.status();
  config::LocusConfig c = *loaded;
  const int streams = o.actors * o.envs_per_actor;
  c.mutable_train()->set_total_env_steps(1'000'000'000'000LL);
  c.mutable_train()->set_checkpoint_every_updates(1'000'000);
  c.mutable_eval()->set_interval_env_steps(1'000'000'000'000LL);
  auto* ae = c.mutable_model()->mutable_autoencoder();
  ae->set_train_layouts(std::min<int64_t>(ae->train_layouts(), 4000));
  ae->set_heldout_layouts(std::min<int64_t>(ae->heldout_layouts(), 500));
  c.mutable_ppo()->set_num_envs(streams);
  c.mutable_dist()->set_chunk_steps((c.ppo().horizon_env_steps() + streams - 1) / streams);
  c.mutable_dist()->set_mode(o.async ? config::ASYNC : config::SYNC);
  c.mutable_dist()->set_domain_id(domain);
  LOCUS_RETURN_IF_ERROR(ValidateConfig(c));
  return c;
}

// What the learner's log says: when each actor's first chunk was used, and the end-of-run
// summary's counts.
struct LearnerLog {
  std::map<int, double> first_used;  // actor -> Unix time
  std::map<int, int64_t> used;       // actor -> chunks used (the summary)
  int64_t stale = -1, lost = -1, rejected = 0, left_behind = 0, left_behind_updates = 0;
  int lost_heartbeats = 0;
  std::map<int, double> used_again;  // actor -> last "a chunk used again" time
  bool summary = false;
};

LearnerLog ParseLearnerLog(const std::string& text) {
  LearnerLog out;
  static const std::regex first(R"(\] actor (\d+): first chunk used)");
  static const std::regex again(R"(\] actor (\d+): a chunk used again)");
  static const std::regex pair(R"(actor (\d+): (\d+))");
  std::smatch m;
  for (const std::string& line : Lines(text)) {
    if (std::regex_search(line, m, first)) out.first_used[std::stoi(m[1])] = LogTime(line);
    if (std::regex_search(line, m, again)) out.used_again[std::stoi(m[1])] = LogTime(line);
    if (line.find("lost: no heartbeat") != std::string::npos) ++out.lost_heartbeats;
    const size_t at = line.find("chunks used per actor:");
    if (at == std::string::npos) continue;
    out.summary = true;
    const std::string s = line.substr(at);
    const size_t end_used = s.find("; stale ");
    const std::string used = s.substr(0, end_used);
    for (auto it = std::sregex_iterator(used.begin(), used.end(), pair);
         it != std::sregex_iterator(); ++it)
      out.used[std::stoi((*it)[1])] = std::stoll((*it)[2]);
    std::sscanf(s.c_str() + end_used, "; stale %ld; lost %ld;", &out.stale, &out.lost);
    if (const size_t lb = s.find("stragglers left behind "); lb != std::string::npos)
      std::sscanf(s.c_str() + lb, "stragglers left behind %ld (in %ld updates)", &out.left_behind,
                  &out.left_behind_updates);
    const size_t rj = s.find("rejected:");
    static const std::regex count(R"( [a-z_]+ (\d+))");
    const std::string rejects = s.substr(rj + 9);
    for (auto it = std::sregex_iterator(rejects.begin(), rejects.end(), count);
         it != std::sregex_iterator(); ++it)
      out.rejected += std::stoll((*it)[1]);
  }
  return out;
}

// What one agent's log says: the versions it took, with how long after their writing.
struct AgentVersion {
  int64_t version;
  double taken_ms, loaded_ms;  // after it was sent
};
std::vector<AgentVersion> ParseAgentLog(const std::string& text) {
  std::vector<AgentVersion> out;
  static const std::regex took(
      R"(: policy v(\d+) of .* taken ([0-9.]+) ms and loaded ([0-9.]+) ms after it was sent)");
  std::smatch m;
  for (const std::string& line : Lines(text))
    if (std::regex_search(line, m, took))
      out.push_back({std::stoll(m[1]), std::stod(m[2]), std::stod(m[3])});
  return out;
}

int64_t LastVersion(const fs::path& versions_csv) {
  int64_t last = -1;
  for (const std::string& line : Lines(ReadAll(versions_csv)))
    if (!line.empty() && std::isdigit(static_cast<unsigned char>(line[0])))
      last = std::max<int64_t>(last, std::atoll(line.c_str()));
  return last;
}

}  // namespace

StatusOr<json> BenchScale(const ScaleBenchOptions& o) {
  if (o.actors < 1 || o.hosts < 1 || o.hosts > 64 || o.agents < 0 || o.envs_per_actor < 1 ||
      o.updates < 1)
    return InvalidArgument("scale: --actors, --hosts (1..64), --envs and --updates must be >= 1");
  if (o.stop_actors + o.slow_actors > o.actors)
    return InvalidArgument(fmt::format("scale: {} stopped and {} slowed of {} actors",
                                       o.stop_actors, o.slow_actors, o.actors));
  const int domain = o.domain >= 0 ? o.domain : 100 + ::getpid() % 100;
  auto cfg = ScaleConfig(o, domain);
  if (!cfg.ok()) return cfg.status();
  const fs::path dir = !o.keep_dir.empty()
                           ? fs::path(o.keep_dir)
                           : fs::temp_directory_path() / fmt::format("locus_scale_{}", ::getpid());
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir);
  const fs::path config_file = dir / "scale.textproto", run = dir / "run";
  LOCUS_RETURN_IF_ERROR(WriteFileAtomic(config_file.string(), cfg->DebugString()));
  const std::set<std::string> shm_before = ListShm();

  Fleet fleet(dir);
  // UDP runs in namespaces of the bench's own, one per host (H = 1 with a discovery server: one
  // namespace), so that no packet goes to an address outside them.
  const bool net = o.hosts > 1 || o.discovery_server;
  if (net) LOCUS_RETURN_IF_ERROR(fleet.MakeHosts(o.hosts));
  const std::string run_name = fmt::format("scale{}", ::getpid());
  const bool shm_ds = !net && o.shm_discovery_server;
  std::vector<std::string> dds = {
      "--domain",  std::to_string(domain),
      "--run",     run_name,
      "--profile", net ? "locus_udp" : (shm_ds ? "locus_shm_ds" : "locus_shm")};
  const double t0 = UnixNow();
  const auto start = Clock::now();
  if (net || shm_ds) {
    const std::string fastdds = Which("fastdds");
    if (fastdds.empty())
      return FailedPrecondition("unavailable: fastdds (fastdds-tools) is missing");
    // On one host, the loopback and a port of this process's own.
    const std::string ip = net ? fleet.Address(0) : "127.0.0.1";
    const std::string port = net ? "11811" : std::to_string(20000 + ::getpid() % 20000);
    fleet.Start(0, {fastdds, "discovery", "-i", "0", "-l", ip, "-p", port}, "discovery");
    dds.push_back("--discovery-server");
    dds.push_back(ip + ":" + port);
  }
  std::vector<std::string> learner_cmd = {
      o.learner_bin, "--config",     config_file.string(),    "--out",
      run.string(),  "--min-actors", std::to_string(o.actors)};
  learner_cmd.insert(learner_cmd.end(), dds.begin(), dds.end());
  Proc& learner = fleet.Start(0, learner_cmd, "learner");
  std::vector<Proc*> actors, agents;
  for (int k = 0; k < o.actors; ++k) {
    std::vector<std::string> cmd = {
        o.actor_bin, "--actor-id", std::to_string(k), "--envs", std::to_string(o.envs_per_actor),
        "--threads", "1"};
    cmd.insert(cmd.end(), dds.begin(), dds.end());
    actors.push_back(&fleet.Start(k % o.hosts, cmd, fmt::format("actor{}", k)));
  }
  for (int a = 0; a < o.agents; ++a) {
    std::vector<std::string> cmd = {o.agent_bin, "--agent-id", std::to_string(a), "--threads", "1"};
    cmd.insert(cmd.end(), dds.begin(), dds.end());
    agents.push_back(&fleet.Start(a % o.hosts, cmd, fmt::format("agent{}", a)));
  }

  // The phases: until every actor has had a chunk used; `updates` updates (the baseline); with
  // stragglers, `updates` more with them, then until each stopped actor has had a chunk used
  // again after it continued.
  const auto deadline = start + std::chrono::duration<double>(o.timeout_s);
  const bool stragglers = o.stop_actors + o.slow_actors > 0;
  int phase = 0;
  int64_t phase_rows = 0;
  double all_matched_at = -1, phase_t = 0, baseline_s = -1, straggler_s = -1, continued_at = -1;
  int64_t straggler_updates = 0;
  int max_fds = 0, max_threads = 0;
  double shm_peak_held = 0, shm_peak_apparent = 0, actor_rss = -1, agent_rss = -1;
  int shm_peak_files = 0;
  std::vector<pid_t> stopped, slowed;
  for (int k = 0; k < o.stop_actors; ++k) stopped.push_back(actors[k]->pid);
  for (int k = 0; k < o.slow_actors; ++k) slowed.push_back(actors[o.stop_actors + k]->pid);
  std::unique_ptr<DutyCycle> duty;
  std::string failure;
  std::set<std::string> ours;  // the /dev/shm files this run's processes mapped
  std::vector<double> phase2_cpu0;
  double slowed_cpu_ratio = -1;
  double learner_cpu0 = 0, actors_cpu0 = 0, learner_cpu_per_update = -1, actors_cpu_per_update = -1;
  auto next_shm_look = Clock::now();
  const std::atomic<bool>& interrupted = InstallStopSignals();  // Ctrl-C still cleans up
  while (phase < 4) {
    if (interrupted.load()) {
      failure = "interrupted";
      break;
    }
    if (!Running(learner)) {
      failure = fmt::format("the learner exited early: {}", ReadAll(learner.err).substr(0, 3000));
      break;
    }
    if (Clock::now() > deadline) {
      static const char* kWhat[] = {"every actor to have a chunk used", "the baseline updates",
                                    "the updates with stragglers", "the stopped actors to rejoin"};
      failure = fmt::format("no result within {} s: still waiting for {} ({} updates)", o.timeout_s,
                            kWhat[phase], CsvRows(run / "train.csv"));
      break;
    }
    max_fds = std::max(max_fds, OpenFds(learner.pid));
    max_threads = std::max(max_threads, static_cast<int>(ProcStatus(learner.pid, "Threads")));
    if (Clock::now() >= next_shm_look) {
      // This run's /dev/shm files are those its processes map (another program's, a test
      // beside this one, are not counted, nor ever removed).
      next_shm_look = Clock::now() + std::chrono::seconds(1);
      std::set<std::string> mapped;
      MappedShm(learner.pid, &mapped);
      for (Proc* p : actors) MappedShm(p->pid, &mapped);
      for (Proc* p : agents) MappedShm(p->pid, &mapped);
      ours.insert(mapped.begin(), mapped.end());
      double held = 0, apparent = 0;
      for (const std::string& name : mapped) {
        struct stat st {};
        if (::stat((fs::path(kShmDir) / name).c_str(), &st) != 0) continue;
        held += static_cast<double>(st.st_blocks) * 512;
        apparent += static_cast<double>(st.st_size);
      }
      shm_peak_held = std::max(shm_peak_held, held);
      shm_peak_apparent = std::max(shm_peak_apparent, apparent);
      shm_peak_files = std::max(shm_peak_files, static_cast<int>(mapped.size()));
    }
    const int64_t rows = CsvRows(run / "train.csv");
    const double now_s = std::chrono::duration<double>(Clock::now() - start).count();
    if (phase == 0) {
      const LearnerLog log = ParseLearnerLog(ReadAll(run / "learner.log"));
      if (static_cast<int>(log.first_used.size()) >= o.actors && all_matched_at < 0) {
        for (const auto& [id, t] : log.first_used) all_matched_at = std::max(all_matched_at, t);
        phase_rows = rows;
      }
      // The baseline starts once the update that used them all is written.
      if (all_matched_at > 0 && rows > phase_rows) {
        phase = 1, phase_rows = rows, phase_t = now_s;
        learner_cpu0 = CpuSeconds(learner.pid);
        actors_cpu0 = 0;
        for (Proc* a : actors) actors_cpu0 += CpuSeconds(a->pid);
      }
    } else if (phase == 1 && rows >= phase_rows + o.updates / 2 && actor_rss < 0) {
      // Mid-baseline: the other processes' memory.
      // Their own (anonymous) memory: VmRSS also counts the shared segments they map.
      double sum = 0;
      for (Proc* a : actors) sum += ProcStatus(a->pid, "RssAnon") / 1024.0;
      actor_rss = sum / actors.size();
      sum = 0;
      for (Proc* a : agents) sum += ProcStatus(a->pid, "RssAnon") / 1024.0;
      agent_rss = agents.empty() ? -1 : sum / agents.size();
    } else if (phase == 1 && rows >= phase_rows + o.updates) {
      baseline_s = now_s - phase_t;
      learner_cpu_per_update = (CpuSeconds(learner.pid) - learner_cpu0) / (rows - phase_rows);
      double actors_cpu = 0;
      for (Proc* a : actors) actors_cpu += CpuSeconds(a->pid);
      actors_cpu_per_update = (actors_cpu - actors_cpu0) / (rows - phase_rows);
      phase_rows = rows, phase_t = now_s;
      phase = stragglers ? 2 : 4;
      for (pid_t p : stopped) ::kill(p, SIGSTOP);
      if (!slowed.empty())
        duty = std::make_unique<DutyCycle>(slowed, o.slow_fraction, o.slow_period_s);
      // The CPU each actor uses while the stragglers are: the slowed ones' against the rest's.
      phase2_cpu0.clear();
      for (Proc* a : actors) phase2_cpu0.push_back(CpuSeconds(a->pid));
    } else if (phase == 2 && rows >= phase_rows + o.updates) {
      straggler_s = now_s - phase_t;
      straggler_updates = rows - phase_rows;
      double slow_cpu = 0, other_cpu = 0;
      for (size_t k = 0; k < actors.size(); ++k) {
        const double used = CpuSeconds(actors[k]->pid) - phase2_cpu0[k];
        const bool is_slow = static_cast<int>(k) >= o.stop_actors &&
                             static_cast<int>(k) < o.stop_actors + o.slow_actors;
        const bool is_stopped = static_cast<int>(k) < o.stop_actors;
        if (is_slow) slow_cpu += used / o.slow_actors;
        if (!is_slow && !is_stopped) other_cpu += used / (o.actors - o.stop_actors - o.slow_actors);
      }
      slowed_cpu_ratio = o.slow_actors > 0 && other_cpu > 0 ? slow_cpu / other_cpu : -1;
      duty.reset();
      for (pid_t p : stopped) ::kill(p, SIGCONT);
      continued_at = UnixNow();
      phase = stopped.empty() ? 4 : 3;
    } else if (phase == 3) {
      const LearnerLog log = ParseLearnerLog(ReadAll(run / "learner.log"));
      int back = 0;
      for (int k = 0; k < o.stop_actors; ++k)
        if (auto it = log.used_again.find(k);
            it != log.used_again.end() && it->second >= continued_at - 0.01)
          ++back;
      if (back == o.stop_actors) phase = 4;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));  // polling, deadline above
  }
  duty.reset();
  for (pid_t p : stopped) ::kill(p, SIGCONT);
  const double learner_hwm = ProcStatus(learner.pid, "VmHWM") / 1024.0;
  const double learner_anon = ProcStatus(learner.pid, "RssAnon") / 1024.0;
  ::kill(learner.pid, SIGINT);
  const int learner_rc = WaitExit(learner, 120);
  const int64_t updates = CsvRows(run / "train.csv");
  for (Proc* p : actors) ::kill(p->pid, SIGINT);
  for (Proc* p : agents) ::kill(p->pid, SIGINT);
  // Those that do not end on SIGINT within 30 s of it are killed (and counted).
  int killed = learner_rc < 0 ? 1 : 0;
  const auto ends_by = Clock::now() + std::chrono::seconds(30);
  std::map<std::string, int> exits;  // exit status -> processes, of the actors and agents
  for (std::vector<Proc*>* group : {&actors, &agents})
    for (Proc* p : *group) {
      const double left = std::chrono::duration<double>(ends_by - Clock::now()).count();
      const int rc = WaitExit(*p, std::max(0.1, left));
      killed += rc < 0;
      ++exits[rc < 0 ? "killed" : std::to_string(rc)];
    }
  const double wall_s = std::chrono::duration<double>(Clock::now() - start).count();
  fleet.Close();

  // /dev/shm: what this run's processes left (counted, then removed), of the files they mapped
  // and that were not there before.
  int shm_left = 0;
  std::map<std::string, int> left_kinds;  // fastrtps_<segment>, fastrtps_port<N>, ...: counts
  for (const std::string& name : ours)
    if (!shm_before.count(name) && fs::exists(fs::path(kShmDir) / name, ec)) {
      ++shm_left;
      ++left_kinds[std::regex_replace(name, std::regex("[0-9a-f]{16}|[0-9]+"), "N")];
      fs::remove(fs::path(kShmDir) / name, ec);
    }

  const LearnerLog log = ParseLearnerLog(ReadAll(run / "learner.log"));
  const int64_t latest = LastVersion(run / "versions.csv");
  int with_latest = 0;
  // Per version, the slowest agent's delay; each agent's first version is a late joiner's
  // delivery of the durable sample, not a broadcast, and is left out, as is every version
  // before the last of those.
  std::map<int64_t, std::vector<AgentVersion>> delays;
  int64_t first_common = -1;
  for (size_t a = 0; a < agents.size(); ++a) {
    const std::vector<AgentVersion> av =
        ParseAgentLog(ReadAll(dir / fmt::format("agent{}.err", a)));
    if (!av.empty()) {
      if (av.back().version == latest) ++with_latest;
      first_common = std::max(first_common, av.front().version);
    }
    for (size_t i = 1; i < av.size(); ++i) delays[av[i].version].push_back(av[i]);
  }
  std::vector<double> to_all, loaded_by_all;
  int64_t missed = 0;
  for (const auto& [version, got] : delays) {
    if (version <= first_common) continue;
    if (static_cast<int>(got.size()) < o.agents) {
      missed += o.agents - static_cast<int64_t>(got.size());
      continue;
    }
    double taken = 0, loaded = 0;
    for (const AgentVersion& v : got)
      taken = std::max(taken, v.taken_ms), loaded = std::max(loaded, v.loaded_ms);
    to_all.push_back(taken);
    loaded_by_all.push_back(loaded);
  }
  int64_t used = 0;
  int matched = 0;
  for (const auto& [id, n] : log.used) used += n, matched += n > 0;
  const int64_t env_steps_per_update = int64_t{cfg->dist().chunk_steps()} * cfg->ppo().num_envs();
  if (o.keep_dir.empty()) fs::remove_all(dir, ec);
  if (!failure.empty()) return Internal(failure);
  if (!log.summary)
    return Internal(
        fmt::format("the learner (exit {}) logged no summary of its chunks", learner_rc));
  const auto rate = [](int64_t n, double s) { return s > 0 ? 60.0 * n / s : -1.0; };
  json out = {
      {"benchmark", "scale"},
      {"config", fs::relative(o.config_path, ec).empty()
                     ? o.config_path
                     : fs::relative(o.config_path, ec).string()},
      {"actors", o.actors},
      {"hosts", o.hosts},
      {"transport", net      ? "udp + discovery server, a network namespace per host"
                    : shm_ds ? "shm + discovery server on the loopback"
                             : "shm, simple discovery"},
      {"agents", o.agents},
      {"envs_per_actor", o.envs_per_actor},
      {"mode", o.async ? "async" : "sync"},
      {"chunk_steps", cfg->dist().chunk_steps()},
      {"env_steps_per_update", env_steps_per_update},
      {"actors_matched", matched},
      {"seconds_to_all_matched", all_matched_at > 0 ? all_matched_at - t0 : -1.0},
      {"updates", updates},
      {"updates_per_min", rate(o.updates, baseline_s)},
      {"env_steps_per_s", baseline_s > 0 ? o.updates * env_steps_per_update / baseline_s : -1.0},
      {"chunks_used", used},
      {"chunks_stale", log.stale},
      {"chunks_rejected", log.rejected},
      {"chunks_lost", log.lost},
      {"actor_heartbeats_lost", log.lost_heartbeats},
      {"stragglers_left_behind", log.left_behind},
      {"agents_with_latest", with_latest},
      {"latest_version", latest},
      {"weights_versions_timed", to_all.size()},
      {"weights_missed", missed},
      {"weights_to_all_p50_ms", Percentile(to_all, 0.5)},
      {"weights_to_all_p99_ms", Percentile(to_all, 0.99)},
      {"weights_loaded_by_all_p50_ms", Percentile(loaded_by_all, 0.5)},
      {"weights_loaded_by_all_p99_ms", Percentile(loaded_by_all, 0.99)},
      {"learner_peak_rss_mib", learner_hwm},
      {"learner_anon_rss_mib", learner_anon},
      {"learner_open_fds", max_fds},
      {"learner_threads", max_threads},
      {"actor_anon_rss_mib", actor_rss},
      {"agent_anon_rss_mib", agent_rss},
      {"shm_files_peak", shm_peak_files},
      {"shm_held_peak_mib", shm_peak_held / 1048576.0},
      {"shm_apparent_peak_mib", shm_peak_apparent / 1048576.0},
      {"shm_files_left", shm_left},
      {"shm_files_left_by_kind", left_kinds},
      {"learner_exit", learner_rc},
      {"processes_killed", killed},
      {"exit_statuses", exits},
      {"learner_cpu_s_per_update", learner_cpu_per_update},
      {"actors_cpu_s_per_update", actors_cpu_per_update},
      {"wall_s", wall_s}};
  if (stragglers) {
    int back = 0;
    for (int k = 0; k < o.stop_actors; ++k)
      if (auto it = log.used_again.find(k);
          it != log.used_again.end() && it->second >= continued_at - 0.01)
        ++back;
    out["stopped_actors"] = o.stop_actors;
    out["slowed_actors"] = o.slow_actors;
    out["slow_fraction"] = o.slow_fraction;
    out["slow_period_s"] = o.slow_period_s;
    // A slowed actor's CPU time over an unslowed one's, while the stragglers were.
    out["slowed_cpu_ratio"] = slowed_cpu_ratio;
    out["sync_quorum"] = cfg->dist().sync_quorum();
    out["straggler_grace"] = cfg->dist().straggler_grace();
    out["updates_per_min_with_stragglers"] = rate(straggler_updates, straggler_s);
    out["stopped_actors_rejoined"] = back;
    out["updates_left_stragglers_behind"] = log.left_behind_updates;
  }
  return out;
}

}  // namespace locus::bench
