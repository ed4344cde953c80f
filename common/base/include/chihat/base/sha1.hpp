#pragma once
// SHA-1 (FIPS 180-4) of byte strings, and lower-case hex. Used in cache keys and checksums, where
// a collision-resistant digest of the exact content is wanted; not for security decisions. The
// SHA-1 engine is Boost's header-only boost/uuid/detail/sha1.hpp (libboost1.81-dev), wrapped
// here so no Boost type appears in this header.
//
// Thread safety: Sha1 is a plain value (one per thread); the free functions share no state.
// Complexity: O(bytes hashed).

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>

namespace chihat {


using Sha1Digest = std::array<std::uint8_t, 20>;

// Incremental SHA-1.
class Sha1 {
 public:
  Sha1();
  ~Sha1();
  Sha1(const Sha1&);
  Sha1& operator=(const Sha1&);

  void update(std::span<const std::byte> bytes);
  void update(std::string_view bytes);
  // The digest of everything passed to update; the object is reset afterwards.
  Sha1Digest finish();

 private:
  struct Engine;
  std::unique_ptr<Engine> engine_;
};

std::string to_hex(std::span<const std::uint8_t> bytes);
Sha1Digest sha1(std::span<const std::byte> bytes);
std::string sha1_hex(std::string_view bytes);

}  // namespace chihat
