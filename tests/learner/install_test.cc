// The installed programs (`cmake --install` into a fresh prefix, as the .deb lays them out) run
// from the installed files alone: locus-eval on an installed config, a short serial training,
// and the distributed learner with a spawned actor, which finds the installed DDS profiles and
// the installed locus-actor rather than the source and build trees', and the installed model
// reader (scripts/locus_model.py) on the installed team. The .deb itself, installed by apt into a
// fresh Debian 12 root, is CleanRootTest's (tests/install).
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/file_util.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"
#include "tests/test_domain.h"

namespace locus::learner {
namespace {

using namespace locus::testing;  // NOLINT: Child, Spawn, Wait, Slurp, CsvRows
using ::testing::HasSubstr;

TEST(InstallTest, InstalledProgramsRunFromTheInstalledFiles) {
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("locus_install_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path prefix = dir / "usr";
  Child install = Spawn({LOCUS_CMAKE, "--install", LOCUS_BINARY_DIR, "--prefix", prefix.string()},
                        dir, "install");
  ASSERT_EQ(Wait(install, std::chrono::seconds(120)), 0) << Slurp(install.err);
  for (const char* file :
       {"bin/locus-learner", "bin/locus-actor", "bin/locus-agent", "bin/locus-eval",
        "bin/locus-report", "share/locus/dds/locus_profiles.xml",
        "share/locus/configs/quick.textproto", "share/locus/configs/default.textproto",
        "share/locus/configs/paper.textproto", "share/locus/scripts/make-certs.sh",
        "share/locus/proto/common/proto/model.proto", "share/locus/idl/locus.idl"})
    EXPECT_TRUE(fs::exists(prefix / file)) << file;

  // locus-eval on an installed config.
  Child eval = Spawn(
      {(prefix / "bin/locus-eval").string(), "--config",
       (prefix / "share/locus/configs/quick.textproto").string(), "--episodes", "3", "--json"},
      dir, "eval");
  ASSERT_EQ(Wait(eval), 0) << Slurp(eval.err);
  EXPECT_EQ(nlohmann::json::parse(Slurp(eval.out))["episodes"].get<int>(), 3);

  // A short serial training, then a distributed one with one spawned actor, neither told where
  // the profiles or the actor are.
  const std::string config = (dir / "tiny.textproto").string();
  ASSERT_TRUE(WriteFileAtomic(config, kTinyConfigText).ok());
  Child serial = Spawn({(prefix / "bin/locus-learner").string(), "--serial", "--config", config,
                        "--out", (dir / "serial").string(), "--stop-after-updates", "2"},
                       dir, "serial");
  ASSERT_EQ(Wait(serial), 0) << Slurp(serial.err);
  EXPECT_EQ(CsvRows(dir / "serial" / "train.csv"), 2);
  ::unsetenv("LOCUS_DDS_PROFILES");
  const fs::path run = dir / "dist";
  Child dist = Spawn({(prefix / "bin/locus-learner").string(), "--config", config, "--out",
                      run.string(), "--domain", std::to_string(TestDomain()), "--spawn-actors", "1",
                      "--stop-after-updates", "2"},
                     dir, "dist");
  ASSERT_EQ(Wait(dist), 0) << Slurp(dist.err);
  EXPECT_EQ(CsvRows(run / "train.csv"), 2);
  const std::string log = Slurp(run / "learner.log");
  EXPECT_THAT(
      log, HasSubstr("DDS profiles: " + (prefix / "share/locus/dds/locus_profiles.xml").string()));
  EXPECT_THAT(Slurp(run / "actors" / "actor-0.log"), HasSubstr("got weights"));

  // The installed model reader finds the installed .proto files (PREFIX/share/locus/proto) and
  // reads the installed team. It needs python3 with numpy and protobuf, and protoc, which the
  // test command installs (PythonReaderTest checks what it computes).
  Child probe = Spawn(
      {"/bin/sh", "-c", "/usr/bin/python3 -c 'import numpy, google.protobuf' && command -v protoc"},
      dir, "reader_probe");
  if (Wait(probe) == 0) {
    Child info =
        Spawn({"/usr/bin/python3", (prefix / "share/locus/scripts/locus_model.py").string(), "info",
               "--model", (prefix / "share/locus/models/default/policy.pb").string()},
              dir, "reader");
    ASSERT_EQ(Wait(info), 0) << Slurp(info.err);
    const auto networks = nlohmann::json::parse(Slurp(info.out))["networks"];
    EXPECT_TRUE(networks.contains("actor")) << networks.dump();
  } else if (std::getenv("CI") != nullptr) {
    ADD_FAILURE() << "python3-numpy, python3-protobuf or protoc is missing (CI must run this): "
                  << Slurp(probe.err);
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace locus::learner
