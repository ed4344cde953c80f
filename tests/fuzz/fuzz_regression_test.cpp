// Regression tests for the fuzzers' findings (docs/RELIABILITY.md, "Fuzzing"), as bytes: each
// input that broke a property, and the exact answer it gets now. Run in the normal suite
// (chihat_tests), not only under libFuzzer.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <span>
#include <string>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/draco_codec.hpp"
#include "chihat/mesh/selection.hpp"

namespace chihat {
namespace {

// fuzz_draco: a Draco mesh whose position attribute claims data type bool; converting its values
// to double loaded a bool of value 8 (undefined behaviour). Minimized input, 130 bytes.
TEST(FuzzRegression, DracoPositionsOfANonFloatTypeAreRefused) {
  const std::string bytes(
      "\x44\x52\x41\x43\x4f\x02\x02\x01\x01\x00\x00\x00\x1c\x34\x00\x33"
      "\x05\x00\x0d\x7f\xf4\xdd\xa3\x52\x85\xa7\xa0\xbc\x59\x29\xa5\x05"
      "\x01\x01\x10\x01\xff\x00\x00\x01\x00\x0b\x03\x00\x00\x00\x00\x00"
      "\x08\x00\x00\x40\x00\x00\x00\x00\x00\x00\xf0\x3f\x00\xbf\xca\x17"
      "\x3d\x2d\x2f\xdc\xe2\xbf\xbc\xb4\xea\x08\x46\x9e\xd5\xbf\xe0\xad"
      "\xce\x31\xa4\x16\xc8\xbf\x1c\xfc\x00\x00\x00\x00\x00\x00\x00\xd5"
      "\x3f\x00\x54\x11\x4d\x38\xbc\x00\xd0\x3f\xf6\x43\x00\x00\x00\x05"
      "\xcd\x3f\x70\x95\xb9\xcd\x00\x00\x00\x00\x00\x00\x5a\x00\x00\x00"
      "\x00\x00",
      130);
  auto mesh = decode_draco(std::span(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()), "finding");
  ASSERT_FALSE(mesh.ok());
  EXPECT_EQ(mesh.error().code, ErrorCode::kParse);
  EXPECT_NE(mesh.error().message.find("finding: Draco positions of data type"), std::string::npos) << mesh.error().message;
}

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
