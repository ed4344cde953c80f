#pragma once
// Band files (.chb): consecutive coefficient bands of one model with its frame, on disk. One
// format for both uses: a model file (`chihat bands`, the viewer's --bands-file) holds bands
// 0..B−1 and no key; an entry of the coefficient cache (coefficient_cache.hpp) holds one band b
// and the ModelKey text that names it.
//
// Layout, every integer and double little-endian regardless of the host (docs/reconstruction.md):
//
//   offset  bytes  field
//   0       8      magic "CHIHATBF"
//   8       4      u32 format version: kBandFileVersion = 2, or kKeyedBandFileVersion = 3 for a
//                  file with a MAC (written with a key); version 1 files are still read
//   12      4      u32 encoding: 0 float64, 1 float32, 2 quantized16 (band_codec.hpp layouts)
//   16      24     frame centre x, y, z (binary64, mesh units)
//   40      8      frame period L (binary64, mesh units, > 0)
//   48      4      u32 band count B (1 ..= kMaxSupportedBand + 1 − f)
//   52      4      u32 first band f (0 ..= kMaxSupportedBand; version 1: reserved, 0)
//   56      4      u32 key length n (<= kMaxBandFileKeyBytes)          (versions 2, 3)
//   60      n      key text, "" for a model file                       (versions 2, 3)
//   ...            per band b = f..f+B−1: u32 b, u32 value count (= band_size(b)),
//                  u64 payload bytes (= encoded_size(encoding, count)), then the payload
//   end−52  32     HMAC-SHA-256 under the writer's SecretKey of every byte before it (version 3 only)
//   end−20  20     SHA-1 of every byte before it
//
// The SHA-1 catches damage; the MAC catches forgery by whoever can write the store but does not
// hold the key (a forger recomputes a SHA-1, not a MAC). A reader given a key accepts version 3
// files whose MAC verifies and nothing else (a version 1/2 file: "no MAC"); a reader without a
// key checks the SHA-1 of any version and ignores a MAC (it cannot check one).
//
// The decoder treats the bytes as untrusted: the size implied by the header is checked against
// the file size before anything is allocated, and every mismatch is a kParse error naming the
// file, the field and the offset ("m.chb: band 12 header at offset 3468: value count 600,
// expected 1218"); non-finite values, a checksum mismatch and (with a key) a missing or wrong MAC
// are rejected too.
//
// Ownership: inputs borrowed, results owned by the caller. Thread safety: free functions
// without shared state. Complexity: O(file size).

#include <complex>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/model_bands.hpp"
#include "chihat/base/hmac.hpp"
#include "chihat/base/result.hpp"

namespace chihat {

inline constexpr std::uint32_t kBandFileVersion = 2;
inline constexpr std::uint32_t kKeyedBandFileVersion = 3;
inline constexpr std::string_view kBandFileMagic = "CHIHATBF";
// Header bytes before the key (version 2); version 1 headers end at 56.
inline constexpr std::size_t kBandFileHeaderBytes = 60;
inline constexpr std::size_t kBandFileBandHeaderBytes = 16;
inline constexpr std::size_t kBandFileChecksumBytes = 20;
inline constexpr std::size_t kBandFileMacBytes = 32;
inline constexpr std::size_t kMaxBandFileKeyBytes = 4096;

// What a band file holds, borrowed for writing: bands[i] is band first_band + i, band_size of it
// values in canonical order.
struct BandFileView {
  ModelFrame frame;
  std::string_view key;  // "" for a model file
  int first_band = 0;
  std::span<const std::vector<std::complex<double>>> bands;
  BandEncoding encoding = BandEncoding::kFloat64;
};

// What a band file holds, decoded.
struct BandFileContents {
  ModelFrame frame;
  std::string key;
  int first_band = 0;
  std::vector<std::vector<std::complex<double>>> bands;
  BandEncoding encoding = BandEncoding::kFloat64;
};

// The exact size of the file described (`with_mac`: version 3); lets a reader refuse a wrong size
// before reading it.
std::size_t band_file_size(BandEncoding encoding, std::size_t key_bytes, int first_band, int band_count,
                           bool with_mac = false);

// The file's bytes: version 2, or version 3 with its MAC under `mac_key` when one is given.
// kInvalidArgument for a band range outside 0..kMaxSupportedBand, a band of the wrong size, a
// non-finite value, a key over kMaxBandFileKeyBytes or a value that does not fit the encoding
// (band_codec.hpp).
Result<std::string> encode_band_file(const BandFileView& file, const SecretKey* mac_key = nullptr);
// A model file of bands 0..B−1 (check_bands must pass).
Result<std::string> encode_band_file(const ModelBands& bands, BandEncoding encoding = BandEncoding::kFloat64);

// Parses any band file held in memory; `name` prefixes the error messages. With `mac_key`, only
// a version 3 file whose MAC verifies under it is accepted (kParse "no MAC …" / "MAC mismatch …").
Result<BandFileContents> decode_band_file_contents(std::string_view bytes, std::string_view name,
                                                   const SecretKey* mac_key = nullptr);
// Parses a model file: as above, and kParse unless it holds bands from 0.
Result<ModelBands> decode_band_file(std::string_view bytes, std::string_view name);

// Writes a model file atomically (a temporary file in the same directory, synced, renamed over
// `path`).
Result<bool> save_bands(const ModelBands& bands, const std::filesystem::path& path,
                        BandEncoding encoding = BandEncoding::kFloat64);

// Reads and decodes a model file; kIo when the file cannot be read.
Result<ModelBands> load_bands(const std::filesystem::path& path);

}  // namespace chihat
