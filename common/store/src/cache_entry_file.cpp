#include "cache_entry_file.hpp"

#include <unistd.h>

#include <cerrno>
#include <span>

#include "chihat/bands/band_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/base/byte_io.hpp"

namespace chihat::store_detail {
namespace {

// The magic of the entries written before they became band files (same names, same directory).
constexpr std::string_view kRetiredMagic = "CHIHATCB";

}  // namespace

std::string file_name(const std::string& digest, int band) {
  return digest + "-" + std::to_string(band) + std::string(kFileSuffix);
}

std::size_t file_bytes(std::size_t key_length, int band, bool with_mac) {
  return band_file_size(BandEncoding::kFloat64, key_length, band, 1, with_mac);
}

Result<std::string> encode(const ModelKey& key, const std::string& key_text, const BandValues& v,
                           const SecretKey* mac_key) {
  auto frame = ModelFrame::from(key.centre, key.period);
  if (!frame) return frame.error();
  return encode_band_file(BandFileView{*frame, key_text, v.band, std::span(&v.values, 1), BandEncoding::kFloat64},
                          mac_key);
}

std::optional<BandValues> decode(std::string_view in, const ModelKey& key, const std::string& key_text, int band,
                                 const SecretKey* mac_key, EntryProblem& problem, std::string& reason) {
  problem = EntryProblem::kDamaged;
  if (in.starts_with(kRetiredMagic)) {
    problem = EntryProblem::kRetiredLayout;
    reason = "an entry in the retired CHIHATCB layout";
    return std::nullopt;
  }
  // The size alone tells a truncated or extended file; the band file's own message says the same
  // at more length, so this one stays short.
  // The layout the file says it has (a keyed one is a MAC longer); whether that layout is
  // acceptable to this reader is the band file's decision below.
  const bool keyed_layout = in.size() >= 12 && load_le<std::uint32_t>(in.data() + 8) == kKeyedBandFileVersion;
  if (const std::size_t expected = file_bytes(key_text.size(), band, keyed_layout); in.size() != expected) {
    reason = "size " + std::to_string(in.size()) + " bytes, expected " + std::to_string(expected) +
             " (truncated or damaged)";
    return std::nullopt;
  }
  auto file = decode_band_file_contents(in, "entry", mac_key);
  if (!file) {
    reason = file.error().message.substr(std::string_view("entry: ").size());
    return std::nullopt;
  }
  // The checksum covers the header, so these differ only for a file written for another key
  // (a digest collision, a hand-copied file) or forged.
  if (file->key != key_text) {
    reason = "key does not match";
    return std::nullopt;
  }
  if (file->first_band != band || file->bands.size() != 1 || file->encoding != BandEncoding::kFloat64) {
    reason = "holds band " + std::to_string(file->first_band) + " in " + to_string(file->encoding) + ", expected band " +
             std::to_string(band) + " in float64";
    return std::nullopt;
  }
  if (file->frame.centre() != key.centre || file->frame.period() != key.period) {
    reason = "frame does not match the key";
    return std::nullopt;
  }
  return BandValues{band, std::move(file->bands.front())};
}

bool read_all(int fd, std::string& bytes) {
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
