#include "chihat/wire/band.hpp"

#include <string>

#include "chihat/wire/codes.hpp"

namespace chihat::wire {

Result<bool> fill_band(const BandValues& band, BandEncoding encoding, std::string_view model_id,
                       std::string_view selection_hash, std::uint32_t stream_id, v1::Band& out) {
  auto payload = encode_band(band.values, encoding);
  if (!payload) return payload.error();
  out.set_stream_id(stream_id);
  out.set_model_id(std::string(model_id));
  out.set_selection_hash(std::string(selection_hash));
  out.set_band(static_cast<std::uint32_t>(band.band));
  out.set_encoding(to_proto(encoding));
  out.set_count(static_cast<std::uint32_t>(band.values.size()));
  out.set_scale(encoding == BandEncoding::kQuantized16 ? quantized16_scale(band.values) : 0.0);
  out.set_payload(std::move(*payload));
  return true;
}

}  // namespace chihat::wire
