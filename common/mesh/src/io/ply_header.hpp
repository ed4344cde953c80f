#pragma once
// Private to common/mesh: the PLY header model (elements, typed properties, encoding) that
// ply_header.cpp parses and ply.cpp reads the data with. A header from untrusted bytes is checked
// here completely (known types, one vertex and one face element, x/y/z scalars, an integer index
// list, counts within MeshLimits) so that the data reader only has to follow it.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/base/result.hpp"
#include "reader_support.hpp"

namespace chihat::mesh_io_detail {

enum class PlyType : std::uint8_t { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

inline std::size_t size_of(PlyType type) {
  switch (type) {
    case PlyType::kInt8:
    case PlyType::kUint8: return 1;
    case PlyType::kInt16:
    case PlyType::kUint16: return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 1;
}

inline bool is_integer_type(PlyType type) { return type != PlyType::kFloat32 && type != PlyType::kFloat64; }

// What the reader does with a property: x, y, z are kX..kZ in this order (role - kX = axis).
enum class PlyRole : std::uint8_t { kSkip, kX, kY, kZ, kIndices };

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;        // scalar type, or the item type of a list
  PlyType count_type = PlyType::kUint8;    // lists only
  bool is_list = false;
  PlyRole role = PlyRole::kSkip;
};

enum class PlyKind : std::uint8_t { kOther, kVertex, kFace };

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;
  PlyKind kind = PlyKind::kOther;

  std::string singular() const {
    return kind == PlyKind::kVertex ? "vertex" : kind == PlyKind::kFace ? "face" : "'" + name + "' element";
  }
  std::string plural() const {
    return kind == PlyKind::kVertex ? "vertices" : kind == PlyKind::kFace ? "faces" : "'" + name + "' elements";
  }
  bool fixed_size() const {
    return std::none_of(properties.begin(), properties.end(), [](const PlyProperty& p) { return p.is_list; });
  }
  // Fewest bytes (binary) or tokens (ASCII) one record can take; a face needs 3 indices.
  std::uint64_t min_record_bytes() const {
    std::uint64_t bytes = 0;
    for (const PlyProperty& p : properties) {
      bytes += p.is_list ? size_of(p.count_type) + (p.role == PlyRole::kIndices ? 3 * size_of(p.type) : 0)
                         : size_of(p.type);
    }
    return bytes;
  }
  std::uint64_t min_record_tokens() const {
    std::uint64_t tokens = 0;
    for (const PlyProperty& p : properties) tokens += p.role == PlyRole::kIndices ? 4 : 1;
    return tokens;
  }
};

enum class PlyEncoding : std::uint8_t { kAscii, kLittleEndian, kBigEndian };

struct PlyHeader {
  PlyEncoding encoding = PlyEncoding::kAscii;
  std::vector<PlyElement> elements;
  std::size_t data_offset = 0;
  std::size_t data_line = 0;  // line number of the first data line (ASCII messages)
  std::uint64_t vertex_count = 0;
  std::uint64_t face_count = 0;
};

// The header up to and including "end_header"; O(header size + P log P) for P properties.
Result<PlyHeader> parse_ply_header(std::string_view bytes, const Context& ctx);

}  // namespace chihat::mesh_io_detail
