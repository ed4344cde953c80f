#include "chihat/base/hmac.hpp"

#include "chihat/base/regular_file.hpp"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace chihat {

SecretKey::~SecretKey() {
  // OPENSSL_cleanse, not memset: a store the compiler may not drop as dead.
  if (!bytes_.empty()) OPENSSL_cleanse(bytes_.data(), bytes_.size());
}

Sha256Digest hmac_sha256(std::span<const std::uint8_t> key, std::span<const std::byte> message) {
  Sha256Digest out{};
  unsigned int length = 0;
  // The one-shot HMAC() (not deprecated in OpenSSL 3); a null key pointer with length 0 is
  // what OpenSSL takes for the empty key.
  static const unsigned char kEmpty = 0;
  const unsigned char* k = key.empty() ? &kEmpty : key.data();
  const unsigned char* d = message.empty() ? &kEmpty : reinterpret_cast<const unsigned char*>(message.data());
  if (HMAC(EVP_sha256(), k, static_cast<int>(key.size()), d, message.size(), out.data(), &length) == nullptr ||
      length != out.size()) {
    // Only an OpenSSL without SHA-256 (a broken install) gets here: no MAC must ever verify then.
    std::fprintf(stderr, "chihat: HMAC-SHA-256 unavailable in this OpenSSL\n");
    std::abort();
  }
  return out;
}

Sha256Digest hmac_sha256(const SecretKey& key, std::span<const std::byte> message) {
  return hmac_sha256(key.bytes(), message);
}

bool equal_in_constant_time(std::span<const std::uint8_t> a, std::span<const std::uint8_t> b) {
  return a.size() == b.size() && (a.empty() || CRYPTO_memcmp(a.data(), b.data(), a.size()) == 0);
}

Result<SecretKey> read_secret_key_file(const std::filesystem::path& path, std::string_view what) {
  const std::string name = std::string(what) + " " + path.string();
  // A FIFO under the name must not block start-up: read_regular_file refuses it as not regular.
  auto read = read_regular_file(path, name, [&](std::uint64_t size, unsigned mode) -> std::optional<Error> {
    if ((mode & 077) != 0) {
      char text[16];
      std::snprintf(text, sizeof text, "%04o", mode & 07777u);
      return make_error(ErrorCode::kInvalidArgument, name + ": mode " + text +
                                                         ": readable or writable by group or others; a secret must be "
                                                         "the owner's alone (chmod 600 " + path.string() + ")");
    }
    if (size > kMaxSecretKeyBytes) {
      return make_error(ErrorCode::kInvalidArgument, name + ": " + std::to_string(size) + " bytes, at most " +
                                                         std::to_string(kMaxSecretKeyBytes));
    }
    return std::nullopt;
  });
  if (!read) return read.error();
  std::vector<std::uint8_t> bytes(read->begin(), read->end());
  OPENSSL_cleanse(read->data(), read->size());
  const std::size_t done = bytes.size();
  SecretKey key(std::move(bytes));
  if (done < kMinSecretKeyBytes) {
    return make_error(ErrorCode::kInvalidArgument,
                      name + ": " + std::to_string(done) + " bytes, a key needs at least " +
                          std::to_string(kMinSecretKeyBytes) + " random bytes (head -c 32 /dev/urandom > " +
                          path.string() + "; chmod 600 " + path.string() + ")");
  }
  return key;
}

}  // namespace chihat
