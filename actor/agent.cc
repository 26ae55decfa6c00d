#include "actor/agent.h"

#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>

#include <fastdds/dds/core/condition/StatusCondition.hpp>
#include <fastdds/dds/core/condition/WaitSet.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "actor/weights.h"
#include "common/config.h"
#include "common/nn/losses.h"
#include "common/nn/model_io.h"
#include "common/nn/threads.h"
#include "env/game.h"
#include "env/types.h"
#include "idl/locusPubSubTypes.h"
#include "idl/topics.h"

namespace locus::actor {

namespace {

// The answer to observation `o` (either topic's), action -1 until a decision is made.
template <typename Observation>
idl::AgentAction RefusedAnswer(const Observation& o, int64_t policy_version) {
  idl::AgentAction a;
  a.team_id(o.team_id());
  a.agent_id(o.agent_id());
  a.schema_version(idl::kSchemaVersion);
  a.decision_id(o.decision_id());
  a.observation_sent_ns(o.sent_ns());
  a.policy_version(policy_version);
  a.action(-1);
  return a;
}

}  // namespace

Status AgentPolicy::Load(const idl::Weights& w) {
  auto loaded = LoadWeights(w);
  if (!loaded.ok()) return loaded.status();
  const model::ModelFile* file = &loaded->file;
  nn::ModelBundle* bundle = &loaded->bundle;
  const int action = bundle->actor->head_index("action");
  if (action < 0) return InvalidArgument("the actor has no action head");
  const int window = file->config().env().window();
  const int channels = env::Game::ActorChannels(file->config().env());
  if (bundle->actor->obs_size() != channels * window * window)
    return InvalidArgument(fmt::format(
        "the actor takes {} inputs, the config's observation has {} channels of {} x {}",
        bundle->actor->obs_size(), channels, window, window));
  bundle_ = std::move(*bundle);
  config_ = file->config();
  run_id_ = w.run_id();
  version_ = w.policy_version();
  action_head_ = action;
  if (const nn::PolicyNet<float>* e = bundle_.estimate_net())
    estimate_head_ = e->head_index("estimate");
  else
    estimate_head_ = -1;
  layout_.clear();  // a new encoder: embeddings are recomputed
  return Status::Ok();
}

idl::AgentAction AgentPolicy::Decide(const idl::AgentObservation& o) {
  idl::AgentAction a = RefusedAnswer(o, version_);
  auto refuse = [&](std::string why) {
    a.error(std::move(why));
    return a;
  };
  if (!loaded()) return refuse("no weights yet");
  if (o.schema_version() != idl::kSchemaVersion)
    return refuse(fmt::format("schema_version {} (this agent reads {})", o.schema_version(),
                              idl::kSchemaVersion));
  const int n = config_.env().window(), h = config_.env().height(), w = config_.env().width();
  if (o.window() != n) return refuse(fmt::format("window {} (the model's is {})", o.window(), n));
  if (o.obs().size() != static_cast<size_t>(bundle_.actor->obs_size()))
    return refuse(
        fmt::format("obs has {} values, {} needed", o.obs().size(), bundle_.actor->obs_size()));
  if (o.mask().size() != static_cast<size_t>(env::kNumActions))
    return refuse(fmt::format("mask has {} entries, {} needed", o.mask().size(), env::kNumActions));
  bool any = false;
  for (uint8_t m : o.mask()) {
    if (m > 1) return refuse("mask entries must be 0 or 1");
    any |= m != 0;
  }
  if (!any) return refuse("the mask allows no action");
  for (size_t i = 0; i < o.obs().size(); ++i)
    if (!std::isfinite(o.obs()[i])) return refuse(fmt::format("obs[{}] is not finite", i));
  const int dim = bundle_.actor->spec().embedding_dim;
  if (dim > 0) {
    if (!o.layout().empty()) {
      if (o.height() != h || o.width() != w || o.layout().size() != static_cast<size_t>(h) * w)
        return refuse(fmt::format("layout {} x {} with {} cells (the model's area is {} x {})",
                                  o.height(), o.width(), o.layout().size(), h, w));
      for (float x : o.layout())
        if (!std::isfinite(x)) return refuse("layout is not finite");
      if (o.layout() != layout_) {
        layout_ = o.layout();
        const float* e = bundle_.encoder->Forward(layout_.data(), 1);
        embedding_.assign(e, e + dim);
      }
    } else if (layout_.empty()) {
      return refuse("no layout yet: send the layout map with the first observation");
    }
  }
  bundle_.actor->Forward(o.obs().data(), embedding_.data(), 1);
  // The controller's mask, less the flags the observation's belief rules out
  // (model.flag_belief_threshold): the same choice as in training and evaluation.
  std::array<uint8_t, env::kNumActions> mask;
  std::copy_n(o.mask().begin(), env::kNumActions, mask.begin());
  env::Game::MaskFlagsByBelief(config_.env(), o.obs().data(), mask.data(),
                               config_.model().flag_belief_threshold());
  const int action =
      nn::MaskedArgmax(bundle_.actor->head_output(action_head_), mask.data(), env::kNumActions);
  a.action(action);
  if (estimate_head_ >= 0 && (action == env::kActionFlagUnreachable || o.estimate_requested())) {
    nn::PolicyNet<float>* net = bundle_.estimate_net();
    if (net != bundle_.actor.get()) net->Forward(o.obs().data(), embedding_.data(), 1);
    const float* e = net->head_output(estimate_head_);
    const double cell = config_.env().cell_size_m();
    a.has_estimate(true);
    a.estimate_x_m(e[0] * w * cell);
    a.estimate_y_m(e[1] * h * cell);
  }
  return a;
}

StatusOr<std::unique_ptr<BayesAgentPolicy>> BayesAgentPolicy::Create(
    const config::LocusConfig& config) {
  auto game = env::Game::Create(config.env());
  if (!game.ok()) return game.status();
  return std::unique_ptr<BayesAgentPolicy>(new BayesAgentPolicy(*std::move(game)));
}

std::string BayesAgentPolicy::Check(const idl::TeamObservation& o, bool new_episode) const {
  if (o.schema_version() != idl::kSchemaVersion)
    return fmt::format("schema_version {} (this agent reads {})", o.schema_version(),
                       idl::kSchemaVersion);
  const int n = game_->num_agents(), h = game_->height(), w = game_->width();
  if (o.agent_id() >= static_cast<uint32_t>(n))
    return fmt::format("agent_id {} (the team has {} agents)", o.agent_id(), n);
  if (o.height() != h || o.width() != w)
    return fmt::format("area {} x {} (the config's is {} x {})", o.height(), o.width(), h, w);
  if (o.step() < 0) return fmt::format("step {} is negative", o.step());
  if (!new_episode && o.step() < step_)
    return fmt::format("step {} after step {} of episode {}: a new episode needs a new episode_id",
                       o.step(), step_, episode_);
  const auto per_agent = [&](const char* field, size_t size, size_t per) -> std::string {
    if (size == static_cast<size_t>(n) * per) return "";
    return fmt::format("{} has {} entries, {} needed ({} per agent)", field, size, n * per, per);
  };
  for (const std::string& why :
       {per_agent("cell_x", o.cell_x().size(), 1), per_agent("cell_y", o.cell_y().size(), 1),
        per_agent("readings", o.readings().size(), 1),
        per_agent("masks", o.masks().size(), env::kNumActions)})
    if (!why.empty()) return why;
  for (int a = 0; a < n; ++a) {
    if (o.cell_x()[a] < 0 || o.cell_x()[a] >= w || o.cell_y()[a] < 0 || o.cell_y()[a] >= h)
      return fmt::format("agent {}'s cell ({}, {}) is off the {} x {} area", a, o.cell_x()[a],
                         o.cell_y()[a], h, w);
    if (o.readings()[a] < 0)
      return fmt::format("agent {}'s reading {} is negative", a, o.readings()[a]);
    bool any = false;
    for (int m = 0; m < env::kNumActions; ++m) {
      const uint8_t legal = o.masks()[a * env::kNumActions + m];
      if (legal > 1)
        return fmt::format("masks: agent {}'s entry {} is {}, not 0 or 1", a, m, legal);
      any |= legal != 0;
    }
    if (!any) return fmt::format("masks: agent {}'s allows no action", a);
  }
  if (new_episode && o.obstacles().empty())
    return fmt::format(
        "episode {} starts without its obstacles map: send it with the first observation",
        o.episode_id());
  if (!o.obstacles().empty()) {
    if (o.obstacles().size() != static_cast<size_t>(h) * w)
      return fmt::format("obstacles has {} cells, {} needed ({} x {})", o.obstacles().size(), h * w,
                         h, w);
    for (uint8_t c : o.obstacles())
      if (c > 1) return fmt::format("obstacles entries must be 0 or 1 (got {})", c);
    if (!new_episode && o.obstacles() != map_)
      return fmt::format(
          "the obstacles map changed within episode {}: a new map needs a new episode_id",
          episode_);
  }
  return "";
}

idl::AgentAction BayesAgentPolicy::Decide(const idl::TeamObservation& o) {
  idl::AgentAction a = RefusedAnswer(o, -1);
  const bool new_episode = !started_ || o.episode_id() != episode_;
  if (std::string why = Check(o, new_episode); !why.empty()) {
    a.error(std::move(why));
    return a;
  }
  const int n = game_->num_agents();
  cells_.resize(n);
  readings_.assign(o.readings().begin(), o.readings().end());
  for (int i = 0; i < n; ++i) cells_[i] = env::Cell{o.cell_x()[i], o.cell_y()[i]};
  if (new_episode) map_.assign(o.obstacles().begin(), o.obstacles().end());
  const env::TeamView view{.height = game_->height(),
                           .width = game_->width(),
                           .step = o.step(),
                           .cells = cells_,
                           .readings = readings_,
                           .masks = std::span<const uint8_t>(o.masks().data(), o.masks().size()),
                           .map = map_};
  if (new_episode) {
    search_.Reset(*game_, view);
    started_ = true;
    episode_ = o.episode_id();
  }
  step_ = o.step();
  actions_.resize(n);
  search_.Act(view, actions_);
  const int action = actions_[o.agent_id()];
  if (!view.IsLegal(static_cast<int>(o.agent_id()), action)) {
    a.error(fmt::format("the searcher's action {} is not legal in agent {}'s mask", action,
                        o.agent_id()));
    return a;
  }
  a.action(action);
  double x = 0, y = 0;
  if (action == env::kActionFlagUnreachable && search_.belief().PocketMean(&x, &y)) {
    const double cell = game_->config().cell_size_m();
    a.has_estimate(true);
    a.estimate_x_m(x * cell);
    a.estimate_y_m(y * cell);
  }
  return a;
}

namespace {

// Answers the observations for this agent's key waiting in `reader` (others' are skipped), one
// action each on `writer`; false once options.max_decisions are made.
template <typename PubSubType, typename Policy>
bool AnswerWaiting(dds::fdds::DataReader* reader, dds::fdds::DataWriter* writer, Policy& policy,
                   const AgentOptions& options, int64_t* decisions) {
  typename PubSubType::type o;
  dds::fdds::SampleInfo info;
  while (reader->take_next_sample(&o, &info) == ReturnCode_t::RETCODE_OK) {
    if (!info.valid_data || o.team_id() != options.team_id || o.agent_id() != options.agent_id)
      continue;
    idl::AgentAction a = policy.Decide(o);
    if (a.action() < 0)
      spdlog::warn("agent {}/{}: refused decision {}: {}", options.team_id, options.agent_id,
                   o.decision_id(), a.error());
    writer->write(&a);
    ++*decisions;
    if (options.max_decisions > 0 && *decisions >= options.max_decisions) return false;
  }
  return true;
}

// locus-agent --policy bayes: team observations in, actions out; no weights.
StatusOr<int64_t> RunBayesAgent(const AgentOptions& options) {
  auto policy = BayesAgentPolicy::Create(*options.bayes);
  if (!policy.ok()) return policy.status();
  auto p = dds::Participant::Create(options.transport);
  if (!p.ok()) return p.status();
  dds::Participant& part = **p;
  auto observations = part.ReaderOn<idl::TeamObservationPubSubType>(idl::kTeamObservationTopic,
                                                                    dds::kAgentReaderProfile);
  auto actions =
      part.WriterOn<idl::AgentActionPubSubType>(idl::kAgentActionTopic, dds::kAgentWriterProfile);
  if (!observations.ok()) return observations.status();
  if (!actions.ok()) return actions.status();
  spdlog::info("agent {}/{} (pid {}): the Bayesian searcher, team observations on DDS domain {}",
               options.team_id, options.agent_id, ::getpid(), options.transport.domain);
  dds::fdds::WaitSet waitset;
  dds::fdds::StatusCondition& condition = (*observations)->get_statuscondition();
  condition.set_enabled_statuses(dds::fdds::StatusMask::data_available());
  waitset.attach_condition(condition);
  dds::fdds::ConditionSeq active;
  int64_t decisions = 0;
  while (!(options.stop && options.stop->load())) {
    if (!AnswerWaiting<idl::TeamObservationPubSubType>(*observations, *actions, **policy, options,
                                                       &decisions))
      return decisions;
    waitset.wait(active, eprosima::fastrtps::Duration_t(0.2));
  }
  return decisions;
}

}  // namespace

StatusOr<int64_t> RunAgent(const AgentOptions& options) {
  if (options.bayes) return RunBayesAgent(options);
  auto p = dds::Participant::Create(options.transport);
  if (!p.ok()) return p.status();
  dds::Participant& part = **p;
  auto weights =
      part.ReaderOn<idl::WeightsPubSubType>(idl::kWeightsTopic, dds::kWeightsReaderProfile);
  auto observations = part.ReaderOn<idl::AgentObservationPubSubType>(idl::kAgentObservationTopic,
                                                                     dds::kAgentReaderProfile);
  auto actions =
      part.WriterOn<idl::AgentActionPubSubType>(idl::kAgentActionTopic, dds::kAgentWriterProfile);
  if (!weights.ok()) return weights.status();
  if (!observations.ok()) return observations.status();
  if (!actions.ok()) return actions.status();
  nn::SetNumThreads(options.threads);
  spdlog::info("agent {}/{} (pid {}): waiting for weights on DDS domain {}", options.team_id,
               options.agent_id, ::getpid(), options.transport.domain);
  AgentPolicy policy;
  int64_t decisions = 0;
  idl::Weights w;
  dds::fdds::SampleInfo info;
  // One wait for either reader, so that new weights are taken as soon as they arrive between
  // decisions (not at the next observation or poll); the timeout only checks the stop flag.
  dds::fdds::WaitSet waitset;
  for (dds::fdds::DataReader* r : {*weights, *observations}) {
    dds::fdds::StatusCondition& condition = r->get_statuscondition();
    condition.set_enabled_statuses(dds::fdds::StatusMask::data_available());
    waitset.attach_condition(condition);
  }
  dds::fdds::ConditionSeq active;
  while (!(options.stop && options.stop->load())) {
    if (!part.joined()) {  // no --run: the weights of the domain's only run
      auto joined = part.TryJoinTheOnlyRun();
      if (!joined.ok()) return joined.status();
      if (*joined)
        spdlog::info("agent {}/{}: joined run {}", options.team_id, options.agent_id,
                     part.options().run);
    }
    // New weights only between decisions.
    while ((*weights)->take_next_sample(&w, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      const int64_t before = policy.version();
      // How long after the writer sent them they were taken, and then loaded (its source
      // timestamp: the same clock on one host; across hosts, as good as their clocks' agreement).
      const auto since_sent_ms = [&] {
        return (std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch())
                    .count() -
                info.source_timestamp.to_ns() * 1e-9) *
               1e3;
      };
      const double taken_ms = since_sent_ms();
      Status loaded = policy.Load(w);
      if (!loaded.ok()) {
        spdlog::warn("agent {}/{}: ignoring weights v{} of '{}': {}", options.team_id,
                     options.agent_id, w.policy_version(), w.run_id().substr(0, 64),
                     loaded.message());
        continue;
      }
      spdlog::info(
          "agent {}/{}: policy v{} of '{}' (was v{}){}, taken {:.2f} ms and loaded {:.2f} ms "
          "after it was sent",
          options.team_id, options.agent_id, policy.version(), policy.run_id(), before,
          policy.has_estimate_head() ? ", with the estimate head" : "", taken_ms, since_sent_ms());
    }
    if (!AnswerWaiting<idl::AgentObservationPubSubType>(*observations, *actions, policy, options,
                                                        &decisions))
      return decisions;
    waitset.wait(active, eprosima::fastrtps::Duration_t(0.2));
  }
  return decisions;
}

}  // namespace locus::actor
