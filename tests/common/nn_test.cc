// Reference values for the NN library: convolution and pooling against naive loops, the masked
// categorical, Adam, gradient clipping, initialisation, and the model file format.
#include <zlib.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/nn/layers.h"
#include "common/nn/losses.h"
#include "common/nn/model_bundle.h"
#include "common/nn/model_io.h"
#include "common/nn/models.h"
#include "common/nn/optim.h"
#include "common/nn/threads.h"
#include "common/rng.h"

namespace locus::nn {
namespace {

using ::testing::HasSubstr;

// PyTorch semantics: cross-correlation, weight [out, in, k, k], NCHW input.
double NaiveConv(const std::vector<double>& x, const std::vector<double>& w, double bias, int c_in,
                 int h, int wd, int k, int stride, int pad, int o, int oy, int ox) {
  double s = bias;
  for (int c = 0; c < c_in; ++c)
    for (int ky = 0; ky < k; ++ky)
      for (int kx = 0; kx < k; ++kx) {
        const int iy = oy * stride - pad + ky, ix = ox * stride - pad + kx;
        if (iy < 0 || iy >= h || ix < 0 || ix >= wd) continue;
        s += x[(c * h + iy) * wd + ix] * w[((o * c_in + c) * k + ky) * k + kx];
      }
  return s;
}

TEST(ConvTest, MatchesNaiveCrossCorrelationInPyTorchLayout) {
  Rng rng(1);
  const int c_in = 3, h = 6, w = 5, c_out = 4, k = 3;
  for (int stride : {1, 2}) {
    for (int pad : {0, 1}) {
      Conv2d<double> conv(Shape::NCHW(c_in, h, w), c_out, k, stride, pad);
      std::vector<double> params(conv.num_params()), grads(params.size());
      for (double& p : params) p = rng.Normal();
      conv.Bind(params.data(), grads.data());
      std::vector<double> x(2 * c_in * h * w);
      for (double& v : x) v = rng.Normal();
      std::vector<double> out(2 * conv.out_shape().size());
      conv.Forward(x.data(), out.data(), 2);
      const Shape o = conv.out_shape();
      ASSERT_EQ(o.layout, Shape::Layout::kNHWC);
      std::vector<double> w_only(params.begin(), params.begin() + c_out * c_in * k * k);
      for (int b = 0; b < 2; ++b) {
        std::vector<double> xb(x.begin() + b * c_in * h * w, x.begin() + (b + 1) * c_in * h * w);
        for (int oc = 0; oc < c_out; ++oc)
          for (int oy = 0; oy < o.height; ++oy)
            for (int ox = 0; ox < o.width; ++ox) {
              const double expect = NaiveConv(xb, w_only, params[c_out * c_in * k * k + oc], c_in,
                                              h, w, k, stride, pad, oc, oy, ox);
              const double got = out[b * o.size() + (oy * o.width + ox) * c_out + oc];
              ASSERT_NEAR(got, expect, 1e-9) << "stride " << stride << " pad " << pad;
            }
      }
    }
  }
}

// Chunked im2col (many chunks, one and two threads) must equal the same layer run one sample at
// a time, forward and backward.
TEST(ConvTest, ChunkedBatchEqualsPerSample) {
  for (int threads : {1, 2}) {
    SetNumThreads(threads);
    Rng rng(9);
    const Shape in = Shape::NCHW(16, 20, 20);  // 57600 patch values per sample: 1-sample chunks
    Conv2d<double> conv(in, 8, 3, 1, 1);
    std::vector<double> params(conv.num_params()), grads(params.size(), 0.0);
    for (double& p : params) p = rng.Normal();
    conv.Bind(params.data(), grads.data());
    const int batch = 7;
    std::vector<double> x(batch * in.size()), d_out(batch * conv.out_shape().size());
    for (double& v : x) v = rng.Normal();
    for (double& v : d_out) v = rng.Normal();
    std::vector<double> out(d_out.size()), d_in(x.size());
    conv.Forward(x.data(), out.data(), batch);
    conv.Backward(x.data(), out.data(), d_out.data(), d_in.data(), batch);
    const std::vector<double> batch_grads = grads;
    std::fill(grads.begin(), grads.end(), 0.0);
    std::vector<double> one_out(conv.out_shape().size()), one_d_in(in.size());
    for (int b = 0; b < batch; ++b) {
      conv.Forward(x.data() + b * in.size(), one_out.data(), 1);
      conv.Backward(x.data() + b * in.size(), one_out.data(), d_out.data() + b * one_out.size(),
                    one_d_in.data(), 1);
      for (size_t i = 0; i < one_out.size(); ++i)
        ASSERT_NEAR(out[b * one_out.size() + i], one_out[i], 1e-9) << "threads " << threads;
      for (size_t i = 0; i < one_d_in.size(); ++i)
        ASSERT_NEAR(d_in[b * in.size() + i], one_d_in[i], 1e-9) << "threads " << threads;
    }
    for (size_t i = 0; i < grads.size(); ++i) ASSERT_NEAR(batch_grads[i], grads[i], 1e-8);
  }
  SetNumThreads(1);
}

TEST(PoolTest, MaxPoolHandExampleFloorMode) {
  // One channel 3x3 (NHWC == NCHW for one channel), kernel 2 stride 2 -> 1x1 over the top-left 2x2.
  MaxPool2d<float> pool(Shape::NHWC(1, 3, 3), 2, 2);
  const std::vector<float> x = {1, 5, 9, 4, 2, 9, 9, 9, 9};
  float out = 0;
  pool.Forward(x.data(), &out, 1);
  EXPECT_EQ(out, 5.0f);  // the 9s are outside the floor-mode window
  std::vector<float> d_in(9);
  const float d_out = 2.0f;
  pool.Backward(x.data(), &out, &d_out, d_in.data(), 1);
  EXPECT_THAT(d_in, ::testing::ElementsAre(0, 2, 0, 0, 0, 0, 0, 0, 0));
}

TEST(FlattenTest, NhwcFlattensInPyTorchChannelMajorOrder) {
  Flatten<float> flatten(Shape::NHWC(2, 1, 3));
  // NHWC: (x0: c0 c1) (x1: c0 c1) (x2: c0 c1)
  const std::vector<float> x = {0, 10, 1, 11, 2, 12};
  std::vector<float> out(6);
  flatten.Forward(x.data(), out.data(), 1);
  EXPECT_THAT(out, ::testing::ElementsAre(0, 1, 2, 10, 11, 12));
}

TEST(CategoricalTest, MaskedEntriesAreNeverChosen) {
  const std::vector<float> logits = {5.0f, 0.0f, 1.0f, 100.0f};
  const std::vector<uint8_t> mask = {1, 1, 1, 0};
  std::vector<float> logp(4);
  MaskedLogSoftmax(logits.data(), mask.data(), 1, 4, logp.data());
  EXPECT_TRUE(std::isinf(logp[3]) && logp[3] < 0);
  double total = 0;
  for (int a = 0; a < 3; ++a) total += std::exp(logp[a]);
  EXPECT_NEAR(total, 1.0, 1e-6);
  EXPECT_EQ(MaskedArgmax(logits.data(), mask.data(), 4), 0);  // 100 is masked
  Rng rng(2);
  std::vector<int> counts(4, 0);
  const int n = 200000;
  for (int i = 0; i < n; ++i) ++counts[SampleCategorical(logp.data(), 4, rng)];
  EXPECT_EQ(counts[3], 0);
  for (int a = 0; a < 3; ++a) {
    const double p = std::exp(logp[a]);
    EXPECT_NEAR(counts[a] / double(n), p, 5 * std::sqrt(p * (1 - p) / n) + 1e-4);
  }
  // Entropy of the legal distribution.
  double h = 0;
  for (int a = 0; a < 3; ++a) h -= std::exp(logp[a]) * logp[a];
  EXPECT_NEAR(CategoricalEntropy(logp.data(), mask.data(), 4), h, 1e-6);
}

TEST(PpoLossTest, ReferenceValuesOnTwoSamples) {
  // Two samples, two actions, uniform logits: log p = log 0.5 for both actions.
  const std::vector<double> logits = {0, 0, 0, 0};
  const std::vector<uint8_t> mask = {1, 1, 1, 1};
  const std::vector<int32_t> taken = {0, 1};
  // Old log-probs: ratio r0 = 0.5 / 0.25 = 2 (clipped to 1.2), r1 = 0.5 / 0.5 = 1.
  const std::vector<double> old_logp = {std::log(0.25), std::log(0.5)};
  const std::vector<double> adv = {1.0, -1.0}, ret = {1.0, 0.0}, old_v = {0.0, 0.0},
                            values = {0.0, 0.5};
  PpoMinibatch<double> mb{2,          2,          mask.data(), taken.data(), old_logp.data(),
                          adv.data(), ret.data(), old_v.data()};
  PpoLossOptions o;
  o.normalize_advantages = false;
  o.entropy_coef = 0.0;
  std::vector<double> scratch(4), d_logits(4), d_values(2);
  const PpoLossStats s = PpoLoss(mb, logits.data(), values.data(), o, scratch.data(),
                                 d_logits.data(), d_values.data());
  // policy: -(min(2*1, 1.2*1) + min(1*-1, 1*-1)) / 2 = -(1.2 - 1) / 2 = -0.1
  EXPECT_NEAR(s.policy_loss, -0.1, 1e-12);
  // value: 0.5 * ((0 - 1)^2 + (0.5 - 0)^2) / 2 = 0.3125
  EXPECT_NEAR(s.value_loss, 0.3125, 1e-12);
  EXPECT_NEAR(s.clip_fraction, 0.5, 1e-12);
  // approx KL: ((2 - 1) - log 2 + 0) / 2
  EXPECT_NEAR(s.approx_kl, (1.0 - std::log(2.0)) / 2, 1e-12);
  EXPECT_NEAR(s.entropy, std::log(2.0), 1e-12);
  // Sample 0 is clipped: no policy gradient. Sample 1: d/dz of -A r log p_1 / n.
  EXPECT_EQ(d_logits[0], 0.0);
  EXPECT_EQ(d_logits[1], 0.0);
  EXPECT_NEAR(d_logits[2], -(-1.0) * 1.0 * (0 - 0.5) / 2, 1e-12);
  EXPECT_NEAR(d_logits[3], -(-1.0) * 1.0 * (1 - 0.5) / 2, 1e-12);
  EXPECT_NEAR(d_values[0], 0.5 * (0.0 - 1.0) / 2, 1e-12);
}

TEST(PpoLossTest, AdvantagesAreNormalisedPerMinibatch) {
  const std::vector<double> logits = {0, 0, 0, 0, 0, 0};
  const std::vector<uint8_t> mask(6, 1);
  const std::vector<int32_t> taken = {0, 0, 0};
  const std::vector<double> old_logp(3, std::log(0.5)), ret(3, 0.0), v(3, 0.0);
  // Advantages 10, 20, 30 normalise to -1, 0, 1 (unbiased std 10): the policy loss is then
  // -mean(A_norm) = 0 at ratio 1, whatever the scale of the raw advantages.
  const std::vector<double> adv = {10, 20, 30};
  PpoMinibatch<double> mb{3,          2,          mask.data(), taken.data(), old_logp.data(),
                          adv.data(), ret.data(), v.data()};
  std::vector<double> scratch(6), d_logits(6), d_values(3);
  PpoLossOptions o;
  const PpoLossStats s =
      PpoLoss(mb, logits.data(), v.data(), o, scratch.data(), d_logits.data(), d_values.data());
  EXPECT_NEAR(s.policy_loss, 0.0, 1e-9);
  // d/dz_0 of sample 2 (A_norm = 1): -(1)(1 - 0.5)/3, plus the entropy term (0 at uniform).
  EXPECT_NEAR(d_logits[4], -0.5 / 3, 1e-6);
}

TEST(AdamTest, FirstStepsMatchHandComputedValues) {
  AdamOptions o;
  o.learning_rate = 0.1;
  o.epsilon = 1e-8;
  Adam<double> adam(2, o);
  std::vector<double> p = {1.0, -2.0};
  const std::vector<double> g = {0.5, -4.0};
  adam.Step(p, g);
  // Step 1: m_hat = g, v_hat = g^2 -> p -= lr * g / (|g| + eps) = lr * sign(g).
  EXPECT_NEAR(p[0], 1.0 - 0.1, 1e-7);
  EXPECT_NEAR(p[1], -2.0 + 0.1, 1e-7);
  const std::vector<double> g2 = {1.0, 0.0};
  adam.Step(p, g2);
  // Step 2, entry 0: m = 0.9*0.05 + 0.1*1 = 0.145 -> m_hat = 0.145/0.19; v = 0.999*0.00025 +
  // 0.001*1 = 0.00124975 -> v_hat = v / 0.001999.
  const double m_hat = 0.145 / 0.19, v_hat = 0.00124975 / (1 - 0.999 * 0.999);
  const double p1 = 1.0 - 0.1 * 0.5 / (0.5 + 1e-8);  // step 1 exactly
  EXPECT_NEAR(p[0], p1 - 0.1 * m_hat / (std::sqrt(v_hat) + 1e-8), 1e-12);
  EXPECT_EQ(adam.steps(), 2);
}

TEST(AdamTest, DecoupledWeightDecayShrinksParameters) {
  AdamOptions o;
  o.learning_rate = 0.1;
  o.weight_decay = 0.5;
  Adam<double> adam(1, o);
  std::vector<double> p = {2.0};
  const std::vector<double> g = {0.0};
  adam.Step(p, g);
  EXPECT_NEAR(p[0], 2.0 * (1 - 0.05), 1e-12);
}

TEST(ClipTest, GlobalNormClipping) {
  std::vector<float> g = {3.0f, 4.0f};
  EXPECT_NEAR(ClipGradNorm<float>(g, 1.0), 5.0, 1e-6);
  EXPECT_NEAR(g[0], 0.6f, 1e-6);
  EXPECT_NEAR(g[1], 0.8f, 1e-6);
  std::vector<float> small = {0.1f};
  ClipGradNorm<float>(small, 1.0);
  EXPECT_EQ(small[0], 0.1f);
}

TEST(InitTest, OrthogonalRowsAreOrthonormalTimesGain) {
  Rng rng(5);
  const int rows = 6, cols = 10;
  std::vector<double> w(rows * cols);
  OrthogonalInit(rng, rows, cols, 2.0, w.data());
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < rows; ++j) {
      double dot = 0;
      for (int k = 0; k < cols; ++k) dot += w[i * cols + k] * w[j * cols + k];
      EXPECT_NEAR(dot, i == j ? 4.0 : 0.0, 1e-9);
    }
}

// ----------------------------------------------------------------------------------------------
// Model files

PolicyNetSpec SmallSpec() {
  PolicyNetSpec spec;
  spec.in_channels = 9;
  spec.window = 5;
  spec.embedding_dim = 4;
  spec.conv = {{4, 3, 1, 1}};
  spec.hidden = {8};
  return spec;
}

AutoencoderSpec SmallCoder() {
  AutoencoderSpec spec;
  spec.height = 10;
  spec.width = 10;
  spec.embedding_dim = 4;
  spec.encoder_conv = {{2, 3, 1, 1}, {2, 3, 2, 1}, {2, 3, 2, 1}};
  spec.encoder_hidden = 8;
  spec.decoder_hidden = 8;
  spec.decoder_channels = 2;
  return spec;
}

ModelBundle SmallBundle() {
  Rng rng(7);
  ModelBundle b;
  b.actor = std::make_unique<PolicyNet<float>>(SmallSpec());
  PolicyNetSpec critic = SmallSpec();
  critic.in_channels = 11;
  critic.heads = {ValueHead()};
  b.critic = std::make_unique<PolicyNet<float>>(critic);
  b.encoder =
      std::make_unique<LayoutCoder<float>>(SmallCoder(), LayoutCoder<float>::Part::kEncoder);
  b.actor->Init(rng);
  b.critic->Init(rng);
  b.encoder->Init(rng);
  b.policy_version = 42;
  return b;
}

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("locus_nn_test_" + name)).string();
}

TEST(ModelFileTest, RoundTripIsExact) {
  ModelBundle b = SmallBundle();
  const std::string path = TempPath("roundtrip.pb");
  ASSERT_TRUE(WriteModelFile(path, b.ToFile()).ok());
  auto loaded = ModelBundle::Load(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(loaded->policy_version, 42);
  EXPECT_TRUE(std::equal(b.actor->params().begin(), b.actor->params().end(),
                         loaded->actor->params().begin()));
  EXPECT_TRUE(std::equal(b.critic->params().begin(), b.critic->params().end(),
                         loaded->critic->params().begin()));
  EXPECT_TRUE(std::equal(b.encoder->params().begin(), b.encoder->params().end(),
                         loaded->encoder->params().begin()));
  EXPECT_EQ(loaded->actor->spec(), b.actor->spec());
  std::filesystem::remove(path);
}

// A deployed model's separate estimator (fit-estimator, when a network of its own localizes
// best) round-trips, gives the estimate in place of the actor, and is refused when it does not
// fit the actor.
TEST(ModelFileTest, ASeparateEstimatorRoundTripsAndMustFitTheActor) {
  ModelBundle b = SmallBundle();
  PolicyNetSpec spec = SmallSpec();
  spec.heads = {EstimateHead()};
  b.estimator = std::make_unique<PolicyNet<float>>(spec);
  Rng rng(11);
  b.estimator->Init(rng);
  const model::ModelFile file = b.ToFile();
  auto loaded = ModelBundle::FromFile(file, "m.pb");
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  ASSERT_NE(loaded->estimator, nullptr);
  EXPECT_EQ(loaded->estimate_net(), loaded->estimator.get());
  EXPECT_TRUE(std::equal(b.estimator->params().begin(), b.estimator->params().end(),
                         loaded->estimator->params().begin()));
  b.estimator.reset();
  EXPECT_EQ(b.estimate_net(), nullptr);  // SmallSpec's actor has no estimate head
  int estimator = 0;
  while (estimator < file.networks_size() && file.networks(estimator).name() != "estimator")
    ++estimator;
  ASSERT_LT(estimator, file.networks_size());
  // The file with its estimator replaced by a network of `wrong_spec`, loaded.
  const auto load_with = [&](const PolicyNetSpec& wrong_spec) {
    PolicyNet<float> wrong(wrong_spec);
    wrong.Init(rng);
    model::ModelFile bad = file;
    *bad.mutable_networks(estimator) = ExportNetwork("estimator", wrong);
    return ModelBundle::FromFile(bad, "m.pb");
  };
  PolicyNetSpec two = SmallSpec();  // an action head beside the estimate
  two.heads = {ActionHead(), EstimateHead()};
  auto r = load_with(two);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("the estimator needs exactly one head"));
  PolicyNetSpec other = SmallSpec();  // another observation than the actor's
  other.in_channels = 11;
  other.heads = {EstimateHead()};
  r = load_with(other);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("does not match the actor"));
}

TEST(ModelFileTest, APocketDecoderRoundTripsWithItsTwoOutputMaps) {
  AutoencoderSpec spec = SmallCoder();
  spec.decoder_outputs = 2;
  LayoutCoder<float> dec(spec, LayoutCoder<float>::Part::kDecoder);
  Rng rng(3);
  dec.Init(rng);
  EXPECT_EQ(dec.out_size(), 2 * spec.height * spec.width);
  auto loaded = LoadLayoutCoder(ExportNetwork("layout_decoder", dec));
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ((*loaded)->spec(), spec);
  EXPECT_TRUE(std::equal(dec.params().begin(), dec.params().end(), (*loaded)->params().begin()));
  spec.decoder_outputs = 3;
  EXPECT_THAT(spec.Validate().message(), HasSubstr("decoder_outputs = 3"));
}

TEST(ModelFileTest, TruncatedCorruptAndForeignFilesGiveClearErrors) {
  const std::string bytes = SerializeModelFile(SmallBundle().ToFile());
  auto expect_error = [](std::string_view data, const char* what) {
    auto r = ParseModelFile(data, "m.pb");
    ASSERT_FALSE(r.ok()) << what;
    EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
    EXPECT_THAT(r.status().message(), HasSubstr(what));
    EXPECT_THAT(r.status().message(), HasSubstr("m.pb"));
  };
  expect_error(std::string_view(bytes).substr(0, 10), "truncated");
  expect_error(std::string_view(bytes).substr(0, bytes.size() - 7), "truncated");
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x40;
  expect_error(flipped, "checksum");
  std::string foreign = bytes;
  foreign[0] = 'X';
  expect_error(foreign, "bad magic");
  std::string future = bytes;
  future[8] = 99;
  expect_error(future, "version 99");
  auto missing = ReadModelFile(TempPath("does_not_exist.pb"));
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);

  // A payload whose own format_version disagrees with the header's (valid checksum and size).
  model::ModelFile message;
  ASSERT_TRUE(message.ParseFromString(bytes.substr(kModelHeaderSize)));
  EXPECT_EQ(message.format_version(), 1u);
  message.set_format_version(2);
  const std::string payload = message.SerializeAsString();
  std::string stitched = bytes.substr(0, kModelHeaderSize);
  const uint32_t crc = static_cast<uint32_t>(
      crc32(0L, reinterpret_cast<const Bytef*>(payload.data()), payload.size()));
  const uint64_t size = payload.size();
  for (int i = 0; i < 4; ++i) stitched[12 + i] = static_cast<char>((crc >> (8 * i)) & 0xFF);
  for (int i = 0; i < 8; ++i) stitched[16 + i] = static_cast<char>((size >> (8 * i)) & 0xFF);
  stitched += payload;
  expect_error(stitched, "the payload says model format version 2, the header 1");
}

TEST(ModelFileTest, MismatchedTensorsAreRejectedByName) {
  model::ModelFile file = SmallBundle().ToFile();
  model::Network* actor = file.mutable_networks(0);
  {
    model::ModelFile bad = file;
    bad.mutable_networks(0)->mutable_tensors(0)->set_shape(0, 5);
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("conv.conv1.weight"));
    EXPECT_THAT(r.status().message(), HasSubstr("shape"));
  }
  {
    model::ModelFile bad = file;
    bad.mutable_networks(0)->mutable_tensors(1)->set_data(0, std::nanf(""));
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("not finite"));
  }
  {
    model::ModelFile bad = file;
    bad.mutable_networks(0)->mutable_tensors()->RemoveLast();
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("missing"));
  }
  {
    model::ModelFile bad = file;
    bad.mutable_networks(0)->mutable_policy_net()->set_window(7);  // tensors stay 5x5-sized? no:
    // the conv weights do not depend on the window, but the first FC does.
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("mlp.fc1.weight"));
  }
  {
    model::ModelFile bad = file;
    bad.mutable_networks(1)->mutable_policy_net()->set_embedding_dim(3);
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
  }
  {
    model::ModelFile bad = file;
    bad.mutable_networks()->RemoveLast();  // no encoder, but the actor takes an embedding
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("layout_encoder"));
  }
  EXPECT_EQ(actor->name(), "actor");
}

TEST(ModelFileTest, HostileArchitecturesAreRejectedBeforeAllocating) {
  model::ModelFile file = SmallBundle().ToFile();
  {
    model::ModelFile bad = file;  // a 2e9-output head would need terabytes
    bad.mutable_networks(0)->mutable_policy_net()->mutable_heads(0)->set_outputs(2000000000);
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("outputs"));
  }
  {
    model::ModelFile bad = file;
    bad.mutable_networks(0)->mutable_policy_net()->set_in_channels(2147483647);
    EXPECT_FALSE(ModelBundle::FromFile(bad, "m.pb").ok());
  }
  {
    model::ModelFile bad = file;  // within every per-field bound, but far too many parameters
    auto* arch = bad.mutable_networks(0)->mutable_policy_net();
    arch->clear_hidden();
    for (int i = 0; i < 8; ++i) arch->add_hidden(16384);
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("parameters"));
  }
  {
    model::ModelFile bad = file;  // a valid, far larger architecture whose tensors are not there
    bad.mutable_networks(0)->mutable_policy_net()->set_hidden(0, 16000);
    bad.mutable_networks(0)->mutable_policy_net()->add_hidden(200);  // ~3.5M parameters
    auto r = ModelBundle::FromFile(bad, "m.pb");
    ASSERT_FALSE(r.ok());
    EXPECT_THAT(r.status().message(), HasSubstr("values"));
  }
}

TEST(NetworkTest, ParamCountMatchesTheBuiltNetworks) {
  PolicyNetSpec actor;
  EXPECT_EQ(actor.ParamCount(), PolicyNet<float>(actor).num_params());
  PolicyNetSpec small = SmallSpec();
  small.heads = {ActionHead(), EstimateHead()};
  EXPECT_EQ(small.ParamCount(), PolicyNet<float>(small).num_params());
  AutoencoderSpec pockets = SmallCoder();
  pockets.decoder_outputs = 2;
  for (const AutoencoderSpec& spec : {AutoencoderSpec(), SmallCoder(), pockets}) {
    EXPECT_EQ(spec.ParamCount(true),
              LayoutCoder<float>(spec, LayoutCoder<float>::Part::kEncoder).num_params());
    EXPECT_EQ(spec.ParamCount(false),
              LayoutCoder<float>(spec, LayoutCoder<float>::Part::kDecoder).num_params());
  }
}

}  // namespace
}  // namespace locus::nn
