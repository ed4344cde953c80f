#include "chihat/common/content_hash.hpp"

#include <bit>
#include <boost/uuid/detail/sha1.hpp>
#include <vector>

namespace chihat {

// Pimpl so that Boost stays out of the public header (and its API, which changed its digest type
// in later Boost releases, is used in this one file only).
struct Sha1::Engine {
  boost::uuids::detail::sha1 sha;
};

Sha1::Sha1() : engine_(std::make_unique<Engine>()) {}
Sha1::~Sha1() = default;
Sha1::Sha1(const Sha1& other) : engine_(std::make_unique<Engine>(*other.engine_)) {}
Sha1& Sha1::operator=(const Sha1& other) {
  if (this != &other) *engine_ = *other.engine_;
  return *this;
}

void Sha1::update(std::span<const std::byte> bytes) {
  if (!bytes.empty()) engine_->sha.process_bytes(bytes.data(), bytes.size());
}

void Sha1::update(std::string_view bytes) {
  if (!bytes.empty()) engine_->sha.process_bytes(bytes.data(), bytes.size());
}

Sha1Digest Sha1::finish() {
  boost::uuids::detail::sha1::digest_type words;
  engine_->sha.get_digest(words);
  engine_->sha.reset();
  Sha1Digest out{};
  // Boost 1.81 returns the five 32-bit state words; the standard digest is their big-endian bytes.
  for (int i = 0; i < 5; ++i) {
    for (int j = 0; j < 4; ++j) out[4 * i + j] = static_cast<std::uint8_t>(words[i] >> (24 - 8 * j));
  }
  return out;
}

std::string to_hex(std::span<const std::uint8_t> bytes) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string s;
  s.reserve(2 * bytes.size());
  for (std::uint8_t b : bytes) {
    s.push_back(kDigits[b >> 4]);
    s.push_back(kDigits[b & 15]);
  }
  return s;
}

Sha1Digest sha1(std::span<const std::byte> bytes) {
  Sha1 h;
  h.update(bytes);
  return h.finish();
}

std::string sha1_hex(std::string_view bytes) {
  Sha1 h;
  h.update(bytes);
  return to_hex(h.finish());
}

namespace {

// Serialises into a fixed buffer so hashing a large mesh needs no mesh-sized allocation.
class LittleEndianFeed {
 public:
  explicit LittleEndianFeed(Sha1& sha) : sha_(sha) { buffer_.reserve(kChunk); }
  ~LittleEndianFeed() { flush(); }
  LittleEndianFeed(const LittleEndianFeed&) = delete;
  LittleEndianFeed& operator=(const LittleEndianFeed&) = delete;

  void u32(std::uint32_t v) {
    for (int i = 0; i < 4; ++i) put(static_cast<std::byte>(v >> (8 * i)));
  }
  void u64(std::uint64_t v) {
    for (int i = 0; i < 8; ++i) put(static_cast<std::byte>(v >> (8 * i)));
  }
  void f64(double v) { u64(std::bit_cast<std::uint64_t>(v)); }
  void flush() {
    sha_.update(std::span<const std::byte>(buffer_));
    buffer_.clear();
  }

 private:
  static constexpr std::size_t kChunk = 1 << 16;
  void put(std::byte b) {
    buffer_.push_back(b);
    if (buffer_.size() == kChunk) flush();
  }
  Sha1& sha_;
  std::vector<std::byte> buffer_;
};

}  // namespace

std::string content_hash(const TriangleMesh& mesh) {
  Sha1 sha;
  sha.update(std::string_view("chihat-mesh-1\n"));
  {
    LittleEndianFeed feed(sha);
    feed.u64(mesh.vertices.size());
    feed.u64(mesh.triangles.size());
    for (const Vec3& v : mesh.vertices) {
      feed.f64(v.x);
      feed.f64(v.y);
      feed.f64(v.z);
    }
    for (const Triangle& t : mesh.triangles) {
      feed.u32(t[0]);
      feed.u32(t[1]);
      feed.u32(t[2]);
    }
  }
  return to_hex(sha.finish());
}

}  // namespace chihat
