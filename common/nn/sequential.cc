#include "common/nn/sequential.h"

#include "common/check.h"

namespace locus::nn {

template <typename T>
void Sequential<T>::Add(std::string name, std::unique_ptr<Layer<T>> layer, double gain) {
  LOCUS_CHECK(layer->in_shape().size() == out_shape().size());
  layers_.push_back(std::move(layer));
  entries_.push_back({std::move(name), gain});
  acts_.emplace_back();
}

template <typename T>
int64_t Sequential<T>::num_params() const {
  int64_t n = 0;
  for (const auto& l : layers_) n += l->num_params();
  return n;
}

template <typename T>
int64_t Sequential<T>::MacsPerSample() const {
  int64_t n = 0;
  for (const auto& l : layers_) n += l->MacsPerSample();
  return n;
}

template <typename T>
void Sequential<T>::AppendSlots(const std::string& prefix, int64_t offset,
                                std::vector<TensorSlot>* out) const {
  for (size_t i = 0; i < layers_.size(); ++i) {
    for (const ParamSpec& p : layers_[i]->Params()) {
      out->push_back({prefix + "." + entries_[i].name + "." + p.name, p.shape, offset});
      offset += p.size();
    }
  }
}

template <typename T>
void Sequential<T>::Bind(T* params, T* grads) {
  int64_t offset = 0;
  for (auto& l : layers_) {
    l->Bind(params + offset, grads + offset);
    offset += l->num_params();
  }
}

template <typename T>
void Sequential<T>::Init(Rng& rng) {
  for (size_t i = 0; i < layers_.size(); ++i) layers_[i]->Init(rng, entries_[i].gain);
}

template <typename T>
void Sequential<T>::SetFrozen(bool frozen) {
  for (auto& l : layers_) l->set_frozen(frozen);
}

template <typename T>
const T* Sequential<T>::Forward(const T* in, int batch) {
  input_ = in;
  const T* x = in;
  for (size_t i = 0; i < layers_.size(); ++i) {
    acts_[i].resize(static_cast<size_t>(batch) * layers_[i]->out_shape().size());
    layers_[i]->Forward(x, acts_[i].data(), batch);
    x = acts_[i].data();
  }
  return x;
}

template <typename T>
void Sequential<T>::Backward(const T* d_out, T* d_in, int batch) {
  LOCUS_CHECK(input_ != nullptr);
  const T* d = d_out;
  for (size_t i = layers_.size(); i-- > 0;) {
    const T* in = i == 0 ? input_ : acts_[i - 1].data();
    T* d_prev = nullptr;
    if (i == 0) {
      d_prev = d_in;
    } else {
      AlignedVector<T>& buf = (d == grad_a_.data()) ? grad_b_ : grad_a_;
      buf.resize(static_cast<size_t>(batch) * layers_[i]->in_shape().size());
      d_prev = buf.data();
    }
    layers_[i]->Backward(in, acts_[i].data(), d, d_prev, batch);
    if (d_prev == nullptr) break;  // nothing upstream needs a gradient
    d = d_prev;
  }
}

template class Sequential<float>;
template class Sequential<double>;

}  // namespace locus::nn
