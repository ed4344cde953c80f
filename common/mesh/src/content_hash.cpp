#include "chihat/mesh/content_hash.hpp"

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "chihat/base/byte_io.hpp"

namespace chihat {

namespace {

// Serialises through a fixed buffer (put_le, so the bytes are little-endian on any host) so that
// hashing a large mesh needs no mesh-sized allocation. The chunking does not change the digest.
class LittleEndianFeed {
 public:
  explicit LittleEndianFeed(Sha1& sha) : sha_(sha) { buffer_.reserve(kChunk + sizeof(std::uint64_t)); }
  ~LittleEndianFeed() { flush(); }
  LittleEndianFeed(const LittleEndianFeed&) = delete;
  LittleEndianFeed& operator=(const LittleEndianFeed&) = delete;

  template <LittleEndianValue T>
  void put(T value) {
    put_le(buffer_, value);
    if (buffer_.size() >= kChunk) flush();
  }
  void flush() {
    sha_.update(std::span<const std::byte>(buffer_));
    buffer_.clear();
  }

 private:
  static constexpr std::size_t kChunk = 1 << 16;
  Sha1& sha_;
  std::vector<std::byte> buffer_;
};

}  // namespace

std::string content_hash(const TriangleMesh& mesh) {
  Sha1 sha;
  sha.update(std::string_view("chihat-mesh-1\n"));
  {
    LittleEndianFeed feed(sha);
    feed.put(std::uint64_t{mesh.vertices.size()});
    feed.put(std::uint64_t{mesh.triangles.size()});
    for (const Vec3& v : mesh.vertices) {
      feed.put(v.x);
      feed.put(v.y);
      feed.put(v.z);
    }
    for (const Triangle& t : mesh.triangles) {
      feed.put(std::uint32_t{t[0]});
      feed.put(std::uint32_t{t[1]});
      feed.put(std::uint32_t{t[2]});
    }
  }
  return to_hex(sha.finish());
}

}  // namespace chihat
