// Model files: networks (architecture + named tensors) to and from Protobuf, and the on-disk
// framing (docs/MODEL_FORMAT.md): "LOCUSMDL", u32 format version, u32 CRC-32 of the payload,
// u64 payload size (little-endian), then one serialized locus.model.ModelFile.
//
// Every read checks the header, size, checksum, parse, architecture and each tensor's name,
// shape and finiteness, and returns an error naming the problem; nothing aborts on bad files.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "common/nn/models.h"
#include "common/proto/model.pb.h"
#include "common/status.h"

namespace locus::nn {

inline constexpr uint32_t kModelFormatVersion = 1;
inline constexpr size_t kModelHeaderSize = 24;

model::PolicyNetArch ToProto(const PolicyNetSpec& spec);
StatusOr<PolicyNetSpec> PolicyNetSpecFromProto(const model::PolicyNetArch& arch);
model::LayoutCoderArch ToProto(const AutoencoderSpec& spec, bool encoder);
StatusOr<AutoencoderSpec> AutoencoderSpecFromProto(const model::LayoutCoderArch& arch);

// A network message with its architecture and every tensor (float32).
model::Network ExportNetwork(const std::string& name, const PolicyNet<float>& net);
model::Network ExportNetwork(const std::string& name, const LayoutCoder<float>& net);

// Copies the tensors of `network` into `params` laid out by `slots`: every slot must be present
// once with the same shape, no extra tensor may appear, and every value must be finite.
Status ImportTensors(const model::Network& network, const std::vector<TensorSlot>& slots,
                     std::span<float> params);

// Builds a network from its message (architecture validated, tensors imported).
StatusOr<std::unique_ptr<PolicyNet<float>>> LoadPolicyNet(const model::Network& network);
StatusOr<std::unique_ptr<LayoutCoder<float>>> LoadLayoutCoder(const model::Network& network);

// The network called `name`, or null.
const model::Network* FindNetwork(const model::ModelFile& file, std::string_view name);

std::string SerializeModelFile(const model::ModelFile& file);
// `source` (a file name) prefixes errors.
StatusOr<model::ModelFile> ParseModelFile(std::string_view bytes, std::string_view source);
Status WriteModelFile(const std::string& path, const model::ModelFile& file);  // atomic
StatusOr<model::ModelFile> ReadModelFile(const std::string& path);

}  // namespace locus::nn
