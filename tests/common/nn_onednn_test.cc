// The oneDNN backend of the float32 Conv2d and Linear layers against the Eigen backend
// (nn::SetBackend): forward outputs, input gradients and accumulated weight and bias gradients
// agree to 1e-4 of each tensor's largest magnitude, for the SPEC shapes at batch sizes 1, 7 and
// 64, for both SPEC networks end to end, and when the actor and the critic run concurrently in
// two OpenMP sections (the PPO update's RunConcurrently) instead of one after the other.
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/nn/layers.h"
#include "common/nn/models.h"
#include "common/nn/threads.h"
#include "common/rng.h"

namespace locus::nn {
namespace {

// The tolerance: |oneDNN - Eigen| <= kTolerance * max |Eigen| over the tensor, element by element.
// Measured differences are ~1e-7 (float rounding of other summation orders).
constexpr double kTolerance = 1e-4;

// max |a - b| / max |b| over n values (0 when b is all zeros and a equals it).
double RelDiff(const float* a, const float* b, size_t n) {
  double diff = 0.0, scale = 0.0;
  for (size_t i = 0; i < n; ++i) {
    diff = std::max(diff, std::fabs(static_cast<double>(a[i]) - b[i]));
    scale = std::max(scale, std::fabs(static_cast<double>(b[i])));
  }
  return scale > 0.0 ? diff / scale : diff;
}

std::vector<float> Random(size_t n, Rng& rng, double scale = 1.0) {
  std::vector<float> v(n);
  for (float& x : v) x = static_cast<float>(scale * rng.Normal());
  return v;
}

class OneDnnTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!OneDnnBuilt()) GTEST_SKIP() << "built without oneDNN (LOCUS_ONEDNN=OFF)";
    threads_ = NumThreads();
  }
  void TearDown() override {
    if (!OneDnnBuilt()) return;
    SetBackend(Backend::kOneDnn);
    SetNumThreads(threads_);
  }
  int threads_ = 1;
  // Layers used across the cases of a test (their plans persist).
  Conv2d<float> shared_conv_{Shape::NHWC(16, 7, 7), 32, 3, 1, 1};
  Linear<float> shared_fc_{256, 11};
};

// One layer's results on one backend.
struct LayerRun {
  std::vector<float> out, d_in, grads;
  std::string kernel;
};

// Forward + Backward of `layer` on `backend`, with the gradient buffer starting at `grads0` (the
// layers add to it) and, if `twice`, a second Forward + Backward adding to the same buffer.
template <typename L>
LayerRun RunLayer(L& layer, Backend backend, int batch, std::vector<float> params,
                  const std::vector<float>& grads0, const std::vector<float>& x,
                  const std::vector<float>& d_out) {
  SetBackend(backend);
  LayerRun r;
  r.grads = grads0;
  layer.Bind(params.data(), r.grads.data());
  r.out.assign(d_out.size(), 0.0f);
  r.d_in.assign(x.size(), 0.0f);
  layer.Forward(x.data(), r.out.data(), batch);
  layer.Backward(x.data(), r.out.data(), d_out.data(), r.d_in.data(), batch);
  r.kernel = layer.KernelInfo();
  return r;
}

struct Worst {
  double out = 0, d_in = 0, weight = 0, bias = 0;
  void Print(const char* what) const {
    std::printf(
        "%s: max relative difference oneDNN vs Eigen: out %.2g, d_in %.2g, weight %.2g, "
        "bias %.2g (tolerance %.0e)\n",
        what, out, d_in, weight, bias, kTolerance);
  }
};

// Compares one layer on both backends: outputs, input gradients, weight and bias gradients
// (accumulated onto non-zero starting values).
template <typename L>
void ExpectLayerMatches(L& eigen_layer, L& onednn_layer, int batch, const std::string& what,
                        Rng& rng, Worst* worst) {
  const int64_t n_params = eigen_layer.num_params();
  const int64_t n_bias = eigen_layer.Params().back().size();
  const std::vector<float> params = Random(n_params, rng, 0.3);
  const std::vector<float> grads0 = Random(n_params, rng);
  const std::vector<float> x = Random(batch * eigen_layer.in_shape().size(), rng);
  const std::vector<float> d_out = Random(batch * eigen_layer.out_shape().size(), rng);
  const LayerRun e = RunLayer(eigen_layer, Backend::kEigen, batch, params, grads0, x, d_out);
  const LayerRun o = RunLayer(onednn_layer, Backend::kOneDnn, batch, params, grads0, x, d_out);
  ASSERT_EQ(e.kernel, "eigen") << what;
  ASSERT_EQ(o.kernel.rfind("onednn", 0), 0u) << what << ": " << o.kernel;
  // Subtract the starting values so that the comparison is of the computed gradients.
  std::vector<float> ge(n_params), go(n_params);
  for (int64_t i = 0; i < n_params; ++i) {
    ge[i] = e.grads[i] - grads0[i];
    go[i] = o.grads[i] - grads0[i];
  }
  const int64_t n_weight = n_params - n_bias;
  const double out = RelDiff(o.out.data(), e.out.data(), e.out.size());
  const double d_in = RelDiff(o.d_in.data(), e.d_in.data(), e.d_in.size());
  const double weight = RelDiff(go.data(), ge.data(), n_weight);
  const double bias = RelDiff(go.data() + n_weight, ge.data() + n_weight, n_bias);
  EXPECT_LE(out, kTolerance) << what << " output (" << o.kernel << ")";
  EXPECT_LE(d_in, kTolerance) << what << " input gradient";
  EXPECT_LE(weight, kTolerance) << what << " weight gradient";
  EXPECT_LE(bias, kTolerance) << what << " bias gradient";
  // And the accumulation itself: oneDNN's result is grads0 + its gradient, to float rounding.
  for (int64_t i = 0; i < n_params; ++i)
    ASSERT_NEAR(o.grads[i], grads0[i] + go[i], 1e-6 * (1 + std::fabs(o.grads[i]))) << what;
  worst->out = std::max(worst->out, out);
  worst->d_in = std::max(worst->d_in, d_in);
  worst->weight = std::max(worst->weight, weight);
  worst->bias = std::max(worst->bias, bias);
}

struct ConvCase {
  Shape in;
  int out_channels, stride, padding;
};

TEST_F(OneDnnTest, ConvMatchesEigen) {
  const ConvCase cases[] = {
      {Shape::NHWC(9, 7, 7), 16, 1, 1},    // the actor's conv1 (after an NHWC layer)
      {Shape::NCHW(9, 7, 7), 16, 1, 1},    // the actor's conv1 on the NCHW observation
      {Shape::NCHW(11, 7, 7), 16, 1, 1},   // the critic's conv1
      {Shape::NHWC(16, 7, 7), 32, 1, 1},   // conv2 of both
      {Shape::NHWC(16, 7, 7), 32, 2, 1},   // stride 2 (the autoencoder's encoder)
      {Shape::NHWC(11, 7, 7), 16, 1, 0}};  // no padding
  Rng rng(1);
  Worst worst;
  for (const ConvCase& c : cases) {
    for (int batch : {1, 7, 64}) {
      Conv2d<float> eigen_conv(c.in, c.out_channels, 3, c.stride, c.padding);
      Conv2d<float> onednn_conv(c.in, c.out_channels, 3, c.stride, c.padding);
      const std::string what = "conv " + std::to_string(c.in.channels) + "->" +
                               std::to_string(c.out_channels) +
                               (c.in.layout == Shape::Layout::kNCHW ? " nchw" : " nhwc") +
                               " stride " + std::to_string(c.stride) + " pad " +
                               std::to_string(c.padding) + " batch " + std::to_string(batch);
      ExpectLayerMatches(eigen_conv, onednn_conv, batch, what, rng, &worst);
    }
  }
  worst.Print("conv");
}

TEST_F(OneDnnTest, LinearMatchesEigen) {
  const std::pair<int, int> cases[] = {{416, 512}, {256, 11}, {256, 1}};
  Rng rng(2);
  Worst worst;
  for (const auto& [in, out] : cases) {
    for (int batch : {1, 7, 64}) {
      Linear<float> eigen_fc(in, out), onednn_fc(in, out);
      const std::string what = "linear " + std::to_string(in) + "->" + std::to_string(out) +
                               " batch " + std::to_string(batch);
      ExpectLayerMatches(eigen_fc, onednn_fc, batch, what, rng, &worst);
    }
  }
  worst.Print("linear");
}

// A frozen layer adds nothing to its gradient; a null d_in is not written. Then a batch size seen
// before reuses its plan, and a second Backward adds again.
TEST_F(OneDnnTest, FrozenLayersAndRepeatedBatchSizes) {
  Rng rng(3);
  for (bool conv : {true, false}) {
    std::unique_ptr<Layer<float>> layer;
    if (conv)
      layer = std::make_unique<Conv2d<float>>(Shape::NHWC(16, 7, 7), 32, 3, 1, 1);
    else
      layer = std::make_unique<Linear<float>>(416, 512);
    const int64_t n = layer->num_params();
    std::vector<float> params = Random(n, rng, 0.3), grads(n, 0.0f);
    layer->Bind(params.data(), grads.data());
    for (int batch : {7, 1, 7}) {
      const std::vector<float> x = Random(batch * layer->in_shape().size(), rng);
      const std::vector<float> d_out = Random(batch * layer->out_shape().size(), rng);
      std::vector<float> out(d_out.size()), d_in(x.size());
      layer->set_frozen(true);
      layer->Forward(x.data(), out.data(), batch);
      layer->Backward(x.data(), out.data(), d_out.data(), d_in.data(), batch);
      EXPECT_TRUE(std::all_of(grads.begin(), grads.end(), [](float g) { return g == 0.0f; }));
      layer->set_frozen(false);
      layer->Forward(x.data(), out.data(), batch);
      layer->Backward(x.data(), out.data(), d_out.data(), nullptr, batch);
      const std::vector<float> once = grads;
      layer->Forward(x.data(), out.data(), batch);
      layer->Backward(x.data(), out.data(), d_out.data(), nullptr, batch);
      for (int64_t i = 0; i < n; ++i) ASSERT_NEAR(grads[i], 2 * once[i], 1e-5 * std::fabs(once[i]));
      std::fill(grads.begin(), grads.end(), 0.0f);
    }
  }
}

// More batch sizes than a layer keeps plans for (the critic's time-out bootstrap): the least
// recently used plans are dropped and rebuilt, with the same results.
TEST_F(OneDnnTest, ManyBatchSizes) {
  Rng rng(6);
  Worst worst;
  for (int batch : {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 3, 1, 12}) {
    Conv2d<float> eigen_conv(Shape::NHWC(16, 7, 7), 32, 3, 1, 1);
    ExpectLayerMatches(eigen_conv, shared_conv_, batch, "conv batch " + std::to_string(batch), rng,
                       &worst);
    Linear<float> eigen_fc(256, 11);
    ExpectLayerMatches(eigen_fc, shared_fc_, batch, "linear batch " + std::to_string(batch), rng,
                       &worst);
  }
  worst.Print("many batch sizes");
}

PolicyNetSpec CriticSpec() {
  PolicyNetSpec critic;
  critic.in_channels = 11;
  critic.heads = {ValueHead()};
  return critic;
}

// One forward + backward of a SPEC network on `batch` random samples: head outputs then gradients.
struct NetRun {
  std::vector<float> outputs, grads;
};
NetRun RunNet(PolicyNet<float>& net, const std::vector<float>& obs, const std::vector<float>& emb,
              const std::vector<std::vector<float>>& d_heads, int batch) {
  net.ZeroGrad();
  net.Forward(obs.data(), emb.empty() ? nullptr : emb.data(), batch);
  NetRun r;
  std::vector<const float*> d;
  for (int h = 0; h < static_cast<int>(d_heads.size()); ++h) {
    const int n = batch * net.spec().heads[h].outputs;
    r.outputs.insert(r.outputs.end(), net.head_output(h), net.head_output(h) + n);
    d.push_back(d_heads[h].data());
  }
  net.Backward(d, batch);
  r.grads.assign(net.grads().begin(), net.grads().end());
  return r;
}

struct NetCase {
  std::vector<float> obs, emb;
  std::vector<std::vector<float>> d_heads;
};
NetCase MakeNetCase(const PolicyNet<float>& net, int batch, Rng& rng) {
  NetCase c;
  c.obs = Random(batch * net.obs_size(), rng);
  c.emb = Random(batch * net.spec().embedding_dim, rng);
  for (const HeadSpec& h : net.spec().heads) c.d_heads.push_back(Random(batch * h.outputs, rng));
  return c;
}

TEST_F(OneDnnTest, SpecNetworksMatchEigen) {
  for (const PolicyNetSpec& spec : {PolicyNetSpec(), CriticSpec()}) {
    PolicyNet<float> net(spec);
    Rng rng(4);
    net.Init(rng);
    for (float& p : net.params()) p += static_cast<float>(0.05 * rng.Normal());  // biases != 0
    const int batch = 7;
    const NetCase c = MakeNetCase(net, batch, rng);
    SetBackend(Backend::kEigen);
    const NetRun e = RunNet(net, c.obs, c.emb, c.d_heads, batch);
    SetBackend(Backend::kOneDnn);
    const NetRun o = RunNet(net, c.obs, c.emb, c.d_heads, batch);
    const double out = RelDiff(o.outputs.data(), e.outputs.data(), e.outputs.size());
    EXPECT_LE(out, kTolerance);
    double grads = 0.0;
    for (const TensorSlot& s : net.slots()) {
      const double d = RelDiff(o.grads.data() + s.offset, e.grads.data() + s.offset, s.size());
      EXPECT_LE(d, kTolerance) << s.name;
      grads = std::max(grads, d);
    }
    std::printf("SPEC %s: max relative difference oneDNN vs Eigen: outputs %.2g, gradients %.2g\n",
                spec.in_channels == 11 ? "critic" : "actor", out, grads);
  }
}

// The PPO update's pattern: actor and critic in two OpenMP sections (each then one thread, and
// oneDNN runs single-threaded there), against one after the other at 1 and at 2 threads. Each
// network meets a batch size first at 2 threads outside a parallel region, so the sections must
// not reuse primitives built for 2 threads.
TEST_F(OneDnnTest, ConcurrentSectionsMatchSerial) {
  PolicyNet<float> actor{PolicyNetSpec()}, critic{CriticSpec()};
  Rng rng(5);
  actor.Init(rng);
  critic.Init(rng);
  const int batch = 64;
  const NetCase ca = MakeNetCase(actor, batch, rng), cc = MakeNetCase(critic, batch, rng);
  SetBackend(Backend::kOneDnn);
  const int omp_threads = omp_get_max_threads();

  SetNumThreads(2);
  const NetRun a2 = RunNet(actor, ca.obs, ca.emb, ca.d_heads, batch);
  const NetRun c2 = RunNet(critic, cc.obs, cc.emb, cc.d_heads, batch);
  SetNumThreads(1);
  const NetRun a1 = RunNet(actor, ca.obs, ca.emb, ca.d_heads, batch);
  const NetRun c1 = RunNet(critic, cc.obs, cc.emb, cc.d_heads, batch);

  SetNumThreads(2);
  NetRun ap, cp;
  int section_threads[2] = {0, 0};
  bool in_parallel[2] = {false, false};
  for (int repeat = 0; repeat < 3; ++repeat) {
    RunConcurrently(
        [&] {
          in_parallel[0] = omp_in_parallel() != 0;
          section_threads[0] = NumThreads();
          ap = RunNet(actor, ca.obs, ca.emb, ca.d_heads, batch);
        },
        [&] {
          in_parallel[1] = omp_in_parallel() != 0;
          section_threads[1] = NumThreads();
          cp = RunNet(critic, cc.obs, cc.emb, cc.d_heads, batch);
        });
    EXPECT_TRUE(in_parallel[0] && in_parallel[1]);
    EXPECT_EQ(section_threads[0], 1);
    EXPECT_EQ(section_threads[1], 1);
    // One thread in a section runs the same primitives as one thread serially: the same bits.
    EXPECT_EQ(ap.outputs, a1.outputs);
    EXPECT_EQ(ap.grads, a1.grads);
    EXPECT_EQ(cp.outputs, c1.outputs);
    EXPECT_EQ(cp.grads, c1.grads);
  }
  // Two threads sum in another order: equal to float rounding.
  EXPECT_LE(RelDiff(a2.outputs.data(), a1.outputs.data(), a1.outputs.size()), kTolerance);
  EXPECT_LE(RelDiff(a2.grads.data(), a1.grads.data(), a1.grads.size()), kTolerance);
  EXPECT_LE(RelDiff(c2.outputs.data(), c1.outputs.data(), c1.outputs.size()), kTolerance);
  EXPECT_LE(RelDiff(c2.grads.data(), c1.grads.data(), c1.grads.size()), kTolerance);
  // And the process's OpenMP thread count is left as it was.
  EXPECT_EQ(omp_get_max_threads(), omp_threads);
}

}  // namespace
}  // namespace locus::nn
