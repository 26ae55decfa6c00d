// deploy/locus_model.py, the Python reader of model files, against `locus-eval model-forward`:
// the same model file and observations give the same logits, probabilities, greedy actions,
// embeddings, values and estimates (a deployed model's separate estimator). Needs /usr/bin/python3
// with numpy and protobuf (Debian's python3-numpy and python3-protobuf, which the test command
// installs) and protoc; skipped, with the reason, without them, and failed without them under CI.
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "common/nn/models.h"
#include "common/rng.h"
#include "tests/learner/tiny_config.h"
#include "tests/process_util.h"

namespace locus::learner {
namespace {

using namespace locus::testing;  // NOLINT: Child, Spawn, Wait, Slurp
using nlohmann::json;

class PythonReaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("locus_pyreader_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    RequireReader();  // a skip or failure here leaves the test's body out
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Why the reader cannot run here, or empty.
  std::string Missing() {
    if (::access(kPython, X_OK) != 0) return std::string(kPython) + " is not installed";
    Child c = Spawn({kPython, "-c", "import numpy, google.protobuf"}, dir_, "probe");
    if (Wait(c, std::chrono::seconds(120)) != 0)
      return "python3-numpy or python3-protobuf is not installed: " + Slurp(c.err);
    Child p = Spawn({"/bin/sh", "-c", "command -v protoc"}, dir_, "protoc");
    if (Wait(p) != 0) return "protoc (protobuf-compiler) is not installed";
    return "";
  }

  // A model for `config_text`: init-model (random encoder, actor and critic).
  std::string MakeModel(const std::string& name, const std::string& config_text) {
    const std::string config = (dir_ / (name + ".textproto")).string();
    EXPECT_TRUE(WriteFileAtomic(config, config_text).ok());
    const std::string model = (dir_ / (name + ".pb")).string();
    Child c = Spawn({LOCUS_LEARNER_BIN, "init-model", "--config", config, "--out", model}, dir_,
                    name + "_init");
    EXPECT_EQ(Wait(c), 0) << Slurp(c.err);
    return model;
  }

  // Random observations of the given shapes, with random masks (idle always legal).
  std::string MakeInput(int actor_size, int critic_size, int cells, int count) {
    Rng rng(11);
    json observations = json::array();
    for (int i = 0; i < count; ++i) {
      json actor = json::array(), critic = json::array(), layout = json::array(),
           mask = json::array();
      for (int k = 0; k < actor_size; ++k) actor.push_back(rng.Uniform());
      for (int k = 0; k < critic_size; ++k) critic.push_back(rng.Uniform());
      for (int k = 0; k < cells; ++k) layout.push_back(rng.Bernoulli(0.2) ? 1 : 0);
      for (int a = 0; a < 11; ++a) mask.push_back(a == 8 || rng.Bernoulli(0.7) ? 1 : 0);
      observations.push_back(
          {{"actor", actor}, {"critic", critic}, {"layout", layout}, {"mask", mask}});
    }
    const std::string path = (dir_ / "input.json").string();
    EXPECT_TRUE(WriteFileAtomic(path, json{{"observations", observations}}.dump()).ok());
    return path;
  }

  json RunJson(const std::vector<std::string>& args, const std::string& tag) {
    Child c = Spawn(args, dir_, tag);
    const int rc = Wait(c, std::chrono::seconds(300));
    EXPECT_EQ(rc, 0) << tag << ": " << Slurp(c.err);
    if (rc != 0) return json();
    return json::parse(Slurp(c.out));
  }

  void ExpectSameOutputs(const std::string& model, const std::string& input) {
    const json ours = RunJson(
        {LOCUS_EVAL_BIN, "model-forward", "--model", model, "--input", input, "--json"}, "ours");
    const json theirs = RunJson({kPython, std::string(LOCUS_SOURCE_DIR) + "/deploy/locus_model.py",
                                 "forward", "--model", model, "--input", input},
                                "python");
    ASSERT_TRUE(ours.contains("outputs") && theirs.contains("outputs"));
    EXPECT_EQ(ours["policy_version"], theirs["policy_version"]);
    ASSERT_EQ(ours["outputs"].size(), theirs["outputs"].size());
    for (size_t i = 0; i < ours["outputs"].size(); ++i) {
      const json& a = ours["outputs"][i];
      const json& b = theirs["outputs"][i];
      SCOPED_TRACE(fmt::format("observation {}", i));
      EXPECT_EQ(a["greedy_action"], b["greedy_action"]);
      for (const char* field : {"logits", "probs", "embedding"}) {
        ASSERT_EQ(a[field].size(), b[field].size()) << field;
        for (size_t k = 0; k < a[field].size(); ++k)
          EXPECT_NEAR(a[field][k].get<double>(), b[field][k].get<double>(), 1e-4)
              << field << "[" << k << "]";
      }
      EXPECT_NEAR(a["value"].get<double>(), b["value"].get<double>(), 1e-4);
      ASSERT_EQ(a.contains("estimate"), b.contains("estimate"));
      if (a.contains("estimate")) {
        for (size_t k = 0; k < 2; ++k)
          EXPECT_NEAR(a["estimate"][k].get<double>(), b["estimate"][k].get<double>(), 1e-4);
      }
    }
  }

  // Adds a random separate estimator (the actor's architecture with the estimate head alone) to
  // the model file at `path`, as fit-estimator deploys one.
  void AddEstimator(const std::string& path) {
    auto file = nn::ReadModelFile(path);
    ASSERT_TRUE(file.ok()) << file.status().ToString();
    const model::Network* actor = nn::FindNetwork(*file, "actor");
    ASSERT_NE(actor, nullptr);
    auto net = nn::LoadPolicyNet(*actor);
    ASSERT_TRUE(net.ok()) << net.status().ToString();
    nn::PolicyNetSpec spec = (*net)->spec();
    spec.heads = {nn::EstimateHead()};
    nn::PolicyNet<float> estimator(spec);
    Rng rng(13);
    estimator.Init(rng);
    *file->add_networks() = nn::ExportNetwork("estimator", estimator);
    ASSERT_TRUE(nn::WriteModelFile(path, *file).ok());
  }

  // Skips the test where the reader cannot run; the test command installs what it needs, so
  // under CI that fails instead.
  void RequireReader() {
    const std::string why = Missing();
    if (why.empty()) return;
    if (std::getenv("CI") != nullptr) FAIL() << why << " (CI must run this test)";
    GTEST_SKIP() << why;
  }

  static constexpr const char* kPython = "/usr/bin/python3";
  fs::path dir_;
};

TEST_F(PythonReaderTest, TinyModelGivesTheSameOutputsAsModelForward) {
  // The tiny nets: 10 x 10 grid, window 5, one conv of 4 filters, max-pool 2, FC 16.
  const std::string model = MakeModel("tiny", kTinyConfigText);
  AddEstimator(model);
  ExpectSameOutputs(model, MakeInput(9 * 25, 11 * 25, 100, 4));
}

TEST_F(PythonReaderTest, SpecModelWithPocketChannelsGivesTheSameOutputs) {
  // The SPEC networks on 11 actor and 17 critic channels (observe_pockets and
  // critic_state_channels) and the SPEC encoder (untrained: init-model's random one).
  const std::string model = MakeModel("spec", R"(
      env { observe_pockets: true critic_state_channels: true })");
  ExpectSameOutputs(model, MakeInput(11 * 49, 17 * 49, 400, 3));
  // A corrupt file gets the reader's own error, naming it.
  std::string bytes = Slurp(model);
  bytes[bytes.size() / 2] ^= 0x5A;
  const std::string bad = (dir_ / "bad.pb").string();
  ASSERT_TRUE(WriteFileAtomic(bad, bytes).ok());
  Child c = Spawn(
      {kPython, std::string(LOCUS_SOURCE_DIR) + "/deploy/locus_model.py", "info", "--model", bad},
      dir_, "bad");
  EXPECT_EQ(Wait(c, std::chrono::seconds(120)), 2);
  EXPECT_THAT(Slurp(c.err), ::testing::HasSubstr("checksum mismatch"));
}

}  // namespace
}  // namespace locus::learner
