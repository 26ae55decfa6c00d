// Basic types of the NN library: row-major Eigen maps over plain buffers, and activation shapes.
//
// Activations are [batch, features] row-major buffers. Conv layers produce NHWC (channels
// innermost) so that their GEMM output needs no transpose; parameters follow the PyTorch
// convention (conv weight [out, in, kh, kw], linear weight [out, in], bias [out]) so a model file
// loads in other frameworks unchanged (docs/MODEL_FORMAT.md).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace locus::nn {

// The storage of every parameter, gradient, optimizer moment and activation buffer: aligned to
// Eigen's packet size (64 bytes with AVX-512). Eigen peels unaligned heads off vectorised loops
// at run time, so with plain heap vectors the summation order of a reduction (a gradient norm,
// a matrix-vector product) would depend on where malloc put the buffer, and a resumed run would
// drift from an uninterrupted one in the last bits. Aligned buffers make results depend only on
// the data.
template <typename T>
using AlignedVector = std::vector<T, Eigen::aligned_allocator<T>>;

template <typename T>
using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename T>
using MatMap = Eigen::Map<Mat<T>>;
template <typename T>
using ConstMatMap = Eigen::Map<const Mat<T>>;
template <typename T>
using Vec = Eigen::Matrix<T, Eigen::Dynamic, 1>;
template <typename T>
using VecMap = Eigen::Map<Vec<T>>;
template <typename T>
using ConstVecMap = Eigen::Map<const Vec<T>>;

// The shape of one sample's activation.
struct Shape {
  enum class Layout : uint8_t { kFlat, kNCHW, kNHWC };
  int channels = 0;
  int height = 1;
  int width = 1;
  Layout layout = Layout::kFlat;

  static Shape Flat(int n) { return {n, 1, 1, Layout::kFlat}; }
  static Shape NCHW(int c, int h, int w) { return {c, h, w, Layout::kNCHW}; }
  static Shape NHWC(int c, int h, int w) { return {c, h, w, Layout::kNHWC}; }
  int64_t size() const { return static_cast<int64_t>(channels) * height * width; }
  // Element strides (channel, row, column) within one sample.
  int64_t stride_c() const { return layout == Layout::kNHWC ? 1 : int64_t{height} * width; }
  int64_t stride_y() const { return layout == Layout::kNHWC ? int64_t{width} * channels : width; }
  int64_t stride_x() const { return layout == Layout::kNHWC ? channels : 1; }
  friend bool operator==(const Shape&, const Shape&) = default;
};

// A named parameter tensor of a layer: its name suffix and PyTorch-convention shape.
struct ParamSpec {
  std::string name;
  std::vector<int64_t> shape;
  int64_t size() const {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    return n;
  }
};

}  // namespace locus::nn
