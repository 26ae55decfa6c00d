#include "common/nn/layers.h"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <type_traits>

#include <Eigen/QR>

#include "common/check.h"
#include "common/nn/onednn.h"
#include "common/nn/threads.h"

namespace locus::nn {

namespace {

std::atomic<Backend>& BackendSetting() {
  static std::atomic<Backend> backend{onednn::Built() ? Backend::kOneDnn : Backend::kEigen};
  return backend;
}

// Whether a float Forward of `batch` samples runs on oneDNN: the backend says so and oneDNN has
// an optimised kernel for it. Creates the layer's kernel on first use.
bool UseOneDnn(std::unique_ptr<onednn::Kernel>& kernel, const onednn::Geometry& g, int batch) {
  if (GetBackend() != Backend::kOneDnn) return false;
  if (!kernel) kernel = onednn::Kernel::Create(g);
  return kernel != nullptr && kernel->Prepare(batch);
}

std::string KernelInfo(bool onednn_forward, const onednn::Kernel* kernel) {
  return onednn_forward ? "onednn (" + kernel->Info() + ")" : "eigen";
}

}  // namespace

void SetBackend(Backend backend) {
  LOCUS_CHECK_MSG(backend != Backend::kOneDnn || onednn::Built(),
                  "this build has no oneDNN (CMake option LOCUS_ONEDNN)");
  BackendSetting().store(backend, std::memory_order_relaxed);
}
Backend GetBackend() { return BackendSetting().load(std::memory_order_relaxed); }
const char* BackendName(Backend backend) {
  return backend == Backend::kOneDnn ? "onednn" : "eigen";
}
bool OneDnnBuilt() { return onednn::Built(); }

// Runs f(b) for every sample, on the NN threads when the batch is large enough to pay for it.
// The serial branch avoids OpenMP entirely: even an `if(false)` parallel region costs ~2 us.
// Bodies capture by value and the serial branch runs on a private copy, so the compiler can keep
// the captured sizes in registers (with captures by reference it reloaded them every iteration,
// costing ~20% at one thread).
template <typename F>
void ForEachSample(int batch, const F& f) {
  const int threads = NumThreads();
  if (threads > 1 && batch >= 16) {
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int b = 0; b < batch; ++b) f(b);
  } else {
    const F local = f;
    for (int b = 0; b < batch; ++b) local(b);
  }
}

template <typename T>
int64_t Layer<T>::num_params() const {
  int64_t n = 0;
  for (const ParamSpec& p : Params()) n += p.size();
  return n;
}

template <typename T>
void OrthogonalInit(Rng& rng, int64_t rows, int64_t cols, double gain, T* out) {
  const int64_t big = std::max(rows, cols), small = std::min(rows, cols);
  Eigen::MatrixXd a(big, small);
  for (int64_t i = 0; i < big; ++i)
    for (int64_t j = 0; j < small; ++j) a(i, j) = rng.Normal();
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
  Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(big, small);
  const Eigen::MatrixXd r = qr.matrixQR().topRows(small).template triangularView<Eigen::Upper>();
  for (int64_t j = 0; j < small; ++j)
    if (r(j, j) < 0) q.col(j) *= -1.0;  // unique Q: positive diagonal of R
  for (int64_t i = 0; i < rows; ++i)
    for (int64_t j = 0; j < cols; ++j)
      out[i * cols + j] = static_cast<T>(gain * (rows >= cols ? q(i, j) : q(j, i)));
}

// ---------------------------------------------------------------------------------------------
// Conv2d

template <typename T>
Conv2d<T>::Conv2d(Shape in, int out_channels, int kernel, int stride, int padding)
    : Layer<T>(in, Shape::NHWC(out_channels, (in.height + 2 * padding - kernel) / stride + 1,
                               (in.width + 2 * padding - kernel) / stride + 1)),
      kernel_(kernel),
      stride_(stride),
      padding_(padding),
      patch_(int64_t{in.channels} * kernel * kernel),
      channels_last_(in.layout == Shape::Layout::kNHWC) {
  LOCUS_CHECK(kernel > 0 && stride > 0 && padding >= 0);
  LOCUS_CHECK(this->out_.height > 0 && this->out_.width > 0);
}

template <typename T>
Conv2d<T>::~Conv2d() = default;

template <typename T>
std::string Conv2d<T>::KernelInfo() const {
  return nn::KernelInfo(onednn_forward_, onednn_.get());
}

template <typename T>
std::vector<ParamSpec> Conv2d<T>::Params() const {
  const int64_t out_c = this->out_.channels;
  return {{"weight", {out_c, this->in_.channels, kernel_, kernel_}}, {"bias", {out_c}}};
}

template <typename T>
int64_t Conv2d<T>::MacsPerSample() const {
  return int64_t{this->out_.height} * this->out_.width * this->out_.channels * patch_;
}

template <typename T>
void Conv2d<T>::Init(Rng& rng, double gain) {
  OrthogonalInit(rng, this->out_.channels, patch_, gain, this->params_);
  std::fill_n(this->params_ + this->out_.channels * patch_, this->out_.channels, T(0));
}

namespace {

// NCHW <-> NHWC for `batch` samples of c x hw.
template <typename T>
void ToChannelsLast(const T* in, int batch, int c, int64_t hw, T* out) {
  ForEachSample(batch, [=](int b) {
    const T* src = in + b * c * hw;
    T* dst = out + b * c * hw;
    for (int ch = 0; ch < c; ++ch)
      for (int64_t p = 0; p < hw; ++p) dst[p * c + ch] = src[ch * hw + p];
  });
}
template <typename T>
void ToChannelsFirst(const T* in, int batch, int c, int64_t hw, T* out) {
  ForEachSample(batch, [=](int b) {
    const T* src = in + b * c * hw;
    T* dst = out + b * c * hw;
    for (int64_t p = 0; p < hw; ++p)
      for (int ch = 0; ch < c; ++ch) dst[ch * hw + p] = src[p * c + ch];
  });
}

}  // namespace

namespace {

// One sample's patches, channels-last: for every output position, k*k runs of C values. kC > 0
// fixes C at compile time so that each run is a fixed-size vector copy.
template <int kC, typename T>
void Im2ColSample(const T* sample, T* dst, int runtime_c, int height, int width, int ho, int wo,
                  int k, int stride, int padding) {
  const int c_in = kC > 0 ? kC : runtime_c;
  const int64_t row_stride = int64_t{width} * c_in, patch = int64_t{c_in} * k * k;
  for (int oy = 0; oy < ho; ++oy) {
    for (int ox = 0; ox < wo; ++ox, dst += patch) {
      const int y0 = oy * stride - padding, x0 = ox * stride - padding;
      T* d = dst;
      for (int ky = 0; ky < k; ++ky) {
        const int iy = y0 + ky;
        if (iy < 0 || iy >= height) {
          for (int i = 0; i < k * c_in; ++i) d[i] = T(0);
          d += k * c_in;
          continue;
        }
        const T* row = sample + iy * row_stride;
        for (int kx = 0; kx < k; ++kx, d += c_in) {
          const int ix = x0 + kx;
          if (ix < 0 || ix >= width) {
            for (int c = 0; c < c_in; ++c) d[c] = T(0);
          } else {
            const T* src = row + int64_t{ix} * c_in;
            for (int c = 0; c < c_in; ++c) d[c] = src[c];
          }
        }
      }
    }
  }
}

}  // namespace

template <typename T>
int Conv2d<T>::ChunkSamples() const {
  constexpr int64_t kChunkFloats = 64 * 1024;  // 256 KiB of patches: measured best here
  const int64_t per_sample = int64_t{this->out_.height} * this->out_.width * patch_;
  return static_cast<int>(std::max<int64_t>(1, kChunkFloats / per_sample));
}

template <typename T>
void Conv2d<T>::Im2Col(const T* in, int b0, int count, T* col) const {
  const Shape& s = this->in_;
  const int ho = this->out_.height, wo = this->out_.width, k = kernel_, c_in = s.channels;
  const int64_t in_size = s.size(), per_sample = int64_t{ho} * wo * patch_;
  for (int i = 0; i < count; ++i) {
    const T* sample = in + (b0 + i) * in_size;
    T* dst = col + i * per_sample;
    switch (c_in) {  // the SPEC networks' channel counts get fixed-size copies
      case 9:
        Im2ColSample<9>(sample, dst, c_in, s.height, s.width, ho, wo, k, stride_, padding_);
        break;
      case 16:
        Im2ColSample<16>(sample, dst, c_in, s.height, s.width, ho, wo, k, stride_, padding_);
        break;
      case 32:
        Im2ColSample<32>(sample, dst, c_in, s.height, s.width, ho, wo, k, stride_, padding_);
        break;
      default:
        Im2ColSample<0>(sample, dst, c_in, s.height, s.width, ho, wo, k, stride_, padding_);
    }
  }
}

template <typename T>
void Conv2d<T>::Col2Im(const T* d_col, int b0, int count, T* d_in) const {
  const Shape& s = this->in_;
  const int ho = this->out_.height, wo = this->out_.width, k = kernel_, c_in = s.channels;
  const int64_t row_stride = int64_t{s.width} * c_in, in_size = s.size();
  for (int i = 0; i < count; ++i) {
    T* sample = d_in + (b0 + i) * in_size;
    std::fill_n(sample, in_size, T(0));
    const T* src = d_col + int64_t{i} * ho * wo * patch_;
    for (int oy = 0; oy < ho; ++oy) {
      for (int ox = 0; ox < wo; ++ox, src += patch_) {
        const int y0 = oy * stride_ - padding_, x0 = ox * stride_ - padding_;
        const T* d = src;
        for (int ky = 0; ky < k; ++ky) {
          const int iy = y0 + ky;
          if (iy < 0 || iy >= s.height) {
            d += k * c_in;
            continue;
          }
          T* row = sample + iy * row_stride;
          for (int kx = 0; kx < k; ++kx, d += c_in) {
            const int ix = x0 + kx;
            if (ix < 0 || ix >= s.width) continue;
            T* at = row + int64_t{ix} * c_in;
            for (int c = 0; c < c_in; ++c) at[c] += d[c];
          }
        }
      }
    }
  }
}

template <typename T>
void Conv2d<T>::Forward(const T* in, T* out, int batch) {
  const int c_in = this->in_.channels, kk = kernel_ * kernel_;
  const int64_t hw = int64_t{this->in_.height} * this->in_.width;
  if (!channels_last_) {
    nhwc_.resize(static_cast<size_t>(batch * this->in_.size()));
    ToChannelsLast(in, batch, c_in, hw, nhwc_.data());
  }
  const T* in_nhwc = channels_last_ ? in : nhwc_.data();
  if constexpr (std::is_same_v<T, float>) {
    const Shape& i = this->in_;
    const Shape& o = this->out_;
    onednn_forward_ = UseOneDnn(
        onednn_,
        {i.channels, i.height, i.width, o.channels, o.height, o.width, kernel_, stride_, padding_},
        batch);
    if (onednn_forward_) {
      onednn_->Forward(in_nhwc, this->params_, out);
      return;
    }
  }
  const int64_t out_c = this->out_.channels,
                positions = int64_t{this->out_.height} * this->out_.width;
  w_perm_.resize(static_cast<size_t>(out_c * patch_));
  for (int64_t o = 0; o < out_c; ++o)
    for (int c = 0; c < c_in; ++c)
      for (int p = 0; p < kk; ++p)
        w_perm_[o * patch_ + int64_t{p} * c_in + c] =
            this->params_[o * patch_ + int64_t{c} * kk + p];
  const int chunk = ChunkSamples();
  const int chunks = (batch + chunk - 1) / chunk;
  const int threads = std::min(NumThreads(), chunks);
  col_.resize(static_cast<size_t>(threads) * chunk * positions * patch_);
  const T* weights = w_perm_.data();
  const T* bias_ptr = this->params_ + out_c * patch_;
  auto run_chunk = [=, this](int index, T* col) {
    const int b0 = index * chunk, count = std::min(chunk, batch - b0);
    Im2Col(in_nhwc, b0, count, col);
    const int64_t rows = count * positions;
    ConstMatMap<T> patches(col, rows, patch_);
    ConstMatMap<T> weight(weights, out_c, patch_);
    Eigen::Map<const Eigen::Matrix<T, 1, Eigen::Dynamic>> bias(bias_ptr, out_c);
    MatMap<T> o(out + b0 * positions * out_c, rows, out_c);
    o.rowwise() = bias;  // the GEMM accumulates onto the bias: no separate zeroing pass
    o.noalias() += patches * weight.transpose();
  };
  T* cols = col_.data();
  const int64_t col_stride = int64_t{chunk} * positions * patch_;
  if (threads > 1) {
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int index = 0; index < chunks; ++index)
      run_chunk(index, cols + omp_get_thread_num() * col_stride);
  } else {
    for (int index = 0; index < chunks; ++index) run_chunk(index, cols);
  }
}

template <typename T>
void Conv2d<T>::Backward(const T* in, const T* /*out*/, const T* d_out, T* d_in, int batch) {
  const int64_t out_c = this->out_.channels,
                positions = int64_t{this->out_.height} * this->out_.width;
  const int c_in = this->in_.channels, kk = kernel_ * kernel_;
  const int64_t hw = int64_t{this->in_.height} * this->in_.width;
  const bool weights_grad = !this->frozen_;
  if (!weights_grad && d_in == nullptr) return;
  const T* in_nhwc = channels_last_ ? in : nhwc_.data();  // nhwc_ is still the Forward input
  T* d_in_nhwc = d_in;
  if (d_in != nullptr && !channels_last_) {
    d_in_nhwc_.resize(static_cast<size_t>(batch * this->in_.size()));  // transposed at the end
    d_in_nhwc = d_in_nhwc_.data();
  }
  if constexpr (std::is_same_v<T, float>) {
    if (onednn_forward_) {
      LOCUS_CHECK(onednn_->batch() == batch);
      if (weights_grad) onednn_->BackwardWeights(in_nhwc, d_out, this->grads_);
      if (d_in != nullptr) {
        onednn_->BackwardData(d_out, d_in_nhwc);
        if (!channels_last_) ToChannelsFirst(d_in_nhwc, batch, c_in, hw, d_in);
      }
      return;
    }
  }
  ConstMatMap<T> weight(w_perm_.data(), out_c, patch_);  // left by Forward
  const int chunk = ChunkSamples();
  col_.resize(std::max(col_.size(), static_cast<size_t>(2 * chunk * positions * patch_)));
  T* col = col_.data();
  T* d_col = col_.data() + chunk * positions * patch_;
  d_w_perm_.assign(static_cast<size_t>(out_c * patch_), T(0));
  MatMap<T> d_w(d_w_perm_.data(), out_c, patch_);
  for (int b0 = 0; b0 < batch; b0 += chunk) {
    const int count = std::min(chunk, batch - b0);
    const int64_t rows = count * positions;
    ConstMatMap<T> d_o(d_out + b0 * positions * out_c, rows, out_c);
    if (weights_grad) {
      Im2Col(in_nhwc, b0, count, col);
      d_w.noalias() += d_o.transpose() * ConstMatMap<T>(col, rows, patch_);
    }
    if (d_in != nullptr) {
      MatMap<T>(d_col, rows, patch_).noalias() = d_o * weight;
      Col2Im(d_col, b0, count, d_in_nhwc);
    }
  }
  if (weights_grad) {
    for (int64_t o = 0; o < out_c; ++o)
      for (int c = 0; c < c_in; ++c)
        for (int p = 0; p < kk; ++p)
          this->grads_[o * patch_ + int64_t{c} * kk + p] +=
              d_w_perm_[o * patch_ + int64_t{p} * c_in + c];
    ConstMatMap<T> d_o_all(d_out, int64_t{batch} * positions, out_c);
    Eigen::Map<Eigen::Matrix<T, 1, Eigen::Dynamic>> d_b(this->grads_ + out_c * patch_, out_c);
    d_b += d_o_all.colwise().sum();
  }
  if (d_in != nullptr && !channels_last_) ToChannelsFirst(d_in_nhwc, batch, c_in, hw, d_in);
}

// ---------------------------------------------------------------------------------------------
// Linear

template <typename T>
Linear<T>::Linear(int in_features, int out_features)
    : Layer<T>(Shape::Flat(in_features), Shape::Flat(out_features)) {}

template <typename T>
Linear<T>::~Linear() = default;

template <typename T>
std::string Linear<T>::KernelInfo() const {
  return nn::KernelInfo(onednn_forward_, onednn_.get());
}

template <typename T>
std::vector<ParamSpec> Linear<T>::Params() const {
  const int64_t in = this->in_.size(), out = this->out_.size();
  return {{"weight", {out, in}}, {"bias", {out}}};
}

template <typename T>
void Linear<T>::Init(Rng& rng, double gain) {
  const int64_t in = this->in_.size(), out = this->out_.size();
  OrthogonalInit(rng, out, in, gain, this->params_);
  std::fill_n(this->params_ + out * in, out, T(0));
}

template <typename T>
void Linear<T>::Forward(const T* in, T* out, int batch) {
  const int64_t in_f = this->in_.size(), out_f = this->out_.size();
  if constexpr (std::is_same_v<T, float>) {
    onednn::Geometry g;
    g.in_c = static_cast<int>(in_f);
    g.out_c = static_cast<int>(out_f);
    onednn_forward_ = UseOneDnn(onednn_, g, batch);
    if (onednn_forward_) {
      onednn_->Forward(in, this->params_, out);
      return;
    }
  }
  ConstMatMap<T> x(in, batch, in_f);
  ConstMatMap<T> weight(this->params_, out_f, in_f);
  Eigen::Map<const Eigen::Matrix<T, 1, Eigen::Dynamic>> bias(this->params_ + out_f * in_f, out_f);
  MatMap<T> y(out, batch, out_f);
  y.rowwise() = bias;
  y.noalias() += x * weight.transpose();
}

template <typename T>
void Linear<T>::Backward(const T* in, const T* /*out*/, const T* d_out, T* d_in, int batch) {
  if constexpr (std::is_same_v<T, float>) {
    if (onednn_forward_) {
      LOCUS_CHECK(onednn_->batch() == batch);
      if (!this->frozen_) onednn_->BackwardWeights(in, d_out, this->grads_);
      if (d_in != nullptr) onednn_->BackwardData(d_out, d_in);
      return;
    }
  }
  const int64_t in_f = this->in_.size(), out_f = this->out_.size();
  ConstMatMap<T> d_y(d_out, batch, out_f);
  ConstMatMap<T> weight(this->params_, out_f, in_f);
  if (!this->frozen_) {
    ConstMatMap<T> x(in, batch, in_f);
    MatMap<T> d_w(this->grads_, out_f, in_f);
    d_w.noalias() += d_y.transpose() * x;
    Eigen::Map<Eigen::Matrix<T, 1, Eigen::Dynamic>> d_b(this->grads_ + out_f * in_f, out_f);
    d_b += d_y.colwise().sum();
  }
  if (d_in != nullptr) {
    MatMap<T> d_x(d_in, batch, in_f);
    d_x.noalias() = d_y * weight;
  }
}

// ---------------------------------------------------------------------------------------------
// Activations, pooling, reshaping

template <typename T>
void ReLU<T>::Forward(const T* in, T* out, int batch) {
  const int64_t n = batch * this->in_.size();
  ConstVecMap<T> x(in, n);
  VecMap<T>(out, n) = x.cwiseMax(T(0));
}

template <typename T>
void ReLU<T>::Backward(const T* /*in*/, const T* out, const T* d_out, T* d_in, int batch) {
  if (d_in == nullptr) return;
  const int64_t n = batch * this->in_.size();
  ConstVecMap<T> y(out, n), d_y(d_out, n);
  VecMap<T>(d_in, n) = (y.array() > T(0)).select(d_y, T(0));
}

template <typename T>
void Sigmoid<T>::Forward(const T* in, T* out, int batch) {
  const int64_t n = batch * this->in_.size();
  ConstVecMap<T> x(in, n);
  VecMap<T>(out, n) = (T(1) + (-x.array()).exp()).inverse().matrix();
}

template <typename T>
void Sigmoid<T>::Backward(const T* /*in*/, const T* out, const T* d_out, T* d_in, int batch) {
  if (d_in == nullptr) return;
  const int64_t n = batch * this->in_.size();
  ConstVecMap<T> y(out, n), d_y(d_out, n);
  VecMap<T>(d_in, n) = (d_y.array() * y.array() * (T(1) - y.array())).matrix();
}

template <typename T>
MaxPool2d<T>::MaxPool2d(Shape in, int kernel, int stride)
    : Layer<T>(in, Shape::NHWC(in.channels, (in.height - kernel) / stride + 1,
                               (in.width - kernel) / stride + 1)),
      kernel_(kernel),
      stride_(stride) {
  LOCUS_CHECK(kernel > 0 && stride > 0 && this->out_.height > 0 && this->out_.width > 0);
}

template <typename T>
void MaxPool2d<T>::Forward(const T* in, T* out, int batch) {
  const Shape& s = this->in_;
  const Shape& o = this->out_;
  const int c_n = o.channels;
  const int64_t sc = s.stride_c(), sy = s.stride_y(), sx = s.stride_x();
  const int64_t in_size = s.size(), out_size = o.size();
  argmax_.resize(static_cast<size_t>(batch * out_size));
  ForEachSample(batch, [=, this](int b) {
    const T* sample = in + b * in_size;
    T* dst = out + b * out_size;
    int32_t* arg = argmax_.data() + b * out_size;
    for (int oy = 0; oy < o.height; ++oy) {
      for (int ox = 0; ox < o.width; ++ox) {
        T* best = dst + (int64_t{oy} * o.width + ox) * c_n;
        int32_t* best_at = arg + (int64_t{oy} * o.width + ox) * c_n;
        // Start from the window's first element, so an all -inf (or NaN) window still routes
        // its gradient inside the window.
        const int64_t first = (oy * stride_) * sy + (ox * stride_) * sx;
        for (int c = 0; c < c_n; ++c) {
          best[c] = sample[first + c * sc];
          best_at[c] = static_cast<int32_t>(first + c * sc);
        }
        // Window positions outermost so the inner loop runs over contiguous channels (NHWC).
        for (int ky = 0; ky < kernel_; ++ky) {
          for (int kx = 0; kx < kernel_; ++kx) {
            const int64_t base = (oy * stride_ + ky) * sy + (ox * stride_ + kx) * sx;
            for (int c = 0; c < c_n; ++c) {
              const int64_t at = base + c * sc;
              const T v = sample[at];
              if (v > best[c]) {
                best[c] = v;
                best_at[c] = static_cast<int32_t>(at);
              }
            }
          }
        }
      }
    }
  });
}

template <typename T>
void MaxPool2d<T>::Backward(const T* /*in*/, const T* /*out*/, const T* d_out, T* d_in, int batch) {
  if (d_in == nullptr) return;
  const int64_t in_size = this->in_.size(), out_size = this->out_.size();
  std::fill_n(d_in, batch * in_size, T(0));
  ForEachSample(batch, [=, this](int b) {
    const int32_t* arg = argmax_.data() + b * out_size;
    for (int64_t k = 0; k < out_size; ++k) d_in[b * in_size + arg[k]] += d_out[b * out_size + k];
  });
}

template <typename T>
void Flatten<T>::Forward(const T* in, T* out, int batch) {
  const Shape& s = this->in_;
  const int64_t n = s.size();
  if (s.layout != Shape::Layout::kNHWC) {
    std::copy_n(in, batch * n, out);
    return;
  }
  const int64_t hw = int64_t{s.height} * s.width;
  ForEachSample(batch, [=](int b) {
    const T* src = in + b * n;
    T* dst = out + b * n;
    for (int64_t p = 0; p < hw; ++p)
      for (int c = 0; c < s.channels; ++c) dst[c * hw + p] = src[p * s.channels + c];
  });
}

template <typename T>
void Flatten<T>::Backward(const T* /*in*/, const T* /*out*/, const T* d_out, T* d_in, int batch) {
  if (d_in == nullptr) return;
  const Shape& s = this->in_;
  const int64_t n = s.size();
  if (s.layout != Shape::Layout::kNHWC) {
    std::copy_n(d_out, batch * n, d_in);
    return;
  }
  const int64_t hw = int64_t{s.height} * s.width;
  ForEachSample(batch, [=](int b) {
    const T* src = d_out + b * n;
    T* dst = d_in + b * n;
    for (int64_t p = 0; p < hw; ++p)
      for (int c = 0; c < s.channels; ++c) dst[p * s.channels + c] = src[c * hw + p];
  });
}

template <typename T>
void Reshape<T>::Forward(const T* in, T* out, int batch) {
  std::copy_n(in, batch * this->in_.size(), out);
}

template <typename T>
void Reshape<T>::Backward(const T* /*in*/, const T* /*out*/, const T* d_out, T* d_in, int batch) {
  if (d_in != nullptr) std::copy_n(d_out, batch * this->in_.size(), d_in);
}

#define LOCUS_INSTANTIATE_LAYERS(T) \
  template class Layer<T>;          \
  template class Conv2d<T>;         \
  template class Linear<T>;         \
  template class ReLU<T>;           \
  template class Sigmoid<T>;        \
  template class MaxPool2d<T>;      \
  template class Flatten<T>;        \
  template class Reshape<T>;        \
  template void OrthogonalInit<T>(Rng&, int64_t, int64_t, double, T*);
LOCUS_INSTANTIATE_LAYERS(float)
LOCUS_INSTANTIATE_LAYERS(double)
#undef LOCUS_INSTANTIATE_LAYERS

}  // namespace locus::nn
