// Layers with forward and backward passes over a whole minibatch.
//
// Each layer computes out = f(in) for `batch` samples at once as matrix products (convolution is
// im2col + GEMM), keeps the scratch its backward pass needs, and never allocates once its
// buffers have grown to the largest batch seen. Parameters and gradients are views into buffers
// owned by the network (Bind), so a network's weights are one flat array.
//
// Backward contract: called after Forward with the same `in`/`out` buffers still valid (and the
// parameters unchanged); ADDS the parameter gradients into the bound gradient view (callers zero
// it per step) unless the layer is frozen, and writes d_in unless it is null.
//
// Backends: float32 Conv2d and Linear run on oneDNN (common/nn/onednn.h) in a build with it (CMake
// option LOCUS_ONEDNN, on by default), else on the Eigen code below, which double precision (the
// finite-difference tests) always uses. The choice is process-wide (SetBackend); a layer reads it
// at each Forward and runs the following Backward on the same backend. A batch size for which
// oneDNN has only its reference implementation runs on Eigen.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/nn/tensor.h"
#include "common/rng.h"

namespace locus::nn {

namespace onednn {
class Kernel;
}

enum class Backend {
  kEigen,   // im2col + Eigen GEMM (the portable code)
  kOneDnn,  // oneDNN primitives (float32 Conv2d and Linear only)
};
// The backend of the float32 Conv2d and Linear layers; default kOneDnn when OneDnnBuilt(). Meant
// for tests and benchmarks that compare the two (nn_onednn_test.cc, `locus-bench nn --backend`);
// set it while no layer is running. kOneDnn in a build without oneDNN is a check failure.
void SetBackend(Backend backend);
Backend GetBackend();
const char* BackendName(Backend backend);  // "eigen", "onednn"
// Whether this build has oneDNN (LOCUS_ONEDNN).
bool OneDnnBuilt();

template <typename T>
class Layer {
 public:
  Layer(Shape in, Shape out) : in_(in), out_(out) {}
  virtual ~Layer() = default;
  Layer(const Layer&) = delete;
  Layer& operator=(const Layer&) = delete;

  virtual std::string kind() const = 0;
  const Shape& in_shape() const { return in_; }
  const Shape& out_shape() const { return out_; }
  // The layer's parameter tensors in buffer order ("weight", "bias"), PyTorch shapes.
  virtual std::vector<ParamSpec> Params() const { return {}; }
  int64_t num_params() const;
  virtual int64_t MacsPerSample() const { return 0; }

  void Bind(T* params, T* grads) {
    params_ = params;
    grads_ = grads;
  }
  // Initialises the parameters (orthogonal weights scaled by `gain`, zero biases).
  virtual void Init(Rng& /*rng*/, double /*gain*/) {}
  // A frozen layer accumulates no parameter gradient (its d_in is still computed).
  void set_frozen(bool frozen) { frozen_ = frozen; }
  bool frozen() const { return frozen_; }

  virtual void Forward(const T* in, T* out, int batch) = 0;
  virtual void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) = 0;

 protected:
  Shape in_;
  Shape out_;
  T* params_ = nullptr;
  T* grads_ = nullptr;
  bool frozen_ = false;
};

// 2-D convolution, square kernel, zero padding. Input in any layout; output NHWC.
//
// Internally the input is taken channels-last (an NCHW input is transposed first). The Eigen
// backend's im2col builds patches in (ky, kx, c) order, so each patch is k*k copies of C
// contiguous values, and its GEMM uses the weights permuted to [out, ky, kx, c]; the oneDNN
// backend runs a direct convolution on the NHWC data. Parameters and gradients stay in the
// PyTorch order [out, c, ky, kx].
template <typename T>
class Conv2d : public Layer<T> {
 public:
  Conv2d(Shape in, int out_channels, int kernel, int stride, int padding);
  ~Conv2d() override;
  std::string kind() const override { return "conv2d"; }
  std::vector<ParamSpec> Params() const override;
  int64_t MacsPerSample() const override;
  void Init(Rng& rng, double gain) override;
  void Forward(const T* in, T* out, int batch) override;
  void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) override;
  // The kernels the last Forward ran on: "eigen", or "onednn (fwd: jit:avx2, ...)".
  std::string KernelInfo() const;

 private:
  // Patches of samples [b0, b0 + count) of the NHWC input into `col` ([count Ho Wo, patch]);
  // gradients of those patches (`d_col`) added back into the NHWC d_in.
  void Im2Col(const T* in_nhwc, int b0, int count, T* col) const;
  void Col2Im(const T* d_col, int b0, int count, T* d_in_nhwc) const;
  // Samples per chunk: im2col and the GEMM run chunk by chunk so that the patch matrix stays in
  // cache (the whole-batch matrix is ~14 MB for the SPEC conv2 at batch 512 and made the GEMM
  // memory-bound); backward recomputes the patches rather than keeping them.
  int ChunkSamples() const;
  int kernel_, stride_, padding_;
  int64_t patch_;  // in_channels * kernel * kernel
  bool channels_last_;
  AlignedVector<T> nhwc_;               // the input transposed to NHWC, when it is channel-major
  AlignedVector<T> col_;                // per thread: [chunk * Ho * Wo, patch]
  AlignedVector<T> d_in_nhwc_;          // the NHWC input gradient, when the input is channel-major
  AlignedVector<T> w_perm_, d_w_perm_;  // [out, ky, kx, c] weights and their gradient
  std::unique_ptr<onednn::Kernel> onednn_;  // float on oneDNN: made by the first such Forward
  bool onednn_forward_ = false;             // the last Forward ran on oneDNN
};

// y = x W^T + b with W [out, in].
template <typename T>
class Linear : public Layer<T> {
 public:
  Linear(int in_features, int out_features);
  ~Linear() override;
  std::string kind() const override { return "linear"; }
  std::vector<ParamSpec> Params() const override;
  int64_t MacsPerSample() const override { return this->in_.size() * this->out_.size(); }
  void Init(Rng& rng, double gain) override;
  void Forward(const T* in, T* out, int batch) override;
  void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) override;
  // As Conv2d::KernelInfo.
  std::string KernelInfo() const;

 private:
  std::unique_ptr<onednn::Kernel> onednn_;
  bool onednn_forward_ = false;
};

template <typename T>
class ReLU : public Layer<T> {
 public:
  explicit ReLU(Shape shape) : Layer<T>(shape, shape) {}
  std::string kind() const override { return "relu"; }
  void Forward(const T* in, T* out, int batch) override;
  void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) override;
};

template <typename T>
class Sigmoid : public Layer<T> {
 public:
  explicit Sigmoid(Shape shape) : Layer<T>(shape, shape) {}
  std::string kind() const override { return "sigmoid"; }
  void Forward(const T* in, T* out, int batch) override;
  void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) override;
};

// Max pooling (kernel k, stride s, no padding, floor mode as PyTorch's MaxPool2d). NHWC in/out.
template <typename T>
class MaxPool2d : public Layer<T> {
 public:
  MaxPool2d(Shape in, int kernel, int stride);
  std::string kind() const override { return "maxpool2d"; }
  void Forward(const T* in, T* out, int batch) override;
  void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) override;

 private:
  int kernel_, stride_;
  std::vector<int32_t> argmax_;  // per output element, the input offset within its sample
};

// Flattens to PyTorch's (c, y, x) order, so the following Linear has PyTorch's weight layout.
template <typename T>
class Flatten : public Layer<T> {
 public:
  explicit Flatten(Shape in) : Layer<T>(in, Shape::Flat(static_cast<int>(in.size()))) {}
  std::string kind() const override { return "flatten"; }
  void Forward(const T* in, T* out, int batch) override;
  void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) override;
};

// Reinterprets a flat (c, y, x) vector as an NCHW image (no data movement).
template <typename T>
class Reshape : public Layer<T> {
 public:
  Reshape(Shape in, Shape out) : Layer<T>(in, out) {}
  std::string kind() const override { return "reshape"; }
  void Forward(const T* in, T* out, int batch) override;
  void Backward(const T* in, const T* out, const T* d_out, T* d_in, int batch) override;
};

// Orthogonal initialisation of a [rows, cols] matrix (Saxe et al. 2014), scaled by gain.
template <typename T>
void OrthogonalInit(Rng& rng, int64_t rows, int64_t cols, double gain, T* out);

}  // namespace locus::nn
