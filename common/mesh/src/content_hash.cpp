#include "chihat/mesh/content_hash.hpp"

#include <bit>
#include <vector>

namespace chihat {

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
