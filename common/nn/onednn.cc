#include "common/nn/onednn.h"

#include "common/check.h"

#if LOCUS_ONEDNN

#include <omp.h>

#include <algorithm>
#include <unordered_map>
#include <vector>

#include <oneapi/dnnl/dnnl.hpp>

#include "common/nn/threads.h"

namespace locus::nn::onednn {
namespace {

using dnnl::memory;
using Tag = memory::format_tag;
using Args = std::unordered_map<int, memory>;

// The weight layouts the primitives are created with. `any` lets oneDNN choose (its blocked
// layouts: each Forward then reorders the parameters, each BackwardWeights reorders the gradient
// back); the plain tag runs on the parameter buffer as it is. The conv weights are small (at
// most 32 x 16 x 3 x 3 in the SPEC networks) and with plain oihw weights oneDNN 2.6 offers only
// its reference convolution for NHWC data (checked); the linear weights are large (512 x 416 for
// the SPEC fc1, which a reorder would copy on every forward, batch 1 included) and oneDNN's gemm
// inner product reads the plain [out, in] layout directly.
constexpr Tag kConvWeights = Tag::any;
constexpr Tag kLinearWeights = Tag::oi;

// The engine lives as long as the process (a leaked singleton): plans and streams may be destroyed
// at exit in any order.
const dnnl::engine& Engine() {
  static const dnnl::engine* engine = new dnnl::engine(dnnl::engine::kind::cpu, 0);
  return *engine;
}

// Streams are not thread-safe; primitives are (on distinct data and scratchpads).
dnnl::stream& Stream() {
  thread_local dnnl::stream stream(Engine());
  return stream;
}

// Sets the calling thread's OpenMP thread count (the nthreads-var that oneDNN reads when it builds
// and runs a primitive) for one scope. Inside a parallel region this changes only the calling
// thread's own value; outside it restores the process's value at the end.
class OmpThreads {
 public:
  explicit OmpThreads(int threads) : saved_(omp_get_max_threads()), threads_(threads) {
    if (threads_ != saved_) omp_set_num_threads(threads_);
  }
  ~OmpThreads() {
    if (threads_ != saved_) omp_set_num_threads(saved_);
  }
  OmpThreads(const OmpThreads&) = delete;
  OmpThreads& operator=(const OmpThreads&) = delete;

 private:
  int saved_, threads_;
};

bool IsReference(const dnnl::primitive_desc_base& pd) {
  return std::string(pd.impl_info_str()).rfind("ref", 0) == 0;
}

// One primitive with what it needs to run: its own user-mode scratchpad, the memory arguments
// (whose data handles the calls set), and the reorders around it. Set up on first use, so that a
// plan only ever used for inference holds no backward buffers.
struct Op {
  dnnl::primitive_desc pd;
  dnnl::primitive primitive;
  memory scratchpad;
  Args args;
  dnnl::primitive reorder;  // forward / backward-data: parameters -> the primitive's weights;
  Args reorder_args;        // backward-weights: its gradient added into the layer's (sum post-op)
  bool ready = false;

  // A scratchpad memory for `md` (empty when it needs none).
  static memory Scratchpad(const memory::desc& md) {
    return md.get_size() > 0 ? memory(md, Engine()) : memory(md, Engine(), nullptr);
  }
};

}  // namespace

bool Built() { return true; }

struct Kernel::Plan {
  int batch = 0, threads = 0;
  uint64_t last_use = 0;
  bool usable = false;
  std::string info;
  dnnl::primitive_attr attr;  // user-mode scratchpad
  memory::desc user_w_md;     // the layer's weight layout
  // The layer's buffers: no data until each call sets it.
  memory src, dst, diff_src, diff_dst, user_w, bias, user_dw;
  memory fwd_w;  // the forward primitive's weights: user_w, or oneDNN's copy in its layout
  Op fwd, bwd_data, bwd_weights;
  memory db;  // the bias gradient of the last BackwardWeights

  // A buffer in `w_md`, and `op`'s reorder that copies the layer's weights into it.
  memory ReorderedWeights(Op& op, const memory::desc& w_md) {
    const dnnl::engine& eng = Engine();
    memory w(w_md, eng);
    const dnnl::reorder::primitive_desc r(eng, user_w_md, eng, w_md, attr);
    op.reorder = dnnl::reorder(r);
    op.reorder_args = {{DNNL_ARG_FROM, user_w},
                       {DNNL_ARG_TO, w},
                       {DNNL_ARG_SCRATCHPAD, Op::Scratchpad(r.scratchpad_desc())}};
    return w;
  }

  void SetUpForward() {
    const memory::desc w_md = fwd.pd.weights_desc(0);
    fwd_w = w_md == user_w_md ? user_w : ReorderedWeights(fwd, w_md);
    fwd.primitive = dnnl::primitive(fwd.pd);
    fwd.scratchpad = Op::Scratchpad(fwd.pd.scratchpad_desc());
    fwd.args = {{DNNL_ARG_SRC, src},
                {DNNL_ARG_WEIGHTS, fwd_w},
                {DNNL_ARG_BIAS, bias},
                {DNNL_ARG_DST, dst},
                {DNNL_ARG_SCRATCHPAD, fwd.scratchpad}};
    fwd.ready = true;
  }

  // Backward-data reuses Forward's copy of the weights when it wants the same layout (the
  // parameters do not change between a Forward and its Backward).
  void SetUpBackwardData() {
    const memory::desc w_md = bwd_data.pd.weights_desc(0);
    memory w = user_w;
    if (w_md == fwd_w.get_desc()) {
      w = fwd_w;
    } else if (!(w_md == user_w_md)) {
      w = ReorderedWeights(bwd_data, w_md);
    }
    bwd_data.primitive = dnnl::primitive(bwd_data.pd);
    bwd_data.scratchpad = Op::Scratchpad(bwd_data.pd.scratchpad_desc());
    bwd_data.args = {{DNNL_ARG_DIFF_DST, diff_dst},
                     {DNNL_ARG_WEIGHTS, w},
                     {DNNL_ARG_DIFF_SRC, diff_src},
                     {DNNL_ARG_SCRATCHPAD, bwd_data.scratchpad}};
    bwd_data.ready = true;
  }

  // The weight gradient goes to oneDNN's buffer, then a reorder with a sum post-op adds it into
  // the layer's gradient (converting the layout where they differ); the bias gradient goes to
  // `db` and is added by a loop.
  void SetUpBackwardWeights() {
    const dnnl::engine& eng = Engine();
    const memory::desc dw_md = bwd_weights.pd.diff_weights_desc(0);
    const memory dw(dw_md, eng);
    db = memory(bwd_weights.pd.diff_weights_desc(1), eng);
    dnnl::post_ops sum;
    sum.append_sum(1.0f);
    dnnl::primitive_attr add_attr;  // a new one: copies of a primitive_attr share their state
    add_attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
    add_attr.set_post_ops(sum);
    const dnnl::reorder::primitive_desc r(eng, dw_md, eng, user_w_md, add_attr);
    bwd_weights.reorder = dnnl::reorder(r);
    bwd_weights.reorder_args = {{DNNL_ARG_FROM, dw},
                                {DNNL_ARG_TO, user_dw},
                                {DNNL_ARG_SCRATCHPAD, Op::Scratchpad(r.scratchpad_desc())}};
    bwd_weights.primitive = dnnl::primitive(bwd_weights.pd);
    bwd_weights.scratchpad = Op::Scratchpad(bwd_weights.pd.scratchpad_desc());
    bwd_weights.args = {{DNNL_ARG_SRC, src},
                        {DNNL_ARG_DIFF_DST, diff_dst},
                        {DNNL_ARG_DIFF_WEIGHTS, dw},
                        {DNNL_ARG_DIFF_BIAS, db},
                        {DNNL_ARG_SCRATCHPAD, bwd_weights.scratchpad}};
    bwd_weights.ready = true;
  }
};

std::unique_ptr<Kernel> Kernel::Create(const Geometry& g) {
  return std::unique_ptr<Kernel>(new Kernel(g));
}

Kernel::Kernel(const Geometry& g) : g_(g) {
  LOCUS_CHECK(g.in_c > 0 && g.out_c > 0);
  weight_size_ = int64_t{g.out_c} * g.in_c * std::max(1, g.kernel) * std::max(1, g.kernel);
}

Kernel::~Kernel() = default;

bool Kernel::Prepare(int batch) {
  LOCUS_CHECK(batch > 0);
  const int threads = NumThreads();
  ++uses_;
  for (const auto& p : plans_) {
    if (p->batch == batch && p->threads == threads) {
      plan_ = p.get();
      plan_->last_use = uses_;
      return plan_->usable;
    }
  }
  if (plans_.size() >= kMaxPlans) {  // drop the least recently used plan
    auto oldest = std::min_element(plans_.begin(), plans_.end(), [](const auto& a, const auto& b) {
      return a->last_use < b->last_use;
    });
    plans_.erase(oldest);
  }
  auto plan = std::make_unique<Plan>();
  Plan& p = *plan;
  p.batch = batch;
  p.threads = threads;
  p.last_use = uses_;
  const OmpThreads scope(threads);
  const dnnl::engine& eng = Engine();
  try {
    p.attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
    const memory::dim n = batch;
    const auto f32 = memory::data_type::f32;
    memory::desc src_md, dst_md, w_md;
    const memory::desc bias_md({g_.out_c}, f32, Tag::x);
    if (g_.conv()) {
      src_md = memory::desc({n, g_.in_c, g_.in_h, g_.in_w}, f32, Tag::nhwc);
      dst_md = memory::desc({n, g_.out_c, g_.out_h, g_.out_w}, f32, Tag::nhwc);
      const memory::dims w_dims = {g_.out_c, g_.in_c, g_.kernel, g_.kernel};
      w_md = memory::desc(w_dims, f32, kConvWeights);
      p.user_w_md = memory::desc(w_dims, f32, Tag::oihw);
      const memory::dims strides = {g_.stride, g_.stride}, pad = {g_.padding, g_.padding};
      const auto algo = dnnl::algorithm::convolution_direct;
      const dnnl::convolution_forward::primitive_desc fwd(
          {dnnl::prop_kind::forward_training, algo, src_md, w_md, bias_md, dst_md, strides, pad,
           pad},
          p.attr, eng);
      p.fwd.pd = fwd;
      p.bwd_data.pd = dnnl::convolution_backward_data::primitive_desc(
          {algo, src_md, w_md, dst_md, strides, pad, pad}, p.attr, eng, fwd);
      p.bwd_weights.pd = dnnl::convolution_backward_weights::primitive_desc(
          {algo, src_md, w_md, bias_md, dst_md, strides, pad, pad}, p.attr, eng, fwd);
    } else {
      src_md = memory::desc({n, g_.in_c}, f32, Tag::nc);
      dst_md = memory::desc({n, g_.out_c}, f32, Tag::nc);
      w_md = memory::desc({g_.out_c, g_.in_c}, f32, kLinearWeights);
      p.user_w_md = memory::desc({g_.out_c, g_.in_c}, f32, Tag::oi);
      const dnnl::inner_product_forward::primitive_desc fwd(
          {dnnl::prop_kind::forward_training, src_md, w_md, bias_md, dst_md}, p.attr, eng);
      p.fwd.pd = fwd;
      p.bwd_data.pd = dnnl::inner_product_backward_data::primitive_desc({src_md, w_md, dst_md},
                                                                        p.attr, eng, fwd);
      p.bwd_weights.pd = dnnl::inner_product_backward_weights::primitive_desc(
          {src_md, w_md, bias_md, dst_md}, p.attr, eng, fwd);
    }
    p.info = "fwd: " + std::string(p.fwd.pd.impl_info_str()) +
             ", bwd_data: " + p.bwd_data.pd.impl_info_str() +
             ", bwd_weights: " + p.bwd_weights.pd.impl_info_str();
    p.usable =
        !IsReference(p.fwd.pd) && !IsReference(p.bwd_data.pd) && !IsReference(p.bwd_weights.pd);
    p.src = memory(src_md, eng, DNNL_MEMORY_NONE);
    p.dst = memory(dst_md, eng, DNNL_MEMORY_NONE);
    p.diff_src = memory(src_md, eng, DNNL_MEMORY_NONE);
    p.diff_dst = memory(dst_md, eng, DNNL_MEMORY_NONE);
    p.user_w = memory(p.user_w_md, eng, DNNL_MEMORY_NONE);
    p.user_dw = memory(p.user_w_md, eng, DNNL_MEMORY_NONE);
    p.bias = memory(bias_md, eng, DNNL_MEMORY_NONE);
  } catch (const dnnl::error& e) {
    p.usable = false;  // no implementation for this shape: the layer runs on Eigen
    p.info = std::string("unavailable: ") + e.what();
  }
  plans_.push_back(std::move(plan));
  plan_ = plans_.back().get();
  return plan_->usable;
}

void Kernel::Forward(const float* in, const float* params, float* out) {
  LOCUS_CHECK(plan_ != nullptr && plan_->usable);
  Plan& p = *plan_;
  const OmpThreads scope(p.threads);
  if (!p.fwd.ready) p.SetUpForward();
  float* w = const_cast<float*>(params);  // oneDNN takes non-const handles; inputs are only read
  p.user_w.set_data_handle(w);
  p.bias.set_data_handle(w + weight_size_);
  p.src.set_data_handle(const_cast<float*>(in));
  p.dst.set_data_handle(out);
  dnnl::stream& stream = Stream();
  if (p.fwd.reorder) p.fwd.reorder.execute(stream, p.fwd.reorder_args);
  p.fwd.primitive.execute(stream, p.fwd.args);
  stream.wait();
  fwd_params_ = params;
}

void Kernel::BackwardData(const float* d_out, float* d_in) {
  LOCUS_CHECK(plan_ != nullptr && plan_->usable && plan_->fwd.ready);
  Plan& p = *plan_;
  const OmpThreads scope(p.threads);
  if (!p.bwd_data.ready) p.SetUpBackwardData();
  p.user_w.set_data_handle(const_cast<float*>(fwd_params_));
  p.diff_dst.set_data_handle(const_cast<float*>(d_out));
  p.diff_src.set_data_handle(d_in);
  dnnl::stream& stream = Stream();
  if (p.bwd_data.reorder) p.bwd_data.reorder.execute(stream, p.bwd_data.reorder_args);
  p.bwd_data.primitive.execute(stream, p.bwd_data.args);
  stream.wait();
}

void Kernel::BackwardWeights(const float* in, const float* d_out, float* grads) {
  LOCUS_CHECK(plan_ != nullptr && plan_->usable && plan_->fwd.ready);
  Plan& p = *plan_;
  const OmpThreads scope(p.threads);
  if (!p.bwd_weights.ready) p.SetUpBackwardWeights();
  p.src.set_data_handle(const_cast<float*>(in));
  p.diff_dst.set_data_handle(const_cast<float*>(d_out));
  p.user_dw.set_data_handle(grads);
  dnnl::stream& stream = Stream();
  p.bwd_weights.primitive.execute(stream, p.bwd_weights.args);
  p.bwd_weights.reorder.execute(stream, p.bwd_weights.reorder_args);
  stream.wait();
  const float* db = static_cast<const float*>(p.db.get_data_handle());
  float* grad_b = grads + weight_size_;
  for (int o = 0; o < g_.out_c; ++o) grad_b[o] += db[o];
}

int Kernel::batch() const { return plan_ != nullptr ? plan_->batch : 0; }

std::string Kernel::Info() const {
  if (plan_ == nullptr) return "no plan";
  std::string s = plan_->info;
  if (plan_->fwd.reorder) s += ", fwd weight reorder";
  if (plan_->bwd_data.reorder) s += ", bwd_data weight reorder";
  if (!plan_->usable) s += " (not used: reference implementation)";
  return s;
}

}  // namespace locus::nn::onednn

#else  // !LOCUS_ONEDNN: no kernels; Create returns nullptr and nothing else is reachable.

namespace locus::nn::onednn {

bool Built() { return false; }
struct Kernel::Plan {};
std::unique_ptr<Kernel> Kernel::Create(const Geometry& /*g*/) { return nullptr; }
Kernel::Kernel(const Geometry& g) : g_(g) {}
Kernel::~Kernel() = default;
bool Kernel::Prepare(int /*batch*/) { return false; }
void Kernel::Forward(const float*, const float*, float*) { LOCUS_CHECK(false); }
void Kernel::BackwardData(const float*, float*) { LOCUS_CHECK(false); }
void Kernel::BackwardWeights(const float*, const float*, float*) { LOCUS_CHECK(false); }
int Kernel::batch() const { return 0; }
std::string Kernel::Info() const { return "built without oneDNN"; }

}  // namespace locus::nn::onednn

#endif  // LOCUS_ONEDNN
