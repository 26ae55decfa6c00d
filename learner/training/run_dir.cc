#include "learner/training/run_dir.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cstring>
#include <fstream>
#include <random>

#include <fmt/format.h>
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "learner/training/metrics.h"

namespace locus::learner {
namespace fs = std::filesystem;

std::shared_ptr<spdlog::logger> MakeRunLogger(const std::string& run_dir, bool to_stderr) {
  std::vector<spdlog::sink_ptr> sinks;
  if (to_stderr) sinks.push_back(std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
  sinks.push_back(std::make_shared<spdlog::sinks::basic_file_sink_mt>(
      (fs::path(run_dir) / "learner.log").string(), /*truncate=*/false));
  auto logger = std::make_shared<spdlog::logger>("learner", sinks.begin(), sinks.end());
  logger->set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] %v");
  logger->flush_on(spdlog::level::info);
  return logger;
}

namespace {

// The saved run id, or a new one (saved).
StatusOr<std::string> ReadOrCreateRunId(const std::string& path) {
  auto saved = ReadFile(path);
  if (saved.ok() && !saved->empty()) return saved->substr(0, saved->find('\n'));
  const std::string run_id = fmt::format(
      "{:016x}",
      std::random_device{}() * 0x9E3779B97F4A7C15ull ^
          static_cast<uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count()));
  LOCUS_RETURN_IF_ERROR(WriteFileAtomic(path, run_id + "\n"));
  return run_id;
}

}  // namespace

std::string CheckpointName(int64_t update) { return fmt::format("ckpt-{:08d}.pb", update); }

std::vector<fs::path> ListCheckpoints(const std::string& run_dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  const fs::path dir = fs::path(run_dir) / "checkpoints";
  if (!fs::is_directory(dir, ec)) return out;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.size() == 16 && name.rfind("ckpt-", 0) == 0 && name.ends_with(".pb"))
      out.push_back(entry.path());
  }
  std::sort(out.begin(), out.end(), std::greater<>());
  return out;
}

Status TruncateCsv(const fs::path& path, const std::string& header, int64_t update) {
  std::error_code ec;
  std::string kept = header + "\n";
  if (fs::exists(path, ec)) {
    std::ifstream in(path);
    std::string line;
    bool first = true;
    while (std::getline(in, line)) {
      if (first) {
        first = false;
        continue;
      }
      const auto comma = line.find(',');
      try {
        if (comma != std::string::npos && std::stoll(line.substr(0, comma)) <= update)
          kept += line + "\n";
      } catch (const std::exception&) {
        // A torn last line of a killed run: dropped.
      }
    }
  }
  return WriteFileAtomic(path.string(), kept);
}

StatusOr<RunLock> RunLock::Acquire(const fs::path& dir) {
  const fs::path path = dir / "lock";
  RunLock lock;
  lock.fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock.fd_ < 0)
    return FailedPrecondition(
        fmt::format("cannot open the run lock {}: {}", path.string(), std::strerror(errno)));
  if (::flock(lock.fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    if (err != EWOULDBLOCK)
      return FailedPrecondition(
          fmt::format("cannot lock {}: {}", path.string(), std::strerror(err)));
    auto holder = ReadFile(path.string());
    std::string who = holder.ok() ? holder->substr(0, holder->find('\n')) : std::string();
    return FailedPrecondition(fmt::format(
        "{} is in use by another learner ({}; lock file {}): stop it first, or choose another "
        "directory",
        dir.string(), who.empty() ? std::string("holder unknown") : who, path.string()));
  }
  const std::string who = fmt::format("pid {} on host {}\n", ::getpid(), HostName());
  if (::ftruncate(lock.fd_, 0) != 0 ||
      ::pwrite(lock.fd_, who.data(), who.size(), 0) != static_cast<ssize_t>(who.size()))
    return FailedPrecondition(
        fmt::format("cannot write the run lock {}: {}", path.string(), std::strerror(errno)));
  return lock;
}

RunLock& RunLock::operator=(RunLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

RunLock::~RunLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the flock
}

StatusOr<RunDirectory> RunDirectory::Open(const std::string& path, bool resume,
                                          bool log_to_stderr) {
  const fs::path dir(path);
  if (resume && ListCheckpoints(path).empty())
    return NotFound(fmt::format("{}: no checkpoint to resume from (in {})", dir.string(),
                                (dir / "checkpoints").string()));
  std::error_code ec;
  fs::create_directories(dir / "checkpoints", ec);
  if (ec)
    return InvalidArgument(
        fmt::format("cannot create run directory {}: {}", dir.string(), ec.message()));
  auto lock = RunLock::Acquire(dir);
  if (!lock.ok()) return lock.status();
  if (!resume && !ListCheckpoints(path).empty())
    return InvalidArgument(fmt::format(
        "{} already holds a training run (checkpoints/): resume it with --resume {} or choose "
        "another --out",
        dir.string(), dir.string()));
  RunDirectory run;
  run.path_ = dir;
  run.lock_ = std::move(lock).value();
  run.log_ = MakeRunLogger(path, log_to_stderr);
  return run;
}

RunDirectory RunDirectory::Follower(const std::string& path, int rank) {
  RunDirectory run;
  run.path_ = fs::path(path);
  run.follower_ = true;
  auto sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
  run.log_ = std::make_shared<spdlog::logger>(fmt::format("rank {}", rank), sink);
  run.log_->set_pattern(fmt::format("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] [rank {}] %v", rank));
  run.log_->set_level(spdlog::level::warn);
  return run;
}

Status RunDirectory::Begin(const config::LocusConfig& config, int64_t update,
                           const std::string& train_header) {
  keep_checkpoints_ = config.train().keep_checkpoints();
  if (follower_) return Status::Ok();
  LOCUS_RETURN_IF_ERROR(
      WriteFileAtomic((path_ / "config.textproto").string(), ConfigToText(config)));
  LOCUS_RETURN_IF_ERROR(TruncateCsv(path_ / "train.csv",
                                    train_header.empty() ? TrainHeader() : train_header, update));
  LOCUS_RETURN_IF_ERROR(TruncateCsv(path_ / "eval.csv", EvalHeader(), update));
  auto run_id = ReadOrCreateRunId((path_ / "run_id").string());
  if (!run_id.ok()) return run_id.status();
  run_id_ = std::move(run_id).value();
  {
    // Versions published by earlier starts of this run (kept across a new start only when it
    // resumes: a new run's versions.csv starts empty).
    const fs::path versions = path_ / "versions.csv";
    if (update < 0) {
      std::error_code ec;
      fs::remove(versions, ec);
    }
    std::ifstream in(versions);
    std::string line;
    bool torn = false;
    while (std::getline(in, line)) {
      torn = in.eof() && !line.empty();
      const size_t comma = line.find(',');
      if (comma == std::string::npos || in.eof()) continue;  // the header, or a torn last row
      int64_t v = -1;
      const auto [end, err] = std::from_chars(line.data(), line.data() + comma, v);
      if (err == std::errc() && end == line.data() + comma)
        last_recorded_version_ = std::max(last_recorded_version_, v);
    }
    const bool fresh = !fs::exists(versions);
    versions_csv_.open(versions, std::ios::app);
    if (fresh) versions_csv_ << "policy_version,weights_hash\n";
    if (torn) versions_csv_ << "\n";  // the next row starts on a line of its own
    versions_csv_ << std::flush;
    if (!versions_csv_)
      return Internal(
          fmt::format("cannot append to {}: {}", versions.string(), std::strerror(errno)));
  }
  train_csv_.open(path_ / "train.csv", std::ios::app);
  eval_csv_.open(path_ / "eval.csv", std::ios::app);
  for (const auto& [stream, name] : {std::pair{&train_csv_, "train.csv"}, {&eval_csv_, "eval.csv"}})
    if (!*stream)
      return Internal(
          fmt::format("cannot append to {}: {}", (path_ / name).string(), std::strerror(errno)));
  return Status::Ok();
}

Status RunDirectory::RecordVersion(int64_t version, uint64_t weights_hash) {
  if (follower_) return Status::Ok();
  versions_csv_ << version << "," << fmt::format("{:016x}", weights_hash) << "\n" << std::flush;
  if (!versions_csv_)
    return Internal(fmt::format("cannot append to {}: {}", (path_ / "versions.csv").string(),
                                std::strerror(errno)));
  return Status::Ok();
}

void RunDirectory::AppendTrain(const std::string& row) {
  if (!follower_) train_csv_ << row << "\n" << std::flush;
}

void RunDirectory::AppendEval(const std::string& row) {
  if (!follower_) eval_csv_ << row << "\n" << std::flush;
}

std::string RunDirectory::CheckpointPath(int64_t update) const {
  return (path_ / "checkpoints" / CheckpointName(update)).string();
}

Status RunDirectory::WriteCheckpoint(const model::ModelFile& checkpoint) {
  if (follower_) return Status::Ok();
  LOCUS_RETURN_IF_ERROR(
      nn::WriteModelFile(CheckpointPath(checkpoint.training().update()), checkpoint));
  const std::vector<fs::path> all = Checkpoints();
  std::error_code ec;  // a checkpoint that will not go is left for the next write to retry
  for (size_t i = static_cast<size_t>(keep_checkpoints_); i < all.size(); ++i)
    fs::remove(all[i], ec);
  return Status::Ok();
}

std::string RunDirectory::PolicyPath() const { return (path_ / "policy.pb").string(); }

Status RunDirectory::WritePolicy(const model::ModelFile& policy) const {
  if (follower_) return Status::Ok();
  return nn::WriteModelFile(PolicyPath(), policy);
}

}  // namespace locus::learner
