#include "cache_entry_file.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>

#include "chihat/bands/bands.hpp"
#include "chihat/base/byte_io.hpp"
#include "chihat/base/sha1.hpp"

namespace chihat::store_detail {
namespace {

constexpr char kMagic[8] = {'C', 'H', 'I', 'H', 'A', 'T', 'C', 'B'};
constexpr std::size_t kFixedHeaderBytes = 8 + 4 + 4 + 8 + 4;
constexpr std::size_t kDigestBytes = 20;
constexpr std::size_t kValueBytes = 16;

}  // namespace

std::string file_name(const std::string& digest, int band) {
  return digest + "-" + std::to_string(band) + std::string(kFileSuffix);
}

std::size_t file_bytes(std::size_t key_length, std::size_t count) {
  return kFixedHeaderBytes + key_length + kDigestBytes + kValueBytes * count;
}

std::vector<std::byte> encode(const std::string& key_text, const BandValues& v) {
  std::vector<std::byte> out;
  out.reserve(file_bytes(key_text.size(), v.values.size()));
  const auto put_text = [&](std::string_view s) {
    const std::size_t at = out.size();
    out.resize(at + s.size());
    if (!s.empty()) std::memcpy(out.data() + at, s.data(), s.size());
  };
  put_text(std::string_view(kMagic, sizeof kMagic));
  put_le(out, std::uint32_t{kCoefficientCacheFormatVersion});
  put_le(out, static_cast<std::uint32_t>(v.band));
  put_le(out, std::uint64_t{v.values.size()});
  put_le(out, static_cast<std::uint32_t>(key_text.size()));
  put_text(key_text);
  const std::size_t digest_at = out.size();
  out.resize(out.size() + kDigestBytes);
  for (const std::complex<double>& c : v.values) {
    put_le(out, c.real());
    put_le(out, c.imag());
  }
  // The checksum covers the header too, so a damaged count or band is caught even when the
  // damage happens to keep the file size plausible.
  Sha1 sha;
  sha.update(std::span<const std::byte>(out.data(), digest_at));
  sha.update(std::span<const std::byte>(out.data() + digest_at + kDigestBytes, out.size() - digest_at - kDigestBytes));
  const Sha1Digest digest = sha.finish();
  std::memcpy(out.data() + digest_at, digest.data(), kDigestBytes);
  return out;
}

std::optional<BandValues> decode(std::span<const std::byte> in, const std::string& key_text, int band,
                                 std::string& reason) {
  const std::size_t count = band_size(band);
  const std::size_t expected = file_bytes(key_text.size(), count);
  if (in.size() != expected) {
    reason = "size " + std::to_string(in.size()) + " bytes, expected " + std::to_string(expected) +
             " (truncated or damaged)";
    return std::nullopt;
  }
  // The size check above makes every read below in bounds.
  std::size_t pos = 0;
  const auto text = [&](std::size_t n) {
    const std::string_view s(reinterpret_cast<const char*>(in.data() + pos), n);
    pos += n;
    return s;
  };
  const auto next = [&]<class T>(T) {
    const T v = load_le<T>(in.data() + pos);
    pos += sizeof(T);
    return v;
  };
  if (text(sizeof kMagic) != std::string_view(kMagic, sizeof kMagic)) {
    reason = "bad magic";
    return std::nullopt;
  }
  if (const std::uint32_t version = next(std::uint32_t{}); version != kCoefficientCacheFormatVersion) {
    reason = "format version " + std::to_string(version) + ", expected " +
             std::to_string(kCoefficientCacheFormatVersion);
    return std::nullopt;
  }
  if (const std::uint32_t b = next(std::uint32_t{}); b != static_cast<std::uint32_t>(band)) {
    reason = "band " + std::to_string(b) + ", expected " + std::to_string(band);
    return std::nullopt;
  }
  if (const std::uint64_t n = next(std::uint64_t{}); n != count) {
    reason = "count " + std::to_string(n) + ", expected " + std::to_string(count);
    return std::nullopt;
  }
  if (const std::uint32_t n = next(std::uint32_t{}); n != key_text.size() || text(n) != key_text) {
    reason = "key does not match";
    return std::nullopt;
  }
  const std::size_t digest_at = pos;
  Sha1 sha;
  sha.update(in.subspan(0, digest_at));
  sha.update(in.subspan(digest_at + kDigestBytes));
  const Sha1Digest digest = sha.finish();
  if (std::memcmp(digest.data(), in.data() + digest_at, kDigestBytes) != 0) {
    reason = "checksum mismatch";
    return std::nullopt;
  }
  pos += kDigestBytes;
  BandValues v;
  v.band = band;
  v.values.resize(count);
  for (std::complex<double>& c : v.values) {
    const double re = next(double{});
    const double im = next(double{});
    c = {re, im};
  }
  return v;
}

bool read_all(int fd, std::vector<std::byte>& bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    if (n == 0) {
      bytes.resize(done);  // shrank since fstat: reported as a size mismatch
      return true;
    }
    done += static_cast<std::size_t>(n);
  }
  return true;
}

}  // namespace chihat::store_detail
