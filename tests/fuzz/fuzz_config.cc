// libFuzzer target: a config file's text, parsed and validated as every program does at start
// (common/config.h). Any input must end in a config or an error, never a crash.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "common/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  auto config = locus::ParseConfigText(text, "fuzz");
  if (config.ok()) (void)locus::ValidateConfig(*config);
  return 0;
}
