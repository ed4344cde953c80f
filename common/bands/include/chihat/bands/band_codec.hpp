#pragma once
// Band payloads: the bytes that carry one coefficient band (bands.hpp) on the wire and in caches.
// A payload holds the band's values only, in the canonical order of band_wavenumbers(b); the
// band index, the count and the encoding travel beside it (proto/chihat/v1/chihat.proto).
//
// Layouts, all little-endian regardless of the host (see proto/README.md):
//   float64      count × (re, im) IEEE-754 binary64                      16 bytes per value
//   float32      count × (re, im) IEEE-754 binary32, round to nearest     8 bytes per value
//   quantized16  scale s (binary64), then count × (q_re, q_im) int16      8 + 4 bytes per value
//                s = max over the band of |re|, |im|; q = round(v / s · 32767) (half away
//                from zero), so q ∈ [-32767, 32767]; decoded v = q · s / 32767.
//
// Accuracy per component (re and im separately), v the double value encoded:
//   float64      exact.
//   float32      |Δ| <= 2^-24 · |v|  (+ 2^-150 below FLT_MIN; coefficients never get there).
//   quantized16  |Δ| <= s / (2 · 32767) ≈ 1.53e-5 · s, up to a few ulps of s (double rounding).
//                Relative to the band's largest component, not to each value: small values of
//                a band with a large one lose their relative precision.
//
// Decoders treat payloads as untrusted: sizes are checked against the expected count before
// anything is allocated and every error is a kParse Result naming the band ("band 12: payload
// of 1000 bytes, expected 1024 for 128 float32 values"); non-finite values, a non-finite or
// negative scale, q = -32768 and non-zero q with s = 0 are rejected.
//
// Units: values are model-frame coefficients c_k (dimensionless: mesh units³ / L³), but the
// codec is unit-agnostic. Ownership: inputs are borrowed, outputs returned by value. Thread
// safety: pure functions. Complexity: O(count) time and output size, one pass.

#include <array>
#include <complex>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/base/result.hpp"

namespace chihat {

// Version of the payload layouts above. Part of every cache key that stores encoded bands;
// bump it whenever a layout or the quantization rule changes.
inline constexpr int kBandCodecVersion = 1;

// Numbering matches nothing on the wire (the proto enum has its own); persist to_string().
enum class BandEncoding : std::uint8_t { kFloat64, kFloat32, kQuantized16 };

inline constexpr BandEncoding kDefaultBandEncoding = BandEncoding::kFloat32;
inline constexpr std::array<BandEncoding, 3> kBandEncodings = {
    BandEncoding::kFloat64, BandEncoding::kFloat32, BandEncoding::kQuantized16};
inline constexpr double kQuantized16Levels = 32767.0;      // largest |q|
inline constexpr std::size_t kQuantized16HeaderBytes = 8;  // the binary64 scale

// "float64", "float32", "quantized16": stable identifiers for logs, options and cache keys.
const char* to_string(BandEncoding encoding) noexcept;
// The inverse of to_string; kInvalidArgument for anything else.
Result<BandEncoding> parse_band_encoding(std::string_view name);

// Bytes of a payload of `count` values (kQuantized16 includes its 8-byte header). O(1).
std::size_t encoded_size(BandEncoding encoding, std::size_t count) noexcept;

// The quantized16 scale of a band: max over the values of |re|, |im| (0 for an empty band).
double quantized16_scale(std::span<const std::complex<double>> values) noexcept;
// The documented per-component quantized16 error bound for a band of scale s.
constexpr double quantized16_error_bound(double scale) { return scale / (2 * kQuantized16Levels); }

// Encodes `values`. kInvalidArgument for a non-finite value, or for float32 a component beyond
// the float range. The result is encoded_size(encoding, values.size()) bytes.
Result<std::string> encode_band(std::span<const std::complex<double>> values,
                                BandEncoding encoding);

// Decodes a payload of `count` values; `band` names the band in error messages only.
Result<std::vector<std::complex<double>>> decode_band(std::string_view payload,
                                                      BandEncoding encoding, std::size_t count,
                                                      int band);
// Decodes a whole band b: count = band_size(b); kInvalidArgument for b outside
// 0..kMaxSupportedBand (checked before anything is allocated).
Result<std::vector<std::complex<double>>> decode_band(std::string_view payload,
                                                      BandEncoding encoding, int band);

// The scale header of a quantized16 payload, validated (finite, >= 0); `band` as above.
Result<double> read_quantized16_scale(std::string_view payload, int band);

}  // namespace chihat
