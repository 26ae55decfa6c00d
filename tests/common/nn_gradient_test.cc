// Finite-difference gradient checks (double precision) for every layer, loss and network.
#include <cmath>
#include <functional>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "common/nn/layers.h"
#include "common/nn/losses.h"
#include "common/nn/models.h"
#include "common/rng.h"

namespace locus::nn {
namespace {

using Fn = std::function<double()>;

// Central differences of f with respect to every entry of x, compared with `analytic`.
void ExpectGradient(std::vector<double>& x, const std::vector<double>& analytic, const Fn& f,
                    const char* what, double tol = 1e-6) {
  ASSERT_EQ(x.size(), analytic.size()) << what;
  const double eps = 1e-6;
  double worst = 0.0;
  for (size_t i = 0; i < x.size(); ++i) {
    const double saved = x[i];
    x[i] = saved + eps;
    const double up = f();
    x[i] = saved - eps;
    const double down = f();
    x[i] = saved;
    const double numeric = (up - down) / (2 * eps);
    const double err = std::fabs(numeric - analytic[i]) / std::max(1.0, std::fabs(numeric));
    worst = std::max(worst, err);
    ASSERT_LT(err, tol) << what << " entry " << i << ": numeric " << numeric << " analytic "
                        << analytic[i];
  }
  SUCCEED() << what << " worst relative error " << worst;
}

std::vector<double> RandomDoubles(size_t n, Rng& rng, double scale = 1.0) {
  std::vector<double> v(n);
  for (double& x : v) x = scale * rng.Normal();
  return v;
}

// Checks a layer: loss = sum(out * weights), gradients w.r.t. input and parameters.
void CheckLayer(Layer<double>& layer, int batch, Rng& rng, const char* what) {
  const size_t in_n = batch * layer.in_shape().size(), out_n = batch * layer.out_shape().size();
  std::vector<double> params = RandomDoubles(layer.num_params(), rng, 0.5);
  std::vector<double> grads(params.size(), 0.0);
  layer.Bind(params.data(), grads.data());
  std::vector<double> x = RandomDoubles(in_n, rng);
  const std::vector<double> w = RandomDoubles(out_n, rng);
  std::vector<double> out(out_n), d_in(in_n);
  auto loss = [&] {
    layer.Forward(x.data(), out.data(), batch);
    double s = 0.0;
    for (size_t i = 0; i < out_n; ++i) s += out[i] * w[i];
    return s;
  };
  loss();
  layer.Backward(x.data(), out.data(), w.data(), d_in.data(), batch);
  ExpectGradient(x, d_in, loss, what);
  if (!params.empty()) {
    const std::vector<double> analytic = grads;
    ExpectGradient(params, analytic, loss, what);
  }
}

TEST(GradientTest, Conv2dNchwInput) {
  Rng rng(1);
  Conv2d<double> conv(Shape::NCHW(3, 5, 5), 4, 3, 1, 1);
  CheckLayer(conv, 2, rng, "conv2d nchw");
}

TEST(GradientTest, Conv2dNhwcStridedUnpadded) {
  Rng rng(2);
  Conv2d<double> conv(Shape::NHWC(2, 7, 6), 3, 3, 2, 0);
  EXPECT_EQ(conv.out_shape().height, 3);
  EXPECT_EQ(conv.out_shape().width, 2);
  CheckLayer(conv, 3, rng, "conv2d nhwc stride 2");
}

TEST(GradientTest, Conv2dStride2Padded) {
  Rng rng(3);
  Conv2d<double> conv(Shape::NCHW(1, 6, 6), 2, 3, 2, 1);
  CheckLayer(conv, 2, rng, "conv2d stride 2 pad 1");
}

TEST(GradientTest, Linear) {
  Rng rng(4);
  Linear<double> fc(7, 5);
  CheckLayer(fc, 4, rng, "linear");
}

TEST(GradientTest, ReLU) {
  Rng rng(5);
  ReLU<double> relu(Shape::Flat(20));
  CheckLayer(relu, 3, rng, "relu");
}

TEST(GradientTest, Sigmoid) {
  Rng rng(6);
  Sigmoid<double> sigmoid(Shape::Flat(9));
  CheckLayer(sigmoid, 3, rng, "sigmoid");
}

TEST(GradientTest, MaxPool) {
  Rng rng(7);
  MaxPool2d<double> pool(Shape::NHWC(3, 7, 7), 2, 2);
  EXPECT_EQ(pool.out_shape().height, 3);  // floor mode: 7 -> 3
  CheckLayer(pool, 2, rng, "maxpool");
}

TEST(GradientTest, FlattenAndReshape) {
  Rng rng(8);
  Flatten<double> flatten(Shape::NHWC(3, 2, 4));
  CheckLayer(flatten, 2, rng, "flatten");
  Reshape<double> reshape(Shape::Flat(24), Shape::NCHW(3, 2, 4));
  CheckLayer(reshape, 2, rng, "reshape");
}

TEST(GradientTest, MseLoss) {
  Rng rng(9);
  std::vector<double> p = RandomDoubles(12, rng), t = RandomDoubles(12, rng), d(12), scratch(12);
  MseLoss(p.data(), t.data(), 12, d.data());
  ExpectGradient(
      p, d, [&] { return MseLoss(p.data(), t.data(), 12, scratch.data()); }, "mse");
}

TEST(GradientTest, BceWithLogits) {
  Rng rng(10);
  std::vector<double> z = RandomDoubles(12, rng, 3.0), t(12), d(12), scratch(12);
  for (size_t i = 0; i < t.size(); ++i) t[i] = rng.Uniform();
  BceWithLogitsLoss(z.data(), t.data(), 12, d.data());
  ExpectGradient(
      z, d, [&] { return BceWithLogitsLoss(z.data(), t.data(), 12, scratch.data()); }, "bce");
}

TEST(GradientTest, PpoLossAllTerms) {
  for (bool clip_value : {false, true}) {
    Rng rng(11);
    const int n = 16, k = 11;
    std::vector<double> logits = RandomDoubles(n * k, rng), values = RandomDoubles(n, rng);
    std::vector<uint8_t> masks(n * k, 1);
    std::vector<int32_t> taken(n);
    std::vector<double> old_logp(n), adv = RandomDoubles(n, rng), ret = RandomDoubles(n, rng),
                                     old_v = RandomDoubles(n, rng);
    std::vector<double> logp(n * k);
    for (int i = 0; i < n; ++i) {
      masks[i * k + (i % 8)] = 0;
      taken[i] = (i % 8) + 1 < k ? (i % 8) + 1 : 8;
    }
    MaskedLogSoftmax(logits.data(), masks.data(), n, k, logp.data());
    // Behaviour log-probs near the current ones so that some ratios clip and some do not.
    for (int i = 0; i < n; ++i) old_logp[i] = logp[i * k + taken[i]] + 0.4 * rng.Normal();
    PpoMinibatch<double> mb{n,          k,          masks.data(), taken.data(), old_logp.data(),
                            adv.data(), ret.data(), old_v.data()};
    PpoLossOptions o;
    o.clip_value = clip_value;
    o.entropy_coef = 0.05;
    std::vector<double> d_logits(n * k), d_values(n), s1(n * k), s2(n * k), s3(n);
    const PpoLossStats stats =
        PpoLoss(mb, logits.data(), values.data(), o, logp.data(), d_logits.data(), d_values.data());
    EXPECT_GT(stats.clip_fraction, 0.0);
    EXPECT_LT(stats.clip_fraction, 1.0);
    auto total = [&] {
      return PpoLoss(mb, logits.data(), values.data(), o, s1.data(), s2.data(), s3.data()).total;
    };
    ExpectGradient(logits, d_logits, total, "ppo logits", 1e-5);
    ExpectGradient(values, d_values, total, "ppo values", 1e-5);
  }
}

TEST(GradientTest, PpoLossWithImitationOfExpertLabels) {
  Rng rng(12);
  const int n = 12, k = 11;
  std::vector<double> logits = RandomDoubles(n * k, rng), values = RandomDoubles(n, rng);
  std::vector<uint8_t> masks(n * k, 1);
  std::vector<int32_t> taken(n), expert(n);
  std::vector<double> old_logp(n), adv = RandomDoubles(n, rng), ret = RandomDoubles(n, rng),
                                   old_v = RandomDoubles(n, rng), logp(n * k);
  for (int i = 0; i < n; ++i) {
    masks[i * k + 10] = i % 2;  // flag 10 masked on even rows
    taken[i] = i % 9;
    expert[i] = i % 4 == 3 ? -1 : (i * 5) % 10;  // every fourth sample unlabelled
  }
  MaskedLogSoftmax(logits.data(), masks.data(), n, k, logp.data());
  for (int i = 0; i < n; ++i) old_logp[i] = logp[i * k + taken[i]] + 0.3 * rng.Normal();
  PpoMinibatch<double> mb{n,          k,          masks.data(), taken.data(), old_logp.data(),
                          adv.data(), ret.data(), old_v.data(), expert.data()};
  PpoLossOptions o;
  o.imitation_coef = 0.7;
  std::vector<double> d_logits(n * k), d_values(n), s1(n * k), s2(n * k), s3(n);
  const PpoLossStats with =
      PpoLoss(mb, logits.data(), values.data(), o, logp.data(), d_logits.data(), d_values.data());
  // The loss is the plain PPO loss plus coef x the mean cross-entropy of the labels.
  double ce = 0.0;
  for (int i = 0; i < n; ++i)
    if (expert[i] >= 0) ce -= logp[i * k + expert[i]] / n;
  PpoLossOptions plain = o;
  plain.imitation_coef = 0.0;
  const PpoLossStats without =
      PpoLoss(mb, logits.data(), values.data(), plain, s1.data(), s2.data(), s3.data());
  EXPECT_NEAR(with.imitation_loss, ce, 1e-12);
  EXPECT_NEAR(with.total, without.total + 0.7 * ce, 1e-12);
  EXPECT_NEAR(with.labelled, 9.0 / 12.0, 1e-12);
  auto total = [&] {
    return PpoLoss(mb, logits.data(), values.data(), o, s1.data(), s2.data(), s3.data()).total;
  };
  ExpectGradient(logits, d_logits, total, "ppo + imitation logits", 1e-5);
  // Labels equal to the greedy actions agree on every labelled sample.
  for (int i = 0; i < n; ++i)
    if (expert[i] >= 0) expert[i] = MaskedArgmax(logits.data() + i * k, masks.data() + i * k, k);
  EXPECT_NEAR(PpoLoss(mb, logits.data(), values.data(), o, s1.data(), s2.data(), s3.data())
                  .expert_agreement,
              9.0 / 12.0, 1e-12);
}

TEST(GradientTest, PolicyNetEndToEnd) {
  Rng rng(12);
  PolicyNetSpec spec;
  spec.in_channels = 3;
  spec.window = 5;
  spec.embedding_dim = 4;
  spec.conv = {{4, 3, 1, 1}, {5, 3, 1, 1}};
  spec.pool = 2;
  spec.hidden = {6, 5};
  spec.heads = {ActionHead(4), ValueHead()};
  PolicyNet<double> net(spec);
  net.Init(rng);
  for (double& p : net.params()) p += 0.1 * rng.Normal();  // non-zero biases
  const int batch = 3;
  std::vector<double> obs = RandomDoubles(batch * net.obs_size(), rng),
                      emb = RandomDoubles(batch * 4, rng);
  const std::vector<double> w0 = RandomDoubles(batch * 4, rng), w1 = RandomDoubles(batch, rng);
  auto loss = [&] {
    net.Forward(obs.data(), emb.data(), batch);
    double s = 0.0;
    for (int i = 0; i < batch * 4; ++i) s += net.head_output(0)[i] * w0[i];
    for (int i = 0; i < batch; ++i) s += net.head_output(1)[i] * w1[i];
    return s;
  };
  net.ZeroGrad();
  loss();
  const double* d[] = {w0.data(), w1.data()};
  net.Backward(d, batch);
  const std::vector<double> analytic(net.grads().begin(), net.grads().end());
  std::vector<double> params(net.params().begin(), net.params().end());
  ExpectGradient(
      params, analytic,
      [&] {
        std::copy(params.begin(), params.end(), net.params().begin());
        return loss();
      },
      "policy net params");
}

TEST(GradientTest, FrozenTrunkLeavesTrunkGradientsZero) {
  Rng rng(13);
  PolicyNetSpec spec;
  spec.in_channels = 2;
  spec.window = 5;
  spec.embedding_dim = 0;
  spec.conv = {{3, 3, 1, 1}};
  spec.hidden = {4};
  spec.heads = {ActionHead(3), EstimateHead()};
  PolicyNet<double> net(spec);
  net.Init(rng);
  net.SetTrunkFrozen(true);
  net.SetHeadFrozen(0, true);
  std::vector<double> obs = RandomDoubles(2 * net.obs_size(), rng), w = RandomDoubles(4, rng);
  net.ZeroGrad();
  net.Forward(obs.data(), nullptr, 2);
  const double* d[] = {nullptr, w.data()};
  net.Backward(d, 2);
  double trunk = 0.0, estimate = 0.0;
  for (const TensorSlot& s : net.slots()) {
    double norm = 0.0;
    for (int64_t i = 0; i < s.size(); ++i) norm += std::fabs(net.grads()[s.offset + i]);
    (s.name.rfind("head.estimate", 0) == 0 ? estimate : trunk) += norm;
  }
  EXPECT_EQ(trunk, 0.0);
  EXPECT_GT(estimate, 0.0);
}

TEST(GradientTest, LayoutAutoencoderEndToEnd) {
  Rng rng(14);
  AutoencoderSpec spec;
  spec.height = 6;
  spec.width = 5;
  spec.embedding_dim = 3;
  spec.encoder_conv = {{2, 3, 1, 1}, {3, 3, 2, 1}, {2, 3, 2, 1}};
  spec.encoder_hidden = 4;
  spec.decoder_hidden = 4;
  spec.decoder_channels = 2;
  LayoutCoder<double> enc(spec, LayoutCoder<double>::Part::kEncoder);
  LayoutCoder<double> dec(spec, LayoutCoder<double>::Part::kDecoder);
  enc.Init(rng);
  dec.Init(rng);
  for (double& p : enc.params()) p += 0.1 * rng.Normal();
  for (double& p : dec.params()) p += 0.1 * rng.Normal();
  const int batch = 2, hw = 30;
  std::vector<double> layout(batch * hw);
  for (double& v : layout) v = rng.Bernoulli(0.3) ? 1.0 : 0.0;
  std::vector<double> d_logits(batch * hw), scratch(batch * hw), d_emb(batch * 3);
  auto loss = [&] {
    const double* e = enc.Forward(layout.data(), batch);
    const double* z = dec.Forward(e, batch);
    return BceWithLogitsLoss(z, layout.data(), batch * hw, scratch.data());
  };
  enc.ZeroGrad();
  dec.ZeroGrad();
  const double* e = enc.Forward(layout.data(), batch);
  const double* z = dec.Forward(e, batch);
  BceWithLogitsLoss(z, layout.data(), batch * hw, d_logits.data());
  dec.Backward(d_logits.data(), d_emb.data(), batch);
  enc.Backward(d_emb.data(), nullptr, batch);
  const std::vector<double> g_enc(enc.grads().begin(), enc.grads().end());
  const std::vector<double> g_dec(dec.grads().begin(), dec.grads().end());
  std::vector<double> pe(enc.params().begin(), enc.params().end());
  std::vector<double> pd(dec.params().begin(), dec.params().end());
  ExpectGradient(
      pe, g_enc,
      [&] {
        std::copy(pe.begin(), pe.end(), enc.params().begin());
        return loss();
      },
      "encoder params");
  ExpectGradient(
      pd, g_dec,
      [&] {
        std::copy(pd.begin(), pd.end(), dec.params().begin());
        return loss();
      },
      "decoder params");
}

TEST(NetworkTest, SpecActorAndCriticSizes) {
  PolicyNetSpec actor;
  PolicyNet<float> a(actor);
  EXPECT_EQ(a.num_params(), 353611);  // SPEC: about 353k
  EXPECT_NEAR(static_cast<double>(a.MacsPerSample()), 0.64e6, 0.01e6);
  PolicyNetSpec critic;
  critic.in_channels = 11;
  critic.heads = {ValueHead()};
  PolicyNet<float> c(critic);
  EXPECT_EQ(c.num_params(), 353611 - 11 * 257 + 257 + 2 * 9 * 16);
  // Tensor manifest: contiguous, in buffer order, PyTorch shapes.
  int64_t offset = 0;
  for (const TensorSlot& s : a.slots()) {
    EXPECT_EQ(s.offset, offset) << s.name;
    offset += s.size();
  }
  EXPECT_EQ(offset, a.num_params());
  EXPECT_EQ(a.slots()[0].name, "conv.conv1.weight");
  EXPECT_EQ(a.slots()[0].shape, (std::vector<int64_t>{16, 9, 3, 3}));
}

}  // namespace
}  // namespace locus::nn
