#include "chihat/bands/bands.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <cstring>
#include <iostream>
#include <limits>
#include <map>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include "chihat/bands/band_codec.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/exact/model_frame.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

std::int64_t norm2(const Wavenumber& k) {
  return std::int64_t{k[0]} * k[0] + std::int64_t{k[1]} * k[1] + std::int64_t{k[2]} * k[2];
}

Wavenumber negated(const Wavenumber& k) { return {-k[0], -k[1], -k[2]}; }

// ------------------------------------------------------------------------------------------
// Bands

TEST(Bands, FirstBandsByHand) {
  // Band 0: k = 0 alone. Band 1: |k|² in {1, 2, 3}: 6 + 12 + 8 points, 13 pairs.
  EXPECT_EQ(band_size(0), 1u);
  EXPECT_EQ(band_size(1), 13u);
  // Band 2: |k|² in 4..8: 6 + 24 + 24 + 0 (7 is no sum of three squares) + 12 = 66 points.
  EXPECT_EQ(band_size(2), 33u);
  EXPECT_EQ(band_wavenumbers(0), (std::vector<Wavenumber>{{0, 0, 0}}));
  const std::vector<Wavenumber> band1 = {{0, 0, 1},  {0, 1, 0},  {1, 0, 0}, {0, 1, -1}, {0, 1, 1},
                                         {1, -1, 0}, {1, 0, -1}, {1, 0, 1}, {1, 1, 0},  {1, -1, -1},
                                         {1, -1, 1}, {1, 1, -1}, {1, 1, 1}};
  EXPECT_EQ(band_wavenumbers(1), band1);
}

TEST(Bands, EnumerationCoversTheBallOnceWithPartners) {
  for (int B = 0; B <= 20; ++B) {
    std::map<Wavenumber, int> seen;
    for (int b = 0; b <= B; ++b) {
      for (const Wavenumber& k : band_wavenumbers(b)) {
        ++seen[k];
        if (k != Wavenumber{0, 0, 0}) ++seen[negated(k)];
      }
    }
    const std::int64_t outer = std::int64_t{B + 1} * (B + 1);
    std::size_t in_ball = 0;
    for (int x = -B - 1; x <= B + 1; ++x) {
      for (int y = -B - 1; y <= B + 1; ++y) {
        for (int z = -B - 1; z <= B + 1; ++z) {
          const Wavenumber k{x, y, z};
          const auto it = seen.find(k);
          if (norm2(k) < outer) {
            ++in_ball;
            ASSERT_NE(it, seen.end()) << "B=" << B << " misses " << x << "," << y << "," << z;
            ASSERT_EQ(it->second, 1) << "B=" << B << " repeats " << x << "," << y << "," << z;
          } else {
            ASSERT_EQ(it, seen.end()) << "B=" << B << " holds " << x << "," << y << "," << z;
          }
        }
      }
    }
    EXPECT_EQ(seen.size(), in_ball);
    EXPECT_EQ(cumulative_size(B), (in_ball - 1) / 2 + 1);
  }
}

TEST(Bands, CountsMatchEnumeration) {
  std::size_t total = 0;
  for (int b = 0; b <= 48; ++b) {
    const std::size_t n = band_wavenumbers(b).size();
    EXPECT_EQ(band_size(b), n) << "band " << b;
    total += n;
    EXPECT_EQ(cumulative_size(b), total) << "band " << b;
  }
}

TEST(Bands, CumulativeSizesUpToTheLimit) {
  std::size_t total = 0;
  for (int b = 0; b <= 100; ++b) total += band_size(b);
  EXPECT_EQ(cumulative_size(100), total);
  // Independent counts (a Python lattice count with math.isqrt) for the largest band.
  EXPECT_EQ(cumulative_size(100), 2157083u);
  EXPECT_EQ(cumulative_size(kMaxSupportedBand), 282751785u);
  EXPECT_EQ(band_size(kMaxSupportedBand), 1649563u);
  // About half the ball's volume 4π/3 (B + 1)³ (the ± pairs), within the lattice-point error.
  const double half_ball = 2.0 / 3.0 * std::acos(-1.0) * std::pow(kMaxSupportedBand + 1, 3);
  EXPECT_NEAR(static_cast<double>(cumulative_size(kMaxSupportedBand)) / half_ball, 1.0, 1e-3);
  EXPECT_EQ(band_wavenumbers(200).size(), band_size(200));
}

TEST(Bands, OutOfRange) {
  EXPECT_EQ(band_size(-1), 0u);
  EXPECT_EQ(cumulative_size(-1), 0u);
  EXPECT_TRUE(band_wavenumbers(-1).empty());
  EXPECT_TRUE(band_wavenumbers(kMaxSupportedBand + 1).empty());
}

TEST(Bands, CanonicalOrder) {
  for (int b = 0; b <= 30; ++b) {
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    for (std::size_t i = 0; i < ks.size(); ++i) {
      const Wavenumber& k = ks[i];
      EXPECT_TRUE(is_representative(k));
      EXPECT_EQ(band_of(k), b);
      EXPECT_GE(norm2(k), std::int64_t{b} * b);
      EXPECT_LT(norm2(k), std::int64_t{b + 1} * (b + 1));
      if (i > 0) {
        const Wavenumber& p = ks[i - 1];
        const std::int64_t np = norm2(p), nk = norm2(k);
        EXPECT_LT(std::tie(np, p[0], p[1], p[2]), std::tie(nk, k[0], k[1], k[2]))
            << "band " << b << " index " << i;
      }
    }
  }
}

TEST(Bands, Representatives) {
  EXPECT_TRUE(is_representative({0, 0, 0}));
  EXPECT_TRUE(is_representative({0, 0, 1}));
  EXPECT_FALSE(is_representative({0, 0, -1}));
  EXPECT_TRUE(is_representative({0, 1, -5}));
  EXPECT_FALSE(is_representative({0, -1, 5}));
  EXPECT_TRUE(is_representative({1, -7, -5}));
  EXPECT_FALSE(is_representative({-1, 7, 5}));
  for (int x = -3; x <= 3; ++x) {
    for (int y = -3; y <= 3; ++y) {
      for (int z = -3; z <= 3; ++z) {
        const Wavenumber k{x, y, z};
        if (k == Wavenumber{0, 0, 0}) continue;
        EXPECT_NE(is_representative(k), is_representative(negated(k)));
      }
    }
  }
}

TEST(Bands, BandOfIsExactFloor) {
  for (int x = -25; x <= 25; ++x) {
    for (int y = -25; y <= 25; ++y) {
      for (int z = -25; z <= 25; ++z) {
        const std::int64_t n = norm2({x, y, z});
        const int b = band_of({x, y, z});
        ASSERT_LE(std::int64_t{b} * b, n);
        ASSERT_GT(std::int64_t{b + 1} * (b + 1), n);
        ASSERT_EQ(b, band_of({-x, -y, -z}));
      }
    }
  }
  // Perfect squares and their neighbours, where a rounded sqrt would be off by one.
  EXPECT_EQ(band_of({46340, 0, 0}), 46340);
  EXPECT_EQ(band_of({3, 4, 12}), 13);
  EXPECT_EQ(band_of({2, 3, 6}), 7);
  EXPECT_EQ(band_of({2, 3, 5}), 6);  // |k|² = 38 < 49
  // Components at the int limits do not overflow; |k| beyond INT_MAX saturates.
  const int big = std::numeric_limits<int>::max();
  const int low = std::numeric_limits<int>::min();
  EXPECT_EQ(band_of({big, 0, 0}), big);
  EXPECT_EQ(band_of({low, 0, 0}), big);
  EXPECT_EQ(band_of({low, low, low}), big);
}

// ------------------------------------------------------------------------------------------
// Band codec

std::vector<std::complex<double>> random_values(std::size_t n, double magnitude, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-magnitude, magnitude);
  std::vector<std::complex<double>> v(n);
  for (auto& c : v) c = {u(rng), u(rng)};
  return v;
}

std::string bytes_of(std::initializer_list<int> bytes) {
  std::string s;
  for (int b : bytes) s.push_back(static_cast<char>(b));
  return s;
}

TEST(BandCodec, NamesRoundTrip) {
  for (BandEncoding e : kBandEncodings) {
    auto parsed = parse_band_encoding(to_string(e));
    ASSERT_TRUE(parsed.ok());
    EXPECT_EQ(*parsed, e);
  }
  auto bad = parse_band_encoding("float16");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, ErrorCode::kInvalidArgument);
  EXPECT_EQ(kDefaultBandEncoding, BandEncoding::kFloat32);
}

TEST(BandCodec, Sizes) {
  EXPECT_EQ(encoded_size(BandEncoding::kFloat64, 128), 2048u);
  EXPECT_EQ(encoded_size(BandEncoding::kFloat32, 128), 1024u);
  EXPECT_EQ(encoded_size(BandEncoding::kQuantized16, 128), 520u);
  EXPECT_EQ(encoded_size(BandEncoding::kQuantized16, 0), 8u);
  const auto v = random_values(77, 1.0, 1);
  for (BandEncoding e : kBandEncodings) {
    auto bytes = encode_band(v, e);
    ASSERT_TRUE(bytes.ok());
    EXPECT_EQ(bytes->size(), encoded_size(e, v.size()));
  }
}

TEST(BandCodec, LittleEndianLayout) {
  const std::vector<std::complex<double>> v = {{1.0, -2.0}};
  EXPECT_EQ(*encode_band(v, BandEncoding::kFloat64),
            bytes_of({0, 0, 0, 0, 0, 0, 0xf0, 0x3f, 0, 0, 0, 0, 0, 0, 0, 0xc0}));
  EXPECT_EQ(*encode_band(v, BandEncoding::kFloat32), bytes_of({0, 0, 0x80, 0x3f, 0, 0, 0, 0xc0}));
  // s = 2: q_re = round(0.5 · 32767) = 16384 (half away from zero), q_im = -32767.
  EXPECT_EQ(*encode_band(v, BandEncoding::kQuantized16),
            bytes_of({0, 0, 0, 0, 0, 0, 0, 0x40, 0x00, 0x40, 0x01, 0x80}));
}

TEST(BandCodec, Float64RoundTripIsExact) {
  auto v = random_values(1000, 1e-3, 2);
  v.push_back({-0.0, 0.0});
  v.push_back({std::numeric_limits<double>::denorm_min(), std::numeric_limits<double>::max()});
  v.push_back({-std::numeric_limits<double>::min(), 1e300});
  auto bytes = encode_band(v, BandEncoding::kFloat64);
  ASSERT_TRUE(bytes.ok());
  auto back = decode_band(*bytes, BandEncoding::kFloat64, v.size(), 7);
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->size(), v.size());
  for (std::size_t i = 0; i < v.size(); ++i) {
    EXPECT_EQ(std::memcmp(&(*back)[i], &v[i], sizeof(v[i])), 0) << i;  // bit-exact, -0 included
  }
}

TEST(BandCodec, Float32RoundTripWithinFloatRounding) {
  auto v = random_values(1000, 1e-2, 3);
  v.push_back({3.4e38, -1e-30});
  auto bytes = encode_band(v, BandEncoding::kFloat32);
  ASSERT_TRUE(bytes.ok());
  auto back = decode_band(*bytes, BandEncoding::kFloat32, v.size(), 7);
  ASSERT_TRUE(back.ok()) << back.error().message;
  for (std::size_t i = 0; i < v.size(); ++i) {
    const auto d = (*back)[i] - v[i];
    EXPECT_LE(std::abs(d.real()), std::ldexp(std::abs(v[i].real()), -24)) << i;
    EXPECT_LE(std::abs(d.imag()), std::ldexp(std::abs(v[i].imag()), -24)) << i;
  }
}

TEST(BandCodec, Quantized16WithinStatedBound) {
  for (double magnitude : {1e-12, 1e-3, 1.0, 1e6}) {
    auto v = random_values(5000, magnitude, 4);
    v.push_back({magnitude, -magnitude});  // the extremes map to ±32767
    auto bytes = encode_band(v, BandEncoding::kQuantized16);
    ASSERT_TRUE(bytes.ok());
    const double s = quantized16_scale(v);
    EXPECT_EQ(s, magnitude);
    auto scale = read_quantized16_scale(*bytes, 3);
    ASSERT_TRUE(scale.ok());
    EXPECT_EQ(*scale, s);
    auto back = decode_band(*bytes, BandEncoding::kQuantized16, v.size(), 3);
    ASSERT_TRUE(back.ok()) << back.error().message;
    // The rounding bound, plus the double rounding of v / s · 32767 and q · s / 32767.
    const double bound = quantized16_error_bound(s) * (1 + 1e-9);
    double worst = 0;
    for (std::size_t i = 0; i < v.size(); ++i) {
      const auto d = (*back)[i] - v[i];
      worst = std::max({worst, std::abs(d.real()), std::abs(d.imag())});
    }
    EXPECT_LE(worst, bound) << "magnitude " << magnitude;
    // The bound is tight: 5000 uniform values come within 1% of it.
    EXPECT_GT(worst, 0.99 * quantized16_error_bound(s)) << "magnitude " << magnitude;
  }
}

TEST(BandCodec, ZeroAndEmptyBands) {
  const std::vector<std::complex<double>> zeros(10);
  for (BandEncoding e : kBandEncodings) {
    auto bytes = encode_band(zeros, e);
    ASSERT_TRUE(bytes.ok());
    auto back = decode_band(*bytes, e, zeros.size(), 0);
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_EQ(*back, zeros);
    auto empty = encode_band({}, e);
    ASSERT_TRUE(empty.ok());
    EXPECT_EQ(empty->size(), encoded_size(e, 0));
    auto none = decode_band(*empty, e, 0, 0);
    ASSERT_TRUE(none.ok());
    EXPECT_TRUE(none->empty());
  }
}

TEST(BandCodec, WrongPayloadSizesAreRejected) {
  const auto v = random_values(128, 1.0, 5);
  for (BandEncoding e : kBandEncodings) {
    const std::string bytes = *encode_band(v, e);
    for (std::size_t cut : {std::size_t{0}, std::size_t{1}, std::size_t{7}, bytes.size() - 1}) {
      auto r = decode_band(std::string_view(bytes).substr(0, cut), e, v.size(), 12);
      ASSERT_FALSE(r.ok()) << to_string(e) << " cut " << cut;
      EXPECT_EQ(r.error().code, ErrorCode::kParse);
    }
    auto longer = decode_band(bytes + "x", e, v.size(), 12);
    ASSERT_FALSE(longer.ok());
    EXPECT_EQ(longer.error().code, ErrorCode::kParse);
    // A payload that is right for another count is wrong for this one.
    EXPECT_FALSE(decode_band(bytes, e, v.size() + 1, 12).ok());
    EXPECT_FALSE(decode_band(bytes, e, v.size() - 1, 12).ok());
  }
  const std::string f32 = *encode_band(v, BandEncoding::kFloat32);
  auto r = decode_band(std::string_view(f32).substr(0, 1000), BandEncoding::kFloat32, 128, 12);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().message,
            "band 12: payload of 1000 bytes, expected 1024 for 128 float32 values");
  const std::string q16 = *encode_band(v, BandEncoding::kQuantized16);
  auto rq = decode_band(q16 + "ab", BandEncoding::kQuantized16, 128, 3);
  ASSERT_FALSE(rq.ok());
  EXPECT_EQ(rq.error().message,
            "band 3: payload of 522 bytes, expected 520 for 128 quantized16 values "
            "(8-byte scale + 4 per value)");
  // A hostile count cannot wrap the size computation.
  auto huge = decode_band(f32, BandEncoding::kFloat32, std::numeric_limits<std::size_t>::max(), 1);
  ASSERT_FALSE(huge.ok());
  EXPECT_EQ(huge.error().code, ErrorCode::kLimit);
}

TEST(BandCodec, WholeBandDecodeChecksTheBandIndex) {
  const int b = 9;
  const auto v = random_values(band_size(b), 1.0, 6);
  const std::string bytes = *encode_band(v, BandEncoding::kFloat32);
  auto back = decode_band(bytes, BandEncoding::kFloat32, b);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->size(), band_size(b));
  EXPECT_FALSE(decode_band(bytes, BandEncoding::kFloat32, b + 1).ok());
  for (int bad : {-1, kMaxSupportedBand + 1, std::numeric_limits<int>::max()}) {
    auto r = decode_band(bytes, BandEncoding::kFloat32, bad);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
  }
}

TEST(BandCodec, NonFiniteInputIsRejected) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (BandEncoding e : kBandEncodings) {
    EXPECT_FALSE(encode_band(std::vector<std::complex<double>>{{1, 0}, {nan, 0}}, e).ok());
    auto r = encode_band(std::vector<std::complex<double>>{{0, inf}}, e);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
  }
  EXPECT_FALSE(
      encode_band(std::vector<std::complex<double>>{{1e39, 0}}, BandEncoding::kFloat32).ok());
}

TEST(BandCodec, CorruptPayloadsAreRejected) {
  const std::vector<std::complex<double>> v = {{0.5, -0.25}, {0.125, 1.0}};
  // NaN in a float64 / float32 value.
  std::string f64 = *encode_band(v, BandEncoding::kFloat64);
  f64.replace(16, 8, bytes_of({0, 0, 0, 0, 0, 0, 0xf8, 0x7f}));
  auto r64 = decode_band(f64, BandEncoding::kFloat64, 2, 5);
  ASSERT_FALSE(r64.ok());
  EXPECT_EQ(r64.error().code, ErrorCode::kParse);
  EXPECT_EQ(r64.error().message, "band 5: value 1 is not finite");
  std::string f32 = *encode_band(v, BandEncoding::kFloat32);
  f32.replace(4, 4, bytes_of({0, 0, 0x80, 0x7f}));  // +inf
  EXPECT_FALSE(decode_band(f32, BandEncoding::kFloat32, 2, 5).ok());

  const std::string q = *encode_band(v, BandEncoding::kQuantized16);
  const std::string nan_scale = bytes_of({0, 0, 0, 0, 0, 0, 0xf8, 0x7f});
  const std::string inf_scale = bytes_of({0, 0, 0, 0, 0, 0, 0xf0, 0x7f});
  const std::string negative_scale = bytes_of({0, 0, 0, 0, 0, 0, 0xf0, 0xbf});
  for (const std::string& scale : {nan_scale, inf_scale, negative_scale}) {
    std::string bad = q;
    bad.replace(0, 8, scale);
    auto r = decode_band(bad, BandEncoding::kQuantized16, 2, 5);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().code, ErrorCode::kParse);
    EXPECT_FALSE(read_quantized16_scale(bad, 5).ok());
  }
  std::string min_level = q;
  min_level.replace(8, 2, bytes_of({0x00, 0x80}));  // -32768
  EXPECT_FALSE(decode_band(min_level, BandEncoding::kQuantized16, 2, 5).ok());
  std::string zero_scale = q;
  zero_scale.replace(0, 8, std::string(8, '\0'));
  auto rz = decode_band(zero_scale, BandEncoding::kQuantized16, 2, 5);
  ASSERT_FALSE(rz.ok());
  EXPECT_EQ(rz.error().message, "band 5: value 0 is non-zero under a zero scale");
  EXPECT_FALSE(read_quantized16_scale("short", 5).ok());
}

// The documented accuracy on real coefficients: a band of an off-centre box, so the values are
// complex with a wide dynamic range (the box's sinc products vanish along some directions).
TEST(BandCodec, ReconstructionDifferenceOnBoxCoefficients) {
  const TriangleMesh box = test::make_box({0.1, -0.3, 0.2}, {1.3, 0.5, 0.9});
  const ExactTransform transform(box);
  auto frame = ModelFrame::around(bounding_box(box));
  ASSERT_TRUE(frame.ok());
  for (int b : {1, 4, 12}) {
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    const std::vector<std::complex<double>> c = fourier_coefficients(transform, *frame, ks);
    double largest = 0;
    for (const auto& v : c) largest = std::max(largest, std::abs(v));
    ASSERT_GT(largest, 0);
    for (BandEncoding e : kBandEncodings) {
      const std::string bytes = *encode_band(c, e);
      auto back = decode_band(bytes, e, b);
      ASSERT_TRUE(back.ok()) << back.error().message;
      double worst = 0;
      for (std::size_t i = 0; i < c.size(); ++i) {
        worst = std::max(worst, std::abs((*back)[i] - c[i]));
      }
      const double relative = worst / largest;
      std::cout << "band " << b << " (" << c.size() << " values) " << to_string(e) << ": "
                << bytes.size() << " bytes, max |dc| / max |c| = " << relative << "\n";
      switch (e) {
        case BandEncoding::kFloat64: EXPECT_EQ(relative, 0.0); break;
        // |Δc| <= 2^-24 |c| per component, so <= 2^-24 |c| in modulus.
        case BandEncoding::kFloat32: EXPECT_LE(relative, std::ldexp(1.0, -24)); break;
        // Per component s / 65534 with s <= max |c|: in modulus at most √2 / 65534 ≈ 2.2e-5.
        case BandEncoding::kQuantized16:
          EXPECT_LE(relative, std::sqrt(2.0) / (2 * kQuantized16Levels) * (1 + 1e-9));
          EXPECT_GT(relative, 0.0);
          break;
      }
    }
  }
}

}  // namespace
}  // namespace chihat
