// locus-learner: the learner process (`locus-learner --help`, and each subcommand's --help).
// Training, PPO:
//   --config FILE --out RUN_DIR [--spawn-actors K] [--min-actors M]
//                                             the distributed learner: actors over DDS
//   --serial --config FILE --out RUN_DIR      one process (rollouts + PPO, no DDS); under
//                                             mpirun -np R: R data-parallel learner ranks
//   [--serial] --resume RUN_DIR [--config FILE] continue a run from its newest valid checkpoint
//                                             (--out on a directory that holds a run resumes
//                                             it too: start-or-resume)
//   [--stop-after-updates U]                  checkpoint and stop after U updates in all
//   the DDS role's flags (also serve-weights'): [--domain D] [--profile P] [--tcp-listen PORT]
//   [--discovery-server IP:PORT] [--security DIR] [--dds-profiles FILE] [--run NAME]
// Subcommands:
//   pretrain-cae --config FILE --out FILE [--keep-decoder]
//                                             train the layout autoencoder, save the encoder
//   train-ddqn --config FILE --out DIR | --resume DIR [--config FILE]
//                                             train the DDQN baseline (learner/ddqn/ddqn.h)
//   init-model --config FILE --out FILE [--encoder FILE]
//                                             a freshly initialised actor + critic model file
//   fit-estimator --model POLICY [--config FILE] --out FILE [--episodes E] [--epochs N] [--lr X]
//                 [--validation-fraction F] [--seed S] [--no-comparisons]
//                                             the transfer-learned estimate head
//                                             (learner/pretrain/estimator.h)
//   export-policy --checkpoint FILE --out FILE
//                                             a checkpoint's policy file (what policy.pb would
//                                             be, had the run ended there)
//   serve-weights --model FILE [the DDS role's flags]
//                                             publishes a fixed model on locus/weights until
//                                             stopped
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "actor/model_factory.h"
#include "common/config.h"
#include "common/file_util.h"
#include "common/nn/model_io.h"
#include "common/nn/threads.h"
#include "common/stop_signal.h"
#include "env/game.h"
#include "learner/ddqn/ddqn.h"
#include "learner/dist/distributed.h"
#include "learner/dist/learner_transport.h"
#include "learner/pretrain/cae_pretrain.h"
#include "learner/pretrain/estimator.h"
#include "learner/training/checkpoint.h"
#include "learner/training/collective.h"
#include "learner/training/rank_share.h"
#include "learner/training/run_dir.h"
#include "learner/training/trainer.h"
#if LOCUS_MPI
#include "learner/mpi/mpi_collective.h"
#endif

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "locus-learner: error: %s\n", message.c_str());
  return 2;
}

int PretrainCae(const std::string& config_path, const std::string& out_path, bool keep_decoder) {
  auto config = locus::LoadConfigFile(config_path);
  if (!config.ok()) return Fail(config.status().message());
  auto game = locus::env::Game::Create(config->env());
  if (!game.ok()) return Fail(game.status().message());
  locus::nn::SetNumThreads(config->model().threads());
  const bool tty = ::isatty(STDERR_FILENO) != 0;
  int last_decile = -1;
  auto progress = [&](const locus::learner::CaeProgress& p) {
    const double frac = double(p.layouts_done) / double(p.layouts_total);
    const std::string line =
        fmt::format("pretrain-cae {:>3.0f}%  {}/{} layouts  train BCE {:.4f}  {:.0f} layouts/s",
                    100 * frac, p.layouts_done, p.layouts_total, p.train_bce, p.layouts_per_sec);
    if (tty) {
      std::fprintf(stderr, "\r%s   ", line.c_str());
      if (p.layouts_done == p.layouts_total) std::fprintf(stderr, "\n");
    } else if (static_cast<int>(frac * 10) != last_decile) {
      last_decile = static_cast<int>(frac * 10);
      std::fprintf(stderr, "%s\n", line.c_str());
    }
  };
  auto result = locus::learner::PretrainAutoencoder(*config, *game, progress);
  if (!result.ok()) return Fail(result.status().message());

  locus::model::ModelFile file;
  *file.add_networks() = locus::nn::ExportNetwork("layout_encoder", *result->encoder);
  if (keep_decoder)
    *file.add_networks() = locus::nn::ExportNetwork("layout_decoder", *result->decoder);
  *file.mutable_config() = *config;
  locus::Status written = locus::nn::WriteModelFile(out_path, file);
  if (!written.ok()) return Fail(written.message());
  nlohmann::json summary = {{"command", "pretrain-cae"},
                            {"out", out_path},
                            {"train_layouts", config->model().autoencoder().train_layouts()},
                            {"seconds", result->seconds},
                            {"encoder_params", result->encoder->num_params()},
                            {"decoder_params", result->decoder->num_params()},
                            {"heldout", result->heldout.ToJson()}};
  std::cout << summary.dump(2) << std::endl;
  return 0;
}

// The policy file of a checkpoint (learner/training/checkpoint.h PolicyFile: the networks without
// the optimizer or training state, the critic's value scale kept), as the run writes policy.pb.
int ExportPolicy(const std::string& checkpoint_path, const std::string& out_path) {
  auto file = locus::nn::ReadModelFile(checkpoint_path);
  if (!file.ok()) return Fail(file.status().message());
  if (!file->has_training())
    return Fail(checkpoint_path +
                ": not a checkpoint (no training state): it is already a policy file");
  const locus::model::ModelFile policy = locus::learner::PolicyFile(*std::move(file));
  locus::Status written = locus::nn::WriteModelFile(out_path, policy);
  if (!written.ok()) return Fail(written.message());
  std::cout << nlohmann::json({{"command", "export-policy"},
                               {"checkpoint", checkpoint_path},
                               {"out", out_path},
                               {"policy_version", policy.policy_version()}})
                   .dump()
            << std::endl;
  return 0;
}

// Writes a freshly initialised actor + critic (+ encoder) model file.
int InitModel(const std::string& config_path, const std::string& out_path,
              const std::string& encoder_path) {
  auto config = locus::LoadConfigFile(config_path);
  if (!config.ok()) return Fail(config.status().message());
  locus::Status model_ok = locus::actor::ValidateModelConfig(*config);
  if (!model_ok.ok()) return Fail(config_path + ": " + model_ok.message());
  std::unique_ptr<locus::nn::LayoutCoder<float>> encoder;
  if (!encoder_path.empty()) {
    auto loaded = locus::actor::LoadLayoutEncoder(encoder_path, *config);
    if (!loaded.ok()) return Fail(loaded.status().message());
    encoder = std::move(loaded).value();
  }
  locus::nn::ModelBundle bundle = locus::actor::NewModelBundle(*config, std::move(encoder));
  locus::model::ModelFile file = bundle.ToFile();
  *file.mutable_config() = *config;
  locus::Status written = locus::nn::WriteModelFile(out_path, file);
  if (!written.ok()) return Fail(written.message());
  std::cout << nlohmann::json({{"command", "init-model"},
                               {"out", out_path},
                               {"actor_params", bundle.actor->num_params()},
                               {"critic_params", bundle.critic->num_params()},
                               {"encoder_params", bundle.encoder->num_params()}})
                   .dump(2)
            << std::endl;
  return 0;
}

// Trains the DDQN baseline into a new run directory (learner/ddqn/ddqn.h).
int TrainDdqnCommand(const std::string& config_path, const std::string& out_path,
                     const std::string& resume_dir) {
  if (out_path.empty() == resume_dir.empty())
    return Fail("train-ddqn: give --out DIR (a new run) or --resume DIR");
  if (resume_dir.empty() && config_path.empty())
    return Fail("train-ddqn: a new run needs --config FILE");
  std::optional<locus::config::LocusConfig> config;
  if (!config_path.empty()) {
    auto loaded = locus::LoadConfigFile(config_path);
    if (!loaded.ok()) return Fail(loaded.status().message());
    config = *loaded;
  }
  locus::learner::DdqnOptions options;
  options.run_dir = resume_dir.empty() ? out_path : resume_dir;
  options.resume = !resume_dir.empty();
  options.stop = &locus::InstallStopSignals();
  auto result = locus::learner::TrainDdqn(config ? &*config : nullptr, options);
  if (!result.ok()) return Fail(result.status().message());
  std::cout << nlohmann::json({{"command", "train-ddqn"},
                               {"run_dir", options.run_dir},
                               {"env_steps", result->env_steps},
                               {"updates", result->updates},
                               {"interrupted", result->interrupted},
                               {"policy", result->policy_path}})
                   .dump(2)
            << std::endl;
  return result->interrupted ? 130 : 0;
}

int FitEstimatorCommand(const std::string& model_path, const std::string& config_path,
                        const std::string& out_path,
                        const locus::learner::EstimatorOptions& options) {
  auto file = locus::nn::ReadModelFile(model_path);
  if (!file.ok()) return Fail(file.status().message());
  locus::config::LocusConfig config;
  if (!config_path.empty()) {
    auto loaded = locus::LoadConfigFile(config_path);
    if (!loaded.ok()) return Fail(loaded.status().message());
    config = *loaded;
  } else if (file->has_config()) {
    config = file->config();
  } else {
    return Fail(model_path + " carries no config; pass --config FILE");
  }
  locus::nn::SetNumThreads(config.model().threads());
  auto result = locus::learner::FitEstimator(*file, config, options);
  if (!result.ok()) return Fail(result.status().message());
  locus::Status written = locus::nn::WriteModelFile(out_path, result->deployed);
  if (!written.ok()) return Fail(written.message());
  std::string csv = "variant,epoch,train_mse,validation_mse\n";
  for (const auto& e : result->curve)
    csv += fmt::format("{},{},{:.6g},{:.6g}\n", e.variant, e.epoch, e.train_mse, e.validation_mse);
  const std::string csv_path = out_path + ".estimator.csv";
  written = locus::WriteFileAtomic(csv_path, csv);
  if (!written.ok()) return Fail(written.message());
  nlohmann::json variants = nlohmann::json::array();
  for (const auto& v : result->variants)
    variants.push_back({{"variant", v.variant},
                        {"train_mse", v.train_mse},
                        {"validation_mse", v.validation_mse},
                        {"mean_error_m", v.mean_error_m},
                        {"median_error_m", v.median_error_m},
                        {"trained_params", v.trained_params},
                        {"seconds", v.seconds}});
  std::cout << nlohmann::json({{"command", "fit-estimator"},
                               {"model", model_path},
                               {"out", out_path},
                               {"curve_csv", csv_path},
                               {"episodes", result->data.episodes_rolled},
                               {"episodes_flagged", result->data.episodes_flagged},
                               {"train_rows", result->train_rows},
                               {"validation_rows", result->validation_rows},
                               {"validation_episodes", result->validation_episodes},
                               {"epochs", options.epochs},
                               {"deployed_variant", result->deployed_variant},
                               {"variants", variants}})
                   .dump(2)
            << std::endl;
  return 0;
}

int ServeWeights(const std::string& model_path, const locus::dds::TransportOptions& transport) {
  // Before anything is published: a signal that follows the "Ctrl-C stops" line must be caught.
  const std::atomic<bool>& stop = locus::InstallStopSignals();
  auto file = locus::nn::ReadModelFile(model_path);
  if (!file.ok()) return Fail(file.status().message());
  auto bundle = locus::nn::ModelBundle::FromFile(*file, model_path);
  if (!bundle.ok()) return Fail(bundle.status().message());
  if (!file->has_config())
    return Fail(model_path + " carries no config (agents take theirs from the weights)");
  file->clear_training();
  for (auto& net : *file->mutable_networks()) net.clear_adam();
  // Weights (and status) only: no reader of chunks or heartbeats that nobody would take from.
  auto t = locus::learner::LearnerTransport::Create(transport, /*experience=*/false);
  if (!t.ok()) return Fail(t.status().message());
  const std::string run_id = "serve:" + std::filesystem::path(model_path).filename().string();
  locus::Status published =
      (*t)->PublishWeights(run_id, file->policy_version(), locus::nn::SerializeModelFile(*file));
  if (!published.ok()) return Fail(published.message());
  std::fprintf(stderr,
               "locus-learner serve-weights: %s (policy v%lld) on locus/weights, DDS domain %d, "
               "run '%s'; Ctrl-C stops\n",
               model_path.c_str(), static_cast<long long>(file->policy_version()), transport.domain,
               transport.run.c_str());
  while (!stop.load())
    std::this_thread::sleep_for(std::chrono::milliseconds(100));  // until a signal
  return 0;
}

// The training command's flags: the run, and the distributed learner's options as parsed
// (DistributedOptions: its transport and its actors).
struct TrainFlags {
  std::string config, out, resume;
  int64_t stop_after_updates = 0;
  int64_t seed = -1;  // --seed (>= 0): the new run's seed in place of the config's
  bool serial = false;
  locus::learner::DistributedOptions dist;
};

int Train(const TrainFlags& flags) {
  const std::string &config_path = flags.config, &out_dir = flags.out, &resume_dir = flags.resume;
  locus::config::LocusConfig config;
  if (!config_path.empty()) {
    auto loaded = locus::LoadConfigFile(config_path);
    if (!loaded.ok()) return Fail(loaded.status().message());
    config = *loaded;
  }
  if (resume_dir.empty() && config_path.empty())
    return Fail("training needs --config FILE (or --resume RUN_DIR)");
  if (resume_dir.empty() && out_dir.empty()) return Fail("training needs --out RUN_DIR");
  if (flags.seed >= 0 && !resume_dir.empty())
    return Fail("--seed is for a new run; a resumed run keeps its own seed");
  if (flags.seed >= 0) config.set_seed(static_cast<uint64_t>(flags.seed));
  if (flags.serial && flags.dist.spawn_actors > 0)
    return Fail("--spawn-actors is for the distributed learner; drop --serial");
  if (!resume_dir.empty() && !out_dir.empty() && out_dir != resume_dir)
    return Fail("--resume RUN_DIR continues that run in place; leave out --out");
  locus::learner::TrainerOptions options;
  // Data-parallel learner ranks: `mpirun -np R locus-learner --serial ...` (or srun).
  bool leader = true;
  std::function<void()> abort_ranks;  // ends every rank (one that fails alone would hang them)
#if LOCUS_MPI
  std::unique_ptr<locus::learner::MpiCollective> mpi;
  if (locus::learner::LaunchedByMpi()) {
    auto created = locus::learner::MpiCollective::Create(nullptr, nullptr);
    if (!created.ok()) return Fail(created.status().message());
    mpi = std::move(created).value();
    if (mpi->size() > 1) {
      options.ranks = mpi.get();
      leader = mpi->rank() == 0;
      abort_ranks = [&mpi] { mpi->Abort(1); };
    }
  }
#else
  if (locus::learner::LaunchedByMpi())
    return Fail(
        "this locus-learner was built without MPI (LOCUS_MPI=OFF): it cannot run as "
        "learner ranks");
#endif
  // First SIGINT/SIGTERM/SIGUSR1: the trainer checkpoints and stops; a second one kills as usual.
  const std::atomic<bool>& stop = locus::InstallStopSignals();
  options.run_dir = resume_dir.empty() ? out_dir : resume_dir;
  // Start or resume: --out on a directory that holds a run continues it (with --config, which
  // may change only train, dist and model.threads), so that a scheduler can requeue the same
  // command line after a pre-emption or a crash.
  options.resume = !resume_dir.empty() || !locus::learner::ListCheckpoints(out_dir).empty();
  if (resume_dir.empty() && options.resume && leader)
    std::cerr << "locus-learner: " << out_dir << " holds a run: resuming it" << std::endl;
  options.stop_after_updates = flags.stop_after_updates;
  options.stop = &stop;
  std::unique_ptr<locus::learner::DistributedSource> source;
  std::unique_ptr<locus::learner::RankShareSource> share;
  if (!flags.serial && leader) {  // with learner ranks, rank 0 alone talks to the actors
    locus::learner::DistributedOptions dopt = flags.dist;
    dopt.transport.name = "locus-learner";
    dopt.transport.security_role = "learner";
    // The run's DDS partition: --run, or the run directory's name.
    std::filesystem::path dir = std::filesystem::path(options.run_dir).lexically_normal();
    if (dir.filename().empty()) dir = dir.parent_path();
    if (dopt.transport.run.empty())
      dopt.transport.run =
          locus::dds::RunNameFrom(std::filesystem::absolute(dir).filename().string());
    if (auto named = locus::dds::CheckRunName(dopt.transport.run, "--run"); !named.ok())
      return Fail(named.message());
    dopt.run_dir = options.run_dir;
    dopt.stop = &stop;
    auto created = locus::learner::DistributedSource::Create(dopt);
    if (!created.ok()) return Fail(created.status().message());
    source = std::move(created).value();
    options.source = source.get();
  }
  if (!flags.serial && options.ranks != nullptr) {
    // Learner ranks with actors: rank 0's source shares out every update's rollout.
    share = std::make_unique<locus::learner::RankShareSource>(options.ranks, source.get());
    options.source = share.get();
  }
  auto result = locus::learner::TrainSerial(config_path.empty() ? nullptr : &config, options);
  share.reset();
  source.reset();  // stops the spawned actors
  if (!result.ok() && abort_ranks) {
    // The other ranks may wait in a collective for this one: end them all.
    std::cerr << "locus-learner (rank " << options.ranks->rank()
              << "): " << result.status().message() << std::endl;
    abort_ranks();
  }
  if (!result.ok()) return Fail(result.status().message());
  if (!leader) return result->interrupted ? 130 : 0;
  std::cout << nlohmann::json({{"command", "train"},
                               {"run_dir", options.run_dir},
                               {"updates", result->updates},
                               {"env_steps", result->env_steps},
                               {"interrupted", result->interrupted},
                               {"policy", result->policy_path}})
                   .dump(2)
            << std::endl;
  return result->interrupted ? 130 : 0;
}

// The transport flags of a DDS role (the learner, or serve-weights), registered once for both.
void AddTransportFlags(CLI::App* app, locus::dds::TransportOptions* t, int* domain,
                       const std::string& domain_help, const std::string& security_help,
                       const std::string& run_help) {
  app->add_option("--domain", *domain, domain_help)->check(CLI::Range(0, 232));
  app->add_option(
      "--profile", t->participant_profile,
      "DDS participant profile: locus_shm (one host), locus_udp or locus_tcp (several)");
  app->add_option("--tcp-listen", t->tcp_listen_port,
                  "With --profile locus_tcp: the TCP port to listen on (actors and agents "
                  "connect with --tcp-peer IP:PORT)")
      ->check(CLI::Range(1, 65535));
  app->add_option("--discovery-server", t->discovery_server,
                  "IP:PORT of a Fast DDS discovery server (use with --profile locus_udp)");
  app->add_option("--security", t->security_dir,
                  "DDS Security: the directory of deploy/security/make-certs.sh; " + security_help);
  app->add_option(
         "--dds-profiles", t->profiles_file,
         "Fast DDS XML profiles (default: $LOCUS_DDS_PROFILES or deploy/dds/locus_profiles.xml)")
      ->check(CLI::ExistingFile);
  app->add_option("--run", t->run, run_help);
}

void AddTrainFlags(CLI::App& app, TrainFlags* f) {
  app.add_flag("--serial", f->serial, "Train in one process: rollouts and updates here, no DDS");
  app.add_option("--spawn-actors", f->dist.spawn_actors,
                 "Start (and restart) this many local locus-actor processes")
      ->check(CLI::Range(1, 999));
  app.add_option(
         "--min-actors", f->dist.min_actors,
         "The first update waits (up to dist.sync_patience_s) until this many actors are live")
      ->check(CLI::Range(1, 100000));
  AddTransportFlags(&app, &f->dist.transport, &f->dist.domain,
                    "DDS domain id (default: the config's dist.domain_id)",
                    "this process is the learner, spawned actors are actors",
                    "The run's name: the DDS partition of its topics, which its actors join "
                    "(default: the run directory's name)");
  app.add_option("--config", f->config, "Run config (text-format LocusConfig)")
      ->check(CLI::ExistingFile);
  app.add_option("--out", f->out, "Run directory to create (checkpoints, CSVs, policy.pb)");
  app.add_option("--resume", f->resume,
                 "Continue the run in this directory from its newest valid checkpoint")
      ->check(CLI::ExistingDirectory);
  app.add_option("--stop-after-updates", f->stop_after_updates,
                 "Checkpoint and stop once the run has done this many updates in total")
      ->check(CLI::PositiveNumber);
  app.add_option("--seed", f->seed,
                 "A new run's seed in place of its config's `seed` (the run's config.textproto "
                 "records it)")
      ->check(CLI::NonNegativeNumber);
}

// Each subcommand: its flags' values and a function that runs it once parsed.
struct Subcommand {
  CLI::App* app = nullptr;
  std::function<int()> run;
};

Subcommand AddFitEstimator(CLI::App& app) {
  auto* fit =
      app.add_subcommand("fit-estimator", "train the estimate head on the policy's frozen trunk");
  auto model = std::make_shared<std::string>(), config = std::make_shared<std::string>(),
       path = std::make_shared<std::string>();
  auto options = std::make_shared<locus::learner::EstimatorOptions>();
  auto no_comparisons = std::make_shared<bool>(false);
  fit->add_option("--model", *model, "Trained policy (policy.pb)")
      ->required()
      ->check(CLI::ExistingFile);
  fit->add_option("--config", *config, "Config (default: the one saved in the model)")
      ->check(CLI::ExistingFile);
  fit->add_option("--out", *path, "Model file to write (actor with action + estimate heads)")
      ->required();
  fit->add_option("--episodes", options->episodes, "Unreachable episodes to roll out")
      ->check(CLI::Range(10, 10000000));
  fit->add_option("--epochs", options->epochs, "Training epochs")->check(CLI::Range(1, 100000));
  fit->add_option("--lr", options->learning_rate, "Adam learning rate")
      ->check(CLI::Range(1e-7, 1.0));
  fit->add_option("--validation-fraction", options->validation_fraction,
                  "Held-out share of the episodes")
      ->check(CLI::Range(0.01, 0.9));
  fit->add_option("--seed", options->seed, "Episodes, split and initialisation");
  fit->add_flag("--no-comparisons", *no_comparisons,
                "Skip the random-trunk and from-scratch comparisons");
  return {fit, [=] {
            options->comparisons = !*no_comparisons;
            return FitEstimatorCommand(*model, *config, *path, *options);
          }};
}

Subcommand AddServeWeights(CLI::App& app) {
  auto* serve = app.add_subcommand("serve-weights",
                                   "publish a fixed model on the weights topic (no training)");
  auto model = std::make_shared<std::string>();
  auto transport = std::make_shared<locus::dds::TransportOptions>();
  serve->add_option("--model", *model, "Model file to serve")->required()->check(CLI::ExistingFile);
  AddTransportFlags(serve, transport.get(), &transport->domain, "DDS domain id",
                    "role weight_server",
                    "The run name agents find these weights under (default: serve-<model file "
                    "name>)");
  return {serve, [=] {
            transport->name = "locus-weight-server";
            transport->security_role = "weight_server";
            if (transport->run.empty())
              transport->run =
                  locus::dds::RunNameFrom("serve-" + std::filesystem::path(*model).stem().string());
            if (auto named = locus::dds::CheckRunName(transport->run, "--run"); !named.ok())
              return Fail(named.message());
            return ServeWeights(*model, *transport);
          }};
}

std::vector<Subcommand> AddSubcommands(CLI::App& app) {
  std::vector<Subcommand> out;
  {
    auto* cae =
        app.add_subcommand("pretrain-cae", "train the layout autoencoder and save the encoder");
    auto config = std::make_shared<std::string>(), path = std::make_shared<std::string>();
    auto keep_decoder = std::make_shared<bool>(false);
    cae->add_option("--config", *config, "Run config (text-format LocusConfig)")
        ->required()
        ->check(CLI::ExistingFile);
    cae->add_option("--out", *path, "Model file to write (the encoder)")->required();
    cae->add_flag("--keep-decoder", *keep_decoder, "Also save the decoder (for inspection)");
    out.push_back({cae, [=] { return PretrainCae(*config, *path, *keep_decoder); }});
  }
  {
    auto* ddqn = app.add_subcommand(
        "train-ddqn", "train the centralized double-DQN baseline (a new run directory)");
    auto config = std::make_shared<std::string>(), path = std::make_shared<std::string>(),
         resume = std::make_shared<std::string>();
    ddqn->add_option("--config", *config,
                     "Run config with its ddqn section (with --resume: a new train section)")
        ->check(CLI::ExistingFile);
    ddqn->add_option("--out", *path, "Run directory to create");
    ddqn->add_option("--resume", *resume,
                     "Continue this run from its newest valid checkpoint (checkpoints/)")
        ->check(CLI::ExistingDirectory);
    out.push_back({ddqn, [=] { return TrainDdqnCommand(*config, *path, *resume); }});
  }
  {
    auto* init =
        app.add_subcommand("init-model", "write a freshly initialised actor + critic model");
    auto config = std::make_shared<std::string>(), path = std::make_shared<std::string>(),
         encoder = std::make_shared<std::string>();
    init->add_option("--config", *config, "Run config")->required()->check(CLI::ExistingFile);
    init->add_option("--out", *path, "Model file to write")->required();
    init->add_option("--encoder", *encoder, "Pre-trained layout encoder (default: random)")
        ->check(CLI::ExistingFile);
    out.push_back({init, [=] { return InitModel(*config, *path, *encoder); }});
  }
  {
    auto* exp = app.add_subcommand("export-policy",
                                   "write a checkpoint's policy file (what policy.pb would be)");
    auto checkpoint = std::make_shared<std::string>(), path = std::make_shared<std::string>();
    exp->add_option("--checkpoint", *checkpoint, "Checkpoint (RUN_DIR/checkpoints/ckpt-*.pb)")
        ->required()
        ->check(CLI::ExistingFile);
    exp->add_option("--out", *path, "Policy file to write")->required();
    out.push_back({exp, [=] { return ExportPolicy(*checkpoint, *path); }});
  }
  out.push_back(AddFitEstimator(app));
  out.push_back(AddServeWeights(app));
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locus-learner: PPO learner for the radiation localization team"};
  app.require_subcommand(0, 1);
  TrainFlags train;
  AddTrainFlags(app, &train);
  const std::vector<Subcommand> subcommands = AddSubcommands(app);
  CLI11_PARSE(app, argc, argv);
  for (const Subcommand& sub : subcommands)
    if (sub.app->parsed()) return sub.run();
  return Train(train);
}
