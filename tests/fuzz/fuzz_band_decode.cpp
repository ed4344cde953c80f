// libFuzzer harness for the band codec's decoders (band_codec.hpp) on untrusted payloads. Input:
// byte 0 picks the encoding, bytes 1-2 the band index (little-endian, so out-of-range bands are
// tried too), byte 3 whether the count is the band's own or bytes 4-7 (a hostile Band.count);
// the rest is the payload. Properties: a decoder either refuses or returns exactly `count`
// finite values; float64 and float32 payloads re-encode to the same bytes (the layouts have
// one encoding per value); a quantized16 payload re-encodes within the documented bound.
#include <cmath>
#include <complex>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <string_view>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "fuzz_support.hpp"

using namespace chihat;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 8) return 0;
  const BandEncoding encoding = kBandEncodings[data[0] % kBandEncodings.size()];
  const int band = static_cast<std::int16_t>(data[1] | (data[2] << 8));
  std::uint32_t claimed = 0;
  std::memcpy(&claimed, data + 4, sizeof claimed);
  const std::string_view payload(reinterpret_cast<const char*>(data) + 8, size - 8);
  Result<std::vector<std::complex<double>>> values =
      (data[3] & 1) ? decode_band(payload, encoding, static_cast<std::size_t>(claimed), band)
                    : decode_band(payload, encoding, band);
  if (encoding == BandEncoding::kQuantized16) (void)read_quantized16_scale(payload, band);
  if (!values) {
    fuzz::require(values.error().code == ErrorCode::kParse || values.error().code == ErrorCode::kInvalidArgument,
                  "unexpected error code: " + values.error().message);
    fuzz::require(!values.error().message.empty(), "empty error message");
    return 0;
  }
  const std::size_t count = (data[3] & 1) ? claimed : band_size(band);
  fuzz::require(values->size() == count, "decoded " + std::to_string(values->size()) + " values, expected " +
                                             std::to_string(count));
  fuzz::require(payload.size() == encoded_size(encoding, count), "accepted a payload of the wrong size");
  for (const auto& v : *values) {
    fuzz::require(std::isfinite(v.real()) && std::isfinite(v.imag()), "decoded a non-finite value");
  }
  auto again = encode_band(*values, encoding);
  fuzz::require(again.ok(), "decoded values do not re-encode: " + (again ? "" : again.error().message));
  if (encoding != BandEncoding::kQuantized16) {
    // -0 and +0 are distinct bit patterns that both decode and re-encode as themselves.
    fuzz::require(*again == payload, std::string("re-encoding changed a ") + to_string(encoding) + " payload");
  } else {
    auto redecoded = decode_band(*again, encoding, count, band);
    fuzz::require(redecoded.ok(), "re-encoded quantized16 payload does not decode");
    // The documented bound is exact arithmetic; the decoded values themselves carry a rounding of
    // a few ulps of the scale, which at a half-way quantization (x/s·32767 = n + ½) is visible
    // against a bound of s/65534 (fuzz_band_decode: 1.3e-12 relative over it).
    const double scale = quantized16_scale(*values);
    const double bound = quantized16_error_bound(scale) + 8 * std::numeric_limits<double>::epsilon() * scale + 1e-300;
    for (std::size_t i = 0; i < count; ++i) {
      fuzz::require(std::abs((*redecoded)[i].real() - (*values)[i].real()) <= bound &&
                        std::abs((*redecoded)[i].imag() - (*values)[i].imag()) <= bound,
                    "quantized16 re-encoding beyond its bound at value " + std::to_string(i));
    }
  }
  return 0;
}
