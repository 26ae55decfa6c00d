#include "common/nn/models.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "common/check.h"

namespace locus::nn {
namespace {

const double kReluGain = std::sqrt(2.0);

ConvSpec ConvFromConfig(const config::ConvLayerConfig& c) {
  return {c.out_channels(), c.kernel(), c.stride(), c.padding()};
}

// Walks the convolutions from (channels, height, width), checking each and the feature maps;
// adds their parameters to *params and leaves the output map in the arguments.
Status WalkConvs(const std::vector<ConvSpec>& convs, int& channels, int& height, int& width,
                 std::string_view field, int64_t* params) {
  if (convs.size() > 16)
    return InvalidArgument(fmt::format("{}: {} convolutions, at most 16", field, convs.size()));
  for (size_t i = 0; i < convs.size(); ++i) {
    const ConvSpec& c = convs[i];
    if (c.out_channels < 1 || c.out_channels > 1024 || c.kernel < 1 || c.kernel > 7 ||
        c.stride < 1 || c.stride > 4 || c.padding < 0 || c.padding > 3)
      return InvalidArgument(
          fmt::format("{}[{}] = {{out_channels {} kernel {} stride {} padding {}}} is out of range "
                      "(out_channels 1..1024, kernel 1..7, stride 1..4, padding 0..3)",
                      field, i, c.out_channels, c.kernel, c.stride, c.padding));
    if (height + 2 * c.padding < c.kernel || width + 2 * c.padding < c.kernel)
      return InvalidArgument(fmt::format("{}[{}]: kernel {} is larger than the padded {} x {} map",
                                         field, i, c.kernel, height, width));
    *params += int64_t{c.out_channels} * channels * c.kernel * c.kernel + c.out_channels;
    height = (height + 2 * c.padding - c.kernel) / c.stride + 1;
    width = (width + 2 * c.padding - c.kernel) / c.stride + 1;
    channels = c.out_channels;
  }
  return Status::Ok();
}

Status CheckParams(int64_t params, std::string_view what) {
  if (params > kMaxParams)
    return InvalidArgument(fmt::format("{} would have {} parameters, more than the limit {}", what,
                                       params, kMaxParams));
  return Status::Ok();
}

}  // namespace

PolicyNetSpec PolicyNetSpec::FromConfig(const config::PolicyNetConfig& config, int in_channels,
                                        int window, int embedding_dim,
                                        std::vector<HeadSpec> heads) {
  PolicyNetSpec spec;
  spec.in_channels = in_channels;
  spec.window = window;
  spec.embedding_dim = embedding_dim;
  if (config.conv_size() > 0) {
    spec.conv.clear();
    for (const auto& c : config.conv()) spec.conv.push_back(ConvFromConfig(c));
  }
  spec.pool = config.pool();
  if (config.hidden_size() > 0) spec.hidden.assign(config.hidden().begin(), config.hidden().end());
  spec.heads = std::move(heads);
  return spec;
}

Status PolicyNetSpec::Validate() const {
  if (in_channels < 1 || in_channels > 64)
    return InvalidArgument(fmt::format("in_channels = {} is out of range [1, 64]", in_channels));
  if (window < 1 || window > 101)
    return InvalidArgument(fmt::format("window = {} is out of range [1, 101]", window));
  if (embedding_dim < 0 || embedding_dim > 4096)
    return InvalidArgument(
        fmt::format("embedding_dim = {} is out of range [0, 4096]", embedding_dim));
  if (conv.empty()) return InvalidArgument("model.net.conv: at least one convolution is needed");
  int64_t conv_params = 0;
  int c = in_channels, h = window, w = window;
  LOCUS_RETURN_IF_ERROR(WalkConvs(conv, c, h, w, "model.net.conv", &conv_params));
  if (pool < 1 || pool > h || pool > w)
    return InvalidArgument(fmt::format("model.net.pool = {} must be in [1, {}] for a {} x {} map",
                                       pool, std::min(h, w), h, w));
  if (hidden.empty()) return InvalidArgument("model.net.hidden: at least one layer is needed");
  if (hidden.size() > 16)
    return InvalidArgument(fmt::format("model.net.hidden: {} layers, at most 16", hidden.size()));
  for (size_t i = 0; i < hidden.size(); ++i)
    if (hidden[i] < 1 || hidden[i] > 16384)
      return InvalidArgument(
          fmt::format("model.net.hidden[{}] = {} is out of range [1, 16384]", i, hidden[i]));
  if (heads.empty() || heads.size() > 8)
    return InvalidArgument(fmt::format("a policy net has 1..8 heads, not {}", heads.size()));
  // Up to 11^5 outputs: the DDQN baseline's head scores every joint action of 5 agents.
  for (const HeadSpec& head : heads)
    if (head.outputs < 1 || head.outputs > 161051)
      return InvalidArgument(
          fmt::format("head '{}' has {} outputs, allowed 1..161051", head.name, head.outputs));
  // Every size is bounded now, so the count cannot overflow int64.
  return CheckParams(ParamCount(), "the policy net");
}

int64_t PolicyNetSpec::ParamCount() const {
  int64_t params = 0;
  int c = in_channels, h = window, w = window;
  LOCUS_CHECK(WalkConvs(conv, c, h, w, "conv", &params).ok());
  if (pool > 1) {
    h = (h - pool) / pool + 1;
    w = (w - pool) / pool + 1;
  }
  int64_t width = int64_t{c} * h * w + embedding_dim;
  for (int hd : hidden) {
    params += width * hd + hd;
    width = hd;
  }
  for (const HeadSpec& head : heads) params += width * head.outputs + head.outputs;
  return params;
}

template <typename T>
PolicyNet<T>::PolicyNet(const PolicyNetSpec& spec)
    : spec_(spec),
      conv_(Shape::NCHW(spec.in_channels, spec.window, spec.window)),
      mlp_(Shape::Flat(1)) {
  LOCUS_CHECK_MSG(spec_.Validate().ok(), spec_.Validate().message().c_str());
  for (size_t i = 0; i < spec_.conv.size(); ++i) {
    const ConvSpec& c = spec_.conv[i];
    conv_.Add(fmt::format("conv{}", i + 1),
              std::make_unique<Conv2d<T>>(conv_.out_shape(), c.out_channels, c.kernel, c.stride,
                                          c.padding),
              kReluGain);
    conv_.Add(fmt::format("relu{}", i + 1), std::make_unique<ReLU<T>>(conv_.out_shape()));
  }
  if (spec_.pool > 1)
    conv_.Add("pool", std::make_unique<MaxPool2d<T>>(conv_.out_shape(), spec_.pool, spec_.pool));
  conv_.Add("flatten", std::make_unique<Flatten<T>>(conv_.out_shape()));
  conv_features_ = conv_.out_shape().size();

  mlp_ = Sequential<T>(Shape::Flat(static_cast<int>(conv_features_ + spec_.embedding_dim)));
  int width = static_cast<int>(conv_features_ + spec_.embedding_dim);
  for (size_t i = 0; i < spec_.hidden.size(); ++i) {
    mlp_.Add(fmt::format("fc{}", i + 1), std::make_unique<Linear<T>>(width, spec_.hidden[i]),
             kReluGain);
    mlp_.Add(fmt::format("relu{}", i + 1), std::make_unique<ReLU<T>>(Shape::Flat(spec_.hidden[i])));
    width = spec_.hidden[i];
  }
  for (const HeadSpec& head : spec_.heads)
    heads_.push_back(std::make_unique<Linear<T>>(width, head.outputs));
  head_out_.resize(heads_.size());

  // One buffer: conv, mlp, then each head.
  int64_t offset = 0;
  conv_.AppendSlots("conv", offset, &slots_);
  offset += conv_.num_params();
  mlp_.AppendSlots("mlp", offset, &slots_);
  offset += mlp_.num_params();
  std::vector<int64_t> head_offsets;
  for (size_t h = 0; h < heads_.size(); ++h) {
    head_offsets.push_back(offset);
    for (const ParamSpec& p : heads_[h]->Params()) {
      slots_.push_back({"head." + spec_.heads[h].name + "." + p.name, p.shape, offset});
      offset += p.size();
    }
  }
  params_.assign(offset, T(0));
  grads_.assign(offset, T(0));
  conv_.Bind(params_.data(), grads_.data());
  mlp_.Bind(params_.data() + conv_.num_params(), grads_.data() + conv_.num_params());
  for (size_t h = 0; h < heads_.size(); ++h)
    heads_[h]->Bind(params_.data() + head_offsets[h], grads_.data() + head_offsets[h]);
}

template <typename T>
int64_t PolicyNet<T>::MacsPerSample() const {
  int64_t macs = conv_.MacsPerSample() + mlp_.MacsPerSample();
  for (const auto& h : heads_) macs += h->MacsPerSample();
  return macs;
}

template <typename T>
int PolicyNet<T>::head_index(const std::string& name) const {
  for (size_t h = 0; h < spec_.heads.size(); ++h)
    if (spec_.heads[h].name == name) return static_cast<int>(h);
  return -1;
}

template <typename T>
void PolicyNet<T>::Init(Rng& rng) {
  conv_.Init(rng);
  mlp_.Init(rng);
  for (size_t h = 0; h < heads_.size(); ++h) heads_[h]->Init(rng, spec_.heads[h].init_gain);
}

template <typename T>
void PolicyNet<T>::ZeroGrad() {
  std::fill(grads_.begin(), grads_.end(), T(0));
}

template <typename T>
void PolicyNet<T>::SetTrunkFrozen(bool frozen) {
  conv_.SetFrozen(frozen);
  mlp_.SetFrozen(frozen);
}

template <typename T>
void PolicyNet<T>::SetConvFrozen(bool frozen) {
  conv_.SetFrozen(frozen);
}

template <typename T>
void PolicyNet<T>::Forward(const T* obs, const T* embedding, int batch) {
  ForwardTrunk(obs, embedding, batch);
  for (size_t h = 0; h < heads_.size(); ++h) ForwardHead(static_cast<int>(h), batch);
}

template <typename T>
void PolicyNet<T>::ForwardTrunk(const T* obs, const T* embedding, int batch) {
  const T* conv_out = conv_.Forward(obs, batch);
  const int64_t e = spec_.embedding_dim, f = conv_features_, width = f + e;
  concat_.resize(static_cast<size_t>(batch * width));
  for (int b = 0; b < batch; ++b) {
    std::copy_n(conv_out + b * f, f, concat_.data() + b * width);
    if (e > 0) std::copy_n(embedding + b * e, e, concat_.data() + b * width + f);
  }
  features_ = mlp_.Forward(concat_.data(), batch);
}

template <typename T>
void PolicyNet<T>::ForwardHead(int head, int batch) {
  head_out_[head].resize(static_cast<size_t>(batch) * spec_.heads[head].outputs);
  heads_[head]->Forward(features_, head_out_[head].data(), batch);
}

template <typename T>
void PolicyNet<T>::Backward(std::span<const T* const> d_heads, int batch) {
  LOCUS_CHECK(d_heads.size() == heads_.size());
  const int64_t feat = feature_size();
  d_features_.assign(static_cast<size_t>(batch * feat), T(0));
  d_head_tmp_.resize(d_features_.size());
  bool any = false;
  for (size_t h = 0; h < heads_.size(); ++h) {
    if (d_heads[h] == nullptr) continue;
    heads_[h]->Backward(features_, head_out_[h].data(), d_heads[h], d_head_tmp_.data(), batch);
    VecMap<T>(d_features_.data(), batch * feat) += ConstVecMap<T>(d_head_tmp_.data(), batch * feat);
    any = true;
  }
  if (any) BackwardTrunk(d_features_.data(), batch);
}

template <typename T>
void PolicyNet<T>::BackwardTrunk(const T* d_features, int batch) {
  if (conv_.layer(0).frozen() && mlp_.layer(0).frozen()) return;
  const int64_t f = conv_features_, width = f + spec_.embedding_dim;
  d_concat_.resize(static_cast<size_t>(batch * width));
  mlp_.Backward(d_features, d_concat_.data(), batch);
  d_conv_.resize(static_cast<size_t>(batch * f));
  for (int b = 0; b < batch; ++b)
    std::copy_n(d_concat_.data() + b * width, f, d_conv_.data() + b * f);
  conv_.Backward(d_conv_.data(), nullptr, batch);
}

AutoencoderSpec AutoencoderSpec::FromConfig(const config::AutoencoderConfig& config, int height,
                                            int width) {
  AutoencoderSpec spec;
  spec.height = height;
  spec.width = width;
  spec.embedding_dim = config.embedding_dim();
  if (config.encoder_conv_size() > 0) {
    spec.encoder_conv.clear();
    for (const auto& c : config.encoder_conv()) spec.encoder_conv.push_back(ConvFromConfig(c));
  }
  spec.encoder_hidden = config.encoder_hidden();
  spec.decoder_hidden = config.decoder_hidden();
  spec.decoder_channels = config.decoder_channels();
  spec.decoder_outputs = config.decode_pockets() ? 2 : 1;
  return spec;
}

Status AutoencoderSpec::Validate() const {
  if (height < 1 || height > 256 || width < 1 || width > 256)
    return InvalidArgument(
        fmt::format("autoencoder: layout {} x {} is out of range [1, 256]", height, width));
  if (embedding_dim < 1 || embedding_dim > 4096)
    return InvalidArgument(fmt::format(
        "model.autoencoder.embedding_dim = {} is out of range [1, 4096]", embedding_dim));
  if (encoder_conv.empty())
    return InvalidArgument("model.autoencoder.encoder_conv: at least one convolution is needed");
  auto check = [](int v, std::string_view name) -> Status {
    if (v < 1 || v > 16384)
      return InvalidArgument(
          fmt::format("model.autoencoder.{} = {} is out of range [1, 16384]", name, v));
    return Status::Ok();
  };
  LOCUS_RETURN_IF_ERROR(check(encoder_hidden, "encoder_hidden"));
  LOCUS_RETURN_IF_ERROR(check(decoder_hidden, "decoder_hidden"));
  if (decoder_channels < 1 || decoder_channels > 64)
    return InvalidArgument(fmt::format(
        "model.autoencoder.decoder_channels = {} is out of range [1, 64]", decoder_channels));
  if (decoder_outputs < 1 || decoder_outputs > 2)
    return InvalidArgument(
        fmt::format("autoencoder: decoder_outputs = {} is out of range [1, 2]", decoder_outputs));
  int64_t params = 0;
  int c = 1, h = height, w = width;
  LOCUS_RETURN_IF_ERROR(
      WalkConvs(encoder_conv, c, h, w, "model.autoencoder.encoder_conv", &params));
  LOCUS_RETURN_IF_ERROR(CheckParams(ParamCount(true), "the layout encoder"));
  return CheckParams(ParamCount(false), "the layout decoder");
}

int64_t AutoencoderSpec::ParamCount(bool encoder) const {
  if (encoder) {
    int64_t params = 0;
    int c = 1, h = height, w = width;
    LOCUS_CHECK(WalkConvs(encoder_conv, c, h, w, "conv", &params).ok());
    const int64_t flat = int64_t{c} * h * w;
    return params + flat * encoder_hidden + encoder_hidden +
           int64_t{encoder_hidden} * embedding_dim + embedding_dim;
  }
  const int64_t hw = int64_t{height} * width, ch = decoder_channels, outs = decoder_outputs;
  return int64_t{embedding_dim} * decoder_hidden + decoder_hidden + decoder_hidden * ch * hw +
         ch * hw + ch * ch * 9 + ch + ch * 9 * outs + outs;
}

template <typename T>
LayoutCoder<T>::LayoutCoder(const AutoencoderSpec& spec, Part part)
    : spec_(spec),
      part_(part),
      net_(part == Part::kEncoder ? Shape::NCHW(1, spec.height, spec.width)
                                  : Shape::Flat(spec.embedding_dim)) {
  LOCUS_CHECK_MSG(spec_.Validate().ok(), spec_.Validate().message().c_str());
  const int hw = spec_.height * spec_.width;
  if (part == Part::kEncoder) {
    for (size_t i = 0; i < spec_.encoder_conv.size(); ++i) {
      const ConvSpec& c = spec_.encoder_conv[i];
      net_.Add(fmt::format("conv{}", i + 1),
               std::make_unique<Conv2d<T>>(net_.out_shape(), c.out_channels, c.kernel, c.stride,
                                           c.padding),
               kReluGain);
      net_.Add(fmt::format("relu{}", i + 1), std::make_unique<ReLU<T>>(net_.out_shape()));
    }
    net_.Add("flatten", std::make_unique<Flatten<T>>(net_.out_shape()));
    const int flat = static_cast<int>(net_.out_shape().size());
    net_.Add("fc1", std::make_unique<Linear<T>>(flat, spec_.encoder_hidden), kReluGain);
    net_.Add("relu_fc1", std::make_unique<ReLU<T>>(Shape::Flat(spec_.encoder_hidden)));
    // A linear bottleneck: a sigmoid here saturated early in training and stalled learning.
    net_.Add("fc2", std::make_unique<Linear<T>>(spec_.encoder_hidden, spec_.embedding_dim), 1.0);
  } else {
    const int c = spec_.decoder_channels;
    net_.Add("fc1", std::make_unique<Linear<T>>(spec_.embedding_dim, spec_.decoder_hidden),
             kReluGain);
    net_.Add("relu_fc1", std::make_unique<ReLU<T>>(Shape::Flat(spec_.decoder_hidden)));
    net_.Add("fc2", std::make_unique<Linear<T>>(spec_.decoder_hidden, c * hw), kReluGain);
    net_.Add("relu_fc2", std::make_unique<ReLU<T>>(Shape::Flat(c * hw)));
    net_.Add("reshape", std::make_unique<Reshape<T>>(Shape::Flat(c * hw),
                                                     Shape::NCHW(c, spec_.height, spec_.width)));
    net_.Add("conv1", std::make_unique<Conv2d<T>>(net_.out_shape(), c, 3, 1, 1), kReluGain);
    net_.Add("relu_conv1", std::make_unique<ReLU<T>>(net_.out_shape()));
    net_.Add("conv2", std::make_unique<Conv2d<T>>(net_.out_shape(), spec_.decoder_outputs, 3, 1, 1),
             1.0);
  }
  net_.AppendSlots(part == Part::kEncoder ? "encoder" : "decoder", 0, &slots_);
  params_.assign(net_.num_params(), T(0));
  grads_.assign(net_.num_params(), T(0));
  net_.Bind(params_.data(), grads_.data());
}

template <typename T>
void LayoutCoder<T>::Init(Rng& rng) {
  net_.Init(rng);
}

template <typename T>
void LayoutCoder<T>::ZeroGrad() {
  std::fill(grads_.begin(), grads_.end(), T(0));
}

template class PolicyNet<float>;
template class PolicyNet<double>;
template class LayoutCoder<float>;
template class LayoutCoder<double>;

}  // namespace locus::nn
