// HMAC-SHA-256 (chihat/base/hmac.hpp) against the RFC 4231 test vectors, and the checks on secret
// key files (missing, not regular, open to group or others, too short, too long).
#include "chihat/base/hmac.hpp"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>
#include <string>
#include <vector>

#include "chihat/base/sha1.hpp"
#include "support/temp_dir.hpp"

namespace chihat {
namespace {

std::vector<std::uint8_t> repeated(std::uint8_t byte, std::size_t n) { return std::vector<std::uint8_t>(n, byte); }
std::vector<std::uint8_t> bytes_of(std::string_view s) { return {s.begin(), s.end()}; }

std::string hmac_hex(const std::vector<std::uint8_t>& key, const std::vector<std::uint8_t>& data) {
  const Sha256Digest mac = hmac_sha256(key, std::as_bytes(std::span(data)));
  return to_hex(mac);
}

// RFC 4231 section 4, test cases 1-4, 6 and 7 in full; case 5 is truncated to 128 bits there.
TEST(Hmac, Rfc4231TestVectors) {
  EXPECT_EQ(hmac_hex(repeated(0x0b, 20), bytes_of("Hi There")),
            "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7");
  EXPECT_EQ(hmac_hex(bytes_of("Jefe"), bytes_of("what do ya want for nothing?")),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
  EXPECT_EQ(hmac_hex(repeated(0xaa, 20), repeated(0xdd, 50)),
            "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe");
  std::vector<std::uint8_t> key4;
  for (std::uint8_t b = 1; b <= 25; ++b) key4.push_back(b);
  EXPECT_EQ(hmac_hex(key4, repeated(0xcd, 50)), "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b");
  EXPECT_EQ(hmac_hex(repeated(0x0c, 20), bytes_of("Test With Truncation")).substr(0, 32),
            "a3b6167473100ee06e0c796c2955552b");
  EXPECT_EQ(hmac_hex(repeated(0xaa, 131), bytes_of("Test Using Larger Than Block-Size Key - Hash Key First")),
            "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
  EXPECT_EQ(hmac_hex(repeated(0xaa, 131),
                     bytes_of("This is a test using a larger than block-size key and a larger than block-size data. "
                              "The key needs to be hashed before being used by the HMAC algorithm.")),
            "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2");
  // The SecretKey overload is the same function.
  const std::vector<std::uint8_t> message = bytes_of("what do ya want for nothing?");
  EXPECT_EQ(to_hex(hmac_sha256(SecretKey(bytes_of("Jefe")), std::as_bytes(std::span(message)))),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
}

TEST(Hmac, ConstantTimeEqualityComparesLengthAndEveryByte) {
  const std::vector<std::uint8_t> a = {1, 2, 3}, b = {1, 2, 3}, c = {1, 2, 4}, d = {1, 2};
  EXPECT_TRUE(equal_in_constant_time(a, b));
  EXPECT_FALSE(equal_in_constant_time(a, c));
  EXPECT_FALSE(equal_in_constant_time(a, d));
  EXPECT_TRUE(equal_in_constant_time({}, {}));
}

void write_key(const std::filesystem::path& path, std::size_t bytes, mode_t mode) {
  std::ofstream(path, std::ios::binary) << std::string(bytes, '\x5c');
  ASSERT_EQ(::chmod(path.c_str(), mode), 0);
}

TEST(SecretKeyFile, GoodFileIsReadByteForByte) {
  test::TempDir dir;
  const auto path = dir.path() / "band.key";
  write_key(path, 33, 0600);
  auto key = read_secret_key_file(path, "band key file");
  ASSERT_TRUE(key) << key.error().message;
  EXPECT_EQ(key->bytes().size(), 33u);
  EXPECT_EQ(key->bytes()[32], 0x5c);
  write_key(path, 32, 0400);
  EXPECT_TRUE(read_secret_key_file(path, "band key file")) << "read-only for the owner is fine";
}

TEST(SecretKeyFile, EachProblemIsNamedPrecisely) {
  test::TempDir dir;
  const auto missing = dir.path() / "missing.key";
  auto r = read_secret_key_file(missing, "--band-key-file");
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().code, ErrorCode::kIo);
  EXPECT_EQ(r.error().message, "--band-key-file " + missing.string() + ": cannot open: No such file or directory");

  const auto open = dir.path() / "open.key";
  write_key(open, 64, 0644);
  r = read_secret_key_file(open, "--band-key-file");
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
  EXPECT_EQ(r.error().message, "--band-key-file " + open.string() +
                                   ": mode 0644: readable or writable by group or others; a secret must be the "
                                   "owner's alone (chmod 600 " + open.string() + ")");
  write_key(open, 64, 0620);  // group-writable only: someone else could set the key
  EXPECT_FALSE(read_secret_key_file(open, "--band-key-file"));

  const auto short_key = dir.path() / "short.key";
  write_key(short_key, 31, 0600);
  r = read_secret_key_file(short_key, "--band-key-file");
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().message, "--band-key-file " + short_key.string() +
                                   ": 31 bytes, a key needs at least 32 random bytes (head -c 32 /dev/urandom > " +
                                   short_key.string() + "; chmod 600 " + short_key.string() + ")");

  const auto long_key = dir.path() / "long.key";
  write_key(long_key, kMaxSecretKeyBytes + 1, 0600);
  r = read_secret_key_file(long_key, "--band-key-file");
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().message, "--band-key-file " + long_key.string() + ": 4097 bytes, at most 4096");

  r = read_secret_key_file(dir.path(), "--band-key-file");
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().message, "--band-key-file " + dir.path().string() + ": not a regular file");
}

}  // namespace
}  // namespace chihat
