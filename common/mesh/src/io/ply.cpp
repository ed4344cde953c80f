// PLY data reader (ASCII, binary little and big endian) following the header of ply_header.cpp,
// and the binary little-endian PLY writer.
#include <algorithm>
#include <bit>
#include <boost/endian/conversion.hpp>
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>
#include <type_traits>

#include "chihat/base/byte_io.hpp"
#include "formats.hpp"
#include "ply_header.hpp"

namespace chihat::mesh_io_detail {
namespace {

// Data sources for the element loop below: both return kEnd when the data runs out; the ASCII
// one also returns kBad with a message for a malformed token.
enum class ReadStatus : std::uint8_t { kOk, kEnd, kBad };

template <std::size_t Bytes>
using UnsignedOfSize = std::conditional_t<
    Bytes == 1, std::uint8_t,
    std::conditional_t<Bytes == 2, std::uint16_t, std::conditional_t<Bytes == 4, std::uint32_t, std::uint64_t>>>;

// A T (integer or IEEE float) stored in `Order` at `p`. Little endian goes through byte_io like
// every other binary format of chihat; big endian is PLY's alone, so Boost.Endian directly.
template <class T, std::endian Order>
T load_ordered(const char* p) {
  using Bits = UnsignedOfSize<sizeof(T)>;
  Bits bits;
  if constexpr (Order == std::endian::little) {
    bits = load_le<Bits>(p);
  } else {
    std::memcpy(&bits, p, sizeof bits);
    bits = boost::endian::big_to_native(bits);
  }
  return std::bit_cast<T>(bits);
}

// The byte order is a template parameter so that the per-value loads compile to a plain load (or
// a load and a byte swap) with no branch on the order.
template <std::endian Order>
class BinarySource {
 public:
  static constexpr bool kBinary = true;
  explicit BinarySource(std::string_view data) : p_(data.data()), end_(data.data() + data.size()) {}

  ReadStatus real(PlyType type, double& out) {
    if (static_cast<std::size_t>(end_ - p_) < size_of(type)) return ReadStatus::kEnd;
    if (type == PlyType::kFloat32) {
      out = load_ordered<float, Order>(p_);
    } else if (type == PlyType::kFloat64) {
      out = load_ordered<double, Order>(p_);
    } else {
      out = static_cast<double>(load_integer(type));  // every PLY integer is exact in a double
    }
    p_ += size_of(type);
    return ReadStatus::kOk;
  }

  ReadStatus integer(PlyType type, std::int64_t& out) {
    if (static_cast<std::size_t>(end_ - p_) < size_of(type)) return ReadStatus::kEnd;
    if (!is_integer_type(type)) return ReadStatus::kBad;  // excluded by the header checks
    out = load_integer(type);
    p_ += size_of(type);
    return ReadStatus::kOk;
  }

  ReadStatus skip(PlyType type, std::uint64_t n) {
    if (!fits(n, size_of(type), static_cast<std::uint64_t>(end_ - p_))) return ReadStatus::kEnd;
    p_ += n * size_of(type);
    return ReadStatus::kOk;
  }

  // Skips `count` fixed-size records at once; returns how many fit when they do not all fit.
  std::uint64_t skip_records(std::uint64_t count, std::uint64_t record_bytes) {
    const auto available = static_cast<std::uint64_t>(end_ - p_);
    if (!fits(count, record_bytes, available)) {
      const std::uint64_t complete = available / record_bytes;
      p_ = end_;
      return complete;
    }
    p_ += count * record_bytes;
    return count;
  }

  std::uint64_t remaining() const { return static_cast<std::uint64_t>(end_ - p_); }
  bool can_hold(std::uint64_t n, PlyType type) const { return fits(n, size_of(type), remaining()); }
  std::string where() const { return {}; }
  std::string problem() const { return {}; }

  // Trailing bytes mean the header does not describe the data; a final newline is tolerated.
  std::optional<std::string> trailing() const {
    if (std::all_of(p_, end_, [](char c) { return is_space(c); })) return std::nullopt;
    return str(static_cast<std::uint64_t>(end_ - p_)) + " bytes of unexpected data after the last element";
  }

 private:
  // The integer of `type` at p_ (which holds size_of(type) bytes); 0 for the float types.
  std::int64_t load_integer(PlyType type) const {
    switch (type) {
      case PlyType::kInt8: return static_cast<std::int8_t>(*p_);
      case PlyType::kUint8: return static_cast<std::uint8_t>(*p_);
      case PlyType::kInt16: return load_ordered<std::int16_t, Order>(p_);
      case PlyType::kUint16: return load_ordered<std::uint16_t, Order>(p_);
      case PlyType::kInt32: return load_ordered<std::int32_t, Order>(p_);
      case PlyType::kUint32: return load_ordered<std::uint32_t, Order>(p_);
      case PlyType::kFloat32:
      case PlyType::kFloat64: break;
    }
    return 0;
  }

  const char* p_;
  const char* end_;
};

class AsciiSource {
 public:
  static constexpr bool kBinary = false;
  AsciiSource(std::string_view data, std::size_t first_line) : cursor_(data, first_line, false) {}

  ReadStatus real(PlyType /*type*/, double& out) {
    std::string_view token;
    if (!cursor_.next(token)) return ReadStatus::kEnd;
    if (!parse_double(token, out)) return bad("expected a number, got " + quote_token(token));
    return ReadStatus::kOk;
  }
  ReadStatus integer(PlyType /*type*/, std::int64_t& out) {
    std::string_view token;
    if (!cursor_.next(token)) return ReadStatus::kEnd;
    if (!parse_integer(token, out)) return bad("expected an integer, got " + quote_token(token));
    return ReadStatus::kOk;
  }
  ReadStatus skip(PlyType type, std::uint64_t n) {
    for (std::uint64_t i = 0; i < n; ++i) {
      double ignored = 0;
      if (const ReadStatus s = real(type, ignored); s != ReadStatus::kOk) return s;
    }
    return ReadStatus::kOk;
  }

  std::uint64_t remaining() const { return cursor_.remaining(); }
  bool can_hold(std::uint64_t n, PlyType /*type*/) const { return fits(n, 2, remaining() + 1); }
  std::string where() const { return at_line(cursor_.line()); }
  const std::string& problem() const { return problem_; }
  std::optional<std::string> trailing() {
    std::string_view token;
    if (!cursor_.next(token)) return std::nullopt;
    return line_prefix(cursor_.line()) + "unexpected data after the last element: " + quote_token(token);
  }

 private:
  ReadStatus bad(std::string message) {
    problem_ = std::move(message);
    return ReadStatus::kBad;
  }
  TextCursor cursor_;
  std::string problem_;
};

// Reads every element the header announces from `Source`, keeping vertex coordinates and
// fan-triangulated face index lists and skipping everything else.
template <class Source>
class PlyElementReader {
 public:
  PlyElementReader(Source& source, const PlyHeader& header, TriangleMesh& mesh, const Context& ctx)
      : source_(source), header_(header), mesh_(mesh), ctx_(ctx), fan_(mesh.triangles) {}

  std::optional<Error> read() {
    reserve_if_plausible();
    for (const PlyElement& element : header_.elements) {
      if (element.properties.empty()) continue;  // records without properties occupy no data
      if constexpr (Source::kBinary) {
        if (element.kind == PlyKind::kOther && element.fixed_size()) {
          const std::uint64_t done = source_.skip_records(element.count, element.min_record_bytes());
          if (done != element.count) return ended(element, done);
          continue;
        }
      }
      if (auto e = read_records(element)) return e;
    }
    if (auto trailing = source_.trailing()) return ctx_.parse(*trailing);
    return std::nullopt;
  }

 private:
  // Reserve only when the announced records can fit in the data; otherwise the loop fails at the
  // truncation point having allocated no more than the data itself holds.
  void reserve_if_plausible() {
    std::uint64_t available = source_.remaining() + (Source::kBinary ? 0 : 1);
    for (const PlyElement& element : header_.elements) {
      const std::uint64_t record = Source::kBinary ? element.min_record_bytes() : 2 * element.min_record_tokens();
      if (!fits(element.count, record, available)) return;
      available -= element.count * record;
    }
    mesh_.vertices.reserve(header_.vertex_count);
    mesh_.triangles.reserve(header_.face_count);
  }

  // The loop over records stays in one function with the per-record work: called per record,
  // the reader was 8 % slower on a 269k-triangle binary PLY.
  std::optional<Error> read_records(const PlyElement& element) {
    for (std::uint64_t i = 0; i < element.count; ++i) {
      Vec3 v;
      for (const PlyProperty& property : element.properties) {
        if (property.is_list) {
          std::int64_t n = 0;
          if (const ReadStatus s = source_.integer(property.count_type, n); s != ReadStatus::kOk) {
            return failure(element, s, i);
          }
          if (property.role == PlyRole::kIndices) {
            if (auto e = read_index_list(element, property, n, i)) return e;
          } else {
            if (n < 0) {
              return ctx_.parse(element.singular() + " " + str(i) + source_.where() + ": list '" + property.name +
                                "' has negative length " + str(n));
            }
            if (const ReadStatus s = source_.skip(property.type, static_cast<std::uint64_t>(n));
                s != ReadStatus::kOk) {
              return failure(element, s, i);
            }
          }
        } else if (property.role == PlyRole::kX || property.role == PlyRole::kY || property.role == PlyRole::kZ) {
          if (const ReadStatus s = source_.real(property.type, v[static_cast<int>(property.role) - 1]);
              s != ReadStatus::kOk) {
            return failure(element, s, i);
          }
        } else {
          if (const ReadStatus s = source_.skip(property.type, 1); s != ReadStatus::kOk) return failure(element, s, i);
        }
      }
      if (element.kind == PlyKind::kVertex) {
        if (const int axis = non_finite_axis(v); axis >= 0) {
          return ctx_.parse("vertex " + str(i) + source_.where() + ": " + non_finite_message(v, axis));
        }
        mesh_.vertices.push_back(v);
      }
    }
    return std::nullopt;
  }

  // The `n` indices of face `i`, after their count.
  std::optional<Error> read_index_list(const PlyElement& element, const PlyProperty& property, std::int64_t n,
                                       std::uint64_t i) {
    if (n < 3) {
      return ctx_.parse("face " + str(i) + source_.where() + ": has " + str(n) + " vertices, at least 3 needed");
    }
    // A corrupt count is a truncation, not a limit problem, when the data cannot hold it.
    if (!source_.can_hold(static_cast<std::uint64_t>(n), property.type)) return ended(element, i);
    if (auto e = check_triangle_budget(ctx_, mesh_.triangles.size() + static_cast<std::uint64_t>(n) - 2,
                                       "faces triangulate to at least")) {
      return e;
    }
    fan_.begin();
    for (std::int64_t k = 0; k < n; ++k) {
      std::int64_t index = 0;
      if (const ReadStatus s = source_.integer(property.type, index); s != ReadStatus::kOk) {
        return failure(element, s, i);
      }
      if (index < 0 || static_cast<std::uint64_t>(index) >= header_.vertex_count) {
        return ctx_.parse("face " + str(i) + source_.where() + ": vertex index " + str(index) + " out of range [0, " +
                          str(header_.vertex_count) + ")");
      }
      fan_.add(static_cast<std::uint32_t>(index));
    }
    return std::nullopt;
  }

  Error ended(const PlyElement& element, std::uint64_t at) const {
    return ctx_.parse("expected " + str(element.count) + " " + element.plural() + ", data ends at " +
                      element.singular() + " " + str(at) + source_.where());
  }
  Error failure(const PlyElement& element, ReadStatus status, std::uint64_t at) const {
    if (status == ReadStatus::kEnd) return ended(element, at);
    return ctx_.parse(element.singular() + " " + str(at) + source_.where() + ": " + source_.problem());
  }

  Source& source_;
  const PlyHeader& header_;
  TriangleMesh& mesh_;
  const Context& ctx_;
  FanBuilder fan_;
};

template <class Source>
std::optional<Error> read_ply_elements(Source& source, const PlyHeader& header, TriangleMesh& mesh,
                                       const Context& ctx) {
  return PlyElementReader<Source>(source, header, mesh, ctx).read();
}

}  // namespace

Result<TriangleMesh> parse_ply(std::string_view bytes, const Context& ctx) {
  auto header = parse_ply_header(bytes, ctx);
  if (!header) return header.error();
  const std::string_view data = bytes.substr(header->data_offset);
  TriangleMesh mesh;
  std::optional<Error> error;
  if (header->encoding == PlyEncoding::kAscii) {
    AsciiSource source(data, header->data_line);
    error = read_ply_elements(source, *header, mesh, ctx);
  } else if (header->encoding == PlyEncoding::kLittleEndian) {
    BinarySource<std::endian::little> source(data);
    error = read_ply_elements(source, *header, mesh, ctx);
  } else {
    BinarySource<std::endian::big> source(data);
    error = read_ply_elements(source, *header, mesh, ctx);
  }
  if (error) return *error;
  return mesh;
}

std::string ply_bytes(const TriangleMesh& mesh, bool as_float, std::span<const Vec3> normals) {
  std::string out = "ply\nformat binary_little_endian 1.0\ncomment written by chihat\n";
  out += "element vertex " + std::to_string(mesh.vertices.size()) + "\n";
  const char* type = as_float ? "float" : "double";
  for (const char* axis : {"x", "y", "z"}) out += std::string("property ") + type + " " + axis + "\n";
  if (!normals.empty()) {
    for (const char* axis : {"nx", "ny", "nz"}) out += std::string("property ") + type + " " + axis + "\n";
  }
  out += "element face " + std::to_string(mesh.triangles.size()) + "\n";
  out += "property list uchar uint vertex_indices\nend_header\n";
  const std::size_t per_vertex = (as_float ? 12 : 24) * (normals.empty() ? 1 : 2);
  out.reserve(out.size() + mesh.vertices.size() * per_vertex + mesh.triangles.size() * 13);
  auto put = [&](Vec3 v) {
    for (int axis = 0; axis < 3; ++axis) {
      if (as_float) {
        put_le(out, std::bit_cast<std::uint32_t>(static_cast<float>(v[axis])));
      } else {
        put_le(out, v[axis]);
      }
    }
  };
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i) {
    put(mesh.vertices[i]);
    if (!normals.empty()) put(normals[i]);
  }
  for (const Triangle& t : mesh.triangles) {
    out.push_back(3);
    for (const std::uint32_t index : t) put_le(out, index);
  }
  return out;
}

}  // namespace chihat::mesh_io_detail
