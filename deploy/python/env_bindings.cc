// locus.VectorEnv and locus.Env: env::VectorEnv and env::State from Python.
//
// VectorEnv keeps the C++ VectorEnv's rule: an env whose episode ends is reset at once with the
// next seed of its own stream, DeriveSeed(seed, {stream_id, e}); the returned observation is
// then the new episode's first, and the final critic observation and layout of the episode that
// ended come in the info dict. Each call copies the C++ batch buffers once into new numpy arrays
// (the caller may keep them), with the GIL released while the envs step and while it copies.
// Env is one episode at a time without automatic reset, for the PettingZoo-style wrapper and for
// replays: its i-th reset() plays episode i of `locus-eval --seed S`.
#include <omp.h>

#include <cstring>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "common/config.h"
#include "common/rng.h"
#include "deploy/python/bindings.h"
#include "env/game.h"
#include "env/state.h"
#include "env/vector_env.h"

namespace locus::python {
namespace {

template <typename T, typename U>
void CopyInto(py::array_t<T>& out, std::span<const U> in) {
  static_assert(sizeof(T) == sizeof(U));
  std::memcpy(out.mutable_data(), in.data(), in.size() * sizeof(U));
}

const char* ScenarioText(env::Scenario s) { return env::ScenarioName(s).data(); }

// The stats of finished episodes as a dict of arrays, one row per episode.
py::dict EpisodeDict(std::span<const env::EpisodeStats> done, std::span<const int> env_ids) {
  const auto f = static_cast<py::ssize_t>(done.size());
  auto env = NewArray<int32_t>({f}), length = NewArray<int32_t>({f});
  auto scenario = NewArray<int8_t>({f}), flagged = NewArray<int8_t>({f});
  auto strength = NewArray<double>({f}), ret = NewArray<double>({f});
  auto cost = NewArray<int64_t>({f});
  auto success = NewArray<bool>({f}), timed_out = NewArray<bool>({f}), wrong = NewArray<bool>({f});
  auto seed = NewArray<uint64_t>({f});
  for (py::ssize_t i = 0; i < f; ++i) {
    const env::EpisodeStats& s = done[i];
    env.mutable_at(i) = env_ids.empty() ? 0 : env_ids[i];
    scenario.mutable_at(i) = static_cast<int8_t>(s.scenario);
    strength.mutable_at(i) = s.strength;
    length.mutable_at(i) = s.length;
    cost.mutable_at(i) = s.cost;
    ret.mutable_at(i) = s.episode_return;
    success.mutable_at(i) = s.success;
    timed_out.mutable_at(i) = s.timed_out;
    wrong.mutable_at(i) = s.wrong_flag;
    flagged.mutable_at(i) = s.wrong_flag ? static_cast<int8_t>(s.flagged) : int8_t{-1};
    seed.mutable_at(i) = s.seed;
  }
  py::dict d;
  d["env"] = env;
  d["scenario"] = scenario;
  d["strength"] = strength;
  d["length"] = length;
  d["cost"] = cost;
  d["return"] = ret;
  d["success"] = success;
  d["timed_out"] = timed_out;
  d["wrong_flag"] = wrong;
  d["flagged"] = flagged;
  d["seed"] = seed;
  return d;
}

std::shared_ptr<const env::Game> MakeGame(const config::LocusConfig& config) {
  return ValueOrThrow(env::Game::Create(config.env()));
}

// The arrays one VectorEnv call returns, allocated with the GIL held and filled without it.
struct Outputs {
  py::array_t<float> obs, critic, layout, rewards;
  py::array_t<bool> mask, terminated, truncated, reset;
  py::array_t<uint64_t> episode_seed;
};

class PyVectorEnv {
 public:
  PyVectorEnv(const std::string& config, int num_envs, uint64_t seed, int threads,
              uint64_t stream_id, bool critic)
      : config_(LoadConfigArg(config)), threads_(threads), critic_(critic) {
    if (num_envs < 1 || num_envs > 1 << 16)
      throw py::value_error(fmt::format("num_envs = {}: must be in 1..65536", num_envs));
    if (threads < 1 || threads > 256)
      throw py::value_error(fmt::format("threads = {}: must be in 1..256", threads));
    venv_ = std::make_unique<env::VectorEnv>(MakeGame(config_), num_envs, seed, stream_id);
  }

  const env::VectorEnv& venv() const { return *venv_; }
  const config::LocusConfig& config() const { return config_; }

  py::tuple Reset() {
    Outputs out = Allocate();
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mu_);
      venv_->Reset();
      Fill(out);
    }
    started_ = true;
    return py::make_tuple(out.obs, Info(out, /*step=*/false));
  }

  py::tuple Step(const py::handle& actions_arg) {
    if (!started_) throw py::value_error("step before reset: call reset() first");
    const env::VectorEnv& v = *venv_;
    auto actions = IntArray(actions_arg, "actions", {v.num_envs(), v.num_agents()});
    std::span<const int> flat(actions.data(), static_cast<size_t>(v.rows()));
    ThrowIfError(v.CheckActions(flat));
    Outputs out = Allocate();
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mu_);
      if (threads_ > 1) {
        venv_->Step(flat, [this](int count, const std::function<void(int, int)>& body) {
#pragma omp parallel num_threads(threads_)
          {
            const int t = omp_get_thread_num(), nt = omp_get_num_threads();
            body(count * t / nt, count * (t + 1) / nt);
          }
        });
      } else {
        venv_->Step(flat);
      }
      Fill(out);
    }
    return py::make_tuple(out.obs, out.rewards, out.terminated, out.truncated,
                          Info(out, /*step=*/true));
  }

 private:
  Outputs Allocate() const {
    const env::VectorEnv& v = *venv_;
    const env::Game& g = v.game();
    const py::ssize_t e = v.num_envs(), n = v.num_agents(), w = g.window();
    Outputs o;
    o.obs = NewArray<float>({e, n, g.actor_channels(), w, w});
    if (critic_) o.critic = NewArray<float>({e, n, g.critic_channels(), w, w});
    o.mask = NewArray<bool>({e, n, env::kNumActions});
    o.layout = NewArray<float>({e, g.height(), g.width()});
    o.rewards = NewArray<float>({e});
    o.terminated = NewArray<bool>({e});
    o.truncated = NewArray<bool>({e});
    o.reset = NewArray<bool>({e});
    o.episode_seed = NewArray<uint64_t>({e});
    return o;
  }

  // Called without the GIL: writes only into buffers allocated above.
  void Fill(Outputs& o) const {
    const env::VectorEnv& v = *venv_;
    CopyInto(o.obs, v.actor_obs());
    if (critic_) CopyInto(o.critic, v.critic_obs());
    CopyInto(o.mask, v.masks());
    CopyInto(o.layout, v.layouts());
    CopyInto(o.rewards, v.rewards());
    CopyInto(o.terminated, v.terminals());
    CopyInto(o.truncated, v.timeouts());
    CopyInto(o.reset, v.resets());
    uint64_t* seeds = o.episode_seed.mutable_data();
    for (int e = 0; e < v.num_envs(); ++e) seeds[e] = v.episode_seed(e);
  }

  py::dict Info(const Outputs& o, bool step) const {
    const env::VectorEnv& v = *venv_;
    const env::Game& g = v.game();
    py::dict info;
    if (critic_) info["critic_obs"] = o.critic;
    info["action_mask"] = o.mask;
    info["layout"] = o.layout;
    info["reset"] = o.reset;
    info["episode_seed"] = o.episode_seed;
    std::vector<int> ended;
    if (step)
      for (int e = 0; e < v.num_envs(); ++e)
        if (v.resets()[e]) ended.push_back(e);
    const auto f = static_cast<py::ssize_t>(ended.size());
    const py::ssize_t n = v.num_agents(), w = g.window();
    const size_t critic = g.critic_obs_size() * n, hw = g.layout_size();
    auto final_critic = NewArray<float>({f, n, g.critic_channels(), w, w});
    auto final_layout = NewArray<float>({f, g.height(), g.width()});
    for (py::ssize_t i = 0; i < f; ++i) {
      std::memcpy(final_critic.mutable_data() + i * critic,
                  v.final_critic_obs().data() + ended[i] * critic, critic * sizeof(float));
      std::memcpy(final_layout.mutable_data() + i * hw, v.final_layouts().data() + ended[i] * hw,
                  hw * sizeof(float));
    }
    info["final_critic_obs"] = final_critic;
    info["final_layout"] = final_layout;
    info["episode"] =
        EpisodeDict(step ? v.finished() : std::span<const env::EpisodeStats>(), ended);
    return info;
  }

  config::LocusConfig config_;
  std::unique_ptr<env::VectorEnv> venv_;
  int threads_ = 1;
  bool critic_ = true;
  bool started_ = false;
  std::mutex mu_;  // one Step or Reset at a time (the GIL is released while they run)
};

class PyEnv {
 public:
  PyEnv(const std::string& config, uint64_t seed)
      : config_(LoadConfigArg(config)), game_(MakeGame(config_)), state_(game_), seed_(seed) {}

  py::tuple Reset(std::optional<uint64_t> episode_seed) {
    const uint64_t s =
        episode_seed ? *episode_seed : DeriveSeed(seed_, {static_cast<uint64_t>(episodes_)});
    ++episodes_;
    state_.Reset(s);
    episode_seed_ = s;
    started_ = true;
    return py::make_tuple(Observation(), Info());
  }

  py::tuple Step(const py::handle& actions_arg) {
    if (!started_) throw py::value_error("step before reset: call reset() first");
    auto actions = IntArray(actions_arg, "actions", {state_.num_agents()});
    std::span<const int> team(actions.data(), static_cast<size_t>(state_.num_agents()));
    ThrowIfError(state_.CheckActions(team));
    state_.ApplyActions(team);
    py::dict info = Info();
    if (state_.done()) {
      const env::EpisodeStats stats = state_.stats();
      info["episode"] = EpisodeDict(std::span<const env::EpisodeStats>(&stats, 1), {});
    }
    return py::make_tuple(Observation(), state_.reward(), state_.terminal(), state_.timeout(),
                          info);
  }

  py::array_t<float> Observation() const {
    const env::Game& g = *game_;
    const py::ssize_t n = g.num_agents(), w = g.window();
    auto out = NewArray<float>({n, g.actor_channels(), w, w});
    for (int a = 0; a < n; ++a)
      state_.ObservationTensor(
          a, std::span<float>(out.mutable_data() + a * g.actor_obs_size(), g.actor_obs_size()));
    return out;
  }

  py::array_t<float> CriticObservation() const {
    const env::Game& g = *game_;
    const py::ssize_t n = g.num_agents(), w = g.window();
    auto out = NewArray<float>({n, g.critic_channels(), w, w});
    for (int a = 0; a < n; ++a)
      state_.CriticObservationTensor(
          a, std::span<float>(out.mutable_data() + a * g.critic_obs_size(), g.critic_obs_size()));
    return out;
  }

  py::dict Info() const {
    const env::Game& g = *game_;
    const int n = g.num_agents();
    auto mask = NewArray<bool>({n, env::kNumActions});
    std::vector<uint8_t> m(env::kNumActions);
    for (int a = 0; a < n; ++a) {
      state_.LegalActionMask(a, m);
      for (int i = 0; i < env::kNumActions; ++i) mask.mutable_at(a, i) = m[i] != 0;
    }
    auto layout = NewArray<float>({g.height(), g.width()});
    state_.LayoutTensor(std::span<float>(layout.mutable_data(), g.layout_size()));
    auto cells = NewArray<int32_t>({n, 2});
    auto readings = NewArray<int64_t>({n});
    for (int a = 0; a < n; ++a) {
      cells.mutable_at(a, 0) = state_.agent_cell(a).x;
      cells.mutable_at(a, 1) = state_.agent_cell(a).y;
      readings.mutable_at(a) = state_.last_reading(a);
    }
    py::dict info;
    info["action_mask"] = mask;
    info["critic_obs"] = CriticObservation();
    info["layout"] = layout;
    info["cells"] = cells;
    info["readings"] = readings;
    info["step"] = state_.step();
    if (state_.done()) info["success"] = state_.success();
    if (state_.wrong_flag()) info["wrong_flag"] = ScenarioText(state_.flagged());
    return info;
  }

  const env::State& state() const { return state_; }
  const env::Game& game() const { return *game_; }
  const config::LocusConfig& config() const { return config_; }
  uint64_t episode_seed() const { return episode_seed_; }

 private:
  config::LocusConfig config_;
  std::shared_ptr<const env::Game> game_;
  env::State state_;
  uint64_t seed_ = 0;
  uint64_t episode_seed_ = 0;
  int64_t episodes_ = 0;
  bool started_ = false;
};

py::tuple ObsShape(const env::Game& g) {
  return py::make_tuple(g.actor_channels(), g.window(), g.window());
}
py::tuple CriticShape(const env::Game& g) {
  return py::make_tuple(g.critic_channels(), g.window(), g.window());
}

void BindVectorEnv(py::module_& m) {
  py::class_<PyVectorEnv>(m, "VectorEnv", R"doc(
A batch of num_envs environments stepped together in C++ (env::VectorEnv).

config: a config file's path or text-format text (validated; errors raise ValueError).
Env e plays the episodes of the seed stream derive_seed(seed, [stream_id, e]); an env whose
episode ends is reset at once, so the observation returned for it is the new episode's first
(info["reset"][e] is set) and the episode that ended is described in info["episode"] and
info["final_critic_obs"] / info["final_layout"] (one row per ended env, in env order).
threads > 1 steps the envs on that many OpenMP threads; the GIL is released while stepping.
critic=False leaves the critic observations out (a copy less per step).)doc")
      .def(py::init<const std::string&, int, uint64_t, int, uint64_t, bool>(), py::arg("config"),
           py::arg("num_envs"), py::arg("seed") = 1, py::arg("threads") = 1,
           py::arg("stream_id") = 0, py::arg("critic") = true)
      .def("reset", &PyVectorEnv::Reset,
           "Resets every env: returns (obs [E, N, C, n, n] float32, info).")
      .def("step", &PyVectorEnv::Step, py::arg("actions"),
           "Applies actions [E, N] (integers, legal under info['action_mask']): returns (obs, "
           "rewards [E] float32, terminated [E] bool, truncated [E] bool, info).")
      .def_property_readonly("num_envs", [](const PyVectorEnv& v) { return v.venv().num_envs(); })
      .def_property_readonly("num_agents",
                             [](const PyVectorEnv& v) { return v.venv().num_agents(); })
      .def_property_readonly("num_actions", [](const PyVectorEnv&) { return env::kNumActions; })
      .def_property_readonly("obs_shape",
                             [](const PyVectorEnv& v) { return ObsShape(v.venv().game()); })
      .def_property_readonly("critic_obs_shape",
                             [](const PyVectorEnv& v) { return CriticShape(v.venv().game()); })
      .def_property_readonly("layout_shape",
                             [](const PyVectorEnv& v) {
                               return py::make_tuple(v.venv().game().height(),
                                                     v.venv().game().width());
                             })
      .def_property_readonly("max_steps",
                             [](const PyVectorEnv& v) { return v.venv().game().max_steps(); })
      .def_property_readonly("config",
                             [](const PyVectorEnv& v) { return ConfigToText(v.config()); });
}

void BindSingleEnv(py::module_& m) {
  py::class_<PyEnv>(m, "Env", R"doc(
One environment (env::State), one episode at a time, no automatic reset.

Its i-th reset() plays episode i of `locus-eval --config CONFIG --seed seed`, i.e. the episode
seed derive_seed(seed, [i]); reset(episode_seed=s) plays State::Reset(s) instead.)doc")
      .def(py::init<const std::string&, uint64_t>(), py::arg("config"), py::arg("seed") = 1)
      .def("reset", &PyEnv::Reset, py::arg("episode_seed") = py::none(),
           "Starts an episode: returns (obs [N, C, n, n] float32, info).")
      .def("step", &PyEnv::Step, py::arg("actions"),
           "Applies actions [N]: returns (obs, reward, terminated, truncated, info).")
      .def("observation", &PyEnv::Observation)
      .def("critic_observation", &PyEnv::CriticObservation)
      .def("ascii", [](const PyEnv& e) { return e.state().ToAscii(); })
      .def_property_readonly("num_agents", [](const PyEnv& e) { return e.game().num_agents(); })
      .def_property_readonly("obs_shape", [](const PyEnv& e) { return ObsShape(e.game()); })
      .def_property_readonly("critic_obs_shape",
                             [](const PyEnv& e) { return CriticShape(e.game()); })
      .def_property_readonly(
          "layout_shape",
          [](const PyEnv& e) { return py::make_tuple(e.game().height(), e.game().width()); })
      .def_property_readonly("max_steps", [](const PyEnv& e) { return e.game().max_steps(); })
      .def_property_readonly("config", [](const PyEnv& e) { return ConfigToText(e.config()); })
      .def_property_readonly("episode_seed", &PyEnv::episode_seed)
      .def_property_readonly("done", [](const PyEnv& e) { return e.state().done(); })
      .def_property_readonly("scenario",
                             [](const PyEnv& e) { return ScenarioText(e.state().scenario()); })
      .def_property_readonly("strength", [](const PyEnv& e) { return e.state().board().strength; })
      .def_property_readonly("source",
                             [](const PyEnv& e) -> py::object {
                               const env::Board& b = e.state().board();
                               if (!b.has_source()) return py::none();
                               return py::make_tuple(b.source.x, b.source.y);
                             })
      .def_property_readonly("obstacles", [](const PyEnv& e) {
        const env::Board& b = e.state().board();
        auto out = NewArray<uint8_t>({b.height, b.width});
        std::memcpy(out.mutable_data(), b.obstacle.data(), b.obstacle.size());
        return out;
      });
}

}  // namespace

void BindEnv(py::module_& m) {
  BindVectorEnv(m);
  BindSingleEnv(m);
}

}  // namespace locus::python
