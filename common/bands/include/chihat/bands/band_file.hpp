#pragma once
// Band files (.chb): the coefficient bands 0..B−1 of one model with its frame, on disk.
//
// Layout, every integer and double little-endian regardless of the host (docs/reconstruction.md):
//
//   offset  bytes  field
//   0       8      magic "CHIHATBF"
//   8       4      u32 format version (kBandFileVersion = 1)
//   12      4      u32 encoding: 0 float64, 1 float32, 2 quantized16 (band_codec.hpp layouts)
//   16      24     frame centre x, y, z (binary64, mesh units)
//   40      8      frame period L (binary64, mesh units, > 0)
//   48      4      u32 band count B (1 ..= kMaxSupportedBand + 1)
//   52      4      u32 reserved, 0
//   56      ...    per band b = 0..B−1: u32 b, u32 value count (= band_size(b)),
//                  u64 payload bytes (= encoded_size(encoding, count)), then the payload
//   end−20  20     SHA-1 of every byte before it
//
// save_bands writes float64 (exact) unless told otherwise. The decoder treats the bytes as
// untrusted: the size implied by the header is checked against the file size before anything is
// allocated, and every mismatch is a kParse error naming the file, the field and the offset
// ("m.chb: band 12 header at offset 3464: value count 600, expected 1218"); non-finite values
// and a checksum mismatch are rejected too.
//
// Ownership: inputs borrowed, results owned by the caller. Thread safety: free functions
// without shared state. Complexity: O(file size).

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/model_bands.hpp"
#include "chihat/base/result.hpp"

namespace chihat {

inline constexpr std::uint32_t kBandFileVersion = 1;
inline constexpr std::string_view kBandFileMagic = "CHIHATBF";
inline constexpr std::size_t kBandFileHeaderBytes = 56;
inline constexpr std::size_t kBandFileBandHeaderBytes = 16;
inline constexpr std::size_t kBandFileChecksumBytes = 20;

// The file's bytes. kInvalidArgument when check_bands fails or a value does not fit the
// encoding (band_codec.hpp).
Result<std::string> encode_band_file(const ModelBands& bands, BandEncoding encoding = BandEncoding::kFloat64);

// Parses a band file held in memory; `name` prefixes the error messages.
Result<ModelBands> decode_band_file(std::string_view bytes, std::string_view name);

// Writes atomically (a temporary file in the same directory, synced, renamed over `path`).
Result<bool> save_bands(const ModelBands& bands, const std::filesystem::path& path,
                        BandEncoding encoding = BandEncoding::kFloat64);

// Reads and decodes; kIo when the file cannot be read.
Result<ModelBands> load_bands(const std::filesystem::path& path);

}  // namespace chihat
