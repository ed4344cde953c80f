#pragma once
// Private to chihat::store: the coefficient cache's band file, one band of one model key (layout
// in coefficient_cache.hpp: magic "CHIHATCB", version, band, count, key, SHA-1, values), and the
// names of band files and of their temporaries in the cache directory.
// Thread safety: pure functions. Complexity: O(file size).

#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/store/coefficient_cache.hpp"

namespace chihat::store_detail {

inline constexpr std::string_view kFileSuffix = ".chb";
inline constexpr std::string_view kTempSuffix = ".tmp";

// "<digest>-<band>.chb".
std::string file_name(const std::string& digest, int band);
// The size of the file of a key of key_length bytes holding `count` values.
std::size_t file_bytes(std::size_t key_length, std::size_t count);
// The file's bytes for (key_text, values).
std::vector<std::byte> encode(const std::string& key_text, const BandValues& v);
// nullopt and a reason when the bytes are not exactly the file of (key_text, band).
std::optional<BandValues> decode(std::span<const std::byte> in, const std::string& key_text, int band,
                                 std::string& reason);
// read(2) into `bytes` until it is full or the file ends (then `bytes` shrinks to what was read);
// false with errno set on failure.
bool read_all(int fd, std::vector<std::byte>& bytes);

}  // namespace chihat::store_detail
