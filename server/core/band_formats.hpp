#pragma once
// The HTTP renderings of a run of bands (GET /v1/models/{id}/bands). All three carry the same
// numbers: the values a client decodes from the requested encoding's payload (float64: exact;
// float32 and quantized16: the rounded values), in canonical band order.
//
//  protobuf  application/protobuf: a serialized chihat.v1.BandList (chihat.proto), the bands
//            in increasing order, each with stream_id 0.
//  json      application/json: {"model_id", "selection_hash", "encoding", "from", "to",
//            "bands": [{"band", "count", "scale", "values": [{"k": [kx, ky, kz], "re", "im"}]}]}
//            with shortest round-trip doubles.
//  npy       application/x-npy: NumPy format 1.0, a 1-d structured array, one row per value:
//            [('band', '<i4'), ('k', '<i4', (3,)), ('c', '<c8' for float32, '<c16' otherwise)].
//
// Thread safety: pure functions. Complexity: O(values).

#include <string>
#include <string_view>
#include <vector>

#include "chihat/bands/band_codec.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/base/result.hpp"

namespace chihat::server {

enum class BandFormat { kJson, kProtobuf, kNpy };

const char* to_string(BandFormat format) noexcept;  // "json", "protobuf", "npy"
const char* content_type(BandFormat format) noexcept;

struct BandSet {
  std::string model_id;
  std::string selection_hash;  // empty for the whole model
  BandEncoding encoding = kDefaultBandEncoding;
  int from = 0, to = 0;
  std::vector<BandPtr> bands;  // bands from..to
};

// The body in `format`; kInvalidArgument when a value cannot be encoded.
Result<std::string> render_bands(const BandSet& set, BandFormat format);

// The header of a .npy file for `rows` rows of the structured dtype above (padded so the data
// starts on a 64-byte boundary, as NumPy writes it).
std::string npy_header(std::size_t rows, BandEncoding encoding);

}  // namespace chihat::server
