// The float32 Conv2d and Linear kernels on oneDNN 2.x (internal to the NN library: layers.cc is
// its only user; the public switch is nn::SetBackend in layers.h).
//
// One Kernel per layer. It keeps a Plan per (batch size, thread count) it has seen: the three
// primitives (forward, backward-data, backward-weights), the weight reorders they need, their
// user-mode scratchpads, and memory objects whose data handles are set per call, each set up on
// first use (an inference-only plan holds no backward buffers). Layers mostly see few batch sizes
// (the minibatch and its remainder, the rollout batch, 1); the critic's time-out bootstrap sees
// varying ones, so a Kernel keeps at most kMaxPlans plans and drops the least recently used.
//
// Layouts are the layer's own: activations NHWC (conv) or [batch, features] (linear); weights
// [out, in, ky, kx] / [out, in] followed by the bias, in the network's flat buffer. Where the
// primitive prefers another weight layout (kConvWeights / kLinearWeights in onednn.cc choose),
// Forward reorders the parameters into the plan's copy and BackwardWeights reorders the gradient
// back; the gradient is always ADDED to the bound gradient buffer, as the Eigen code does.
//
// Threads: a plan is created and run with the calling thread's OpenMP thread count set to
// nn::NumThreads() (1 inside a parallel region such as RunConcurrently's sections, where oneDNN
// would run serially anyway); the thread count is part of the plan's key, so a primitive built
// for 2 threads is never run by 1. Streams are per thread; a Kernel itself is not thread-safe (one
// layer is used by one thread at a time, like the Eigen path's scratch buffers).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace locus::nn::onednn {

// Whether this build has oneDNN (CMake option LOCUS_ONEDNN).
bool Built();

// A convolution with square kernel and symmetric zero padding, or (kernel 0) a linear layer
// in_c -> out_c.
struct Geometry {
  int in_c = 0, in_h = 1, in_w = 1;
  int out_c = 0, out_h = 1, out_w = 1;
  int kernel = 0, stride = 1, padding = 0;
  bool conv() const { return kernel > 0; }
};

class Kernel {
 public:
  // nullptr when the build has no oneDNN.
  static std::unique_ptr<Kernel> Create(const Geometry& g);
  ~Kernel();
  Kernel(const Kernel&) = delete;
  Kernel& operator=(const Kernel&) = delete;

  // Selects (creating it on first use) the plan for `batch` samples at nn::NumThreads() threads.
  // False when oneDNN offers only its reference implementation for it (or none): the caller then
  // runs its Eigen code for this Forward and the Backward that follows.
  bool Prepare(int batch);
  // With the plan selected by the last Prepare. `params` = [weights | bias].
  void Forward(const float* in, const float* params, float* out);
  // d_in = d_out * W, with W as of the last Forward (the Eigen path has the same contract).
  void BackwardData(const float* d_out, float* d_in);
  // grads[weights | bias] += the parameter gradient of the last Forward's batch.
  void BackwardWeights(const float* in, const float* d_out, float* grads);
  // The batch size of the selected plan.
  int batch() const;
  // oneDNN's implementation names of the selected plan: "fwd: jit:avx2, bwd_data: ..., ...".
  std::string Info() const;

 private:
  struct Plan;
  explicit Kernel(const Geometry& g);
  static constexpr size_t kMaxPlans = 8;
  Geometry g_;
  int64_t weight_size_ = 0;  // floats before the bias in the parameter buffer
  std::vector<std::unique_ptr<Plan>> plans_;
  Plan* plan_ = nullptr;
  uint64_t uses_ = 0;                  // Prepare calls, for the least-recently-used order
  const float* fwd_params_ = nullptr;  // the parameters of the last Forward
};

}  // namespace locus::nn::onednn
