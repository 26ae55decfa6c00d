#include "actor/weights.h"

#include <fmt/format.h>

#include "common/config.h"
#include "common/nn/model_io.h"
#include "idl/topics.h"

namespace locus::actor {

StatusOr<LoadedWeights> LoadWeights(const idl::Weights& w) {
  if (w.schema_version() != idl::kSchemaVersion)
    return InvalidArgument(fmt::format("schema_version {} (this program reads {})",
                                       w.schema_version(), idl::kSchemaVersion));
  auto file = nn::ParseModelFile(
      std::string_view(reinterpret_cast<const char*>(w.model().data()), w.model().size()),
      "weights");
  if (!file.ok()) return file.status();
  if (!file->has_config()) return InvalidArgument("the weights carry no run config");
  LOCUS_RETURN_IF_ERROR(ValidateConfig(file->config()));
  auto bundle = nn::ModelBundle::FromFile(*file, "weights");
  if (!bundle.ok()) return bundle.status();
  return LoadedWeights{std::move(file).value(), std::move(bundle).value()};
}

}  // namespace locus::actor
