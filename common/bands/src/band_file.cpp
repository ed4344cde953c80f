#include "chihat/bands/band_file.hpp"

#include <bit>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <system_error>

#include "chihat/base/atomic_file.hpp"
#include "chihat/base/byte_io.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/content_hash.hpp"

namespace chihat {

namespace {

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



// Bytes of a file holding bands 0..count−1: O(count²) through cumulative_size, not a sum of
// band_size calls (O(count³) for the largest files).
std::size_t file_size_for(BandEncoding encoding, int count) {
  const std::size_t per_value = encoded_size(encoding, 1) - encoded_size(encoding, 0);
  const auto bands = static_cast<std::size_t>(count);
  return kBandFileHeaderBytes + kBandFileChecksumBytes + bands * (kBandFileBandHeaderBytes + encoded_size(encoding, 0)) +
         per_value * cumulative_size(count - 1);
}

}  // namespace

Result<std::string> encode_band_file(const ModelBands& bands, BandEncoding encoding) {
  if (auto ok = check_bands(bands); !ok) return ok.error();
  std::string out;
  std::size_t total = kBandFileHeaderBytes + kBandFileChecksumBytes;
  for (int b = 0; b < bands.band_count(); ++b) {
    total += kBandFileBandHeaderBytes + encoded_size(encoding, band_size(b));
  }
  out.reserve(total);
  out.append(kBandFileMagic);
  put_le(out, std::uint32_t{kBandFileVersion});
  put_le(out, std::uint32_t{file_code(encoding)});
  put_le(out, bands.frame.centre().x);
  put_le(out, bands.frame.centre().y);
  put_le(out, bands.frame.centre().z);
  put_le(out, bands.frame.period());
  put_le(out, static_cast<std::uint32_t>(bands.band_count()));
  put_le(out, std::uint32_t{0});
  for (int b = 0; b < bands.band_count(); ++b) {
    const auto& values = bands.bands[static_cast<std::size_t>(b)];
    auto payload = encode_band(values, encoding);
    if (!payload) return make_error(payload.error().code, "band " + std::to_string(b) + ": " + payload.error().message);
    put_le(out, static_cast<std::uint32_t>(b));
    put_le(out, static_cast<std::uint32_t>(values.size()));
    put_le(out, std::uint64_t{payload->size()});
    out.append(*payload);
  }
  const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(out.data(), out.size())));
  out.append(reinterpret_cast<const char*>(digest.data()), digest.size());
  return out;
}

Result<ModelBands> decode_band_file(std::string_view bytes, std::string_view name) {
  const std::string file(name);
  auto parse_error = [&](const std::string& what) { return make_error(ErrorCode::kParse, file + ": " + what); };
  if (bytes.size() < kBandFileHeaderBytes + kBandFileChecksumBytes) {
    if (bytes.size() >= kBandFileMagic.size() && bytes.substr(0, kBandFileMagic.size()) != kBandFileMagic) {
      return parse_error("not a chihat band file (no CHIHATBF magic)");
    }
    return parse_error("truncated: " + std::to_string(bytes.size()) + " bytes, the header and checksum alone need " +
                       std::to_string(kBandFileHeaderBytes + kBandFileChecksumBytes));
  }
  if (bytes.substr(0, kBandFileMagic.size()) != kBandFileMagic) {
    return parse_error("not a chihat band file (no CHIHATBF magic)");
  }
  const auto version = load_le<std::uint32_t>(bytes.data() + 8);
  if (version != kBandFileVersion) {
    return parse_error("format version " + std::to_string(version) + ", this build reads version " +
                       std::to_string(kBandFileVersion));
  }
  const auto code = load_le<std::uint32_t>(bytes.data() + 12);
  if (code > 2) return parse_error("offset 12: unknown encoding " + std::to_string(code));
  const BandEncoding encoding = code == 0 ? BandEncoding::kFloat64
                                          : (code == 1 ? BandEncoding::kFloat32 : BandEncoding::kQuantized16);
  const Vec3 centre{load_le<double>(bytes.data() + 16), load_le<double>(bytes.data() + 24),
                    load_le<double>(bytes.data() + 32)};
  const double period = load_le<double>(bytes.data() + 40);
  auto frame = ModelFrame::from(centre, period);
  if (!frame || !std::isfinite(centre.x) || !std::isfinite(centre.y) || !std::isfinite(centre.z)) {
    return parse_error("offset 16: invalid frame (centre must be finite, period positive and finite)");
  }
  const auto count = load_le<std::uint32_t>(bytes.data() + 48);
  if (count == 0 || count > static_cast<std::uint32_t>(kMaxSupportedBand) + 1) {
    return parse_error("offset 48: band count " + std::to_string(count) + ", expected 1.." +
                       std::to_string(kMaxSupportedBand + 1));
  }
  if (load_le<std::uint32_t>(bytes.data() + 52) != 0) return parse_error("offset 52: reserved field is not 0");
  // The whole size is known from the header: refuse a mismatch before allocating anything.
  const std::size_t expected = file_size_for(encoding, static_cast<int>(count));
  if (bytes.size() != expected) {
    return parse_error(std::string(bytes.size() < expected ? "truncated" : "trailing bytes") + ": " +
                       std::to_string(bytes.size()) + " bytes, " + std::to_string(count) + " " + to_string(encoding) +
                       " bands need " + std::to_string(expected));
  }
  ModelBands out{*frame, {}};
  out.bands.reserve(count);
  std::size_t offset = kBandFileHeaderBytes;
  for (int b = 0; b < static_cast<int>(count); ++b) {
    const std::string where = "band " + std::to_string(b) + " header at offset " + std::to_string(offset) + ": ";
    const std::uint64_t index = load_le<std::uint32_t>(bytes.data() + offset);
    const std::uint64_t values = load_le<std::uint32_t>(bytes.data() + offset + 4);
    const auto payload_bytes = load_le<std::uint64_t>(bytes.data() + offset + 8);
    if (index != static_cast<std::uint64_t>(b)) return parse_error(where + "band index " + std::to_string(index));
    if (values != band_size(b)) {
      return parse_error(where + "value count " + std::to_string(values) + ", expected " + std::to_string(band_size(b)));
    }
    if (payload_bytes != encoded_size(encoding, values)) {
      return parse_error(where + "payload of " + std::to_string(payload_bytes) + " bytes, expected " +
                         std::to_string(encoded_size(encoding, values)));
    }
    offset += kBandFileBandHeaderBytes;
    auto decoded = decode_band(bytes.substr(offset, payload_bytes), encoding, b);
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
  return out;
}

Result<bool> save_bands(const ModelBands& bands, const std::filesystem::path& path, BandEncoding encoding) {
  auto bytes = encode_band_file(bands, encoding);
  if (!bytes) return make_error(bytes.error().code, path.string() + ": " + bytes.error().message);
  return write_file_atomically(path, *bytes);
}

Result<ModelBands> load_bands(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return make_error(ErrorCode::kIo, name + ": cannot read: " + ec.message());
  // The largest valid file: every band up to kMaxSupportedBand in float64.
  static const std::size_t largest = file_size_for(BandEncoding::kFloat64, kMaxSupportedBand + 1);
  if (size > largest) {
    return make_error(ErrorCode::kLimit, name + ": " + std::to_string(size) + " bytes, larger than any band file (" +
                                             std::to_string(largest) + ")");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return make_error(ErrorCode::kIo, name + ": cannot open");
  std::string bytes(static_cast<std::size_t>(size), '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (static_cast<std::size_t>(in.gcount()) != bytes.size()) return make_error(ErrorCode::kIo, name + ": read error");
  return decode_band_file(bytes, name);
}

}  // namespace chihat
