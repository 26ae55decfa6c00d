// The networks of SPEC section 2: the policy trunk with heads (actor, critic, estimator, the
// deployed two-head model) and the layout autoencoder's encoder and decoder.
//
// Every network owns one contiguous parameter buffer and one gradient buffer; slots() names each
// tensor ("conv.conv1.weight", PyTorch shapes) with its offset, so a weight snapshot is one flat
// array plus that manifest. T is float for training and inference, double for gradient checks.
#pragma once

#include <span>
#include <string>
#include <vector>

#include "common/nn/sequential.h"
#include "common/proto/config.pb.h"
#include "common/status.h"

namespace locus::nn {

// Upper bound on the parameters of one network (128 MiB of float32), so that a hostile model
// file or config cannot make a loader allocate without limit.
inline constexpr int64_t kMaxParams = int64_t{1} << 25;

struct ConvSpec {
  int out_channels = 16;
  int kernel = 3;
  int stride = 1;
  int padding = 1;
  friend bool operator==(const ConvSpec&, const ConvSpec&) = default;
};

struct HeadSpec {
  std::string name;  // "action", "value", "estimate"
  int outputs = 0;
  double init_gain = 1.0;
  friend bool operator==(const HeadSpec&, const HeadSpec&) = default;
};
inline HeadSpec ActionHead(int actions = 11) { return {"action", actions, 0.01}; }
inline HeadSpec ValueHead() { return {"value", 1, 1.0}; }
inline HeadSpec EstimateHead() { return {"estimate", 2, 1.0}; }

// Architecture of a PolicyNet. Defaults are the SPEC actor.
struct PolicyNetSpec {
  int in_channels = 9;
  int window = 7;
  int embedding_dim = 128;  // 0: no layout embedding input
  std::vector<ConvSpec> conv = {{16, 3, 1, 1}, {32, 3, 1, 1}};
  int pool = 2;  // 1: none
  std::vector<int> hidden = {512, 256};
  std::vector<HeadSpec> heads = {ActionHead()};

  // The trunk from `config` (empty lists take the SPEC defaults), with the given inputs/heads.
  static PolicyNetSpec FromConfig(const config::PolicyNetConfig& config, int in_channels,
                                  int window, int embedding_dim, std::vector<HeadSpec> heads);
  // Checks sizes (positive, bounded, output map not empty, at most kMaxParams parameters);
  // errors name the field. Safe on hostile values: nothing is allocated.
  Status Validate() const;
  // Parameters of the network this spec describes. Precondition: Validate().ok().
  int64_t ParamCount() const;
  friend bool operator==(const PolicyNetSpec&, const PolicyNetSpec&) = default;
};

template <typename T>
class PolicyNet {
 public:
  explicit PolicyNet(const PolicyNetSpec& spec);  // Precondition: spec.Validate().ok()
  PolicyNet(const PolicyNet&) = delete;
  PolicyNet& operator=(const PolicyNet&) = delete;

  const PolicyNetSpec& spec() const { return spec_; }
  int64_t num_params() const { return static_cast<int64_t>(params_.size()); }
  int64_t MacsPerSample() const;
  std::span<T> params() { return params_; }
  std::span<const T> params() const { return params_; }
  std::span<T> grads() { return grads_; }
  const std::vector<TensorSlot>& slots() const { return slots_; }
  int obs_size() const { return spec_.in_channels * spec_.window * spec_.window; }
  int feature_size() const { return spec_.hidden.back(); }
  // Index of the head called `name`, or -1.
  int head_index(const std::string& name) const;

  void Init(Rng& rng);  // orthogonal init (gain sqrt 2 for ReLU layers, the heads' own gains)
  void ZeroGrad();
  void SetTrunkFrozen(bool frozen);
  // The convolutions alone (the fully connected trunk layers keep their state).
  void SetConvFrozen(bool frozen);
  void SetHeadFrozen(int head, bool frozen) { heads_[head]->set_frozen(frozen); }

  // obs [batch, in_channels n n] (NCHW per sample), embedding [batch, embedding_dim].
  // The pointers must stay valid until Backward.
  void Forward(const T* obs, const T* embedding, int batch);
  // Forward of the trunk alone, for a caller that needs few of a head's outputs (the DDQN's
  // update reads one of its 11^N per sample): features() is set, head_output() is not.
  void ForwardTrunk(const T* obs, const T* embedding, int batch);
  const T* features() const { return features_; }                          // [batch, hidden.back()]
  const T* head_output(int head) const { return head_out_[head].data(); }  // [batch, outputs]
  // Forward of the trunk only, then of one head (for the estimate head of a deployed model).
  void ForwardHead(int head, int batch);
  // d_heads[h]: gradient of the loss w.r.t. head h's output, or null if the loss does not use
  // it. Adds parameter gradients (of unfrozen layers).
  void Backward(std::span<const T* const> d_heads, int batch);
  // Backward of the trunk alone from d_features [batch, hidden.back()], the gradient of the loss
  // w.r.t. features() of the last forward pass (a caller that differentiated the heads itself).
  void BackwardTrunk(const T* d_features, int batch);

 private:
  PolicyNetSpec spec_;
  Sequential<T> conv_;
  Sequential<T> mlp_;
  std::vector<std::unique_ptr<Linear<T>>> heads_;
  AlignedVector<T> params_, grads_;
  std::vector<TensorSlot> slots_;
  int64_t conv_features_ = 0;
  AlignedVector<T> concat_, d_features_, d_head_tmp_, d_concat_, d_conv_;
  std::vector<AlignedVector<T>> head_out_;
  const T* features_ = nullptr;
};

// Architecture of the layout autoencoder.
struct AutoencoderSpec {
  int height = 20;
  int width = 20;
  int embedding_dim = 128;
  std::vector<ConvSpec> encoder_conv = {{16, 3, 1, 1}, {32, 3, 2, 1}, {32, 3, 2, 1}};
  int encoder_hidden = 256;
  int decoder_hidden = 256;
  int decoder_channels = 8;
  // Maps the decoder predicts: 1 (the layout) or 2 (the layout, then the pocket map of
  // env::PocketMap). The encoder is the same either way.
  int decoder_outputs = 1;

  static AutoencoderSpec FromConfig(const config::AutoencoderConfig& config, int height, int width);
  Status Validate() const;  // bounded sizes, as PolicyNetSpec::Validate
  // Parameters of the encoder or decoder. Precondition: Validate().ok().
  int64_t ParamCount(bool encoder) const;
  friend bool operator==(const AutoencoderSpec&, const AutoencoderSpec&) = default;
};

// Encoder: layout [batch, h w] (1 = obstacle) -> embedding [batch, embedding_dim] (linear).
// Decoder: embedding -> logits [batch, decoder_outputs h w]: the layout, then the pocket map.
// Each is its own network (buffer).
template <typename T>
class LayoutCoder {
 public:
  enum class Part { kEncoder, kDecoder };
  LayoutCoder(const AutoencoderSpec& spec, Part part);
  LayoutCoder(const LayoutCoder&) = delete;
  LayoutCoder& operator=(const LayoutCoder&) = delete;

  const AutoencoderSpec& spec() const { return spec_; }
  Part part() const { return part_; }
  int64_t num_params() const { return static_cast<int64_t>(params_.size()); }
  int64_t MacsPerSample() const { return net_.MacsPerSample(); }
  std::span<T> params() { return params_; }
  std::span<const T> params() const { return params_; }
  std::span<T> grads() { return grads_; }
  const std::vector<TensorSlot>& slots() const { return slots_; }
  int in_size() const { return static_cast<int>(net_.in_shape().size()); }
  int out_size() const { return static_cast<int>(net_.out_shape().size()); }

  void Init(Rng& rng);
  void ZeroGrad();
  const T* Forward(const T* in, int batch) { return net_.Forward(in, batch); }
  void Backward(const T* d_out, T* d_in, int batch) { net_.Backward(d_out, d_in, batch); }

 private:
  AutoencoderSpec spec_;
  Part part_;
  Sequential<T> net_;
  AlignedVector<T> params_, grads_;
  std::vector<TensorSlot> slots_;
};

}  // namespace locus::nn
