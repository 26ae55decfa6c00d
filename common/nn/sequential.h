// Sequential: a chain of named layers with their activations, over parameter views.
//
// The owner (a model) allocates one flat parameter buffer and one gradient buffer for all its
// Sequentials and heads and binds each at an offset, so a model's weights are one array.
// Activation buffers grow to the largest batch seen and are then reused: no allocation per call.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "common/nn/layers.h"

namespace locus::nn {

// A parameter tensor of a model: full name ("trunk.conv1.weight"), shape, and offset in the
// model's flat buffer.
struct TensorSlot {
  std::string name;
  std::vector<int64_t> shape;
  int64_t offset = 0;
  int64_t size() const {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    return n;
  }
};

template <typename T>
class Sequential {
 public:
  explicit Sequential(Shape in) : in_(in) {}
  Sequential(const Sequential&) = delete;
  Sequential& operator=(const Sequential&) = delete;
  Sequential(Sequential&&) = default;
  Sequential& operator=(Sequential&&) = default;

  // Appends `layer` (its input shape must be out_shape()); `gain` is its init gain.
  void Add(std::string name, std::unique_ptr<Layer<T>> layer, double gain = 1.0);
  Shape in_shape() const { return in_; }
  Shape out_shape() const { return layers_.empty() ? in_ : layers_.back()->out_shape(); }
  int64_t num_params() const;
  int64_t MacsPerSample() const;
  // Appends this chain's tensors, named `prefix`.`layer`.`param`, at `offset` onwards.
  void AppendSlots(const std::string& prefix, int64_t offset, std::vector<TensorSlot>* out) const;
  void Bind(T* params, T* grads);
  void Init(Rng& rng);
  void SetFrozen(bool frozen);
  size_t size() const { return layers_.size(); }
  Layer<T>& layer(size_t i) { return *layers_[i]; }

  // Runs the chain on `batch` samples of `in` (kept by pointer for Backward); returns the output
  // buffer, valid until the next Forward.
  const T* Forward(const T* in, int batch);
  // Back-propagates d_out (of the last Forward) and writes d_in unless it is null.
  void Backward(const T* d_out, T* d_in, int batch);

 private:
  struct Entry {
    std::string name;
    double gain;
  };
  Shape in_;
  std::vector<std::unique_ptr<Layer<T>>> layers_;
  std::vector<Entry> entries_;
  std::vector<AlignedVector<T>> acts_;
  AlignedVector<T> grad_a_, grad_b_;
  const T* input_ = nullptr;
};

}  // namespace locus::nn
