#pragma once
// Private to chihat::store: the coefficient cache's entries on disk, each a band file
// (band_file.hpp) of one band of one model key, float64, keyed by the ModelKey text (and with a
// MAC when the cache has a band key); and the
// names of entries and of their temporaries in the cache directory.
// Thread safety: pure functions. Complexity: O(file size).

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/base/hmac.hpp"
#include "chihat/base/result.hpp"
#include "chihat/store/coefficient_cache.hpp"

namespace chihat::store_detail {

inline constexpr std::string_view kFileSuffix = ".chb";
inline constexpr std::string_view kTempSuffix = ".tmp";

// "<digest>-<band>.chb".
std::string file_name(const std::string& digest, int band);
// The size of the entry of a key of key_length bytes holding band `band` (`with_mac`: a keyed
// entry, band file version 3).
std::size_t file_bytes(std::size_t key_length, int band, bool with_mac);
// The entry's bytes for (key, values), with a MAC under `mac_key` when given; kInvalidArgument
// for a key without a valid frame or values the band file refuses (wrong count, non-finite).
Result<std::string> encode(const ModelKey& key, const std::string& key_text, const BandValues& v,
                           const SecretKey* mac_key);
// Why decode refused a file: damaged (or forged), or an entry in the retired "CHIHATCB" layout
// that caches wrote before their entries became band files.
enum class EntryProblem { kDamaged, kRetiredLayout };
// nullopt, the problem and a reason when the bytes are not exactly the entry of (key, band) —
// with `mac_key`, an entry whose MAC verifies under it (a missing or wrong MAC is kDamaged).
std::optional<BandValues> decode(std::string_view in, const ModelKey& key, const std::string& key_text, int band,
                                 const SecretKey* mac_key, EntryProblem& problem, std::string& reason);
// read(2) into `bytes` until it is full or the file ends (then `bytes` shrinks to what was read);
// false with errno set on failure.
bool read_all(int fd, std::string& bytes);

}  // namespace chihat::store_detail
