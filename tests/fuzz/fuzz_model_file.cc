// libFuzzer target: a model file (policy.pb, a checkpoint, a weights sample's payload), parsed
// and loaded into networks as locus-eval, the actors and the agents do (common/nn/model_io.h,
// model_bundle.h): hostile architectures must be refused before they allocate, and every error
// must come back as a Status. The first byte chooses: even, the rest is a whole file (header,
// checksum, payload); odd, the rest is the payload, parsed as if its checksum held, so that
// mutations reach the parser behind the CRC.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>

#include "common/nn/model_bundle.h"
#include "common/nn/model_io.h"
#include "tests/fuzz/fuzz_util.h"
#include "tests/fuzz/tiny_model.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const locus::model::ModelFile file = locus::fuzz::TinyModelFile();
  locus::fuzz::WriteSeed("tiny_model.bin",
                         std::string(1, '\0') + locus::nn::SerializeModelFile(file));
  locus::fuzz::WriteSeed("tiny_payload.bin", std::string(1, '\1') + file.SerializeAsString());
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string_view bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
  locus::model::ModelFile file;
  if (data[0] % 2 == 0) {
    auto parsed = locus::nn::ParseModelFile(bytes, "fuzz");
    if (!parsed.ok()) return 0;
    file = std::move(parsed).value();
  } else if (!file.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) {
    return 0;
  }
  (void)locus::nn::ModelBundle::FromFile(file, "fuzz");
  return 0;
}
