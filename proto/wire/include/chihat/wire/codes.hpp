#pragma once
// Encodings and error codes between chihat.v1 and the core enums, plus the serialized Error
// envelope. The input side treats values as untrusted (an unknown enum value is an Error).
// Thread safety: pure functions. Complexity: O(1), serialized_error O(message).

#include <cstdint>
#include <string>
#include <string_view>

#include "chihat/bands/band_codec.hpp"
#include "chihat/base/result.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat::wire {

// ENCODING_UNSPECIFIED means float32 (proto/README.md); unknown values are kInvalidArgument
// ("unsupported encoding N").
Result<BandEncoding> encoding_from_proto(int encoding);
v1::Encoding to_proto(BandEncoding encoding);

v1::ErrorCode to_proto(ErrorCode code);

// A serialized ServerMessage holding an Error; stream_id (not owned, may be null) is set when given.
std::string serialized_error(v1::ErrorCode code, std::string_view message, const std::uint32_t* stream_id = nullptr);

}  // namespace chihat::wire
