// Regression tests for the fuzzers' findings (docs/RELIABILITY.md, "Fuzzing"), as bytes: each
// input that broke a property, and the exact answer it gets now. Run in the normal suite
// (chihat_tests), not only under libFuzzer.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/selection.hpp"

namespace chihat {
namespace {

// fuzz_band_decode / fuzz_server_message: a quantized16 payload whose scale is near DBL_MAX
// decoded q = 32767 to inf (q * s overflows before the division).
TEST(FuzzRegression, Quantized16ScaleThatWouldOverflowIsRefused) {
  std::string payload(kQuantized16HeaderBytes + 4, '\0');
  const double s = std::numeric_limits<double>::max() / 2;
  std::memcpy(payload.data(), &s, sizeof s);  // little-endian host, as the layout
  const std::int16_t q[2] = {32767, -32767};
  std::memcpy(payload.data() + kQuantized16HeaderBytes, q, sizeof q);
  auto values = decode_band(payload, BandEncoding::kQuantized16, 1, 0);
  ASSERT_FALSE(values.ok());
  EXPECT_EQ(values.error().code, ErrorCode::kParse);
  EXPECT_EQ(values.error().message,
            "band 0: quantized16 scale " + std::to_string(s) + " is too large to decode (q * s would overflow)");
  // A large scale whose q * s stays finite still decodes, to finite values.
  const double large = 1e300;
  std::memcpy(payload.data(), &large, sizeof large);
  auto ok = decode_band(payload, BandEncoding::kQuantized16, 1, 0);
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  EXPECT_TRUE(std::isfinite((*ok)[0].real()) && std::isfinite((*ok)[0].imag()));
}

// fuzz_client_message: index 4294967295 validated, and its canonical text
// "indices:4294967295..4294967295" did not parse back.
TEST(FuzzRegression, IndexUint32MaxIsRefusedByValidate) {
  auto valid = validate(Selection::indices({0, UINT32_MAX}));
  ASSERT_FALSE(valid.ok());
  EXPECT_EQ(valid.error().code, ErrorCode::kInvalidArgument);
  EXPECT_EQ(valid.error().message, "selection: index 4294967295 is beyond any mesh (at most 4294967294)");
  EXPECT_TRUE(validate(Selection::indices({0, UINT32_MAX - 1})).ok());
}

// fuzz_client_message (CI run): an index selection with no triangles has the canonical text
// "indices:", which the shared parser refused ("no index given") after the client's stricter copy
// became the one parser: the round trip canonical_text -> parse_selection_text must hold.
TEST(FuzzRegression, EmptyIndexSelectionRoundTrips) {
  const Selection empty = Selection::indices({}, {});
  ASSERT_EQ(canonical_text(empty), "indices:");
  auto again = parse_selection_text(canonical_text(empty), 10);
  ASSERT_TRUE(again.ok()) << again.error().message;
  EXPECT_EQ(selection_hash(*again), selection_hash(empty));
}

// fuzz_band_decode (CI run): a half-way quantized16 value (q/s·32767 = -16383.5 after
// re-encoding at scale 2s/32767, s = 2.48e-265) re-encodes with an error of exactly the
// documented bound s'/65534 in exact arithmetic; in doubles it is over by rounding of the
// decoded value (1.3e-12 relative), which the harness now allows. The codec itself is unchanged.
TEST(FuzzRegression, HalfWayQuantized16ValueIsWithinTheBoundPlusRounding) {
  std::string payload(kQuantized16HeaderBytes + 4, '\0');
  const unsigned char scale_bytes[8] = {0xfc, 0xa9, 0xf1, 0xff, 0xff, 0xff, 0xff, 0x08};
  std::memcpy(payload.data(), scale_bytes, sizeof scale_bytes);
  const std::int16_t q[2] = {-1, 2};
  std::memcpy(payload.data() + kQuantized16HeaderBytes, q, sizeof q);
  auto values = decode_band(payload, BandEncoding::kQuantized16, 1, 0);
  ASSERT_TRUE(values.ok()) << values.error().message;
  auto again = encode_band(*values, BandEncoding::kQuantized16);
  ASSERT_TRUE(again.ok());
  auto redecoded = decode_band(*again, BandEncoding::kQuantized16, 1, 0);
  ASSERT_TRUE(redecoded.ok());
  const double scale = quantized16_scale(*values);
  const double error = std::abs((*redecoded)[0].real() - (*values)[0].real());
  EXPECT_GT(error, quantized16_error_bound(scale) * 0.999);  // the half-way case: at the bound
  EXPECT_LE(error, quantized16_error_bound(scale) + 8 * std::numeric_limits<double>::epsilon() * scale);
}

}  // namespace
}  // namespace chihat
