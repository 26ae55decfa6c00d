// The Python module `locus` from a fresh /usr/bin/python3, where users get it: the build tree's
// python/ folder, and an install (`cmake --install`, the .deb's layout) with nothing of the build
// or source trees on its path. Each case runs one class of deploy/python/tests/test_locus.py
// (numpy only) with unittest, which compares the module's episodes and decisions with the
// locus-eval it is given; the case fails with the interpreter's output if any of them fails.
#include <unistd.h>

#include <filesystem>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/process_util.h"

namespace locus::python {
namespace {

using namespace locus::testing;  // NOLINT: Child, Spawn, Wait, Slurp
using ::testing::HasSubstr;

constexpr const char* kPython = "/usr/bin/python3";

// Runs the unittest `name` (a class or class.method of test_locus.py) with `pythonpath`, `eval`
// and `model`, from `dir` as its working directory; returns its exit status and its output.
int RunPythonTests(const fs::path& dir, const std::string& name, const std::string& pythonpath,
                   const std::string& eval, const std::string& model, std::string* output) {
  ::setenv("PYTHONPATH", pythonpath.c_str(), 1);
  ::setenv("LOCUS_SOURCE_DIR", LOCUS_SOURCE_DIR, 1);
  ::setenv("LOCUS_EVAL", eval.c_str(), 1);
  ::setenv("LOCUS_MODEL", model.c_str(), 1);
  const fs::path tests = fs::path(LOCUS_SOURCE_DIR) / "deploy/python/tests";
  ::setenv("LOCUS_PYTHON_TESTS", tests.c_str(), 1);
  Child c = Spawn({kPython, "-s", "-P", "-c",
                   "import sys, os, unittest; sys.path.insert(0, os.environ['LOCUS_PYTHON_TESTS']);"
                   "import locus; print('locus from', locus.__file__);"
                   "r = unittest.main(module='test_locus', argv=['test_locus', '-v', '" +
                       name + "'], exit=False).result; sys.exit(0 if r.wasSuccessful() else 1)"},
                  dir, "python");
  const int rc = Wait(c, std::chrono::seconds(300));
  *output = Slurp(c.out) + Slurp(c.err);
  return rc;
}

fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / (name + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

class PythonModuleTest : public ::testing::TestWithParam<std::string> {};

TEST_P(PythonModuleTest, FromTheBuildTree) {
  const fs::path dir = FreshDir("locus_python_");
  std::string output;
  const fs::path package = fs::path(LOCUS_BINARY_DIR) / "python";
  ASSERT_EQ(RunPythonTests(dir, GetParam(), package.string(), LOCUS_EVAL_BIN,
                           std::string(LOCUS_SOURCE_DIR) + "/models/default/policy.pb", &output),
            0)
      << output;
  EXPECT_THAT(output, HasSubstr("locus from " + (package / "locus/__init__.py").string()));
  EXPECT_THAT(output, HasSubstr("OK"));
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Classes, PythonModuleTest,
                         ::testing::Values("VectorEnvTest", "SameBitsAsCppTest", "ErrorsTest",
                                           "ParallelEnvTest"));

// The installed package: its module, its locus-eval and its shipped model, and no build tree.
TEST(PythonInstallTest, InstalledPackageImportsAndPlaysAsItsLocusEval) {
  const fs::path dir = FreshDir("locus_python_install_");
  const fs::path prefix = dir / "usr";
  Child install = Spawn({LOCUS_CMAKE, "--install", LOCUS_BINARY_DIR, "--prefix", prefix.string()},
                        dir, "install");
  ASSERT_EQ(Wait(install, std::chrono::seconds(120)), 0) << Slurp(install.err);
  const fs::path package = prefix / "lib/python3/dist-packages";
  ASSERT_TRUE(fs::exists(package / "locus/__init__.py"));
  ASSERT_TRUE(fs::exists(package / "locus/pettingzoo.py"));
  bool extension = false;
  for (const auto& entry : fs::directory_iterator(package / "locus"))
    extension = extension || entry.path().filename().string().starts_with("_locus.");
  ASSERT_TRUE(extension) << "no _locus extension installed in " << package / "locus";
  // The same checks the build tree passes, against the installed locus-eval and model.
  std::string output;
  const int rc = RunPythonTests(
      dir, "SameBitsAsCppTest", package.string(), (prefix / "bin/locus-eval").string(),
      (prefix / "share/locus/models/default/policy.pb").string(), &output);
  EXPECT_EQ(rc, 0) << output;
  EXPECT_THAT(output, HasSubstr("locus from " + (package / "locus/__init__.py").string()));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace locus::python
