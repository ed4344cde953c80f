#pragma once
// One computed band as a chihat.v1.Band message (the server's side; clients decode the payload
// with band_codec.hpp after their own checks).
// Thread safety: pure function. Complexity: O(values).

#include <cstdint>
#include <string_view>

#include "chihat/bands/band_codec.hpp"
#include "chihat/base/result.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat::wire {

// Fills `out` with the band, its payload encoded with `encoding` (scale set for quantized16, 0
// otherwise). kInvalidArgument when the values cannot be encoded (non-finite, or beyond float
// range for float32); `out` is then unchanged.
Result<bool> fill_band(const BandValues& band, BandEncoding encoding, std::string_view model_id,
                       std::string_view selection_hash, std::uint32_t stream_id, v1::Band& out);

}  // namespace chihat::wire
