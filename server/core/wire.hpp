#pragma once
// Conversions between the wire (chihat.v1 protobuf messages, URL query values) and the core
// types, all treating their input as untrusted: every number is checked (finite, in range)
// before use, and failures are Results naming the field.
// Thread safety: pure functions. Complexity: linear in the message.

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "chihat/bands/band_codec.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/base/result.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/v1/chihat.pb.h"
#include "core/catalog.hpp"

namespace chihat::server {

// ENCODING_UNSPECIFIED means float32 (proto/README.md); unknown values are kInvalidArgument.
Result<BandEncoding> encoding_from_proto(int encoding);
v1::Encoding to_proto(BandEncoding encoding);
v1::ErrorCode to_proto(ErrorCode code);

// The proto Selection; an unset oneof is the whole model. Empty TriangleRanges (begin == end)
// select nothing and are dropped; begin > end is kInvalidArgument.
Result<Selection> selection_from_proto(const v1::Selection& selection);

// "l,m,n" with each |component| <= 1'000'000 (a bound far above any servable band).
Result<Wavenumber> parse_wavenumber(std::string_view text);

// A whole-model or selection source for `model`, keyed by its resolved triangle set (so two
// descriptions that pick the same triangles share cache entries): a selection that resolves to
// every triangle is the whole model. O(T) for regions, O(n log n) for indices.
struct ResolvedSource {
  ModelSource source;
  std::string wire_selection_hash;  // Band.selection_hash: empty for the whole model
  std::size_t triangles = 0;        // in the selection
};
Result<ResolvedSource> resolve_selection(const Model& model, const Selection& selection, std::size_t max_items);

void fill_model_info(const Model& model, int max_band, v1::ModelInfo& info);

// One Band message: payload encoded with `encoding`. kInvalidArgument when the values cannot be
// encoded (non-finite, or beyond float range for float32).
Result<bool> fill_band(const BandValues& band, BandEncoding encoding, std::string_view model_id,
                       std::string_view selection_hash, std::uint32_t stream_id, v1::Band& out);

// A serialized ServerMessage holding an Error.
std::string serialized_error(v1::ErrorCode code, std::string_view message, const std::uint32_t* stream_id = nullptr);

}  // namespace chihat::server
