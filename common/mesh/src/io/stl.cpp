// STL reader, binary (80-byte header, u32 count, 50-byte records of little-endian float32) and
// ASCII ("solid ... facet normal ... outer loop vertex ... endloop endfacet ... endsolid").
// STL stores every triangle corner separately; corners with equal coordinates become one vertex.
#include <algorithm>
#include <bit>
#include <chrono>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "chihat/base/byte_io.hpp"
#include "formats.hpp"

namespace chihat::mesh_io_detail {
namespace {

// Merges vertices with equal coordinates. Equality is bitwise after mapping -0 to +0, i.e.
// ordinary == on finite doubles. Open addressing keeps it to one flat allocation. The hash is
// seeded per welder (time and address) so that uploaded coordinates cannot be crafted to collide;
// the vertex order does not depend on it.
class VertexWelder {
 public:
  explicit VertexWelder(std::vector<Vec3>& vertices)
      : vertices_(vertices),
        seed_(static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count()) ^
              static_cast<std::uint64_t>(reinterpret_cast<std::uintptr_t>(this))) {
    rehash(1024);
  }

  void reserve(std::size_t expected_unique) {
    std::size_t capacity = 1024;
    while (capacity < 2 * expected_unique) capacity *= 2;
    if (capacity > slots_.size()) rehash(capacity);
  }

  std::uint32_t index_of(Vec3 v) {
    v = {v.x + 0.0, v.y + 0.0, v.z + 0.0};  // -0 + 0 = +0
    const std::size_t mask = slots_.size() - 1;
    for (std::size_t slot = hash(v) & mask;; slot = (slot + 1) & mask) {
      const std::uint32_t index = slots_[slot];
      if (index == kEmpty) {
        const auto added = static_cast<std::uint32_t>(vertices_.size());
        vertices_.push_back(v);
        slots_[slot] = added;
        if (2 * vertices_.size() > slots_.size()) rehash(2 * slots_.size());
        return added;
      }
      if (vertices_[index] == v) return index;
    }
  }

 private:
  static constexpr std::uint32_t kEmpty = std::numeric_limits<std::uint32_t>::max();

  std::size_t hash(const Vec3& v) const {
    std::uint64_t h = seed_;
    for (const double c : {v.x, v.y, v.z}) {
      h ^= std::bit_cast<std::uint64_t>(c) + 0x9e3779b97f4a7c15ULL + (h << 6) + (h >> 2);
      h = (h ^ (h >> 30)) * 0xbf58476d1ce4e5b9ULL;
      h = (h ^ (h >> 27)) * 0x94d049bb133111ebULL;
      h ^= h >> 31;
    }
    return static_cast<std::size_t>(h);
  }

  void rehash(std::size_t capacity) {
    slots_.assign(capacity, kEmpty);
    const std::size_t mask = capacity - 1;
    for (std::size_t i = 0; i < vertices_.size(); ++i) {
      std::size_t slot = hash(vertices_[i]) & mask;
      while (slots_[slot] != kEmpty) slot = (slot + 1) & mask;
      slots_[slot] = static_cast<std::uint32_t>(i);
    }
  }

  std::vector<Vec3>& vertices_;
  std::uint64_t seed_;
  std::vector<std::uint32_t> slots_;
};

constexpr std::size_t kBinaryHeaderBytes = 84;  // 80 bytes of text, then the u32 triangle count
constexpr std::size_t kBinaryRecordBytes = 50;  // normal, 3 corners (12 float32), u16 attribute

std::uint32_t binary_triangle_count(std::string_view bytes) { return load_le<std::uint32_t>(bytes.data() + 80); }

float load_float(const char* p) { return std::bit_cast<float>(load_le<std::uint32_t>(p)); }

Result<TriangleMesh> parse_stl_binary(std::string_view bytes, const Context& ctx) {
  if (bytes.size() < kBinaryHeaderBytes) {
    return ctx.parse("not an STL file: " + str(std::uint64_t{bytes.size()}) +
                     " bytes is too short for a binary STL (84-byte header) and it does not start with 'solid'");
  }
  const std::uint32_t count = binary_triangle_count(bytes);
  // The size rule comes first: a count the file cannot hold is corruption (kParse), and only a
  // consistent file that is really that large is a limit problem.
  const std::uint64_t available = (bytes.size() - kBinaryHeaderBytes) / kBinaryRecordBytes;
  if (available < count) {
    return ctx.parse("binary STL: expected " + str(std::uint64_t{count}) + " triangles, data ends at triangle " +
                     str(available));
  }
  if (available > count || (bytes.size() - kBinaryHeaderBytes) % kBinaryRecordBytes != 0) {
    return ctx.parse("binary STL: header announces " + str(std::uint64_t{count}) + " triangles (" +
                     str(kBinaryHeaderBytes + kBinaryRecordBytes * std::uint64_t{count}) + " bytes) but the file has " +
                     str(std::uint64_t{bytes.size()}) + " bytes");
  }
  if (auto e = check_triangle_budget(ctx, count, "binary STL header announces")) return *e;
  TriangleMesh mesh;
  mesh.triangles.reserve(count);
  mesh.vertices.reserve(std::min<std::size_t>(count / 2 + 16, ctx.limits.max_vertices));
  VertexWelder welder(mesh.vertices);
  welder.reserve(count / 2 + 16);  // a closed mesh has about T/2 vertices
  const char* p = bytes.data() + kBinaryHeaderBytes;
  for (std::uint32_t t = 0; t < count; ++t, p += kBinaryRecordBytes) {
    Triangle triangle{};
    for (int corner = 0; corner < 3; ++corner) {
      const char* q = p + 12 + 12 * corner;  // skip the facet normal
      const Vec3 v{load_float(q), load_float(q + 4), load_float(q + 8)};
      if (const int axis = non_finite_axis(v); axis >= 0) {
        return ctx.parse("triangle " + str(std::uint64_t{t}) + ", corner " + str(std::int64_t{corner}) +
                         ": " + non_finite_message(v, axis));
      }
      triangle[corner] = welder.index_of(v);
    }
    if (auto e = check_vertex_budget(ctx, mesh.vertices.size(), "binary STL has at least")) return *e;
    mesh.triangles.push_back(triangle);
  }
  return mesh;
}

// The ASCII grammar, one keyword at a time; every error names the line.
class AsciiStlReader {
 public:
  AsciiStlReader(std::string_view bytes, const Context& ctx)
      : cursor_(bytes, 1, false), welder_(mesh_.vertices), fan_(mesh_.triangles), ctx_(ctx) {}

  Result<TriangleMesh> read() {
    if (auto e = expect("solid")) return *e;
    cursor_.skip_line();  // solid name
    while (true) {
      if (!cursor_.next(token_)) return ctx_.parse("data ends inside a solid (no 'endsolid')" + at_line(cursor_.line()));
      if (iequals(token_, "endsolid")) {
        cursor_.skip_line();
        if (!cursor_.next(token_)) break;
        // Several solids may be concatenated in one file.
        if (!iequals(token_, "solid")) return unexpected("expected 'solid' or the end of the file, got ");
        cursor_.skip_line();
        continue;
      }
      if (!iequals(token_, "facet")) return unexpected("expected 'facet' or 'endsolid', got ");
      if (auto e = read_facet()) return *e;
      ++facet_;
    }
    if (mesh_.triangles.empty()) return ctx_.parse("ASCII STL has no facets");
    return std::move(mesh_);
  }

 private:
  // After "facet": the normal, the loop of corners, "endfacet".
  std::optional<Error> read_facet() {
    if (auto e = expect("normal")) return e;
    for (int i = 0; i < 3; ++i) {
      double ignored = 0;  // the normal is recomputed from the vertices, so nan here is harmless
      if (!cursor_.next(token_)) return ended_in_facet();
      if (!parse_double(token_, ignored)) return unexpected("expected a number, got ");
    }
    if (auto e = expect("outer")) return e;
    if (auto e = expect("loop")) return e;
    fan_.begin();
    std::uint64_t corners = 0;
    while (true) {
      if (!cursor_.next(token_)) return ended_in_facet();
      if (iequals(token_, "endloop")) break;
      if (!iequals(token_, "vertex")) return unexpected("expected 'vertex' or 'endloop', got ");
      if (auto e = read_corner()) return e;
      ++corners;
    }
    if (corners < 3) {
      return ctx_.parse("facet " + str(facet_) + at_line(cursor_.line()) + ": has " + str(corners) +
                        " vertices, at least 3 needed");
    }
    return expect("endfacet");
  }

  // After "vertex": three coordinates.
  std::optional<Error> read_corner() {
    Vec3 v;
    for (int axis = 0; axis < 3; ++axis) {
      if (!cursor_.next(token_)) return ended_in_facet();
      if (!parse_double(token_, v[axis])) return unexpected("expected a number, got ");
    }
    if (const int axis = non_finite_axis(v); axis >= 0) {
      return ctx_.parse("facet " + str(facet_) + at_line(cursor_.line()) + ": " + non_finite_message(v, axis));
    }
    fan_.add(welder_.index_of(v));
    if (auto e = check_vertex_budget(ctx_, mesh_.vertices.size(), "ASCII STL has at least")) return e;
    return check_triangle_budget(ctx_, mesh_.triangles.size(), "ASCII STL has at least");
  }

  std::optional<Error> expect(std::string_view keyword) {
    if (!cursor_.next(token_)) {
      return ctx_.parse("data ends where '" + std::string(keyword) + "' was expected" + at_line(cursor_.line()));
    }
    if (!iequals(token_, keyword)) return unexpected("expected '" + std::string(keyword) + "', got ");
    return std::nullopt;
  }

  // "line N: <what>'<token>'".
  Error unexpected(const std::string& what) const {
    return ctx_.parse(line_prefix(cursor_.line()) + what + quote_token(token_));
  }
  Error ended_in_facet() const { return ctx_.parse("data ends inside facet " + str(facet_) + at_line(cursor_.line())); }

  TextCursor cursor_;
  TriangleMesh mesh_;
  VertexWelder welder_;
  FanBuilder fan_;
  const Context& ctx_;
  std::string_view token_;
  std::uint64_t facet_ = 0;
};

}  // namespace

bool is_binary_stl_size(std::string_view bytes) {
  if (bytes.size() < kBinaryHeaderBytes) return false;
  return kBinaryHeaderBytes + kBinaryRecordBytes * std::uint64_t{binary_triangle_count(bytes)} == bytes.size();
}

bool starts_with_solid(std::string_view bytes) {
  std::size_t i = 0;
  while (i < bytes.size() && is_space(bytes[i])) ++i;
  return bytes.size() - i >= 5 && iequals(bytes.substr(i, 5), "solid") &&
         (bytes.size() - i == 5 || is_space(bytes[i + 5]));
}

Result<TriangleMesh> parse_stl(std::string_view bytes, const Context& ctx) {
  if (is_binary_stl_size(bytes)) return parse_stl_binary(bytes, ctx);
  // A binary header may start with "solid" too; ASCII STL is text, and a binary count field
  // below 2^24 triangles always holds a zero byte.
  const std::string_view head = bytes.substr(0, 1024);
  if (starts_with_solid(bytes) && head.find('\0') == std::string_view::npos) {
    return AsciiStlReader(bytes, ctx).read();
  }
  return parse_stl_binary(bytes, ctx);
}

}  // namespace chihat::mesh_io_detail
