// The distributed learner with real processes over shared-memory DDS (no network): runs with
// spawned actors in both modes, an actor killed with SIGKILL mid-run, malformed chunks from a
// hostile writer, and a learner that restarts while its actors carry on.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "actor/chunk_writer.h"
#include "actor/model_factory.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "env/game.h"
#include "idl/dds.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"
#include "learner/dist/chunk.h"
#include "learner/dist/distributed.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

namespace locus::learner {
namespace {

using namespace locus::testing;  // NOLINT
using ::testing::HasSubstr;
using ::testing::Not;
using namespace std::chrono_literals;

// Column `name` of every row of a CSV.
std::vector<double> Column(const fs::path& path, const std::string& name) {
  std::istringstream in(Slurp(path));
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header;
  std::stringstream hs(line);
  for (std::string h; std::getline(hs, h, ',');) header.push_back(h);
  const auto col = std::find(header.begin(), header.end(), name) - header.begin();
  EXPECT_LT(col, static_cast<long>(header.size())) << name;
  std::vector<double> out;
  while (std::getline(in, line)) {
    std::stringstream ls(line);
    std::string cell;
    for (long i = 0; i <= col && std::getline(ls, cell, ','); ++i) {
    }
    out.push_back(std::stod(cell));
  }
  return out;
}

// The pid of actor `id` in the learner's log: the last "actor ID started (pid N)".
pid_t ActorPid(const fs::path& log, int id) {
  const std::string text = Slurp(log), key = "actor " + std::to_string(id) + " started (pid ";
  const size_t at = text.rfind(key);
  return at == std::string::npos ? 0 : std::stoi(text.substr(at + key.size()));
}

class DistTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_dist_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    domain_ = std::to_string(TestDomain());
    WriteConfig("");
  }
  void TearDown() override {
    for (Child& c : children_)
      if (c.pid > 0) {
        kill(c.pid, SIGKILL);
        Wait(c, 10s);
      }
    fs::remove_all(dir_);
  }
  // The tiny run, long, with `extra` appended (e.g. a dist section).
  void WriteConfig(const std::string& extra) {
    std::string text = kTinyConfigText;
    text.replace(text.find("total_env_steps: 192"), 20, "total_env_steps: 100000000");
    config_ = (dir_ / "tiny.textproto").string();
    ASSERT_TRUE(WriteFileAtomic(config_, text + "\n" + extra).ok());
  }
  Child& Start(const std::vector<std::string>& args, const std::string& tag) {
    children_.push_back(Spawn(args, dir_, tag));
    return children_.back();
  }
  std::vector<std::string> Learner(const fs::path& run, std::vector<std::string> more) {
    std::vector<std::string> a = {learner_,     "--config", config_, "--out",
                                  run.string(), "--domain", domain_};
    a.insert(a.end(), more.begin(), more.end());
    return a;
  }

  // A writer on the trajectory topic of run "run" that is none of its actors (it knows the run's
  // name, so it writes in the run's partition), once the learner's reader matches it; and a
  // rollout buffer of the tiny run's shapes (2 streams, every action legal) for its chunks.
  void StartHostileWriter() {
    dds::TransportOptions opt;
    opt.domain = TestDomain();
    opt.run = "run";
    auto participant = dds::Participant::Create(opt);
    ASSERT_TRUE(participant.ok()) << participant.status().ToString();
    hostile_ = std::move(participant).value();
    auto topic = hostile_->Topic<idl::TrajectoryChunkPubSubType>(idl::kTrajectoryTopic);
    ASSERT_TRUE(topic.ok());
    auto writer = hostile_->Writer(*topic, dds::kTrajectoryWriterProfile);
    ASSERT_TRUE(writer.ok());
    hostile_writer_ = *writer;
    ASSERT_TRUE(dds::WaitUntil([&] { return dds::MatchedReaders(hostile_writer_) > 0; }, 20s));
    const config::LocusConfig config = TinyConfig();
    auto game = env::Game::Create(config.env());
    ASSERT_TRUE(game.ok());
    hostile_buffer_.Resize(ChunkSteps(config), 2, (*game)->actor_obs_size(),
                           (*game)->critic_obs_size(), config.model().autoencoder().embedding_dim(),
                           env::kNumActions);
    std::fill(hostile_buffer_.masks.begin(), hostile_buffer_.masks.end(), 1);
  }

  fs::path dir_;
  std::string config_, domain_;
  std::vector<Child> children_;
  std::unique_ptr<dds::Participant> hostile_;
  eprosima::fastdds::dds::DataWriter* hostile_writer_ = nullptr;
  actor::RolloutBuffer hostile_buffer_;
  const std::string learner_ = LOCUS_LEARNER_BIN;
  const std::string actor_ = LOCUS_ACTOR_BIN;
};

TEST_F(DistTest, SyncRunUsesOneChunkOfTheCurrentVersionFromEveryActor) {
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "2", "--stop-after-updates", "4"}), "learner");
  ASSERT_EQ(Wait(c), 0) << Slurp(c.err);
  ASSERT_EQ(CsvRows(run / "train.csv"), 4);
  for (double v : Column(run / "train.csv", "chunks")) EXPECT_EQ(v, 2);
  for (double v : Column(run / "train.csv", "actors")) EXPECT_EQ(v, 2);
  for (double v : Column(run / "train.csv", "lag_max")) EXPECT_EQ(v, 0);
  for (double v : Column(run / "train.csv", "rejected_chunks")) EXPECT_EQ(v, 0);
  // One serial rollout's worth per update: 2 actors x 2 envs x 12 steps.
  for (double v : Column(run / "train.csv", "samples")) EXPECT_EQ(v, 2 * 2 * 12 * 2);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr("chunks used per actor: actor 0: 4, actor 1: 4;"));
  EXPECT_THAT(log, HasSubstr("rejected: none"));
  // The actors were stopped with the learner.
  EXPECT_THAT(Slurp(run / "actors" / "actor-0.log"), HasSubstr("stopping after"));
}

// A curriculum with spawned actors: the weights name the stage, the actors play it. 48 env steps
// per update; stage 1 until 96, stage 2 until 192, then env itself.
TEST_F(DistTest, SpawnedActorsPlayTheCurriculumStageTheWeightsName) {
  std::string text = kTinyConfigText;
  text.replace(text.find("train { total_env_steps: 192"), 28,
               "train { total_env_steps: 100000000 "
               "curriculum { until_env_steps: 96 playable_size: 7 max_obstacles: 0 } "
               "curriculum { until_env_steps: 192 playable_size: 8 strength_values: [5e8] }");
  ASSERT_TRUE(WriteFileAtomic(config_, text).ok());
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "2", "--stop-after-updates", "5"}), "learner");
  ASSERT_EQ(Wait(c), 0) << Slurp(c.err);
  ASSERT_EQ(CsvRows(run / "train.csv"), 5);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr("curriculum stage 1 of 2 (until 96 env steps)"));
  EXPECT_THAT(log, HasSubstr("curriculum stage 2 of 2 (until 192 env steps)"));
  EXPECT_THAT(log, HasSubstr("curriculum: past its 2 stages at 192 env steps"));
  for (int id : {0, 1}) {
    const std::string actor = Slurp(run / "actors" / fmt::format("actor-{}.log", id));
    const size_t one = actor.find("curriculum stage 1 of 2"),
                 two = actor.find("curriculum stage 2 of 2"),
                 past = actor.find("curriculum: past its 2 stages, playing env itself");
    ASSERT_NE(one, std::string::npos) << actor;
    ASSERT_NE(two, std::string::npos) << actor;
    ASSERT_NE(past, std::string::npos) << actor;
    EXPECT_LT(one, two);
    EXPECT_LT(two, past);
  }
}

TEST_F(DistTest, SecuredRunTrainsWithSpawnedActorsAndBadSecurityFilesAreNamed) {
  if (std::system("command -v openssl >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "openssl is not installed";
  const fs::path sec = dir_ / "sec";
  ASSERT_TRUE(MakeCerts(sec));
  // DDS Security end to end: the learner authenticates as `learner`, its spawned actors as
  // `actor`; the permissions let each publish and read what the run needs.
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "2", "--security", sec.string()}), "learner");
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= 3; }, 120s))
      << Slurp(c.err) << Slurp(run / "actors" / "actor-0.log");
  // An unsecured process on the same domain: its chunk writer matches no reader, so nothing it
  // writes can reach the learner.
  dds::TransportOptions plain;
  plain.domain = std::stoi(domain_);
  auto outsider = dds::Participant::Create(plain);
  ASSERT_TRUE(outsider.ok()) << outsider.status().ToString();
  auto writer = (*outsider)->WriterOn<idl::TrajectoryChunkPubSubType>(
      idl::kTrajectoryTopic, dds::kTrajectoryWriterProfile);
  ASSERT_TRUE(writer.ok());
  EXPECT_FALSE(dds::WaitUntil([&] { return dds::MatchedReaders(*writer) > 0; }, 3s));
  ASSERT_EQ(kill(c.pid, SIGINT), 0);
  ASSERT_EQ(Wait(c), 130) << Slurp(c.err);
  const int64_t updates = CsvRows(run / "train.csv");
  for (double v : Column(run / "train.csv", "chunks")) EXPECT_EQ(v, 2);
  const std::string log = Slurp(run / "learner.log");
  // Every update used both actors' chunks (the update SIGINT interrupted may have taken its own).
  const bool whole = log.find(fmt::format("chunks used per actor: actor 0: {}, actor 1: {};",
                                          updates, updates)) != std::string::npos;
  const bool plus_one = log.find(fmt::format("chunks used per actor: actor 0: {}, actor 1: {};",
                                             updates + 1, updates + 1)) != std::string::npos;
  EXPECT_TRUE(whole || plus_one) << log;
  EXPECT_THAT(log, HasSubstr("rejected: none"));

  // A missing directory, a key that is not the certificate's and a certificate of another CA
  // are refused before any participant is made, naming the file.
  const fs::path other = dir_ / "other";
  ASSERT_TRUE(MakeCerts(other));
  const fs::path bad_key = dir_ / "bad_key", bad_ca = dir_ / "bad_ca";
  fs::copy(sec, bad_key, fs::copy_options::recursive);
  fs::copy(sec, bad_ca, fs::copy_options::recursive);
  fs::copy_file(sec / "actor.key.pem", bad_key / "learner.key.pem",
                fs::copy_options::overwrite_existing);
  fs::copy_file(other / "learner.cert.pem", bad_ca / "learner.cert.pem",
                fs::copy_options::overwrite_existing);
  const struct {
    fs::path dir;
    std::string message;
  } cases[] = {
      {dir_ / "nowhere", "is not a directory"},
      {bad_key, (bad_key / "learner.key.pem").string() + " is not the key of " +
                    (bad_key / "learner.cert.pem").string()},
      {bad_ca, (bad_ca / "learner.cert.pem").string() + " is not signed by " +
                   (bad_ca / "identity_ca.cert.pem").string()},
  };
  for (const auto& k : cases) {
    Child b = Start(Learner(dir_ / ("run_" + k.dir.filename().string()),
                            {"--spawn-actors", "1", "--security", k.dir.string()}),
                    "bad_" + k.dir.filename().string());
    EXPECT_EQ(Wait(b, 60s), 2) << k.dir;
    EXPECT_THAT(Slurp(b.err), HasSubstr(k.message)) << k.dir;
  }
}

// A TCP port of the loopback that nothing listens on now.
int FreeTcpPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof addr;
  int port = 0;
  if (fd >= 0 && bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0)
    port = ntohs(addr.sin_port);
  if (fd >= 0) close(fd);
  return port;
}

TEST_F(DistTest, SecuredMultiHostRunTrainsOverTcpAndASecuredDiscoveryServerIsRefused) {
  if (std::system("command -v openssl >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "openssl is not installed";
  const fs::path sec = dir_ / "sec";
  ASSERT_TRUE(MakeCerts(sec));
  // The multi-host layout, secured, on the loopback: the learner listens on TCP and its actors
  // connect to it (--tcp-peer 127.0.0.1:PORT), each authenticated.
  const int port = FreeTcpPort();
  ASSERT_GT(port, 0);
  const fs::path run = dir_ / "run";
  Child& c = Start(
      Learner(run, {"--spawn-actors", "2", "--security", sec.string(), "--profile", "locus_tcp",
                    "--tcp-listen", std::to_string(port), "--stop-after-updates", "2"}),
      "learner");
  // Actor 0 stalls for 10 s (twice the lease duration) as it is being authenticated, as an
  // actor starved of CPU can: on Fast DDS 2.9.1 its participant then never matched the learner
  // (CI; and here with SIGSTOP 0.1 to 0.8 s after its participant was made, in 5 of 8 runs),
  // so it makes a new one (ActorTransport::Rejoin) and both actors' chunks make every update.
  const fs::path actor0 = run / "actors" / "actor-0.log";
  ASSERT_TRUE(
      WaitFor([&] { return Slurp(actor0).find("waiting for weights") != std::string::npos; }, 60s))
      << Slurp(c.err);
  const pid_t stalled = ActorPid(run / "learner.log", 0);
  ASSERT_GT(stalled, 0);
  // The fault's timing, not a wait for anything: the stall starts once discovery is under way,
  // well before the weights can come (a secured match takes over a second here), and lasts 10 s.
  std::this_thread::sleep_for(100ms);
  ASSERT_EQ(kill(stalled, SIGSTOP), 0);
  std::this_thread::sleep_for(10s);
  ASSERT_EQ(kill(stalled, SIGCONT), 0);
  ASSERT_EQ(Wait(c, 120s), 0) << Slurp(c.err) << Slurp(actor0);
  ASSERT_EQ(CsvRows(run / "train.csv"), 2);
  // Every update used a rollout's worth of chunks, of both actors (under load one actor may
  // deliver a chunk more than the other), and none was rejected.
  const std::string actors = Slurp(run / "actors" / "actor-0.log") + "\n-- actor 1:\n" +
                             Slurp(run / "actors" / "actor-1.log");
  for (double v : Column(run / "train.csv", "chunks")) EXPECT_EQ(v, 2) << actors;
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr("chunks used per actor: actor 0: "));
  EXPECT_THAT(log, HasSubstr(", actor 1: "));
  EXPECT_THAT(log, HasSubstr("rejected: none"));
  // A secured discovery-server run cannot work on Fast DDS 2.9: refused at start, saying what to
  // do instead, before anything is spawned.
  Child d = Start(
      Learner(dir_ / "run_ds", {"--spawn-actors", "1", "--security", sec.string(), "--profile",
                                "locus_udp", "--discovery-server", "127.0.0.1:11811"}),
      "ds");
  EXPECT_EQ(Wait(d, 60s), 2);
  EXPECT_THAT(Slurp(d.err), HasSubstr("--discovery-server with --security: Fast DDS 2.9 cannot"));
  EXPECT_THAT(Slurp(d.err), HasSubstr("--profile locus_tcp"));
  EXPECT_FALSE(fs::exists(dir_ / "run_ds" / "actors" / "actor-0.log"));
}

// Data-parallel learner ranks with actors: `mpirun -np 2 locus-learner ... --spawn-actors 2`.
// Rank 0 alone spawns and hears the actors and writes the run directory; every update's chunks
// reach both ranks (learner/rank_share.h), which train in step (the hash check at update 10
// passes) on every chunk.
TEST_F(DistTest, TwoLearnerRanksTrainOnTheActorsChunks) {
  const std::string mpirun = LOCUS_MPIEXEC;
  if (mpirun.empty()) GTEST_SKIP() << "built without MPI (LOCUS_MPI=OFF)";
  const fs::path run = dir_ / "run";
  std::vector<std::string> a = MpirunArgs(mpirun, 2);
  for (const std::string& arg : Learner(run, {"--spawn-actors", "2", "--stop-after-updates", "10"}))
    a.push_back(arg);
  Child& c = Start(a, "ranks");
  ASSERT_EQ(Wait(c, 300s), 0) << Slurp(c.err);
  EXPECT_EQ(CsvRows(run / "train.csv"), 10);
  for (double v : Column(run / "train.csv", "chunks")) EXPECT_EQ(v, 2);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr("2 ranks; rank 0 takes the actors' chunks"));
  // Both actors' chunks (under load one actor may deliver a chunk more than the other).
  EXPECT_THAT(log, HasSubstr("chunks used per actor: actor 0: "));
  EXPECT_THAT(log, HasSubstr(", actor 1: "));
  EXPECT_THAT(log, HasSubstr("rejected: none"));
  // Two actors (rank 0's), not four.
  EXPECT_TRUE(fs::exists(run / "actors" / "actor-1.log"));
  EXPECT_FALSE(fs::exists(run / "actors" / "actor-2.log"));
  EXPECT_EQ(Slurp(c.err).find("diverged"), std::string::npos) << Slurp(c.err);
  // One learner process resumes the ranks' run (any R may resume it) with its own actors.
  Child& one = Start({learner_, "--resume", run.string(), "--domain", domain_, "--spawn-actors",
                      "2", "--stop-after-updates", "12"},
                     "one");
  ASSERT_EQ(Wait(one, 300s), 0) << Slurp(one.err);
  EXPECT_EQ(CsvRows(run / "train.csv"), 12);
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("paused after update 12"));
}

TEST_F(DistTest, AsyncRunKeepsThePolicyLagWithinTheBound) {
  WriteConfig("dist { mode: ASYNC max_policy_lag: 1 }");
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "2", "--stop-after-updates", "8"}), "learner");
  ASSERT_EQ(Wait(c), 0) << Slurp(c.err);
  ASSERT_EQ(CsvRows(run / "train.csv"), 8);
  for (double v : Column(run / "train.csv", "lag_max")) EXPECT_LE(v, 1);
  for (double v : Column(run / "train.csv", "env_steps_per_s")) EXPECT_GT(v, 0);
  std::vector<double> steps = Column(run / "train.csv", "env_steps");
  for (size_t i = 0; i < steps.size(); ++i)
    EXPECT_GE(steps[i] - (i ? steps[i - 1] : 0.0), 48)
        << "update " << i + 1 << " used less than a rollout";
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("distributed PPO (async, policy lag <= 1)"));
}

TEST_F(DistTest, KilledActorIsRestartedGetsTheLatestWeightsAndTrainingGoesOn) {
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "2"}), "learner");
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= 3; }, 60s)) << Slurp(c.err);
  const pid_t victim = ActorPid(run / "learner.log", 1);
  ASSERT_GT(victim, 0);
  ASSERT_EQ(kill(victim, SIGKILL), 0);
  const int64_t rows_at_kill = CsvRows(run / "train.csv");
  ASSERT_TRUE(WaitFor([&] { return ActorPid(run / "learner.log", 1) != victim; }, 30s))
      << Slurp(run / "learner.log");
  EXPECT_THAT(Slurp(run / "learner.log"),
              HasSubstr("actor 1 (pid " + std::to_string(victim) + ") died: signal 9"));
  // The restarted actor's first weights: "got weights vN of run R X s after start".
  const fs::path actor_log = run / "actors" / "actor-1.log";
  ASSERT_TRUE(WaitFor(
      [&] { return locus::testing::CountOccurrences(Slurp(actor_log), "got weights") >= 2; }, 30s))
      << Slurp(actor_log);
  const std::string text = Slurp(actor_log);
  // "got weights vN of run R X s after start"
  std::istringstream last(text.substr(text.rfind("got weights")));
  std::string got, weights, version, of, run_word, run_id;
  double seconds = -1;
  last >> got >> weights >> version >> of >> run_word >> run_id >> seconds;
  ASSERT_EQ(version.front(), 'v') << text;
  EXPECT_GE(seconds, 0.0) << text;
  // From the weights topic's history (transient local, depth 1; see
  // IdlTest.LateJoinerGetsTheLatestWeightsAtOnce): a version at least as new as the one that was
  // current when its predecessor died (train.csv's row k is written around policy vk's broadcast,
  // hence the - 1). How fast it comes is a benchmark figure, not asserted here: a 2 s bound
  // flaked on the 2-core CI machine.
  EXPECT_GE(std::stoi(version.substr(1)), rows_at_kill - 1)
      << "the restarted actor got old weights, not the latest:\n"
      << text;
  // Training goes on, with both actors again.
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= rows_at_kill + 20; }, 60s));
  ASSERT_TRUE(WaitFor([&] { return Column(run / "train.csv", "chunks").back() == 2; }, 30s));
  ASSERT_EQ(kill(c.pid, SIGINT), 0);
  EXPECT_EQ(Wait(c), 130) << Slurp(c.err);
}

TEST_F(DistTest, MalformedChunksAreRejectedAndCountedWhileTrainingGoesOn) {
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "1"}), "learner");
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= 2; }, 60s)) << Slurp(c.err);
  const std::string run_id = Slurp(run / "run_id").substr(0, 16);
  ASSERT_NO_FATAL_FAILURE(StartHostileWriter());
  // A well-formed chunk of the run's shapes, then spoiled three ways.
  actor::RolloutBuffer& b = hostile_buffer_;
  std::fill(b.log_probs.begin(), b.log_probs.end(), -2.0f);
  idl::TrajectoryChunk shape, nan, version;
  actor::ToChunk(b, {}, actor::ChunkMeta{500, run_id, 0, 0}, &shape);
  shape.actor_obs().resize(shape.actor_obs().size() - 1);
  actor::ToChunk(b, {}, actor::ChunkMeta{501, run_id, 0, 0}, &nan);
  nan.values()[1] = std::numeric_limits<float>::quiet_NaN();
  actor::ToChunk(b, {}, actor::ChunkMeta{502, run_id, 0, 0}, &version);
  version.schema_version(idl::kSchemaVersion + 41);
  const int64_t rows_before = CsvRows(run / "train.csv");
  for (auto* chunk : {&shape, &nan, &version}) ASSERT_TRUE(hostile_writer_->write(chunk));
  const fs::path log = run / "learner.log";
  ASSERT_TRUE(WaitFor(
      [&] {
        return locus::testing::CountOccurrences(Slurp(log), "rejected chunk from actor 50") >= 3;
      },
      30s))
      << Slurp(log);
  const std::string text = Slurp(log);
  EXPECT_THAT(text,
              HasSubstr("rejected chunk from actor 500 (seq 0, policy v0): shape: actor_obs has"));
  EXPECT_THAT(
      text,
      HasSubstr("rejected chunk from actor 501 (seq 0, policy v0): non_finite: values[1] = nan"));
  EXPECT_THAT(
      text,
      HasSubstr(
          "rejected chunk from actor 502 (seq 0, policy v0): schema_version: schema_version 42"));
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= rows_before + 5; }, 60s));
  // The learner status topic reports them too.
  auto status_topic = hostile_->Topic<idl::v2::LearnerStatusPubSubType>(idl::kLearnerStatusTopic);
  ASSERT_TRUE(status_topic.ok());
  auto status_reader = hostile_->Reader(*status_topic, dds::kStatusReaderProfile);
  ASSERT_TRUE(status_reader.ok());
  idl::v2::LearnerStatus status;
  ASSERT_TRUE(WaitFor(
      [&] {
        eprosima::fastdds::dds::SampleInfo info;
        while ((*status_reader)->take_next_sample(&status, &info) == ReturnCode_t::RETCODE_OK) {
        }
        // The actor's host comes with its heartbeats, which may follow its first chunks.
        return status.chunks_rejected() == 3 && status.actors().size() == 1 &&
               !status.actors()[0].host().empty();
      },
      30s))
      << status.chunks_rejected() << " rejected, " << status.actors().size() << " actors";
  EXPECT_EQ(status.run_id(), run_id);
  EXPECT_GT(status.update(), 0);
  EXPECT_EQ(status.live_actors(), 1u);
  // Schema 2: what a monitor shows. The hostile writers' ids were never live actors of the
  // run: they are counted in the run's rejects, not reported as actors.
  EXPECT_EQ(status.schema_version(), idl::kStatusSchemaVersion);
  EXPECT_EQ(status.state(), "training");
  EXPECT_FALSE(status.run().empty());
  EXPECT_FALSE(status.host().empty());
  EXPECT_GT(status.total_env_steps(), 0u);
  EXPECT_GT(status.sent_unix_ms(), 0);
  EXPECT_EQ(status.eval_success_by_scenario().size(), 3u);
  ASSERT_EQ(status.actors().size(), 1u);
  EXPECT_TRUE(status.actors()[0].live());
  EXPECT_GT(status.actors()[0].chunks_used(), 0u);
  EXPECT_EQ(status.actors()[0].chunks_rejected(), 0u);
  EXPECT_FALSE(status.actors()[0].host().empty());
  ASSERT_EQ(kill(c.pid, SIGINT), 0);
  EXPECT_EQ(Wait(c), 130) << Slurp(c.err);
  double rejected = 0;
  for (double v : Column(run / "train.csv", "rejected_chunks")) rejected += v;
  EXPECT_EQ(rejected, 3);
  EXPECT_THAT(Slurp(log), HasSubstr("rejected: schema_version 1, shape 1, non_finite 1"));
}

// The peak resident memory of process `pid` (VmHWM of /proc/PID/status), in bytes; -1 if gone.
int64_t PeakRss(pid_t pid) {
  std::istringstream in(Slurp(fmt::format("/proc/{}/status", pid)));
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmHWM:", 0) == 0) return std::stoll(line.substr(6)) * 1024;
  return -1;
}

// A writer that ignores every quota: as many 1 MiB chunks as it can write in 4 s (about 2 GB/s
// here), into the run's partition. The learner takes each chunk off the DDS reader as it
// arrives into a queue of at most 64 MiB for this run (the floor of the bound; its pending
// chunks hold at most a rollout's worth, a few KB here: docs/DISTRIBUTED.md, "The learner's
// memory"), so its peak memory grows by less than that, plus 64 MiB of the flooder's
// shared-memory segment that the learner maps and 64 MiB of slack for the allocator (seen:
// +115-137 MiB). Without the bound it grew by 2.1 GB. The honest actor's chunks still get
// through and training goes on.
TEST_F(DistTest, AFloodingWriterLeavesTheLearnersMemoryBoundedAndHonestActorsTraining) {
#if defined(__SANITIZE_ADDRESS__)
  // AddressSanitizer keeps freed memory in quarantine (256 MB by default) and adds shadow
  // memory: the learner gets a small quarantine, and the bound 128 MiB more.
  const std::string asan = std::getenv("ASAN_OPTIONS") ? std::getenv("ASAN_OPTIONS") : "";
  ::setenv("ASAN_OPTIONS", (asan + ":quarantine_size_mb=16").c_str(), 1);
  constexpr int64_t kSanitizerSlack = int64_t{128} << 20;
#else
  constexpr int64_t kSanitizerSlack = 0;
#endif
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "1"}), "learner");
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= 3; }, 60s)) << Slurp(c.err);
  const std::string run_id = Slurp(run / "run_id").substr(0, 16);
  ASSERT_NO_FATAL_FAILURE(StartHostileWriter());
  idl::TrajectoryChunk flood;
  actor::ToChunk(hostile_buffer_, {}, actor::ChunkMeta{900, run_id, 0, 0}, &flood);
  constexpr int64_t kChunkBytes = 1 << 20;
  flood.actor_obs().resize(kChunkBytes / sizeof(float), 0.5f);  // wrong shape: rejected
  const int64_t peak_before = PeakRss(c.pid);
  const int64_t rows_before = CsvRows(run / "train.csv");
  int64_t written = 0;
  for (const auto end = std::chrono::steady_clock::now() + 4s;
       std::chrono::steady_clock::now() < end; ++written) {
    flood.chunk_seq(static_cast<uint32_t>(written));
    hostile_writer_->write(&flood);
  }
  // Training goes on through the flood's aftermath, with the honest actor's chunks.
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= rows_before + 10; }, 60s))
      << Slurp(run / "learner.log");
  const int64_t growth = PeakRss(c.pid) - peak_before;
  std::cerr << "flood: " << written << " chunks of 1 MiB written; learner peak RSS "
            << peak_before / 1048576 << " MiB -> +" << growth / 1048576 << " MiB\n";
  EXPECT_GT(written, 64);
  EXPECT_LT(growth, (int64_t{64 + 64 + 64} << 20) + kSanitizerSlack)
      << written << " chunks written";
  EXPECT_EQ(Column(run / "train.csv", "chunks").back(), 1);
  ASSERT_EQ(kill(c.pid, SIGINT), 0);
  EXPECT_EQ(Wait(c), 130) << Slurp(c.err);
}

// Two runs on one domain: each learner's topics travel in its run's partition, so neither gets
// the other's chunks (they would be rejected, and counted, for their run id), and an actor told
// no --run refuses to guess between them and names both.
TEST_F(DistTest, TwoRunsOnOneDomainKeepToThemselvesAndAnActorWithoutRunNamesThem) {
  const fs::path alpha = dir_ / "alpha", beta = dir_ / "beta";
  children_.reserve(8);  // the references below stay valid
  Child& a = Start(Learner(alpha, {"--stop-after-updates", "3"}), "alpha");
  Child& b = Start(Learner(beta, {"--stop-after-updates", "3"}), "beta");
  for (const fs::path& run : {alpha, beta})
    ASSERT_TRUE(
        WaitFor([&] { return Slurp(run / "learner.log").find("run '") != std::string::npos; }, 60s))
        << Slurp(a.err) << Slurp(b.err);
  Child& lost = Start({actor_, "--domain", domain_, "--envs", "4"}, "lost");
  EXPECT_NE(Wait(lost, 60s), 0);
  EXPECT_THAT(Slurp(lost.err), HasSubstr("holds 2 runs (alpha, beta): choose one with --run"));
  Start({actor_, "--domain", domain_, "--run", "alpha", "--actor-id", "1", "--envs", "4"},
        "actor_alpha");
  Start({actor_, "--domain", domain_, "--run", "beta", "--actor-id", "2", "--envs", "4"},
        "actor_beta");
  EXPECT_EQ(Wait(a, 120s), 0) << Slurp(a.err);
  EXPECT_EQ(Wait(b, 120s), 0) << Slurp(b.err);
  const std::string la = Slurp(alpha / "learner.log"), lb = Slurp(beta / "learner.log");
  EXPECT_THAT(la, HasSubstr("chunks used per actor: actor 1: 3;"));
  EXPECT_THAT(lb, HasSubstr("chunks used per actor: actor 2: 3;"));
  EXPECT_THAT(la, HasSubstr("rejected: none"));
  EXPECT_THAT(lb, HasSubstr("rejected: none"));
}

TEST_F(DistTest, ActorsOfAnotherRunOnTheDomainDoNotCountAsLive) {
  // Sync mode with the default 60 s patience: were the foreign actor counted as live, every
  // update would wait for a chunk from it that never comes, and the 30 s deadline below fails.
  const fs::path run = dir_ / "run";
  Child& c = Start(Learner(run, {"--spawn-actors", "1"}), "learner");
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= 1; }, 60s)) << Slurp(c.err);
  // In the run's partition (another run's actors never get there), with another run id.
  dds::TransportOptions opt;
  opt.domain = TestDomain();
  opt.run = "run";
  auto participant = dds::Participant::Create(opt);
  ASSERT_TRUE(participant.ok()) << participant.status().ToString();
  auto writer = (*participant)
                    ->WriterOn<idl::v2::ActorHeartbeatPubSubType>(idl::kActorStatusTopic,
                                                                  dds::kHeartbeatWriterProfile);
  ASSERT_TRUE(writer.ok()) << writer.status().ToString();
  ASSERT_TRUE(dds::WaitUntil([&] { return dds::MatchedReaders(*writer) > 0; }, 20s));
  idl::v2::ActorHeartbeat hb;
  hb.actor_id(900);
  hb.schema_version(idl::kStatusSchemaVersion);
  hb.run_id("another-learners-run");
  hb.policy_version(3);
  hb.envs(2);
  hb.pid(1);
  const int64_t rows_before = CsvRows(run / "train.csv");
  // Heartbeats every 20 ms (the waits' poll period) until the learner has seen one and ignored
  // it, and the run has made 4 more updates meanwhile (a tiny update takes a few ms: it may make
  // them before the first heartbeat is taken).
  const std::string ignored = "ignoring actor 900 (pid 1): it follows run 'another-learners-run'";
  ASSERT_TRUE(WaitFor(
      [&] {
        EXPECT_TRUE((*writer)->write(&hb));
        return CsvRows(run / "train.csv") >= rows_before + 4 &&
               Slurp(run / "learner.log").find(ignored) != std::string::npos;
      },
      30s))
      << Slurp(run / "learner.log");
  const int64_t rows_seen = CsvRows(run / "train.csv");
  // ... and goes on at its pace with the foreign heartbeats still coming.
  ASSERT_TRUE(WaitFor(
      [&] {
        EXPECT_TRUE((*writer)->write(&hb));
        return CsvRows(run / "train.csv") >= rows_seen + 4;
      },
      30s))
      << Slurp(run / "learner.log");
  for (double v : Column(run / "train.csv", "actors")) EXPECT_EQ(v, 1);
  ASSERT_EQ(kill(c.pid, SIGINT), 0);
  EXPECT_EQ(Wait(c), 130) << Slurp(c.err);
}

TEST_F(DistTest, ActorsIgnoreInvalidWeightsAndKeepTheirPolicy) {
  // The test is the only weights writer here (no learner), so nothing races its samples.
  // The actor has no --run: it joins the domain's only run, the test's.
  Child& actor = Start({actor_, "--domain", domain_, "--actor-id", "7", "--envs", "1"}, "actor");
  dds::TransportOptions opt;
  opt.domain = TestDomain();
  opt.run = "weights-test";
  auto participant = dds::Participant::Create(opt);
  ASSERT_TRUE(participant.ok());
  auto writer =
      (*participant)
          ->WriterOn<idl::WeightsPubSubType>(idl::kWeightsTopic, dds::kWeightsWriterProfile);
  auto beats = (*participant)
                   ->ReaderOn<idl::v2::ActorHeartbeatPubSubType>(idl::kActorStatusTopic,
                                                                 dds::kHeartbeatReaderProfile);
  ASSERT_TRUE(writer.ok() && beats.ok());
  ASSERT_TRUE(dds::WaitUntil([&] { return dds::MatchedReaders(*writer) > 0; }, 20s));
  auto weights = [&](int64_t version) {
    config::LocusConfig config = TinyConfig();
    nn::ModelBundle bundle = actor::NewModelBundle(config, nullptr);
    bundle.policy_version = version;
    model::ModelFile file = bundle.ToFile();
    *file.mutable_config() = config;
    const std::string bytes = nn::SerializeModelFile(file);
    idl::Weights w;
    w.schema_version(idl::kSchemaVersion);
    w.run_id("run-x");
    w.policy_version(version);
    w.model().assign(bytes.begin(), bytes.end());
    return w;
  };
  // The actor's policy version, from its heartbeats.
  auto version_is = [&](int64_t v) {
    return WaitFor(
        [&] {
          idl::v2::ActorHeartbeat hb;
          eprosima::fastdds::dds::SampleInfo info;
          bool seen = false;
          while ((*beats)->take_next_sample(&hb, &info) == ReturnCode_t::RETCODE_OK)
            if (info.valid_data && hb.actor_id() == 7) seen = hb.policy_version() == v;
          return seen;
        },
        30s);
  };
  idl::Weights v1 = weights(1);
  ASSERT_TRUE((*writer)->write(&v1));
  ASSERT_TRUE(version_is(1)) << Slurp(actor.err);
  idl::Weights garbage;
  garbage.schema_version(idl::kSchemaVersion);
  garbage.run_id("evil");
  garbage.policy_version(1 << 30);
  garbage.model().assign(5000, 0x5A);
  ASSERT_TRUE((*writer)->write(&garbage));
  ASSERT_TRUE(WaitFor(
      [&] { return locus::testing::CountOccurrences(Slurp(actor.err), "ignoring weights") >= 1; },
      30s))
      << Slurp(actor.err);
  EXPECT_THAT(Slurp(actor.err), HasSubstr("of run 'evil'"));
  idl::Weights future = v1;
  future.schema_version(idl::kSchemaVersion + 9);
  future.policy_version(5);
  ASSERT_TRUE((*writer)->write(&future));
  ASSERT_TRUE(WaitFor(
      [&] { return locus::testing::CountOccurrences(Slurp(actor.err), "ignoring weights") >= 2; },
      30s))
      << Slurp(actor.err);
  EXPECT_THAT(Slurp(actor.err), HasSubstr("schema_version 10"));
  EXPECT_TRUE(version_is(1)) << "the actor dropped its policy";
  // Valid weights are still taken.
  idl::Weights v2 = weights(2);
  ASSERT_TRUE((*writer)->write(&v2));
  EXPECT_TRUE(version_is(2)) << Slurp(actor.err);
  ASSERT_EQ(kill(actor.pid, SIGTERM), 0);
  EXPECT_EQ(Wait(actor, 30s), 0) << Slurp(actor.err);
}

TEST_F(DistTest, RestartedLearnerResumesAndItsActorsCarryOn) {
  const fs::path run = dir_ / "run";
  for (int i = 0; i < 2; ++i)
    Start({actor_, "--domain", domain_, "--actor-id", std::to_string(i), "--envs", "2"},
          "actor" + std::to_string(i));
  Child& first =
      Start(Learner(run, {"--stop-after-updates", "3", "--min-actors", "2"}), "learner1");
  ASSERT_EQ(Wait(first), 0) << Slurp(first.err);
  ASSERT_EQ(CsvRows(run / "train.csv"), 3);
  Child& second = Start({learner_, "--resume", run.string(), "--domain", domain_,
                         "--stop-after-updates", "6", "--min-actors", "2"},
                        "learner2");
  ASSERT_EQ(Wait(second), 0) << Slurp(second.err);
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("resuming"));
  ASSERT_EQ(CsvRows(run / "train.csv"), 6);
  const std::vector<double> chunks = Column(run / "train.csv", "chunks");
  // Both actors delivered to both learners, every update. (The first update after the restart
  // may also use a chunk of the same version that an actor finished for the stopped learner:
  // the resumed learner publishes the same weights under that version.)
  for (size_t i = 0; i < chunks.size(); ++i) EXPECT_GE(chunks[i], 2) << "update " << i + 1;
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log.substr(log.rfind("chunks used per actor")), HasSubstr("actor 0: "));
  EXPECT_THAT(log.substr(log.rfind("chunks used per actor")), HasSubstr("actor 1: "));
  for (int i = 0; i < 2; ++i) {
    Child& a = children_[i];
    ASSERT_EQ(kill(a.pid, SIGTERM), 0);
    EXPECT_EQ(Wait(a, 30s), 0) << Slurp(a.err);
    EXPECT_THAT(Slurp(a.err), Not(HasSubstr("error")));
  }
}

// A learner killed with SIGKILL had published versions past its newest checkpoint; the learner
// that resumes the run skips past them, so no version number names two sets of weights and none
// of the dead versions' chunks can be used (sync: only the current version's are).
TEST_F(DistTest, KilledLearnerIsResumedWithoutReusingAVersionNumber) {
  const fs::path run = dir_ / "run";
  for (int i = 0; i < 2; ++i)
    Start({actor_, "--domain", domain_, "--actor-id", std::to_string(i), "--envs", "2"},
          "actor" + std::to_string(i));
  Child& first =
      Start(Learner(run, {"--stop-after-updates", "2", "--min-actors", "2"}), "learner1");
  ASSERT_EQ(Wait(first), 0) << Slurp(first.err);
  // The second learner checkpoints no more (the newest checkpoint stays update 2) and is killed
  // once it has published a few versions.
  std::string text = Slurp(config_);
  text.replace(text.find("checkpoint_every_updates: 1"), 27, "checkpoint_every_updates: 1000");
  const std::string rare = (dir_ / "rare.textproto").string();
  ASSERT_TRUE(WriteFileAtomic(rare, text).ok());
  Child& second = Start({learner_, "--resume", run.string(), "--config", rare, "--domain", domain_,
                         "--min-actors", "2"},
                        "learner2");
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= 5; }, 120s)) << Slurp(second.err);
  ASSERT_EQ(kill(second.pid, SIGKILL), 0);
  Wait(second, 10s);
  // What the dead learner published: every version it put on the wire is in versions.csv.
  const std::vector<double> dead_versions = Column(run / "versions.csv", "policy_version");
  ASSERT_FALSE(dead_versions.empty());
  const int64_t dead = static_cast<int64_t>(dead_versions.back());
  ASSERT_GE(dead, 5);
  Child& third = Start({learner_, "--resume", run.string(), "--domain", domain_,
                        "--stop-after-updates", "5", "--min-actors", "2"},
                       "learner3");
  ASSERT_EQ(Wait(third), 0) << Slurp(third.err) << "\nactor 0:\n"
                            << Slurp(children_[0].err) << "\nactor 1:\n"
                            << Slurp(children_[1].err);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(log, HasSubstr(fmt::format("versions up to v{} were published after checkpoint v2: "
                                         "the next update is v{}",
                                         dead, dead + 1)));
  // Updates 3-5 of the resumed run are versions past the dead learner's.
  const std::vector<double> versions = Column(run / "train.csv", "policy_version");
  ASSERT_EQ(versions.size(), 5u);
  EXPECT_EQ(versions[1], 2);
  for (size_t i = 2; i < versions.size(); ++i)
    EXPECT_EQ(versions[i], static_cast<double>(dead + static_cast<int64_t>(i) - 1));
  // No version number was published with two different sets of weights.
  std::map<std::string, std::string> hash_of;
  std::istringstream in(Slurp(run / "versions.csv"));
  std::string line;
  std::getline(in, line);
  int rows = 0;
  while (std::getline(in, line)) {
    const size_t comma = line.find(',');
    ASSERT_NE(comma, std::string::npos) << line;
    const auto [it, inserted] = hash_of.emplace(line.substr(0, comma), line.substr(comma + 1));
    EXPECT_EQ(it->second, line.substr(comma + 1)) << "version " << it->first;
    ++rows;
  }
  // v2 three times (the first learner's last, each resumed learner's first), the rest once.
  EXPECT_EQ(rows, static_cast<int>(hash_of.size()) + 2);
  EXPECT_TRUE(hash_of.count(std::to_string(dead + 3)));
}

}  // namespace
}  // namespace locus::learner
