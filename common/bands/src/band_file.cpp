#include "chihat/bands/band_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <system_error>

#include "chihat/base/atomic_file.hpp"
#include "chihat/base/byte_io.hpp"
#include "chihat/base/regular_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/content_hash.hpp"

namespace chihat {

namespace {

// Version 1 files (no first band, no key) are read as model files from band 0.
constexpr std::uint32_t kVersion1 = 1;
constexpr std::size_t kVersion1HeaderBytes = 56;

// Stable file numbering, independent of the BandEncoding enum's values (band_codec.hpp asks for
// that: the enum's numbering is not a persistence format).
std::uint32_t file_code(BandEncoding encoding) {
  switch (encoding) {
    case BandEncoding::kFloat64: return 0;
    case BandEncoding::kFloat32: return 1;
    case BandEncoding::kQuantized16: return 2;
  }
  return 0;
}

// Bytes of bands first..first+count−1 with their headers: O(last²) through cumulative_size, not a
// sum of band_size calls (O(last³) for the largest files).
std::size_t bands_bytes(BandEncoding encoding, int first, int count) {
  const std::size_t per_value = encoded_size(encoding, 1) - encoded_size(encoding, 0);
  const std::size_t values = cumulative_size(first + count - 1) - (first > 0 ? cumulative_size(first - 1) : 0);
  return static_cast<std::size_t>(count) * (kBandFileBandHeaderBytes + encoded_size(encoding, 0)) +
         per_value * values;
}

bool valid_range(int first, int count) {
  return first >= 0 && count >= 1 && first <= kMaxSupportedBand && count <= kMaxSupportedBand + 1 - first;
}

Result<bool> check_view(const BandFileView& file) {
  const int count = static_cast<int>(file.bands.size());
  if (!valid_range(file.first_band, count)) {
    return make_error(ErrorCode::kInvalidArgument, "bands " + std::to_string(file.first_band) + ".." +
                                                       std::to_string(file.first_band + count - 1) +
                                                       ": outside 0.." + std::to_string(kMaxSupportedBand));
  }
  if (file.key.size() > kMaxBandFileKeyBytes) {
    return make_error(ErrorCode::kInvalidArgument, "key of " + std::to_string(file.key.size()) +
                                                       " bytes, at most " + std::to_string(kMaxBandFileKeyBytes));
  }
  for (int i = 0; i < count; ++i) {
    const int b = file.first_band + i;
    if (file.bands[static_cast<std::size_t>(i)].size() != band_size(b)) {
      return make_error(ErrorCode::kInvalidArgument, "band " + std::to_string(b) + " has " +
                                                         std::to_string(file.bands[static_cast<std::size_t>(i)].size()) +
                                                         " values, expected " + std::to_string(band_size(b)));
    }
  }
  return true;
}

Result<BandEncoding> encoding_of(std::uint32_t code) {
  switch (code) {
    case 0: return BandEncoding::kFloat64;
    case 1: return BandEncoding::kFloat32;
    case 2: return BandEncoding::kQuantized16;
    default: return make_error(ErrorCode::kParse, "offset 12: unknown encoding " + std::to_string(code));
  }
}

}  // namespace

std::size_t band_file_size(BandEncoding encoding, std::size_t key_bytes, int first_band, int band_count,
                           bool with_mac) {
  return kBandFileHeaderBytes + key_bytes + bands_bytes(encoding, first_band, band_count) +
         (with_mac ? kBandFileMacBytes : 0) + kBandFileChecksumBytes;
}

Result<std::string> encode_band_file(const BandFileView& file, const SecretKey* mac_key) {
  if (auto ok = check_view(file); !ok) return ok.error();
  const int count = static_cast<int>(file.bands.size());
  std::string out;
  out.reserve(band_file_size(file.encoding, file.key.size(), file.first_band, count, mac_key != nullptr));
  out.append(kBandFileMagic);
  put_le(out, std::uint32_t{mac_key ? kKeyedBandFileVersion : kBandFileVersion});
  put_le(out, std::uint32_t{file_code(file.encoding)});
  put_le(out, file.frame.centre().x);
  put_le(out, file.frame.centre().y);
  put_le(out, file.frame.centre().z);
  put_le(out, file.frame.period());
  put_le(out, static_cast<std::uint32_t>(count));
  put_le(out, static_cast<std::uint32_t>(file.first_band));
  put_le(out, static_cast<std::uint32_t>(file.key.size()));
  out.append(file.key);
  for (int i = 0; i < count; ++i) {
    const int b = file.first_band + i;
    const auto& values = file.bands[static_cast<std::size_t>(i)];
    auto payload = encode_band(values, file.encoding);
    if (!payload) return make_error(payload.error().code, "band " + std::to_string(b) + ": " + payload.error().message);
    put_le(out, static_cast<std::uint32_t>(b));
    put_le(out, static_cast<std::uint32_t>(values.size()));
    put_le(out, std::uint64_t{payload->size()});
    out.append(*payload);
  }
  if (mac_key) {
    const Sha256Digest mac = hmac_sha256(*mac_key, std::as_bytes(std::span<const char>(out.data(), out.size())));
    out.append(reinterpret_cast<const char*>(mac.data()), mac.size());
  }
  const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(out.data(), out.size())));
  out.append(reinterpret_cast<const char*>(digest.data()), digest.size());
  return out;
}

Result<std::string> encode_band_file(const ModelBands& bands, BandEncoding encoding) {
  if (auto ok = check_bands(bands); !ok) return ok.error();
  return encode_band_file(BandFileView{bands.frame, {}, 0, bands.bands, encoding});
}

Result<BandFileContents> decode_band_file_contents(std::string_view bytes, std::string_view name,
                                                   const SecretKey* mac_key) {
  const std::string file(name);
  auto parse_error = [&](const std::string& what) { return make_error(ErrorCode::kParse, file + ": " + what); };
  const bool magic_ok = bytes.substr(0, kBandFileMagic.size()) == kBandFileMagic;
  if (bytes.size() >= kBandFileMagic.size() && !magic_ok) return parse_error("not a chihat band file (no CHIHATBF magic)");
  const std::uint32_t version = bytes.size() >= 12 ? load_le<std::uint32_t>(bytes.data() + 8) : kBandFileVersion;
  const std::size_t header = version == kVersion1 ? kVersion1HeaderBytes : kBandFileHeaderBytes;
  const std::size_t mac_bytes = version == kKeyedBandFileVersion ? kBandFileMacBytes : 0;
  if (bytes.size() < header + mac_bytes + kBandFileChecksumBytes) {
    return parse_error("truncated: " + std::to_string(bytes.size()) + " bytes, the header and checksum alone need " +
                       std::to_string(header + mac_bytes + kBandFileChecksumBytes));
  }
  if (version != kBandFileVersion && version != kVersion1 && version != kKeyedBandFileVersion) {
    return parse_error("format version " + std::to_string(version) + ", this build reads versions 1 to " +
                       std::to_string(kKeyedBandFileVersion));
  }
  auto encoding = encoding_of(load_le<std::uint32_t>(bytes.data() + 12));
  if (!encoding) return parse_error(encoding.error().message);
  const Vec3 centre{load_le<double>(bytes.data() + 16), load_le<double>(bytes.data() + 24),
                    load_le<double>(bytes.data() + 32)};
  const double period = load_le<double>(bytes.data() + 40);
  auto frame = ModelFrame::from(centre, period);
  if (!frame || !std::isfinite(centre.x) || !std::isfinite(centre.y) || !std::isfinite(centre.z)) {
    return parse_error("offset 16: invalid frame (centre must be finite, period positive and finite)");
  }
  const auto count = load_le<std::uint32_t>(bytes.data() + 48);
  const auto first = load_le<std::uint32_t>(bytes.data() + 52);
  if (version == kVersion1 && first != 0) return parse_error("offset 52: reserved field is not 0");
  if (first > static_cast<std::uint32_t>(kMaxSupportedBand)) {
    return parse_error("offset 52: first band " + std::to_string(first) + ", expected 0.." +
                       std::to_string(kMaxSupportedBand));
  }
  if (!valid_range(static_cast<int>(first), static_cast<int>(std::min<std::uint32_t>(count, 1u << 20)))) {
    return parse_error("offset 48: band count " + std::to_string(count) + ", expected 1.." +
                       std::to_string(kMaxSupportedBand + 1 - static_cast<int>(first)) + " from band " +
                       std::to_string(first));
  }
  const std::size_t key_bytes = version == kVersion1 ? 0 : load_le<std::uint32_t>(bytes.data() + 56);
  if (key_bytes > kMaxBandFileKeyBytes) {
    return parse_error("offset 56: key of " + std::to_string(key_bytes) + " bytes, at most " +
                       std::to_string(kMaxBandFileKeyBytes));
  }
  // The whole size is known from the header: refuse a mismatch before allocating anything.
  const std::size_t expected = header + key_bytes + bands_bytes(*encoding, static_cast<int>(first), static_cast<int>(count)) +
                               mac_bytes + kBandFileChecksumBytes;
  if (bytes.size() != expected) {
    return parse_error(std::string(bytes.size() < expected ? "truncated" : "trailing bytes") + ": " +
                       std::to_string(bytes.size()) + " bytes, " + std::to_string(count) + " " + to_string(*encoding) +
                       " bands from band " + std::to_string(first) + " need " + std::to_string(expected));
  }
  BandFileContents out{*frame, std::string(bytes.substr(header, key_bytes)), static_cast<int>(first), {}, *encoding};
  out.bands.reserve(count);
  std::size_t offset = header + key_bytes;
  for (int b = out.first_band; b < out.first_band + static_cast<int>(count); ++b) {
    const std::string where = "band " + std::to_string(b) + " header at offset " + std::to_string(offset) + ": ";
    const std::uint64_t index = load_le<std::uint32_t>(bytes.data() + offset);
    const std::uint64_t values = load_le<std::uint32_t>(bytes.data() + offset + 4);
    const auto payload_bytes = load_le<std::uint64_t>(bytes.data() + offset + 8);
    if (index != static_cast<std::uint64_t>(b)) return parse_error(where + "band index " + std::to_string(index));
    if (values != band_size(b)) {
      return parse_error(where + "value count " + std::to_string(values) + ", expected " + std::to_string(band_size(b)));
    }
    if (payload_bytes != encoded_size(*encoding, values)) {
      return parse_error(where + "payload of " + std::to_string(payload_bytes) + " bytes, expected " +
                         std::to_string(encoded_size(*encoding, values)));
    }
    offset += kBandFileBandHeaderBytes;
    auto decoded = decode_band(bytes.substr(offset, payload_bytes), *encoding, b);
    if (!decoded) return parse_error("offset " + std::to_string(offset) + ": " + decoded.error().message);
    out.bands.push_back(std::move(*decoded));
    offset += payload_bytes;
  }
  // Last, so that a damaged header gets its precise message above; corrupted values that are
  // still finite numbers are caught only here.
  const std::size_t body = bytes.size() - kBandFileChecksumBytes;
  const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(bytes.data(), body)));
  if (std::memcmp(digest.data(), bytes.data() + body, digest.size()) != 0) {
    return parse_error("checksum mismatch (SHA-1 of the first " + std::to_string(body) +
                       " bytes): the file is corrupted");
  }
  // After the SHA-1: a file that fails it is damaged, one that passes it and fails the MAC was
  // written by someone without the key (a forger recomputes a SHA-1, never a MAC).
  if (mac_key) {
    if (mac_bytes == 0) {
      return parse_error("no MAC: a version " + std::to_string(version) +
                         " file, written without a band key, and this reader requires one");
    }
    const std::size_t signed_bytes = body - kBandFileMacBytes;
    const Sha256Digest mac = hmac_sha256(*mac_key, std::as_bytes(std::span<const char>(bytes.data(), signed_bytes)));
    const auto* stored = reinterpret_cast<const std::uint8_t*>(bytes.data() + signed_bytes);
    if (!equal_in_constant_time(mac, std::span<const std::uint8_t>(stored, kBandFileMacBytes))) {
      return parse_error("MAC mismatch (HMAC-SHA-256 of the first " + std::to_string(signed_bytes) +
                         " bytes): forged, or written with another band key");
    }
  }
  return out;
}

Result<ModelBands> decode_band_file(std::string_view bytes, std::string_view name) {
  auto contents = decode_band_file_contents(bytes, name);
  if (!contents) return contents.error();
  if (contents->first_band != 0) {
    return make_error(ErrorCode::kParse, std::string(name) + ": holds bands " + std::to_string(contents->first_band) +
                                             ".." +
                                             std::to_string(contents->first_band +
                                                            static_cast<int>(contents->bands.size()) - 1) +
                                             ", a model file starts at band 0 (a coefficient-cache entry?)");
  }
  return ModelBands{contents->frame, std::move(contents->bands)};
}

Result<bool> save_bands(const ModelBands& bands, const std::filesystem::path& path, BandEncoding encoding) {
  auto bytes = encode_band_file(bands, encoding);
  if (!bytes) return make_error(bytes.error().code, path.string() + ": " + bytes.error().message);
  return write_file_atomically(path, *bytes);
}

Result<ModelBands> load_bands(const std::filesystem::path& path) {
  const std::string name = path.string();
  // The largest valid file: every band up to kMaxSupportedBand in float64 with the longest key
  // and a MAC.
  static const std::size_t largest =
      band_file_size(BandEncoding::kFloat64, kMaxBandFileKeyBytes, 0, kMaxSupportedBand + 1, true);
  // A FIFO (or device) under the file's name is neither waited on nor read (read_regular_file).
  auto bytes = read_regular_file(path, name, [&](std::uint64_t size, unsigned) -> std::optional<Error> {
    if (size <= largest) return std::nullopt;
    return make_error(ErrorCode::kLimit, name + ": " + std::to_string(size) + " bytes, larger than any band file (" +
                                             std::to_string(largest) + ")");
  });
  if (!bytes) return bytes.error();
  return decode_band_file(*bytes, name);

}

}  // namespace chihat
