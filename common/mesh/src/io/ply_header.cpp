// PLY header parsing, one stage per header keyword (format, element, property) and a final
// completeness check; the messages name the header line.
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "ply_header.hpp"

namespace chihat::mesh_io_detail {
namespace {

std::optional<PlyType> ply_type(std::string_view name) {
  static constexpr std::pair<std::string_view, PlyType> kNames[] = {
      {"char", PlyType::kInt8},     {"int8", PlyType::kInt8},      {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},   {"short", PlyType::kInt16},    {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16}, {"uint16", PlyType::kUint16},  {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},   {"uint", PlyType::kUint32},    {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32}, {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& [text, type] : kNames) {
    if (text == name) return type;
  }
  return std::nullopt;
}

using Words = std::vector<std::string_view>;

// The header being built, line by line. Each handler gets the line's words and the message
// prefix "PLY header line N: ".
class PlyHeaderParser {
 public:
  explicit PlyHeaderParser(const Context& ctx) : ctx_(ctx) {}

  std::optional<Error> format_line(const Words& words, const std::string& where) {
    if (words.size() != 3) return ctx_.parse(where + "expected 'format <encoding> 1.0'");
    if (words[1] == "ascii") {
      header_.encoding = PlyEncoding::kAscii;
    } else if (words[1] == "binary_little_endian") {
      header_.encoding = PlyEncoding::kLittleEndian;
    } else if (words[1] == "binary_big_endian") {
      header_.encoding = PlyEncoding::kBigEndian;
    } else {
      return ctx_.parse(where + "unknown PLY format " + quote_token(words[1]));
    }
    if (words[2] != "1.0" && words[2] != "1") {
      return ctx_.parse(where + "unsupported PLY version " + quote_token(words[2]));
    }
    have_format_ = true;
    return std::nullopt;
  }

  std::optional<Error> element_line(const Words& words, const std::string& where) {
    std::int64_t count = 0;
    if (words.size() != 3 || !parse_integer(words[2], count) || count < 0) {
      return ctx_.parse(where + "expected 'element <name> <count>'");
    }
    PlyElement element;
    element.name = std::string(words[1]);
    element.count = static_cast<std::uint64_t>(count);
    if (element.name == "vertex") {
      if (have_vertex_) return ctx_.parse(where + "second 'vertex' element");
      have_vertex_ = true;
      element.kind = PlyKind::kVertex;
      header_.vertex_count = element.count;
      if (auto e = check_vertex_budget(ctx_, element.count, "header announces")) return e;
    } else if (element.name == "face") {
      if (have_face_) return ctx_.parse(where + "second 'face' element");
      have_face_ = true;
      element.kind = PlyKind::kFace;
      header_.face_count = element.count;
      if (auto e = check_triangle_budget(ctx_, element.count, "header announces at least")) return e;
    }
    header_.elements.push_back(std::move(element));
    property_names_.clear();
    return std::nullopt;
  }

  std::optional<Error> property_line(const Words& words, const std::string& where) {
    if (header_.elements.empty()) return ctx_.parse(where + "property before any element");
    PlyProperty property;
    if (auto e = words.size() >= 2 && words[1] == "list" ? list_property(words, where, property)
                                                          : scalar_property(words, where, property)) {
      return e;
    }
    if (!property_names_.insert(property.name).second) {
      return ctx_.parse(where + "duplicate property " + quote_token(property.name));
    }
    if (auto e = assign_role(where, property)) return e;
    header_.elements.back().properties.push_back(std::move(property));
    return std::nullopt;
  }

  // What only the whole header can tell: the required lines, elements and properties.
  Result<PlyHeader> finish(std::size_t data_offset, std::size_t data_line) && {
    if (!have_format_) return ctx_.parse("PLY header has no format line");
    if (!have_vertex_) return ctx_.parse("PLY header has no 'vertex' element");
    if (!have_face_) return ctx_.parse("PLY header has no 'face' element (point clouds are not solids)");
    const auto has_role = [](const PlyElement& element, PlyRole role) {
      return std::any_of(element.properties.begin(), element.properties.end(),
                         [role](const PlyProperty& p) { return p.role == role; });
    };
    for (const PlyElement& element : header_.elements) {
      if (element.kind == PlyKind::kVertex) {
        for (PlyRole role : {PlyRole::kX, PlyRole::kY, PlyRole::kZ}) {
          if (!has_role(element, role)) {
            return ctx_.parse(std::string("PLY vertex element has no property '") +
                              "xyz"[static_cast<int>(role) - 1] + "'");
          }
        }
      }
      if (element.kind == PlyKind::kFace && !has_role(element, PlyRole::kIndices)) {
        return ctx_.parse("PLY face element has no 'vertex_indices' list");
      }
    }
    if (header_.face_count == 0) return ctx_.parse("PLY header announces no faces");
    header_.data_offset = data_offset;
    header_.data_line = data_line;
    return std::move(header_);
  }

 private:
  std::optional<Error> list_property(const Words& words, const std::string& where, PlyProperty& property) const {
    if (words.size() != 5) return ctx_.parse(where + "expected 'property list <count type> <type> <name>'");
    const auto count_type = ply_type(words[2]);
    const auto item_type = ply_type(words[3]);
    if (!count_type) return ctx_.parse(where + "unknown property type " + quote_token(words[2]));
    if (!item_type) return ctx_.parse(where + "unknown property type " + quote_token(words[3]));
    if (!is_integer_type(*count_type)) return ctx_.parse(where + "list count type must be an integer type");
    property.is_list = true;
    property.count_type = *count_type;
    property.type = *item_type;
    property.name = std::string(words[4]);
    return std::nullopt;
  }

  std::optional<Error> scalar_property(const Words& words, const std::string& where, PlyProperty& property) const {
    if (words.size() != 3) return ctx_.parse(where + "expected 'property <type> <name>'");
    const auto type = ply_type(words[1]);
    if (!type) return ctx_.parse(where + "unknown property type " + quote_token(words[1]));
    property.type = *type;
    property.name = std::string(words[2]);
    return std::nullopt;
  }

  // Vertex x/y/z and the face index list, with the shape checks those need.
  std::optional<Error> assign_role(const std::string& where, PlyProperty& property) const {
    const PlyKind kind = header_.elements.back().kind;
    const std::string& name = property.name;
    if (kind == PlyKind::kVertex && (name == "x" || name == "y" || name == "z")) {
      if (property.is_list) return ctx_.parse(where + "vertex coordinate " + name + " is a list");
      property.role = name == "x" ? PlyRole::kX : name == "y" ? PlyRole::kY : PlyRole::kZ;
    }
    if (kind == PlyKind::kFace && (name == "vertex_indices" || name == "vertex_index")) {
      if (property_names_.count("vertex_indices") + property_names_.count("vertex_index") > 1) {
        return ctx_.parse(where + "second face index list");
      }
      if (!property.is_list) return ctx_.parse(where + "face " + name + " is not a list");
      if (!is_integer_type(property.type)) return ctx_.parse(where + "face vertex indices must have an integer type");
      property.role = PlyRole::kIndices;
    }
    return std::nullopt;
  }

  const Context& ctx_;
  PlyHeader header_;
  bool have_format_ = false;
  bool have_vertex_ = false, have_face_ = false;
  // Property names of the current element: a set, so a hostile header with millions of
  // properties costs O(P log P) rather than a quadratic duplicate scan.
  std::set<std::string, std::less<>> property_names_;
};

}  // namespace

Result<PlyHeader> parse_ply_header(std::string_view bytes, const Context& ctx) {
  PlyHeaderParser parser(ctx);
  LineReader lines(bytes);
  std::string_view line;
  Words words;
  while (true) {
    if (!lines.next(line)) return ctx.parse("PLY header has no end_header line");
    split_words(line, words);  // a trailing '\r' is blank to split_words
    if (lines.number() == 1) {
      if (words.size() != 1 || words[0] != "ply") return ctx.parse("not a PLY file (no 'ply' magic line)");
      continue;
    }
    if (words.empty()) continue;
    const std::string_view keyword = words[0];
    if (keyword == "comment" || keyword == "obj_info") continue;
    const std::string where = "PLY header line " + str(std::uint64_t{lines.number()}) + ": ";
    if (keyword == "end_header") {
      if (words.size() != 1) return ctx.parse(where + "unexpected words after end_header");
      break;
    }
    std::optional<Error> error;
    if (keyword == "format") {
      error = parser.format_line(words, where);
    } else if (keyword == "element") {
      error = parser.element_line(words, where);
    } else if (keyword == "property") {
      error = parser.property_line(words, where);
    } else {
      error = ctx.parse(where + "unknown header keyword " + quote_token(keyword));
    }
    if (error) return *std::move(error);
  }
  return std::move(parser).finish(lines.offset(), lines.number() + 1);
}

}  // namespace chihat::mesh_io_detail
