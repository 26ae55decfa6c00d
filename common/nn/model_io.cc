#include "common/nn/model_io.h"

#include <zlib.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <unordered_map>

#include <fmt/format.h>

#include "common/file_util.h"

namespace locus::nn {
namespace {

constexpr char kMagic[8] = {'L', 'O', 'C', 'U', 'S', 'M', 'D', 'L'};

model::Conv ConvToProto(const ConvSpec& c) {
  model::Conv p;
  p.set_out_channels(c.out_channels);
  p.set_kernel(c.kernel);
  p.set_stride(c.stride);
  p.set_padding(c.padding);
  return p;
}
ConvSpec ConvFromProto(const model::Conv& p) {
  return {p.out_channels(), p.kernel(), p.stride(), p.padding()};
}

void PutLe(std::string& out, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
uint64_t GetLe(std::string_view in, size_t at, int bytes) {
  uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= uint64_t{static_cast<uint8_t>(in[at + i])} << (8 * i);
  return v;
}

template <typename Net>
void AddTensors(const Net& net, model::Network* out) {
  const auto params = net.params();
  for (const TensorSlot& slot : net.slots()) {
    model::Tensor* t = out->add_tensors();
    t->set_name(slot.name);
    for (int64_t d : slot.shape) t->add_shape(d);
    t->mutable_data()->Add(params.begin() + slot.offset,
                           params.begin() + slot.offset + slot.size());
  }
}

// Before building a network from a file: an architecture much larger than the values the file
// holds is rejected at once, so a loader never allocates far beyond the file's own size. Smaller
// mismatches go on to ImportTensors, whose errors name the tensor.
Status CheckTensorTotal(const model::Network& network, int64_t expected) {
  int64_t total = 0;
  for (const model::Tensor& t : network.tensors()) total += t.data_size();
  if (expected > 2 * total + (int64_t{1} << 20))
    return InvalidArgument(
        fmt::format("network '{}': its tensors hold {} values, its architecture has {} parameters",
                    network.name(), total, expected));
  return Status::Ok();
}

}  // namespace

model::PolicyNetArch ToProto(const PolicyNetSpec& spec) {
  model::PolicyNetArch a;
  a.set_in_channels(spec.in_channels);
  a.set_window(spec.window);
  a.set_embedding_dim(spec.embedding_dim);
  for (const ConvSpec& c : spec.conv) *a.add_conv() = ConvToProto(c);
  a.set_pool(spec.pool);
  for (int h : spec.hidden) a.add_hidden(h);
  for (const HeadSpec& h : spec.heads) {
    model::Head* p = a.add_heads();
    p->set_name(h.name);
    p->set_outputs(h.outputs);
    p->set_init_gain(h.init_gain);
  }
  return a;
}

StatusOr<PolicyNetSpec> PolicyNetSpecFromProto(const model::PolicyNetArch& a) {
  PolicyNetSpec spec;
  spec.in_channels = a.in_channels();
  spec.window = a.window();
  spec.embedding_dim = a.embedding_dim();
  spec.conv.clear();
  for (const auto& c : a.conv()) spec.conv.push_back(ConvFromProto(c));
  spec.pool = a.pool();
  spec.hidden.assign(a.hidden().begin(), a.hidden().end());
  spec.heads.clear();
  for (const auto& h : a.heads()) spec.heads.push_back({h.name(), h.outputs(), h.init_gain()});
  Status valid = spec.Validate();
  if (!valid.ok()) return InvalidArgument("policy net architecture: " + valid.message());
  return spec;
}

model::LayoutCoderArch ToProto(const AutoencoderSpec& spec, bool encoder) {
  model::LayoutCoderArch a;
  a.set_part(encoder ? model::LayoutCoderArch::ENCODER : model::LayoutCoderArch::DECODER);
  a.set_height(spec.height);
  a.set_width(spec.width);
  a.set_embedding_dim(spec.embedding_dim);
  for (const ConvSpec& c : spec.encoder_conv) *a.add_encoder_conv() = ConvToProto(c);
  a.set_encoder_hidden(spec.encoder_hidden);
  a.set_decoder_hidden(spec.decoder_hidden);
  a.set_decoder_channels(spec.decoder_channels);
  a.set_decoder_outputs(spec.decoder_outputs);
  return a;
}

StatusOr<AutoencoderSpec> AutoencoderSpecFromProto(const model::LayoutCoderArch& a) {
  AutoencoderSpec spec;
  spec.height = a.height();
  spec.width = a.width();
  spec.embedding_dim = a.embedding_dim();
  spec.encoder_conv.clear();
  for (const auto& c : a.encoder_conv()) spec.encoder_conv.push_back(ConvFromProto(c));
  spec.encoder_hidden = a.encoder_hidden();
  spec.decoder_hidden = a.decoder_hidden();
  spec.decoder_channels = a.decoder_channels();
  spec.decoder_outputs = a.decoder_outputs();
  Status valid = spec.Validate();
  if (!valid.ok()) return InvalidArgument("layout coder architecture: " + valid.message());
  return spec;
}

model::Network ExportNetwork(const std::string& name, const PolicyNet<float>& net) {
  model::Network out;
  out.set_name(name);
  *out.mutable_policy_net() = ToProto(net.spec());
  AddTensors(net, &out);
  return out;
}

model::Network ExportNetwork(const std::string& name, const LayoutCoder<float>& net) {
  model::Network out;
  out.set_name(name);
  *out.mutable_layout_coder() =
      ToProto(net.spec(), net.part() == LayoutCoder<float>::Part::kEncoder);
  AddTensors(net, &out);
  return out;
}

Status ImportTensors(const model::Network& network, const std::vector<TensorSlot>& slots,
                     std::span<float> params) {
  std::unordered_map<std::string, const model::Tensor*> by_name;
  for (const model::Tensor& t : network.tensors()) {
    if (!by_name.emplace(t.name(), &t).second)
      return InvalidArgument(
          fmt::format("network '{}': tensor '{}' appears twice", network.name(), t.name()));
  }
  for (const TensorSlot& slot : slots) {
    auto it = by_name.find(slot.name);
    if (it == by_name.end())
      return InvalidArgument(
          fmt::format("network '{}': tensor '{}' is missing", network.name(), slot.name));
    const model::Tensor& t = *it->second;
    const std::vector<int64_t> shape(t.shape().begin(), t.shape().end());
    if (shape != slot.shape)
      return InvalidArgument(fmt::format("network '{}': tensor '{}' has shape [{}], expected [{}]",
                                         network.name(), slot.name, fmt::join(shape, ", "),
                                         fmt::join(slot.shape, ", ")));
    if (t.data_size() != slot.size())
      return InvalidArgument(
          fmt::format("network '{}': tensor '{}' has {} values, its shape needs {}", network.name(),
                      slot.name, t.data_size(), slot.size()));
    for (int i = 0; i < t.data_size(); ++i) {
      if (!std::isfinite(t.data(i)))
        return InvalidArgument(fmt::format("network '{}': tensor '{}' value {} is not finite",
                                           network.name(), slot.name, i));
    }
    std::copy(t.data().begin(), t.data().end(), params.begin() + slot.offset);
    by_name.erase(it);
  }
  if (!by_name.empty())
    return InvalidArgument(fmt::format("network '{}': unexpected tensor '{}'", network.name(),
                                       by_name.begin()->first));
  return Status::Ok();
}

StatusOr<std::unique_ptr<PolicyNet<float>>> LoadPolicyNet(const model::Network& network) {
  if (!network.has_policy_net())
    return InvalidArgument(fmt::format("network '{}' is not a policy net", network.name()));
  auto spec = PolicyNetSpecFromProto(network.policy_net());
  if (!spec.ok()) return spec.status();
  LOCUS_RETURN_IF_ERROR(CheckTensorTotal(network, spec->ParamCount()));
  auto net = std::make_unique<PolicyNet<float>>(*spec);
  LOCUS_RETURN_IF_ERROR(ImportTensors(network, net->slots(), net->params()));
  return net;
}

StatusOr<std::unique_ptr<LayoutCoder<float>>> LoadLayoutCoder(const model::Network& network) {
  if (!network.has_layout_coder())
    return InvalidArgument(fmt::format("network '{}' is not a layout coder", network.name()));
  auto spec = AutoencoderSpecFromProto(network.layout_coder());
  if (!spec.ok()) return spec.status();
  const auto part = network.layout_coder().part() == model::LayoutCoderArch::ENCODER
                        ? LayoutCoder<float>::Part::kEncoder
                        : LayoutCoder<float>::Part::kDecoder;
  LOCUS_RETURN_IF_ERROR(
      CheckTensorTotal(network, spec->ParamCount(part == LayoutCoder<float>::Part::kEncoder)));
  auto net = std::make_unique<LayoutCoder<float>>(*spec, part);
  LOCUS_RETURN_IF_ERROR(ImportTensors(network, net->slots(), net->params()));
  return net;
}

const model::Network* FindNetwork(const model::ModelFile& file, std::string_view name) {
  for (const model::Network& n : file.networks())
    if (n.name() == name) return &n;
  return nullptr;
}

std::string SerializeModelFile(const model::ModelFile& file) {
  model::ModelFile copy = file;
  copy.set_format_version(kModelFormatVersion);
  const std::string payload = copy.SerializeAsString();
  std::string out(kMagic, sizeof(kMagic));
  PutLe(out, kModelFormatVersion, 4);
  PutLe(out, crc32(0L, reinterpret_cast<const Bytef*>(payload.data()), payload.size()), 4);
  PutLe(out, payload.size(), 8);
  out += payload;
  return out;
}

StatusOr<model::ModelFile> ParseModelFile(std::string_view bytes, std::string_view source) {
  if (bytes.size() < kModelHeaderSize)
    return DataLoss(
        fmt::format("{}: truncated: {} bytes, a model file starts with a {}-byte header", source,
                    bytes.size(), kModelHeaderSize));
  if (std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0)
    return DataLoss(fmt::format("{}: not a locus model file (bad magic)", source));
  const uint64_t version = GetLe(bytes, 8, 4);
  if (version != kModelFormatVersion)
    return DataLoss(
        fmt::format("{}: model format version {} is not supported (this build reads {})", source,
                    version, kModelFormatVersion));
  const uint32_t crc = static_cast<uint32_t>(GetLe(bytes, 12, 4));
  const uint64_t size = GetLe(bytes, 16, 8);
  if (size > static_cast<uint64_t>(std::numeric_limits<int>::max()))
    return DataLoss(
        fmt::format("{}: the header announces {} payload bytes, more than a model file "
                    "may hold (2 GiB)",
                    source, size));
  const std::string_view payload = bytes.substr(kModelHeaderSize);
  if (payload.size() != size)
    return DataLoss(
        fmt::format("{}: truncated or padded: the header announces {} payload bytes, "
                    "the file holds {}",
                    source, size, payload.size()));
  if (crc32(0L, reinterpret_cast<const Bytef*>(payload.data()), payload.size()) != crc)
    return DataLoss(fmt::format("{}: corrupt: payload checksum mismatch", source));
  model::ModelFile file;
  if (!file.ParseFromArray(payload.data(), static_cast<int>(payload.size())))
    return DataLoss(
        fmt::format("{}: corrupt: the payload is not a valid ModelFile message", source));
  // The payload carries the version too (written since version 1); it must agree with the
  // header's, or the file was stitched together from two.
  if (file.has_format_version() && file.format_version() != version)
    return DataLoss(fmt::format("{}: the payload says model format version {}, the header {}",
                                source, file.format_version(), version));
  return file;
}

Status WriteModelFile(const std::string& path, const model::ModelFile& file) {
  return WriteFileAtomic(path, SerializeModelFile(file));
}

StatusOr<model::ModelFile> ReadModelFile(const std::string& path) {
  auto bytes = ReadFile(path);
  if (!bytes.ok()) return bytes.status();
  return ParseModelFile(*bytes, path);
}

}  // namespace locus::nn
