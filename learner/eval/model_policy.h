// A trained actor as a decision rule: greedy (masked argmax) team decisions, each agent from its
// own observation and the layout embedding. `GreedyModelPolicy` plugs into Evaluate (the same
// evaluation as the `uniform` baseline); `EvaluateGreedy` is the batched evaluation the learner
// runs during training (SPEC section 3: test env steps on environments with their own seeds).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/nn/model_bundle.h"
#include "common/rng.h"
#include "learner/eval/evaluate.h"

namespace locus::learner {

// What the policy's decisions were and how sure it was of them, by the kind of action chosen:
// a move (0-7), idle (8), flag "no target" (9), flag "unreachable" (10). For each kind: how
// often it was chosen and the mean masked-softmax mass the policy put on each kind when it was.
// A greedy "idle" while the eight moves together hold more mass than idle is the argmax
// choosing one action over a direction the policy is unsure of (counted in idle_outweighed).
struct DecisionStats {
  static constexpr int kKinds = 4;  // move, idle, no target, unreachable
  static constexpr const char* kNames[kKinds] = {"move", "idle", "no_target", "unreachable"};
  std::array<int64_t, kKinds> chosen{};
  std::array<std::array<double, kKinds>, kKinds> mass_sum{};  // [chosen kind][mass of kind]
  int64_t idle_outweighed = 0;
  static int KindOf(int action) { return action < 8 ? 0 : action - 7; }
  // Counts one decision `action` under `probs` (kNumActions masked probabilities).
  void Add(int action, const float* probs);
  nlohmann::json ToJson() const;
};

// OK when `model` can play the observations of `game` (made from `env`): the actor's input
// shape and the encoder's grid; otherwise an error naming `model_path` and what differs.
Status CheckModelFitsGame(const nn::ModelBundle& model, const env::Game& game,
                          const config::EnvConfig& env, const std::string& model_path);

class GreedyModelPolicy : public TeamPolicy {
 public:
  // `model` needs an actor and (if the actor takes an embedding) an encoder; not owned. With
  // `sample_seed`, each agent samples its action from the masked softmax (the stochastic policy
  // that training plays) instead of taking the argmax, from an RNG of that seed.
  explicit GreedyModelPolicy(nn::ModelBundle* model, std::string name = "model",
                             std::optional<uint64_t> sample_seed = std::nullopt);
  std::string name() const override { return name_; }
  void BeginEpisode(const env::State& state) override;
  void Act(const env::State& state, std::span<int> actions) override;
  const DecisionStats& decisions() const { return decisions_; }
  const LocalizationStats& localization() const { return localization_; }
  // model.flag_belief_threshold of the model's config (env::Game::MaskFlagsByBelief).
  void set_flag_belief_threshold(double threshold) { flag_belief_threshold_ = threshold; }

 private:
  // Records the team's estimate error when this joint action flags "unreachable".
  void Localize(const env::State& state, std::span<const int> actions);

  DecisionStats decisions_;
  LocalizationStats localization_;
  nn::ModelBundle* model_;
  std::string name_;
  std::optional<Rng> sampler_;
  double flag_belief_threshold_ = 0.0;
  std::vector<float> log_probs_, probs_;
  std::vector<float> layout_, embedding_, obs_;
  std::vector<uint8_t> masks_;
};

// Greedy evaluation on a fresh VectorEnv of `num_envs` envs seeded with `seed`, with a budget of
// `env_steps` steps in all (env_steps / num_envs per env, rounded up): every episode that starts
// within its env's budget counts and runs to its end, so the summary is not biased toward short
// episodes; the ones that start after it do not count. The same seed gives the same boards,
// so successive evaluations compare. `flag_belief_threshold`: model.flag_belief_threshold.
EvalSummary EvaluateGreedy(nn::ModelBundle& model, std::shared_ptr<const env::Game> game,
                           int64_t env_steps, uint64_t seed, int num_envs = 16,
                           double flag_belief_threshold = 0.0);

}  // namespace locus::learner
