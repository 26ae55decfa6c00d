// CDR decoding and encoding for the libFuzzer targets of DDS samples (tests/fuzz), as the
// locus readers and writers do it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include <fastdds/rtps/common/SerializedPayload.h>

#include "idl/dds.h"

namespace locus::fuzz {

// Decodes `size` bytes (the encapsulation header first, as on the wire) into `out` with the
// type support every locus reader uses (dds::SafeType over the generated one), as a
// DataReader's take does. False when the bytes are not a `T`.
template <typename PubSubType, typename T>
bool FromCdr(const uint8_t* data, size_t size, T* out) {
  locus::dds::SafeType<PubSubType> type;
  eprosima::fastrtps::rtps::SerializedPayload_t payload(static_cast<uint32_t>(size));
  if (size > 0) std::memcpy(payload.data, data, size);
  payload.length = static_cast<uint32_t>(size);
  return type.deserialize(&payload, out);
}

// The encoding of `sample` as the DDS writers send it.
template <typename PubSubType, typename T>
std::string ToCdr(T& sample) {
  PubSubType type;
  eprosima::fastrtps::rtps::SerializedPayload_t payload(type.getSerializedSizeProvider(&sample)());
  type.serialize(&sample, &payload);
  return std::string(reinterpret_cast<const char*>(payload.data), payload.length);
}

}  // namespace locus::fuzz
