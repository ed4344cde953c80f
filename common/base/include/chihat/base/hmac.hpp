#pragma once
// Keyed MACs: HMAC-SHA-256 (RFC 2104 over FIPS 180-4 SHA-256, as RFC 4231 tests it), and the
// secret keys they take, read from a file only its owner may read. Used to authenticate band
// files written to a store others can write (a cache directory, a Redis shared by replicas):
// docs/RELIABILITY.md, "Keyed band files". The HMAC is OpenSSL's libcrypto (libssl-dev), so this
// project carries no hand-written cryptography; it stays out of this header.
//
// Ownership: SecretKey owns its bytes and zeroes them when destroyed; it is never printed.
// Thread safety: SecretKey is immutable after construction (share it by const reference or
// shared_ptr); the free functions share no state. Complexity: O(bytes).

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string_view>
#include <utility>
#include <vector>

#include "chihat/base/result.hpp"

namespace chihat {

using Sha256Digest = std::array<std::uint8_t, 32>;

// A MAC key. Keys shorter than kMinSecretKeyBytes are refused by read_secret_key_file (HMAC-SHA-256
// takes any length; 32 random bytes give its full 256-bit strength).
inline constexpr std::size_t kMinSecretKeyBytes = 32;
inline constexpr std::size_t kMaxSecretKeyBytes = 4096;

class SecretKey {
 public:
  explicit SecretKey(std::vector<std::uint8_t> bytes) : bytes_(std::move(bytes)) {}
  ~SecretKey();
  SecretKey(const SecretKey&) = default;
  SecretKey& operator=(const SecretKey&) = default;
  std::span<const std::uint8_t> bytes() const { return bytes_; }

 private:
  std::vector<std::uint8_t> bytes_;
};

// HMAC-SHA-256 of `message` under `key`.
Sha256Digest hmac_sha256(const SecretKey& key, std::span<const std::byte> message);
Sha256Digest hmac_sha256(std::span<const std::uint8_t> key, std::span<const std::byte> message);
// a == b in time that depends on the length only (MAC comparisons).
bool equal_in_constant_time(std::span<const std::uint8_t> a, std::span<const std::uint8_t> b);

// The whole file, byte for byte (a trailing newline is part of the key), as a key. `what` names
// the key in errors ("band key file"). Errors, each naming the file: kIo when it cannot be opened
// or read, or is not a regular file; kInvalidArgument when group or others have any permission on
// it ("mode 0644: readable or writable by group or others; chmod 600 FILE"), when it holds fewer
// than kMinSecretKeyBytes bytes or more than kMaxSecretKeyBytes. The mode is checked on the file
// opened (fstat), not on the path.
Result<SecretKey> read_secret_key_file(const std::filesystem::path& path, std::string_view what = "key file");

}  // namespace chihat
