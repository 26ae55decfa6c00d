// locus-bench nn: speed of the SPEC actor and critic (see bench_nn.h).
#include "tests/bench/bench_nn.h"

#include <algorithm>
#include <chrono>
#include <vector>

#include <fmt/format.h>

#include "common/cpu_check.h"
#include "common/nn/losses.h"
#include "common/nn/models.h"
#include "common/nn/optim.h"
#include "common/nn/threads.h"
#include "common/rng.h"
#include "tests/bench/alloc_counter.h"

namespace locus::bench {
namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;
constexpr int kActions = 11;

double Since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

struct Data {
  std::vector<float> actor_obs, critic_obs, embedding;
  std::vector<uint8_t> masks;
  std::vector<int32_t> actions;
  std::vector<float> old_logp, adv, returns, old_values;
};

Data MakeData(const nn::PolicyNetSpec& actor, const nn::PolicyNetSpec& critic, int batch,
              Rng& rng) {
  Data d;
  const int n2 = actor.window * actor.window;
  d.actor_obs.resize(static_cast<size_t>(batch) * actor.in_channels * n2);
  d.critic_obs.resize(static_cast<size_t>(batch) * critic.in_channels * n2);
  d.embedding.resize(static_cast<size_t>(batch) * actor.embedding_dim);
  for (auto* v : {&d.actor_obs, &d.critic_obs, &d.embedding})
    for (float& x : *v) x = static_cast<float>(rng.Uniform());
  d.masks.assign(static_cast<size_t>(batch) * kActions, 1);
  for (int b = 0; b < batch; ++b) {
    d.masks[b * kActions + rng.UniformInt(8)] = 0;  // some masked moves
    d.actions.push_back(8 + static_cast<int32_t>(rng.UniformInt(3)));
    d.old_logp.push_back(-2.4f);
    d.adv.push_back(static_cast<float>(rng.Normal()));
    d.returns.push_back(static_cast<float>(rng.Normal()));
    d.old_values.push_back(0.0f);
  }
  return d;
}

json Measure(int threads, double seconds) {
  nn::SetNumThreads(threads);
  const nn::PolicyNetSpec actor_spec;  // SPEC defaults
  nn::PolicyNetSpec critic_spec;
  critic_spec.in_channels = 11;
  critic_spec.heads = {nn::ValueHead()};
  nn::PolicyNet<float> actor(actor_spec), critic(critic_spec);
  Rng rng(3);
  actor.Init(rng);
  critic.Init(rng);
  json out = {{"threads", threads}};

  // Single decision: forward batch 1, masked softmax, sample.
  {
    Data d = MakeData(actor_spec, critic_spec, 1, rng);
    std::vector<float> logp(kActions);
    std::vector<double> us;
    us.reserve(static_cast<size_t>(seconds * 1e6));  // timings must not allocate while measured
    for (int i = 0; i < 200; ++i) actor.Forward(d.actor_obs.data(), d.embedding.data(), 1);
    const int64_t allocs = AllocationCount();
    const auto start = Clock::now();
    int sink = 0;
    while (Since(start) < seconds) {
      const auto t = Clock::now();
      actor.Forward(d.actor_obs.data(), d.embedding.data(), 1);
      nn::MaskedLogSoftmax(actor.head_output(0), d.masks.data(), 1, kActions, logp.data());
      sink += nn::SampleCategorical(logp.data(), kActions, rng);
      us.push_back(1e6 * Since(t));
    }
    const int64_t allocated = AllocationCount() - allocs;
    std::sort(us.begin(), us.end());
    out["decision_latency_us"] = {
        {"median", us[us.size() / 2]},
        {"p99", us[us.size() * 99 / 100]},
        {"samples", us.size()},
        {"allocations_per_call", static_cast<double>(allocated) / us.size()},
        {"checksum", sink}};
  }

  // Batched actor + critic inference.
  for (int batch : {64, 256}) {
    Data d = MakeData(actor_spec, critic_spec, batch, rng);
    auto step = [&] {
      nn::RunConcurrently([&] { actor.Forward(d.actor_obs.data(), d.embedding.data(), batch); },
                          [&] { critic.Forward(d.critic_obs.data(), d.embedding.data(), batch); });
    };
    for (int i = 0; i < 10; ++i) step();
    int64_t calls = 0;
    const int64_t allocs = AllocationCount();
    const auto start = Clock::now();
    while (Since(start) < seconds) {
      step();
      ++calls;
    }
    const double elapsed = Since(start);
    const int64_t allocated = AllocationCount() - allocs;  // before the JSON below allocates
    out[fmt::format("inference_batch{}", batch)] = {
        {"obs_per_sec", calls * batch / elapsed},
        {"allocations_per_call", static_cast<double>(allocated) / calls}};
  }

  // PPO minibatch step: forward both networks, PPO loss, backward both, Adam both.
  {
    const int batch = 512;
    Data d = MakeData(actor_spec, critic_spec, batch, rng);
    nn::Adam<float> actor_opt(actor.num_params(), {}), critic_opt(critic.num_params(), {});
    std::vector<float> logp(batch * kActions), d_logits(batch * kActions), d_values(batch);
    nn::PpoMinibatch<float> mb;
    mb.size = batch;
    mb.actions = kActions;
    mb.masks = d.masks.data();
    mb.taken = d.actions.data();
    mb.old_log_probs = d.old_logp.data();
    mb.advantages = d.adv.data();
    mb.returns = d.returns.data();
    mb.old_values = d.old_values.data();
    // The actor and the critic are independent networks with their own optimizers: with two
    // threads each runs on its own (nn::RunConcurrently); the PPO loss joins them in between.
    const float* da[] = {d_logits.data()};
    const float* dc[] = {d_values.data()};
    auto step = [&] {
      nn::RunConcurrently(
          [&] {
            actor.ZeroGrad();
            actor.Forward(d.actor_obs.data(), d.embedding.data(), batch);
          },
          [&] {
            critic.ZeroGrad();
            critic.Forward(d.critic_obs.data(), d.embedding.data(), batch);
          });
      nn::PpoLoss(mb, actor.head_output(0), critic.head_output(0), {}, logp.data(), d_logits.data(),
                  d_values.data());
      nn::RunConcurrently(
          [&] {
            actor.Backward(da, batch);
            nn::ClipGradNorm(actor.grads(), 0.5);
            actor_opt.Step(actor.params(), actor.grads());
          },
          [&] {
            critic.Backward(dc, batch);
            nn::ClipGradNorm(critic.grads(), 0.5);
            critic_opt.Step(critic.params(), critic.grads());
          });
    };
    for (int i = 0; i < 10; ++i) step();
    int64_t calls = 0;
    const int64_t allocs = AllocationCount();
    const auto start = Clock::now();
    while (Since(start) < seconds) {
      step();
      ++calls;
    }
    const double elapsed = Since(start);
    const int64_t allocated = AllocationCount() - allocs;  // before the JSON below allocates
    out["ppo_minibatch512"] = {{"samples_per_sec", calls * batch / elapsed},
                               {"allocations_per_call", static_cast<double>(allocated) / calls}};
  }
  return out;
}

}  // namespace

StatusOr<json> BenchNn(double seconds, const std::vector<int>& thread_counts,
                       const std::string& backend) {
  if (backend == "onednn" && !nn::OneDnnBuilt())
    return InvalidArgument(
        "--backend onednn: this build has no oneDNN (CMake option LOCUS_ONEDNN)");
  if (!backend.empty())
    nn::SetBackend(backend == "onednn" ? nn::Backend::kOneDnn : nn::Backend::kEigen);
  const nn::PolicyNetSpec actor_spec;
  nn::PolicyNetSpec critic_spec;
  critic_spec.in_channels = 11;
  critic_spec.heads = {nn::ValueHead()};
  nn::PolicyNet<float> actor(actor_spec), critic(critic_spec);
  json out = {
      {"benchmark", "nn"},
      {"actor", {{"params", actor.num_params()}, {"macs_per_sample", actor.MacsPerSample()}}},
      {"critic", {{"params", critic.num_params()}, {"macs_per_sample", critic.MacsPerSample()}}},
      {"backend", nn::BackendName(nn::GetBackend())},
      {"arch", BuildArch()},
      {"eigen_simd", Eigen::SimdInstructionSetsInUse()}};
  json runs = json::array();
  for (int threads : thread_counts) runs.push_back(Measure(threads, seconds));
  out["runs"] = runs;
  return out;
}

}  // namespace locus::bench
