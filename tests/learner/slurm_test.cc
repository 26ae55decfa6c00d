// deploy/slurm/train.sbatch, in both its layouts (serial learner ranks; the learner, actor tasks
// and a discovery server), on a real one-node Slurm (Debian's slurm-wlm and munge), started
// here as root with a config of its own (loopback addresses, ports of this process, state in a
// temporary directory) and stopped at the end whatever the outcome. Skipped, with the reason,
// without root, Slurm, munge or MPI.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/file_util.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

namespace locus::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using namespace locus::testing;  // NOLINT: WaitFor, CsvRows, Slurp

// The standard output of `command` (stderr joined), and its exit status.
std::pair<std::string, int> Shell(const std::string& command) {
  std::string out;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return {"popen failed", -1};
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, pipe)) > 0) out.append(buf, n);
  const int status = pclose(pipe);
  return {out, WIFEXITED(status) ? WEXITSTATUS(status) : -1};
}

bool Have(const std::string& program) { return Shell("command -v " + program).second == 0; }

class SlurmTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (geteuid() != 0) GTEST_SKIP() << "needs root to start slurmctld, slurmd and munged";
    for (const char* p : {"slurmctld", "slurmd", "munged", "sbatch", "scontrol", "sinfo"})
      if (!Have(p)) GTEST_SKIP() << p << " is missing (apt-get install slurm-wlm munge)";
    if (std::string(LOCUS_MPIEXEC).empty()) GTEST_SKIP() << "built without MPI (LOCUS_MPI=OFF)";
    if (!fs::exists("/etc/munge/munge.key")) GTEST_SKIP() << "no /etc/munge/munge.key";
    dir_ = fs::path(::testing::TempDir()) / fmt::format("locus_slurm_{}", getpid());
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "state");
    fs::create_directories(dir_ / "spool");
    const std::string name = Shell("hostname -s").first;
    const std::string host = name.substr(0, name.find('\n'));
    const int port = 20000 + 2 * (getpid() % 5000);
    const std::string d = dir_.string();
    conf_ = dir_ / "slurm.conf";
    std::ofstream(conf_) << fmt::format(
        "ClusterName=locustest\nSlurmctldHost={0}(127.0.0.1)\nSlurmctldPort={1}\n"
        "SlurmdPort={2}\nAuthType=auth/munge\nAuthInfo=socket={3}/munge.socket\n"
        "CredType=cred/munge\nSlurmUser=root\nSlurmdUser=root\nStateSaveLocation={3}/state\n"
        "SlurmdSpoolDir={3}/spool\nSlurmctldPidFile={3}/slurmctld.pid\n"
        "SlurmdPidFile={3}/slurmd.pid\nSlurmctldLogFile={3}/slurmctld.log\n"
        "SlurmdLogFile={3}/slurmd.log\nProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n"
        "JobAcctGatherType=jobacct_gather/none\nSwitchType=switch/none\nMpiDefault=none\n"
        "SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\nReturnToService=2\n"
        // The scheduler looks at pending jobs every second (default: every minute).
        "SchedulerParameters=sched_interval=1\n"
        // 4 CPUs whatever the machine has (a job of 2 learner ranks and an actor takes 3 tasks).
        "SlurmdParameters=config_overrides\n"
        "NodeName={0} NodeAddr=127.0.0.1 CPUs=4 RealMemory=1000 State=UNKNOWN\n"
        "PartitionName=test Nodes={0} Default=YES MaxTime=INFINITE State=UP\n",
        host, port, port + 1, d);
    setenv("SLURM_CONF", conf_.c_str(), 1);
    started_ = true;
    auto [munge_out, munge_rc] = Shell(fmt::format(
        "munged --socket={0}/munge.socket --key-file=/etc/munge/munge.key "
        "--pid-file={0}/munged.pid --log-file={0}/munged.log --seed-file={0}/munge.seed -f",
        d));
    ASSERT_EQ(munge_rc, 0) << munge_out;
    auto [ctld_out, ctld_rc] = Shell(fmt::format("slurmctld -f {}", conf_.string()));
    ASSERT_EQ(ctld_rc, 0) << ctld_out;
    auto [d_out, d_rc] = Shell(fmt::format("slurmd -f {}", conf_.string()));
    ASSERT_EQ(d_rc, 0) << d_out;
    ASSERT_TRUE(WaitFor([] { return Shell("sinfo -h -o %t").first.find("idle") == 0; },
                        std::chrono::seconds(60)))
        << Shell("sinfo").first << Slurp(dir_ / "slurmctld.log") << Slurp(dir_ / "slurmd.log");
  }
  void TearDown() override {
    if (!started_) return;
    for (const char* pid_file : {"slurmd.pid", "slurmctld.pid", "munged.pid"}) {
      const std::string text = Slurp(dir_ / pid_file);
      const int pid = std::atoi(text.c_str());
      if (pid > 0) {
        kill(pid, SIGTERM);
        WaitFor([&] { return kill(pid, 0) != 0; }, std::chrono::seconds(20));
        if (kill(pid, 0) == 0) kill(pid, SIGKILL);
      }
    }
    // Ranks of a job that the daemons left behind.
    Shell(fmt::format("pkill -f -- '--out {}/r'", dir_.string()));
    unsetenv("SLURM_CONF");
    // What a test passed to its jobs (sbatch --export=ALL) must not reach the next test's.
    for (const char* name : {"LOCUS_RUN_DIR", "LOCUS_CONFIG", "LOCUS_LEARNER", "LOCUS_MPIRUN_ARGS",
                             "LOCUS_ACTOR", "LOCUS_ACTORS", "LOCUS_ACTOR_ARGS", "LOCUS_DISCOVERY",
                             "LOCUS_DOMAIN", "LOCUS_LEARNER_RANKS"})
      unsetenv(name);
    fs::remove_all(dir_);
  }
  std::string JobState(const std::string& job) {
    const std::string out = Shell("scontrol show job " + job).first;
    const size_t at = out.find("JobState=");
    return at == std::string::npos ? out : out.substr(at + 9, out.find(' ', at) - at - 9);
  }
  // Submits deploy/slurm/train.sbatch with `tasks` tasks and its output in DIR/OUT; the job id
  // (empty, with a failure, when sbatch refused it).
  std::string Submit(int tasks, const std::string& out) {
    auto [submitted, rc] = Shell(fmt::format(
        "sbatch --parsable --ntasks={0} -o {1}/{2} --export=ALL {3}/deploy/slurm/train.sbatch",
        tasks, dir_.string(), out, LOCUS_SOURCE_DIR));
    EXPECT_EQ(rc, 0) << submitted;
    return rc == 0 ? submitted.substr(0, submitted.find_first_of(";\n")) : std::string();
  }
  fs::path dir_, conf_;
  bool started_ = false;
};

TEST_F(SlurmTest, JobTrainsCheckpointsOnTheTimeLimitSignalRequeuesAndTheSameScriptResumes) {
  std::string text = kTinyConfigText;
  text.replace(text.find("total_env_steps: 192"), 20, "total_env_steps: 100000000");
  const fs::path config = dir_ / "tiny.textproto";
  ASSERT_TRUE(WriteFileAtomic(config.string(), text).ok());
  const fs::path run = dir_ / "run";
  // The job's environment is this process's (sbatch --export=ALL; values with commas cannot go
  // in the --export list). Shared memory and loopback only.
  setenv("LOCUS_RUN_DIR", run.c_str(), 1);
  setenv("LOCUS_CONFIG", config.c_str(), 1);
  setenv("LOCUS_LEARNER", LOCUS_LEARNER_BIN, 1);
  // Each fsync of the ranks takes 350 ms (tests/learner/slow_fsync.cc), as on a busy shared file
  // system: the last checkpoint and policy (4 fsyncs) then take 1.4 s, longer than the second
  // mpirun gives its ranks after a SIGTERM before it kills them.
  setenv("LOCUS_MPIRUN_ARGS",
         "--oversubscribe --mca btl self,vader --mca oob_tcp_if_include lo "
         "-x ASAN_OPTIONS=detect_leaks=0:new_delete_type_mismatch=0:verify_asan_link_order=0 "
         "-x LD_PRELOAD=" LOCUS_SLOW_FSYNC_LIB " -x LOCUS_SLOW_FSYNC_MS=350",
         1);
  const std::string job = Submit(2, "job.out");
  ASSERT_FALSE(job.empty());
  // The job trains; then the time-limit signal (what --signal=B:TERM@300 sends).
  ASSERT_TRUE(WaitFor([&] { return CsvRows(run / "train.csv") >= 3; }, std::chrono::seconds(180)))
      << Slurp(dir_ / "job.out") << Slurp(dir_ / "slurmd.log");
  auto [signalled, src] = Shell("scancel --signal=TERM --batch " + job);
  ASSERT_EQ(src, 0) << signalled;
  // The script passes it on, the ranks checkpoint, the job requeues itself.
  ASSERT_TRUE(WaitFor(
      [&] {
        return Shell("scontrol show job " + job).first.find("Restarts=1") != std::string::npos;
      },
      std::chrono::seconds(120)))
      << Slurp(dir_ / "job.out");
  const int64_t rows = CsvRows(run / "train.csv");
  EXPECT_GE(rows, 3);
  EXPECT_THAT(Slurp(dir_ / "job.out"), HasSubstr("the learner checkpoints and stops"));
  // The ranks had the time to save the last complete update (not killed half-way).
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("stopped after update"))
      << Slurp(dir_ / "job.out");
  // The requeued job would run the same command, and `--out` resumes. Slurm holds a requeued
  // job back for two minutes (it has revoked the job's credentials), so the test cancels it and
  // submits the same script again, which is what the requeue runs. Its config now ends the run
  // 5 updates on (a resume may change train).
  ASSERT_TRUE(WaitFor([&] { return JobState(job) == "PENDING"; }, std::chrono::seconds(60)))
      << JobState(job) << "\n"
      << Slurp(dir_ / "slurmctld.log");
  ASSERT_EQ(Shell("scancel " + job).second, 0);
  text.replace(text.find("total_env_steps: 100000000"), 26,
               fmt::format("total_env_steps: {}", (rows + 5) * 48));
  ASSERT_TRUE(WriteFileAtomic(config.string(), text).ok());
  const std::string job2 = Submit(2, "job2.out");
  ASSERT_FALSE(job2.empty());
  ASSERT_TRUE(WaitFor([&] { return JobState(job2) == "COMPLETED"; }, std::chrono::seconds(180)))
      << JobState(job2) << "\n"
      << Slurp(dir_ / "job2.out") << Slurp(dir_ / "slurmctld.log") << Slurp(run / "learner.log");
  EXPECT_THAT(Slurp(dir_ / "job.out"), HasSubstr("requeueing job " + job));
  EXPECT_THAT(Slurp(dir_ / "job2.out"), HasSubstr("the run is done"));
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("resuming"));
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("data-parallel learner: MPI"));
  EXPECT_EQ(CsvRows(run / "train.csv"), rows + 5);
  EXPECT_TRUE(fs::exists(run / "policy.pb"));
  EXPECT_FALSE(fs::is_empty(run / "checkpoints"));
}

// LOCUS_ACTORS=1: the job runs a discovery server and the learner in its batch step and an actor
// task as a job step, over UDP on loopback; the run trains to its end, and the job then stops
// the actor and the server and completes.
TEST_F(SlurmTest, LearnerAndActorTasksTrainTheRunOverUdpAndTheJobStopsItsActorsAtTheEnd) {
  const fs::path config = dir_ / "tiny.textproto";
  ASSERT_TRUE(WriteFileAtomic(config.string(), kTinyConfigText).ok());  // 192 env steps
  const fs::path run = dir_ / "run";
  const std::string domain = std::to_string(TestDomain());
  const std::string server = fmt::format("127.0.0.1:{}", 30000 + getpid() % 2500);
  setenv("LOCUS_RUN_DIR", run.c_str(), 1);
  setenv("LOCUS_CONFIG", config.c_str(), 1);
  setenv("LOCUS_LEARNER", LOCUS_LEARNER_BIN, 1);
  setenv("LOCUS_ACTOR", LOCUS_ACTOR_BIN, 1);
  setenv("LOCUS_ACTORS", "1", 1);
  setenv("LOCUS_ACTOR_ARGS", "--envs 2", 1);
  setenv("LOCUS_DISCOVERY", server.c_str(), 1);
  setenv("LOCUS_DOMAIN", domain.c_str(), 1);
  // One task too few is refused before anything starts.
  const std::string refused_job = Submit(1, "refused.out");
  ASSERT_FALSE(refused_job.empty());
  ASSERT_TRUE(WaitFor([&] { return JobState(refused_job) == "FAILED"; }, std::chrono::seconds(60)))
      << JobState(refused_job) << Slurp(dir_ / "refused.out");
  EXPECT_THAT(Slurp(dir_ / "refused.out"), HasSubstr("LOCUS_ACTORS=1 needs 2 tasks"));

  const std::string job = Submit(2, "job.out");
  ASSERT_FALSE(job.empty());
  ASSERT_TRUE(WaitFor([&] { return JobState(job) == "COMPLETED"; }, std::chrono::seconds(240)))
      << JobState(job) << "\n"
      << Slurp(dir_ / "job.out") << Slurp(fs::path(run.string() + ".actor-0.log"))
      << Slurp(run / "learner.log") << Slurp(dir_ / "slurmd.log");
  const std::string out = Slurp(dir_ / "job.out");
  EXPECT_THAT(out, HasSubstr("1 actor tasks, discovery server " + server));
  EXPECT_THAT(out, HasSubstr("the run is done"));
  EXPECT_GE(CsvRows(run / "train.csv"), 4);
  EXPECT_TRUE(fs::exists(run / "policy.pb"));
  EXPECT_FALSE(fs::is_empty(run / "checkpoints"));
  EXPECT_THAT(Slurp(run / "learner.log"), HasSubstr("chunks used per actor"));
  EXPECT_THAT(Slurp(fs::path(run.string() + ".actor-0.log")), HasSubstr("got weights"));
  // Nothing of the job is left: no actor of its domain, no server on its port.
  // (The brackets keep the pattern from matching the shell that runs pgrep.)
  EXPECT_NE(Shell("pgrep -f -- '--domai[n] " + domain + "'").second, 0);
  EXPECT_NE(Shell("pgrep -f -- 'fast-discovery-serve[r] -i 0 -l 127.0.0.1 -p " +
                  server.substr(server.find(':') + 1) + "'")
                .second,
            0);

  // LOCUS_LEARNER_RANKS=2: the learner is two data-parallel ranks on the node (mpirun in the
  // batch step; rank 0 hears the actor and shares every update out), beside the actor task.
  const fs::path ranked = dir_ / "ranked";
  setenv("LOCUS_RUN_DIR", ranked.c_str(), 1);
  setenv("LOCUS_LEARNER_RANKS", "2", 1);
  setenv("LOCUS_MPIRUN_ARGS",
         "--oversubscribe --mca btl self,vader --mca oob_tcp_if_include lo "
         "-x ASAN_OPTIONS=detect_leaks=0:new_delete_type_mismatch=0:verify_asan_link_order=0",
         1);
  const std::string few = Submit(2, "few.out");
  ASSERT_FALSE(few.empty());
  ASSERT_TRUE(WaitFor([&] { return JobState(few) == "FAILED"; }, std::chrono::seconds(60)))
      << JobState(few) << Slurp(dir_ / "few.out");
  EXPECT_THAT(Slurp(dir_ / "few.out"), HasSubstr("LOCUS_ACTORS=1 needs 3 tasks"));
  const std::string job2 = Submit(3, "ranked.out");
  ASSERT_FALSE(job2.empty());
  ASSERT_TRUE(WaitFor([&] { return JobState(job2) == "COMPLETED"; }, std::chrono::seconds(240)))
      << JobState(job2) << "\n"
      << Slurp(dir_ / "ranked.out") << Slurp(fs::path(ranked.string() + ".actor-0.log"))
      << Slurp(ranked / "learner.log") << Slurp(dir_ / "slurmd.log");
  const std::string out2 = Slurp(dir_ / "ranked.out");
  EXPECT_THAT(out2, HasSubstr("learner (2 ranks), 1 actor tasks"));
  EXPECT_THAT(out2, HasSubstr("the run is done"));
  EXPECT_GE(CsvRows(ranked / "train.csv"), 4);
  EXPECT_TRUE(fs::exists(ranked / "policy.pb"));
  EXPECT_THAT(Slurp(ranked / "learner.log"), HasSubstr("2 ranks; rank 0 takes the actors' chunks"));
  EXPECT_THAT(Slurp(ranked / "learner.log"), HasSubstr("chunks used per actor: actor "));
  EXPECT_THAT(Slurp(ranked / "learner.log"), HasSubstr("rejected: none"));
}

}  // namespace
}  // namespace locus::learner
