// Band files: exact round trips, and a precise error for every kind of damage.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <unistd.h>

#include "chihat/bands/band_file.hpp"
#include "chihat/base/byte_io.hpp"
#include "chihat/base/hmac.hpp"
#include "chihat/base/sha1.hpp"
#include "chihat/bands/bands.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

ModelBands sample_bands(int max_band) {
  const TriangleMesh box = test::make_box({-0.5, 0.25, 10}, {1.5, 0.75, 11});
  auto frame = ModelFrame::around(bounding_box(box));
  auto bands = compute_bands(box, *frame, max_band);
  EXPECT_TRUE(bands.ok());
  return std::move(*bands);
}

std::filesystem::path temp_path(const std::string& name) {
  return std::filesystem::temp_directory_path() / ("chihat_band_file_" + std::to_string(::getpid()) + "_" + name);
}

std::string message_of(std::string_view bytes) {
  auto r = decode_band_file(bytes, "m.chb");
  if (r.ok()) return "";
  EXPECT_EQ(r.error().code, ErrorCode::kParse);
  EXPECT_EQ(r.error().message.rfind("m.chb: ", 0), 0u) << r.error().message;
  return r.error().message;
}

// Overwrites the u32 at `offset` (the file's little-endian layout).
void put_u32(std::string& bytes, std::size_t offset, std::uint32_t v) { store_le(bytes.data() + offset, v); }

TEST(BandFile, RoundTripIsExact) {
  const ModelBands bands = sample_bands(6);
  const auto path = temp_path("exact.chb");
  ASSERT_TRUE(save_bands(bands, path).ok());
  auto loaded = load_bands(path);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(loaded->frame.centre(), bands.frame.centre());
  EXPECT_EQ(loaded->frame.period(), bands.frame.period());
  ASSERT_EQ(loaded->band_count(), 7);
  for (int b = 0; b <= 6; ++b) {
    ASSERT_EQ(loaded->bands[b].size(), band_size(b));
    for (std::size_t i = 0; i < band_size(b); ++i) ASSERT_EQ(loaded->bands[b][i], bands.bands[b][i]);
  }
  // The documented size, and no temporary file left behind.
  std::size_t expected = kBandFileHeaderBytes + kBandFileChecksumBytes;
  for (int b = 0; b <= 6; ++b) expected += kBandFileBandHeaderBytes + 16 * band_size(b);
  EXPECT_EQ(std::filesystem::file_size(path), expected);
  for (const auto& entry : std::filesystem::directory_iterator(path.parent_path())) {
    EXPECT_EQ(entry.path().string().find(path.string() + ".tmp"), std::string::npos);
  }
  std::filesystem::remove(path);
}

TEST(BandFile, HeaderLayoutIsTheDocumentedOne) {
  const ModelBands bands = sample_bands(2);
  auto bytes = encode_band_file(bands);
  ASSERT_TRUE(bytes.ok());
  const std::string& s = *bytes;
  EXPECT_EQ(s.substr(0, 8), "CHIHATBF");
  EXPECT_EQ(s[8], 2);   // version
  EXPECT_EQ(s[12], 0);  // float64
  double period;
  std::memcpy(&period, s.data() + 40, 8);  // little-endian hosts only; the test machine is one
  EXPECT_EQ(period, bands.frame.period());
  EXPECT_EQ(s[48], 3);  // bands 0..2
  EXPECT_EQ(s[52], 0);  // from band 0
  EXPECT_EQ(s[56], 0);  // no key
  EXPECT_EQ(s[60], 0);  // band 0 header: index 0, one value, 16 bytes
  EXPECT_EQ(s[64], 1);
  EXPECT_EQ(s[68], 16);
}

TEST(BandFile, LossyEncodingsRoundTripWithinTheirBounds) {
  const ModelBands bands = sample_bands(5);
  for (const BandEncoding e : {BandEncoding::kFloat32, BandEncoding::kQuantized16}) {
    auto bytes = encode_band_file(bands, e);
    ASSERT_TRUE(bytes.ok());
    auto back = decode_band_file(*bytes, "lossy");
    ASSERT_TRUE(back.ok()) << back.error().message;
    for (int b = 0; b <= 5; ++b) {
      const double scale = quantized16_scale(bands.bands[b]);
      for (std::size_t i = 0; i < band_size(b); ++i) {
        const auto v = bands.bands[b][i], w = back->bands[b][i];
        const double bound = e == BandEncoding::kFloat32 ? 6e-8 * std::abs(v) + 1e-300
                                                         : quantized16_error_bound(scale) * 1.0001;
        EXPECT_LE(std::abs(v.real() - w.real()), bound);
        EXPECT_LE(std::abs(v.imag() - w.imag()), bound);
      }
    }
  }
}

TEST(BandFile, EveryTruncationIsAnError) {
  auto bytes = encode_band_file(sample_bands(3));
  ASSERT_TRUE(bytes.ok());
  for (std::size_t n = 0; n < bytes->size(); ++n) {
    const std::string m = message_of(std::string_view(*bytes).substr(0, n));
    ASSERT_FALSE(m.empty()) << n;
    if (n >= kBandFileHeaderBytes + kBandFileChecksumBytes) {
      EXPECT_NE(m.find("truncated"), std::string::npos) << m;
    }
  }
  EXPECT_NE(message_of(*bytes + "x").find("trailing bytes"), std::string::npos);
}

TEST(BandFile, DamageGetsAPreciseMessage) {
  auto good = encode_band_file(sample_bands(3));
  ASSERT_TRUE(good.ok());
  auto damaged = [&](auto edit) {
    std::string s = *good;
    edit(s);
    return message_of(s);
  };
  EXPECT_NE(damaged([](std::string& s) { s[0] = 'X'; }).find("magic"), std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 8, 4); }).find("format version 4, this build reads versions 1 to 3"),
            std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 12, 7); }).find("unknown encoding 7"), std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { std::memset(s.data() + 40, 0, 8); }).find("invalid frame"),
            std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 48, 0); }).find("band count 0"), std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 48, 100000); }).find("band count 100000"), std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 48, 5); }).find("truncated"), std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 52, 600); }).find("offset 52: first band 600"), std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 52, 511); }).find("band count 4, expected 1..2 from band 511"),
            std::string::npos);
  // Bands 1..4 instead of 0..3: the size no longer matches.
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 52, 1); }).find("4 float64 bands from band 1 need"),
            std::string::npos);
  EXPECT_NE(damaged([](std::string& s) { put_u32(s, 56, 5000); }).find("offset 56: key of 5000 bytes"),
            std::string::npos);
  // Band 1's header: after the file header and band 0 (16 + 16 bytes).
  const std::size_t band1 = kBandFileHeaderBytes + kBandFileBandHeaderBytes + 16;
  const std::string count = damaged([&](std::string& s) { put_u32(s, band1 + 4, 5); });
  EXPECT_NE(count.find("band 1 header at offset 92: value count 5, expected " + std::to_string(band_size(1))),
            std::string::npos)
      << count;
  EXPECT_NE(damaged([&](std::string& s) { put_u32(s, band1, 9); }).find("band index 9"), std::string::npos);
  const std::string payload = damaged([&](std::string& s) { put_u32(s, band1 + 8, 47); });
  EXPECT_NE(payload.find("payload of 47 bytes, expected " + std::to_string(16 * band_size(1))), std::string::npos)
      << payload;
  // A NaN value: named by its band.
  const std::string nan = damaged([&](std::string& s) {
    const double q = std::numeric_limits<double>::quiet_NaN();
    std::memcpy(s.data() + band1 + kBandFileBandHeaderBytes, &q, 8);
  });
  EXPECT_NE(nan.find("band 1"), std::string::npos) << nan;
  EXPECT_NE(nan.find("not finite"), std::string::npos) << nan;
  // A finite but wrong value: only the checksum sees it.
  const std::string flipped = damaged([&](std::string& s) { s[band1 + kBandFileBandHeaderBytes + 3] ^= 0x10; });
  EXPECT_NE(flipped.find("checksum mismatch"), std::string::npos) << flipped;
  EXPECT_NE(damaged([](std::string& s) { s.back() ^= 1; }).find("checksum mismatch"), std::string::npos);
}

TEST(BandFile, FileErrorsNameTheFile) {
  auto missing = load_bands("/nonexistent/dir/m.chb");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kIo);
  EXPECT_NE(missing.error().message.find("/nonexistent/dir/m.chb"), std::string::npos);
  auto unwritable = save_bands(sample_bands(1), "/nonexistent/dir/m.chb");
  ASSERT_FALSE(unwritable.ok());
  EXPECT_EQ(unwritable.error().code, ErrorCode::kIo);
  const auto garbage = temp_path("garbage.chb");
  {
    std::ofstream f(garbage, std::ios::binary);
    f << "ply\nformat ascii 1.0\nelement vertex 3\nend_header\n0 0 0\n1 0 0\n0 1 0\n";
  }
  auto g = load_bands(garbage);
  ASSERT_FALSE(g.ok());
  EXPECT_EQ(g.error().code, ErrorCode::kParse);
  EXPECT_NE(g.error().message.find(garbage.string() + ": not a chihat band file"), std::string::npos)
      << g.error().message;
  std::filesystem::remove(garbage);
  // Invalid bands are refused before anything is written.
  ModelBands bad = sample_bands(2);
  bad.bands[2].pop_back();
  EXPECT_EQ(save_bands(bad, temp_path("bad.chb")).error().code, ErrorCode::kInvalidArgument);
  EXPECT_FALSE(std::filesystem::exists(temp_path("bad.chb")));
}

// A coefficient-cache entry (coefficient_cache.hpp) is a band file of one band with its key.
TEST(BandFile, OneBandWithAKeyRoundTrips) {
  const ModelBands bands = sample_bands(5);
  const std::string key = "chihat-bands v1 mesh=abc selection=all";
  auto bytes = encode_band_file(BandFileView{bands.frame, key, 5, std::span(&bands.bands[5], 1), BandEncoding::kFloat64});
  ASSERT_TRUE(bytes.ok()) << bytes.error().message;
  EXPECT_EQ(bytes->size(), band_file_size(BandEncoding::kFloat64, key.size(), 5, 1));
  auto back = decode_band_file_contents(*bytes, "entry");
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->key, key);
  EXPECT_EQ(back->first_band, 5);
  ASSERT_EQ(back->bands.size(), 1u);
  EXPECT_EQ(back->bands[0], bands.bands[5]);
  EXPECT_EQ(back->frame.period(), bands.frame.period());
  // Not a model file: those start at band 0.
  auto model = decode_band_file(*bytes, "entry.chb");
  ASSERT_FALSE(model.ok());
  EXPECT_NE(model.error().message.find("entry.chb: holds bands 5..5, a model file starts at band 0"), std::string::npos)
      << model.error().message;
  // What the writer refuses: a band of the wrong size, a range past the last band, a huge key.
  std::vector<std::vector<std::complex<double>>> short_band{bands.bands[4]};
  EXPECT_EQ(encode_band_file(BandFileView{bands.frame, key, 5, short_band, BandEncoding::kFloat64}).error().code,
            ErrorCode::kInvalidArgument);
  EXPECT_EQ(encode_band_file(BandFileView{bands.frame, key, kMaxSupportedBand + 1, std::span(&bands.bands[5], 1),
                                          BandEncoding::kFloat64})
                .error()
                .code,
            ErrorCode::kInvalidArgument);
  const std::string huge(kMaxBandFileKeyBytes + 1, 'k');
  EXPECT_EQ(encode_band_file(BandFileView{bands.frame, huge, 5, std::span(&bands.bands[5], 1), BandEncoding::kFloat64})
                .error()
                .code,
            ErrorCode::kInvalidArgument);
}

// Files written before the format had a first band and a key (version 1: bands from 0, the
// u32 at 52 reserved, no key length) are still read.
// Keyed files (version 3): an HMAC-SHA-256 of everything before it sits before the SHA-1. A reader
// with the key accepts exactly the files whose MAC verifies; one without reads them as before.
TEST(BandFile, KeyedFilesCarryAMacThatAReaderWithTheKeyRequires) {
  const ModelBands bands = sample_bands(4);
  const std::string key_text = "chihat-bands v1 mesh=abc selection=all";
  const SecretKey key(std::vector<std::uint8_t>(32, 0x42)), other(std::vector<std::uint8_t>(32, 0x43));
  const BandFileView view{bands.frame, key_text, 4, std::span(&bands.bands[4], 1), BandEncoding::kFloat64};
  auto keyed = encode_band_file(view, &key);
  auto plain = encode_band_file(view);
  ASSERT_TRUE(keyed.ok() && plain.ok());
  EXPECT_EQ(load_le<std::uint32_t>(keyed->data() + 8), kKeyedBandFileVersion);
  EXPECT_EQ(load_le<std::uint32_t>(plain->data() + 8), kBandFileVersion) << "unkeyed files are unchanged";
  EXPECT_EQ(keyed->size(), band_file_size(BandEncoding::kFloat64, key_text.size(), 4, 1, true));
  EXPECT_EQ(keyed->size(), plain->size() + kBandFileMacBytes);
  // The MAC is HMAC-SHA-256 of the bytes before it, the SHA-1 that of everything before itself.
  const std::size_t signed_bytes = keyed->size() - kBandFileChecksumBytes - kBandFileMacBytes;
  const Sha256Digest mac = hmac_sha256(key, std::as_bytes(std::span<const char>(keyed->data(), signed_bytes)));
  EXPECT_EQ(std::memcmp(keyed->data() + signed_bytes, mac.data(), mac.size()), 0);
  EXPECT_EQ(keyed->substr(0, signed_bytes).substr(12), plain->substr(0, signed_bytes).substr(12))
      << "the same header and bands after the version";

  auto back = decode_band_file_contents(*keyed, "entry", &key);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->bands[0], bands.bands[4]);
  auto unkeyed_reader = decode_band_file_contents(*keyed, "entry");
  ASSERT_TRUE(unkeyed_reader.ok()) << unkeyed_reader.error().message;
  EXPECT_EQ(unkeyed_reader->bands[0], bands.bands[4]);

  auto refused = [&](const std::string& bytes, const SecretKey& with) {
    auto r = decode_band_file_contents(bytes, "entry", &with);
    EXPECT_FALSE(r.ok());
    return r.ok() ? std::string() : r.error().message;
  };
  EXPECT_EQ(refused(*plain, key), "entry: no MAC: a version 2 file, written without a band key, and this reader requires one");
  EXPECT_EQ(refused(*keyed, other), "entry: MAC mismatch (HMAC-SHA-256 of the first " + std::to_string(signed_bytes) +
                                        " bytes): forged, or written with another band key");
  // A forger's edit: a value changed and the SHA-1 recomputed. The checksum passes, the MAC does not.
  std::string forged = *keyed;
  const double half = 0.5 * bands.bands[4][0].real();
  std::memcpy(forged.data() + signed_bytes - 16 * band_size(4), &half, sizeof half);
  const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(forged.data(), forged.size() - 20)));
  std::memcpy(forged.data() + forged.size() - 20, digest.data(), digest.size());
  ASSERT_TRUE(decode_band_file_contents(forged, "entry").ok()) << "without a key, a recomputed SHA-1 is all it takes";
  EXPECT_NE(refused(forged, key).find("MAC mismatch"), std::string::npos);
  // Damage is still the checksum's: a flipped MAC byte is a corrupted file.
  std::string flipped = *keyed;
  flipped[signed_bytes + 5] ^= 0x01;
  EXPECT_NE(refused(flipped, key).find("checksum mismatch"), std::string::npos);
  // Model files take a key too, and load through the same decoder.
  auto model = encode_band_file(BandFileView{bands.frame, {}, 0, bands.bands, BandEncoding::kFloat32}, &key);
  ASSERT_TRUE(model.ok());
  EXPECT_TRUE(decode_band_file(*model, "m.chb").ok());
}

TEST(BandFile, VersionOneFilesAreRead) {
  const ModelBands bands = sample_bands(3);
  auto v2 = encode_band_file(bands, BandEncoding::kFloat32);
  ASSERT_TRUE(v2.ok());
  std::string v1 = v2->substr(0, 56) + v2->substr(kBandFileHeaderBytes, v2->size() - kBandFileHeaderBytes - 20);
  put_u32(v1, 8, 1);
  const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(v1.data(), v1.size())));
  v1.append(reinterpret_cast<const char*>(digest.data()), digest.size());
  auto back = decode_band_file(v1, "old.chb");
  ASSERT_TRUE(back.ok()) << back.error().message;
  auto same = decode_band_file(*v2, "new.chb");
  ASSERT_TRUE(same.ok());
  EXPECT_EQ(back->bands, same->bands);
  put_u32(v1, 52, 1);
  EXPECT_NE(message_of(v1).find("offset 52: reserved field is not 0"), std::string::npos) << message_of(v1);
}

}  // namespace
}  // namespace chihat
