#include "chihat/bands/band_codec.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "chihat/bands/bands.hpp"
#include "chihat/base/byte_io.hpp"

namespace chihat {

namespace {


std::size_t value_bytes(BandEncoding encoding) {
  switch (encoding) {
    case BandEncoding::kFloat64: return 16;
    case BandEncoding::kFloat32: return 8;
    case BandEncoding::kQuantized16: return 4;
  }
  return 16;
}

std::size_t header_bytes(BandEncoding encoding) {
  return encoding == BandEncoding::kQuantized16 ? kQuantized16HeaderBytes : 0;
}

std::string band_prefix(int band) { return "band " + std::to_string(band) + ": "; }

// round(x / s · 32767), half away from zero, as documented. |x| <= s makes |x / s| <= 1 exactly
// (division is correctly rounded and monotone), so q stays within ±32767. An all-zero band keeps
// s = 0 and q = 0 rather than dividing by zero.
std::int16_t quantize(double x, double s) {
  if (!(s > 0)) return 0;
  return static_cast<std::int16_t>(std::lround(x / s * kQuantized16Levels));
}

}  // namespace

const char* to_string(BandEncoding encoding) noexcept {
  switch (encoding) {
    case BandEncoding::kFloat64: return "float64";
    case BandEncoding::kFloat32: return "float32";
    case BandEncoding::kQuantized16: return "quantized16";
  }
  return "unknown";
}

Result<BandEncoding> parse_band_encoding(std::string_view name) {
  for (BandEncoding e : kBandEncodings) {
    if (name == to_string(e)) return e;
  }
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown band encoding '" + std::string(name) +
                        "' (expected float64, float32 or quantized16)");
}

std::size_t encoded_size(BandEncoding encoding, std::size_t count) noexcept {
  return header_bytes(encoding) + value_bytes(encoding) * count;
}

double quantized16_scale(std::span<const std::complex<double>> values) noexcept {
  double s = 0;
  for (const auto& v : values) s = std::max({s, std::abs(v.real()), std::abs(v.imag())});
  return s;
}

Result<std::string> encode_band(std::span<const std::complex<double>> values,
                                BandEncoding encoding) {
  for (std::size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i].real()) || !std::isfinite(values[i].imag())) {
      return make_error(ErrorCode::kInvalidArgument,
                        "encode band: value " + std::to_string(i) + " is not finite");
    }
  }
  std::string out(encoded_size(encoding, values.size()), '\0');
  char* p = out.data();
  switch (encoding) {
    case BandEncoding::kFloat64:
      for (const auto& v : values) {
        store_le(p, v.real());
        store_le(p + 8, v.imag());
        p += 16;
      }
      break;
    case BandEncoding::kFloat32:
      for (std::size_t i = 0; i < values.size(); ++i) {
        const float re = static_cast<float>(values[i].real());
        const float im = static_cast<float>(values[i].imag());
        if (!std::isfinite(re) || !std::isfinite(im)) {
          return make_error(ErrorCode::kInvalidArgument, "encode band: value " + std::to_string(i) +
                                                             " exceeds the float32 range");
        }
        store_le(p, std::bit_cast<std::uint32_t>(re));
        store_le(p + 4, std::bit_cast<std::uint32_t>(im));
        p += 8;
      }
      break;
    case BandEncoding::kQuantized16: {
      const double s = quantized16_scale(values);
      store_le(p, s);
      p += kQuantized16HeaderBytes;
      for (const auto& v : values) {
        store_le(p, std::bit_cast<std::uint16_t>(quantize(v.real(), s)));
        store_le(p + 2, std::bit_cast<std::uint16_t>(quantize(v.imag(), s)));
        p += 4;
      }
      break;
    }
  }
  return out;
}

Result<double> read_quantized16_scale(std::string_view payload, int band) {
  if (payload.size() < kQuantized16HeaderBytes) {
    return make_error(ErrorCode::kParse, band_prefix(band) + "quantized16 payload of " +
                                             std::to_string(payload.size()) +
                                             " bytes has no 8-byte scale header");
  }
  const double s = load_le<double>(payload.data());
  if (!std::isfinite(s) || s < 0) {
    return make_error(ErrorCode::kParse,
                      band_prefix(band) + "quantized16 scale is not a finite non-negative number");
  }
  // q · s must stay finite for every q the decoder accepts (fuzz_band_decode found s = 1.6e308
  // decoding to inf); real scales are coefficient moduli, many orders of magnitude below this.
  if (!std::isfinite(s * kQuantized16Levels)) {
    return make_error(ErrorCode::kParse, band_prefix(band) + "quantized16 scale " + std::to_string(s) +
                                             " is too large to decode (q * s would overflow)");
  }
  return s;
}

Result<std::vector<std::complex<double>>> decode_band(std::string_view payload,
                                                      BandEncoding encoding, std::size_t count,
                                                      int band) {
  // Checked before multiplying so that a hostile count cannot wrap the expected size.
  const std::size_t per_value = value_bytes(encoding);
  if (count > (std::numeric_limits<std::size_t>::max() - header_bytes(encoding)) / per_value) {
    return make_error(ErrorCode::kLimit,
                      band_prefix(band) + "count " + std::to_string(count) + " is too large");
  }
  const std::size_t expected = encoded_size(encoding, count);
  if (payload.size() != expected) {
    std::string message = band_prefix(band) + "payload of " + std::to_string(payload.size()) +
                          " bytes, expected " + std::to_string(expected) + " for " +
                          std::to_string(count) + " " + to_string(encoding) + " values";
    if (encoding == BandEncoding::kQuantized16) message += " (8-byte scale + 4 per value)";
    return make_error(ErrorCode::kParse, std::move(message));
  }

  std::vector<std::complex<double>> out(count);
  const char* p = payload.data();
  switch (encoding) {
    case BandEncoding::kFloat64:
      for (std::size_t i = 0; i < count; ++i, p += 16) out[i] = {load_le<double>(p), load_le<double>(p + 8)};
      break;
    case BandEncoding::kFloat32:
      for (std::size_t i = 0; i < count; ++i, p += 8) {
        out[i] = {std::bit_cast<float>(load_le<std::uint32_t>(p)), std::bit_cast<float>(load_le<std::uint32_t>(p + 4))};
      }
      break;
    case BandEncoding::kQuantized16: {
      auto scale = read_quantized16_scale(payload, band);
      if (!scale) return scale.error();
      const double s = *scale;
      p += kQuantized16HeaderBytes;
      for (std::size_t i = 0; i < count; ++i, p += 4) {
        const std::int16_t qr = load_le<std::int16_t>(p), qi = load_le<std::int16_t>(p + 2);
        // The encoder never writes -32768 or a non-zero q under s = 0: such bytes are corrupt
        // or forged, and accepting them would decode values beyond the stated scale.
        if (qr == std::numeric_limits<std::int16_t>::min() ||
            qi == std::numeric_limits<std::int16_t>::min()) {
          return make_error(ErrorCode::kParse, band_prefix(band) + "value " + std::to_string(i) +
                                                   " holds the unused quantized level -32768");
        }
        if (s == 0 && (qr != 0 || qi != 0)) {
          return make_error(ErrorCode::kParse, band_prefix(band) + "value " + std::to_string(i) +
                                                   " is non-zero under a zero scale");
        }
        out[i] = {qr * s / kQuantized16Levels, qi * s / kQuantized16Levels};
      }
      return out;
    }
  }
  for (std::size_t i = 0; i < count; ++i) {
    if (!std::isfinite(out[i].real()) || !std::isfinite(out[i].imag())) {
      return make_error(ErrorCode::kParse,
                        band_prefix(band) + "value " + std::to_string(i) + " is not finite");
    }
  }
  return out;
}

Result<std::vector<std::complex<double>>> decode_band(std::string_view payload,
                                                      BandEncoding encoding, int band) {
  if (band < 0 || band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "band " + std::to_string(band) +
                                                       ": outside the supported range 0.." +
                                                       std::to_string(kMaxSupportedBand));
  }
  return decode_band(payload, encoding, band_size(band), band);
}

}  // namespace chihat
