#include "chihat/base/hmac.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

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
  // O_NONBLOCK: a FIFO under the name must not block start-up; it is refused as not regular.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) return make_error(ErrorCode::kIo, name + ": cannot open: " + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) return make_error(ErrorCode::kIo, name + ": cannot read: " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) return make_error(ErrorCode::kIo, name + ": not a regular file");
  if ((st.st_mode & 077) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    return make_error(ErrorCode::kInvalidArgument, name + ": mode " + mode +
                                                       ": readable or writable by group or others; a secret must be "
                                                       "the owner's alone (chmod 600 " + path.string() + ")");
  }
  const auto size = static_cast<std::uint64_t>(st.st_size);
  if (size > kMaxSecretKeyBytes) {
    return make_error(ErrorCode::kInvalidArgument, name + ": " + std::to_string(size) + " bytes, at most " +
                                                       std::to_string(kMaxSecretKeyBytes));
  }
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return make_error(ErrorCode::kIo, name + ": cannot read: " + std::strerror(errno));
    if (n == 0) break;
    done += static_cast<std::size_t>(n);
  }
  bytes.resize(done);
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
