#include "chihat/mesh/mesh_io.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <optional>
#include <set>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "chihat/base/atomic_file.hpp"

namespace chihat {
namespace {

// ---------------------------------------------------------------------------------------------
// Messages

// Errors carry the input's name and a location; everything here builds one-line messages.
struct Context {
  std::string_view name;
  const MeshLimits& limits;

  Error error(ErrorCode code, const std::string& message) const {
    std::string text;
    text.reserve(name.size() + 2 + message.size());
    text.append(name).append(": ").append(message);
    return make_error(code, std::move(text));
  }
  Error parse(const std::string& message) const { return error(ErrorCode::kParse, message); }
  Error limit(const std::string& message) const { return error(ErrorCode::kLimit, message); }
};

std::string str(std::uint64_t value) { return std::to_string(value); }
std::string str(std::int64_t value) { return std::to_string(value); }

// Tokens come from untrusted bytes: quote them shortened and with control bytes escaped, so a
// binary blob cannot break the one-line message format.
std::string quote_token(std::string_view token) {
  constexpr std::size_t kMaxShown = 32;
  std::string out = "'";
  for (std::size_t i = 0; i < token.size() && i < kMaxShown; ++i) {
    const auto c = static_cast<unsigned char>(token[i]);
    if (c >= 0x20 && c < 0x7f && c != '\'' && c != '\\') {
      out.push_back(static_cast<char>(c));
    } else {
      constexpr char kHex[] = "0123456789abcdef";
      out.append("\\x").push_back(kHex[c >> 4]);
      out.push_back(kHex[c & 15]);
    }
  }
  if (token.size() > kMaxShown) out.append("...");
  out.push_back('\'');
  return out;
}

std::string describe_value(double value) {
  if (std::isnan(value)) return "nan";
  return value > 0 ? "inf" : "-inf";
}

// Index of the first non-finite coordinate, or -1.
int non_finite_axis(const Vec3& v) {
  for (int axis = 0; axis < 3; ++axis) {
    if (!std::isfinite(v[axis])) return axis;
  }
  return -1;
}

std::string non_finite_message(const Vec3& v, int axis) {
  return std::string("coordinate ") + "xyz"[axis] + " is " + describe_value(v[axis]);
}

std::string at_line(std::size_t line) { return " (line " + str(std::uint64_t{line}) + ")"; }

// ---------------------------------------------------------------------------------------------
// Numbers

bool is_blank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }
bool is_space(char c) { return is_blank(c) || c == '\n'; }

// from_chars gives correctly rounded doubles (17-digit values round-trip exactly) independent of
// the locale. It rejects a leading '+', which some writers emit, so that is stripped first.
bool parse_double(std::string_view token, double& out) {
  const char* first = token.data();
  const char* last = first + token.size();
  if (first != last && *first == '+') ++first;
  if (first == last || *first == '+') return false;
  const auto [ptr, ec] = std::from_chars(first, last, out);
  if (ptr != last) return false;
  if (ec == std::errc::result_out_of_range) {
    // from_chars leaves `out` alone on overflow (and on some underflows). strtod gives inf or the
    // correctly rounded subnormal; overflow then fails the finiteness check with a clear message.
    // It is locale dependent, so its result only counts when it consumed the whole token.
    const std::string copy(first, last);
    char* end = nullptr;
    errno = 0;
    const double value = std::strtod(copy.c_str(), &end);
    if (end != copy.c_str() + copy.size()) return false;
    out = value;
    return true;
  }
  return ec == std::errc();
}

bool parse_integer(std::string_view token, std::int64_t& out) {
  const char* first = token.data();
  const char* last = first + token.size();
  if (first != last && *first == '+') ++first;
  if (first == last || *first == '+') return false;
  const auto [ptr, ec] = std::from_chars(first, last, out);
  return ec == std::errc() && ptr == last;
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const auto lower = [](char c) { return c >= 'A' && c <= 'Z' ? static_cast<char>(c + 32) : c; };
    if (lower(a[i]) != lower(b[i])) return false;
  }
  return true;
}

// Whether `count` records of at least `record_bytes` each can fit in `available` bytes, without
// overflowing the product (counts come from untrusted headers).
bool fits(std::uint64_t count, std::uint64_t record_bytes, std::uint64_t available) {
  return record_bytes == 0 || count <= available / record_bytes;
}

// ---------------------------------------------------------------------------------------------
// Text tokens (OFF, ASCII PLY, ASCII STL)

class TextCursor {
 public:
  TextCursor(std::string_view text, std::size_t first_line, bool hash_comments)
      : text_(text), line_(first_line), hash_comments_(hash_comments) {}

  // Next whitespace-separated token; false at the end of the text. line() is then its line.
  bool next(std::string_view& token) {
    if (!skip_blank()) return false;
    const std::size_t start = pos_;
    while (pos_ < text_.size() && !is_space(text_[pos_]) && !(hash_comments_ && text_[pos_] == '#')) {
      ++pos_;
    }
    token = text_.substr(start, pos_ - start);
    return true;
  }

  // Token on the current line, without consuming it; empty when the line has no more tokens.
  std::string_view peek_on_line() {
    std::size_t p = pos_;
    while (p < text_.size() && is_blank(text_[p])) ++p;
    if (p == text_.size() || text_[p] == '\n' || (hash_comments_ && text_[p] == '#')) return {};
    const std::size_t start = p;
    while (p < text_.size() && !is_space(text_[p]) && !(hash_comments_ && text_[p] == '#')) ++p;
    return text_.substr(start, p - start);
  }

  // Discards what is left of the current line (per-vertex colours, normals, face colours).
  void skip_line() {
    const std::size_t newline = text_.find('\n', pos_);
    if (newline == std::string_view::npos) {
      pos_ = text_.size();
    } else {
      pos_ = newline + 1;
      ++line_;
    }
  }

  std::size_t line() const { return line_; }
  std::size_t remaining() const { return text_.size() - pos_; }

 private:
  bool skip_blank() {
    while (pos_ < text_.size()) {
      const char c = text_[pos_];
      if (c == '\n') {
        ++line_;
        ++pos_;
      } else if (is_blank(c)) {
        ++pos_;
      } else if (c == '#' && hash_comments_) {
        const std::size_t newline = text_.find('\n', pos_);
        pos_ = newline == std::string_view::npos ? text_.size() : newline;
      } else {
        return true;
      }
    }
    return false;
  }

  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t line_;
  bool hash_comments_;
};

// ---------------------------------------------------------------------------------------------
// Shared checks

std::optional<Error> check_vertex_budget(const Context& ctx, std::uint64_t count, const char* what) {
  const std::uint64_t cap =
      std::min<std::uint64_t>(ctx.limits.max_vertices, std::numeric_limits<std::uint32_t>::max());
  if (count > cap) {
    return ctx.limit(std::string(what) + " " + str(count) + " vertices, more than the limit of " +
                     str(cap));
  }
  return std::nullopt;
}

std::optional<Error> check_triangle_budget(const Context& ctx, std::uint64_t count, const char* what) {
  if (count > ctx.limits.max_triangles) {
    return ctx.limit(std::string(what) + " " + str(count) + " triangles, more than the limit of " +
                     str(std::uint64_t{ctx.limits.max_triangles}));
  }
  return std::nullopt;
}

// Fan triangulation of a polygon given one corner at a time: (v0, v1, v2), (v0, v2, v3), ...
class FanBuilder {
 public:
  explicit FanBuilder(std::vector<Triangle>& out) : out_(out) {}
  void begin() { corners_ = 0; }
  void add(std::uint32_t index) {
    if (corners_ == 0) {
      first_ = index;
    } else if (corners_ >= 2) {
      out_.push_back({first_, previous_, index});
    }
    previous_ = index;
    ++corners_;
  }

 private:
  std::vector<Triangle>& out_;
  std::uint32_t first_ = 0, previous_ = 0;
  std::uint64_t corners_ = 0;
};

std::string faces_ended(std::uint64_t expected, std::uint64_t at) {
  return "expected " + str(expected) + " faces, data ends at face " + str(at);
}

// ---------------------------------------------------------------------------------------------
// OFF

bool is_off_keyword(std::string_view token) {
  if (token.size() < 3 || token.substr(token.size() - 3) != "OFF") return false;
  return token.substr(0, token.size() - 3).find_first_not_of("STCN4n") == std::string_view::npos;
}

Result<TriangleMesh> parse_off(std::string_view bytes, const Context& ctx) {
  TextCursor cursor(bytes, 1, true);
  std::string_view token;
  if (!cursor.next(token)) return ctx.parse("empty input (no OFF header)");
  if (is_off_keyword(token)) {
    const std::string_view prefix = token.substr(0, token.size() - 3);
    if (prefix.find_first_of("4n") != std::string_view::npos) {
      return ctx.parse("line " + str(std::uint64_t{cursor.line()}) + ": " + quote_token(token) +
                       " (4D or n-dimensional OFF) is not supported");
    }
    if (cursor.peek_on_line() == "BINARY") {
      return ctx.parse("line " + str(std::uint64_t{cursor.line()}) + ": binary OFF is not supported");
    }
    if (!cursor.next(token)) return ctx.parse("file ends after the OFF keyword (no counts)");
  }

  // Counts: vertices, faces, edges (the edge count is informative and ignored; some writers omit
  // it, so it is only read when it is on the same line).
  std::int64_t counts[2] = {0, 0};
  const std::size_t counts_line = cursor.line();
  for (int i = 0; i < 2; ++i) {
    if (i > 0 && !cursor.next(token)) return ctx.parse("file ends inside the OFF counts line");
    if (!parse_integer(token, counts[i]) || counts[i] < 0) {
      return ctx.parse("line " + str(std::uint64_t{cursor.line()}) + ": expected a " +
                       (i == 0 ? "vertex" : "face") + " count, got " + quote_token(token));
    }
  }
  if (cursor.line() == counts_line) {
    const std::string_view edges = cursor.peek_on_line();
    std::int64_t ignored = 0;
    if (!edges.empty() && !parse_integer(edges, ignored)) {
      return ctx.parse("line " + str(std::uint64_t{cursor.line()}) + ": expected an edge count, got " +
                       quote_token(edges));
    }
    cursor.skip_line();
  }
  const auto vertex_count = static_cast<std::uint64_t>(counts[0]);
  const auto face_count = static_cast<std::uint64_t>(counts[1]);
  if (auto e = check_vertex_budget(ctx, vertex_count, "header announces")) return *e;
  if (auto e = check_triangle_budget(ctx, face_count, "header announces at least")) return *e;
  if (face_count == 0) return ctx.parse("header announces no faces");

  TriangleMesh mesh;
  // "0 0 0\n" is the shortest vertex and "3 0 0 0\n" the shortest face: reserve only what the
  // remaining bytes can hold, so a lying header costs no memory and fails at the truncation.
  const std::uint64_t available = cursor.remaining() + 1;
  if (fits(vertex_count, 6, available) &&
      fits(face_count, 8, available - vertex_count * 6)) {
    mesh.vertices.reserve(vertex_count);
    mesh.triangles.reserve(face_count);
  }

  for (std::uint64_t i = 0; i < vertex_count; ++i) {
    Vec3 v;
    for (int axis = 0; axis < 3; ++axis) {
      if (!cursor.next(token)) {
        return ctx.parse("expected " + str(vertex_count) + " vertices, data ends at vertex " + str(i) +
                         at_line(cursor.line()));
      }
      if (!parse_double(token, v[axis])) {
        return ctx.parse("vertex " + str(i) + at_line(cursor.line()) + ": expected a number, got " +
                         quote_token(token));
      }
    }
    if (const int axis = non_finite_axis(v); axis >= 0) {
      return ctx.parse("vertex " + str(i) + at_line(cursor.line()) + ": " + non_finite_message(v, axis));
    }
    mesh.vertices.push_back(v);
    cursor.skip_line();  // colours, normals, texture coordinates (COFF, NOFF, STOFF)
  }

  FanBuilder fan(mesh.triangles);
  for (std::uint64_t f = 0; f < face_count; ++f) {
    if (!cursor.next(token)) return ctx.parse(faces_ended(face_count, f) + at_line(cursor.line()));
    const std::size_t line = cursor.line();
    const std::string where = "face " + str(f) + at_line(line) + ": ";
    std::int64_t corners = 0;
    if (!parse_integer(token, corners)) {
      return ctx.parse(where + "expected a vertex count, got " + quote_token(token));
    }
    if (corners < 3) return ctx.parse(where + "has " + str(corners) + " vertices, at least 3 needed");
    if (!fits(static_cast<std::uint64_t>(corners), 2, cursor.remaining() + 1)) {
      return ctx.parse(where + "announces " + str(corners) + " vertices, more than the data holds");
    }
    if (auto e = check_triangle_budget(ctx, mesh.triangles.size() + static_cast<std::uint64_t>(corners) - 2,
                                       "faces triangulate to at least")) {
      return *e;
    }
    fan.begin();
    for (std::int64_t k = 0; k < corners; ++k) {
      std::int64_t index = 0;
      if (!cursor.next(token)) return ctx.parse(where + "data ends inside the face");
      if (!parse_integer(token, index)) {
        return ctx.parse(where + "expected a vertex index, got " + quote_token(token) +
                         (cursor.line() != line ? at_line(cursor.line()) : ""));
      }
      if (index < 0 || static_cast<std::uint64_t>(index) >= vertex_count) {
        return ctx.parse(where + "vertex index " + str(index) + " out of range [0, " +
                         str(vertex_count) + ")");
      }
      fan.add(static_cast<std::uint32_t>(index));
    }
    cursor.skip_line();  // per-face colour values
  }
  if (cursor.next(token)) {
    return ctx.parse("line " + str(std::uint64_t{cursor.line()}) + ": unexpected data after the last face: " +
                     quote_token(token));
  }
  return mesh;
}

// ---------------------------------------------------------------------------------------------
// PLY

enum class PlyType : std::uint8_t { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

std::size_t size_of(PlyType type) {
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

bool is_integer_type(PlyType type) { return type != PlyType::kFloat32 && type != PlyType::kFloat64; }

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

Result<PlyHeader> parse_ply_header(std::string_view bytes, const Context& ctx) {
  PlyHeader header;
  bool have_format = false;
  bool have_vertex = false, have_face = false;
  std::size_t pos = 0;
  std::size_t line_number = 0;
  std::vector<std::string_view> words;
  // Property names of the current element: a set, so a hostile header with millions of
  // properties costs O(P log P) rather than a quadratic duplicate scan.
  std::set<std::string, std::less<>> property_names;
  while (true) {
    if (pos >= bytes.size()) return ctx.parse("PLY header has no end_header line");
    const std::size_t newline = bytes.find('\n', pos);
    const std::size_t line_end = newline == std::string_view::npos ? bytes.size() : newline;
    std::string_view line = bytes.substr(pos, line_end - pos);
    pos = newline == std::string_view::npos ? bytes.size() : newline + 1;
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    const std::string where = "PLY header line " + str(std::uint64_t{line_number}) + ": ";

    words.clear();
    for (std::size_t i = 0; i < line.size();) {
      while (i < line.size() && is_blank(line[i])) ++i;
      const std::size_t start = i;
      while (i < line.size() && !is_blank(line[i])) ++i;
      if (i > start) words.push_back(line.substr(start, i - start));
    }
    if (line_number == 1) {
      if (words.size() != 1 || words[0] != "ply") return ctx.parse("not a PLY file (no 'ply' magic line)");
      continue;
    }
    if (words.empty()) continue;
    const std::string_view keyword = words[0];
    if (keyword == "comment" || keyword == "obj_info") continue;
    if (keyword == "end_header") {
      if (words.size() != 1) return ctx.parse(where + "unexpected words after end_header");
      break;
    }
    if (keyword == "format") {
      if (words.size() != 3) return ctx.parse(where + "expected 'format <encoding> 1.0'");
      if (words[1] == "ascii") {
        header.encoding = PlyEncoding::kAscii;
      } else if (words[1] == "binary_little_endian") {
        header.encoding = PlyEncoding::kLittleEndian;
      } else if (words[1] == "binary_big_endian") {
        header.encoding = PlyEncoding::kBigEndian;
      } else {
        return ctx.parse(where + "unknown PLY format " + quote_token(words[1]));
      }
      if (words[2] != "1.0" && words[2] != "1") {
        return ctx.parse(where + "unsupported PLY version " + quote_token(words[2]));
      }
      have_format = true;
      continue;
    }
    if (keyword == "element") {
      std::int64_t count = 0;
      if (words.size() != 3 || !parse_integer(words[2], count) || count < 0) {
        return ctx.parse(where + "expected 'element <name> <count>'");
      }
      PlyElement element;
      element.name = std::string(words[1]);
      element.count = static_cast<std::uint64_t>(count);
      if (element.name == "vertex") {
        if (have_vertex) return ctx.parse(where + "second 'vertex' element");
        have_vertex = true;
        element.kind = PlyKind::kVertex;
        header.vertex_count = element.count;
        if (auto e = check_vertex_budget(ctx, element.count, "header announces")) return *e;
      } else if (element.name == "face") {
        if (have_face) return ctx.parse(where + "second 'face' element");
        have_face = true;
        element.kind = PlyKind::kFace;
        header.face_count = element.count;
        if (auto e = check_triangle_budget(ctx, element.count, "header announces at least")) return *e;
      }
      header.elements.push_back(std::move(element));
      property_names.clear();
      continue;
    }
    if (keyword == "property") {
      if (header.elements.empty()) return ctx.parse(where + "property before any element");
      PlyElement& element = header.elements.back();
      PlyProperty property;
      if (words.size() >= 2 && words[1] == "list") {
        if (words.size() != 5) return ctx.parse(where + "expected 'property list <count type> <type> <name>'");
        const auto count_type = ply_type(words[2]);
        const auto item_type = ply_type(words[3]);
        if (!count_type) return ctx.parse(where + "unknown property type " + quote_token(words[2]));
        if (!item_type) return ctx.parse(where + "unknown property type " + quote_token(words[3]));
        if (!is_integer_type(*count_type)) return ctx.parse(where + "list count type must be an integer type");
        property.is_list = true;
        property.count_type = *count_type;
        property.type = *item_type;
        property.name = std::string(words[4]);
      } else {
        if (words.size() != 3) return ctx.parse(where + "expected 'property <type> <name>'");
        const auto type = ply_type(words[1]);
        if (!type) return ctx.parse(where + "unknown property type " + quote_token(words[1]));
        property.type = *type;
        property.name = std::string(words[2]);
      }
      if (!property_names.insert(property.name).second) {
        return ctx.parse(where + "duplicate property " + quote_token(property.name));
      }
      if (element.kind == PlyKind::kVertex &&
          (property.name == "x" || property.name == "y" || property.name == "z")) {
        if (property.is_list) return ctx.parse(where + "vertex coordinate " + property.name + " is a list");
        property.role = property.name == "x" ? PlyRole::kX : property.name == "y" ? PlyRole::kY : PlyRole::kZ;
      }
      if (element.kind == PlyKind::kFace &&
          (property.name == "vertex_indices" || property.name == "vertex_index")) {
        if (property_names.count("vertex_indices") + property_names.count("vertex_index") > 1) {
          return ctx.parse(where + "second face index list");
        }
        if (!property.is_list) return ctx.parse(where + "face " + property.name + " is not a list");
        if (!is_integer_type(property.type)) {
          return ctx.parse(where + "face vertex indices must have an integer type");
        }
        property.role = PlyRole::kIndices;
      }
      element.properties.push_back(std::move(property));
      continue;
    }
    return ctx.parse(where + "unknown header keyword " + quote_token(keyword));
  }
  if (!have_format) return ctx.parse("PLY header has no format line");
  if (!have_vertex) return ctx.parse("PLY header has no 'vertex' element");
  if (!have_face) return ctx.parse("PLY header has no 'face' element (point clouds are not solids)");
  for (const PlyElement& element : header.elements) {
    if (element.kind == PlyKind::kVertex) {
      for (PlyRole role : {PlyRole::kX, PlyRole::kY, PlyRole::kZ}) {
        if (std::none_of(element.properties.begin(), element.properties.end(),
                         [role](const PlyProperty& p) { return p.role == role; })) {
          return ctx.parse(std::string("PLY vertex element has no property '") +
                           "xyz"[static_cast<int>(role) - 1] + "'");
        }
      }
    }
    if (element.kind == PlyKind::kFace &&
        std::none_of(element.properties.begin(), element.properties.end(),
                     [](const PlyProperty& p) { return p.role == PlyRole::kIndices; })) {
      return ctx.parse("PLY face element has no 'vertex_indices' list");
    }
  }
  if (header.face_count == 0) return ctx.parse("PLY header announces no faces");
  header.data_offset = pos;
  header.data_line = line_number + 1;
  return header;
}

// Data sources for the element loop below: both return kEnd when the data runs out; the ASCII
// one also returns kBad with a message for a malformed token.
enum class ReadStatus : std::uint8_t { kOk, kEnd, kBad };

template <class T>
T load(const char* p, bool swap) {
  std::array<char, sizeof(T)> raw;
  std::memcpy(raw.data(), p, sizeof(T));
  if (swap) std::reverse(raw.begin(), raw.end());
  return std::bit_cast<T>(raw);
}

class BinarySource {
 public:
  static constexpr bool kBinary = true;
  BinarySource(std::string_view data, bool swap) : p_(data.data()), end_(data.data() + data.size()), swap_(swap) {}

  ReadStatus real(PlyType type, double& out) {
    if (static_cast<std::size_t>(end_ - p_) < size_of(type)) return ReadStatus::kEnd;
    switch (type) {
      case PlyType::kInt8: out = static_cast<std::int8_t>(*p_); break;
      case PlyType::kUint8: out = static_cast<std::uint8_t>(*p_); break;
      case PlyType::kInt16: out = load<std::int16_t>(p_, swap_); break;
      case PlyType::kUint16: out = load<std::uint16_t>(p_, swap_); break;
      case PlyType::kInt32: out = load<std::int32_t>(p_, swap_); break;
      case PlyType::kUint32: out = load<std::uint32_t>(p_, swap_); break;
      case PlyType::kFloat32: out = load<float>(p_, swap_); break;
      case PlyType::kFloat64: out = load<double>(p_, swap_); break;
    }
    p_ += size_of(type);
    return ReadStatus::kOk;
  }

  ReadStatus integer(PlyType type, std::int64_t& out) {
    if (static_cast<std::size_t>(end_ - p_) < size_of(type)) return ReadStatus::kEnd;
    switch (type) {
      case PlyType::kInt8: out = static_cast<std::int8_t>(*p_); break;
      case PlyType::kUint8: out = static_cast<std::uint8_t>(*p_); break;
      case PlyType::kInt16: out = load<std::int16_t>(p_, swap_); break;
      case PlyType::kUint16: out = load<std::uint16_t>(p_, swap_); break;
      case PlyType::kInt32: out = load<std::int32_t>(p_, swap_); break;
      case PlyType::kUint32: out = load<std::uint32_t>(p_, swap_); break;
      case PlyType::kFloat32:
      case PlyType::kFloat64: return ReadStatus::kBad;  // excluded by the header checks
    }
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
  const char* p_;
  const char* end_;
  bool swap_;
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
    return "line " + str(std::uint64_t{cursor_.line()}) + ": unexpected data after the last element: " +
           quote_token(token);
  }

 private:
  ReadStatus bad(std::string message) {
    problem_ = std::move(message);
    return ReadStatus::kBad;
  }
  TextCursor cursor_;
  std::string problem_;
};

template <class Source>
std::optional<Error> read_ply_elements(Source& source, const PlyHeader& header, TriangleMesh& mesh,
                                       const Context& ctx) {
  // Reserve only when the announced records can fit in the data; otherwise the loop below fails at
  // the truncation point having allocated no more than the data itself holds.
  {
    std::uint64_t available = source.remaining() + (Source::kBinary ? 0 : 1);
    bool plausible = true;
    for (const PlyElement& element : header.elements) {
      const std::uint64_t record = Source::kBinary ? element.min_record_bytes() : 2 * element.min_record_tokens();
      if (!fits(element.count, record, available)) {
        plausible = false;
        break;
      }
      available -= element.count * record;
    }
    if (plausible) {
      mesh.vertices.reserve(header.vertex_count);
      mesh.triangles.reserve(header.face_count);
    }
  }

  FanBuilder fan(mesh.triangles);
  for (const PlyElement& element : header.elements) {
    const auto ended = [&](std::uint64_t at) {
      return ctx.parse("expected " + str(element.count) + " " + element.plural() + ", data ends at " +
                       element.singular() + " " + str(at) + source.where());
    };
    const auto failure = [&](ReadStatus status, std::uint64_t at) {
      if (status == ReadStatus::kEnd) return ended(at);
      return ctx.parse(element.singular() + " " + str(at) + source.where() + ": " + source.problem());
    };

    if (element.properties.empty()) continue;  // records without properties occupy no data
    if constexpr (Source::kBinary) {
      if (element.kind == PlyKind::kOther && element.fixed_size()) {
        const std::uint64_t done = source.skip_records(element.count, element.min_record_bytes());
        if (done != element.count) return ended(done);
        continue;
      }
    }

    for (std::uint64_t i = 0; i < element.count; ++i) {
      Vec3 v;
      for (const PlyProperty& property : element.properties) {
        if (property.is_list) {
          std::int64_t n = 0;
          if (const ReadStatus s = source.integer(property.count_type, n); s != ReadStatus::kOk) {
            return failure(s, i);
          }
          if (property.role == PlyRole::kIndices) {
            if (n < 3) {
              return ctx.parse("face " + str(i) + source.where() + ": has " + str(n) +
                               " vertices, at least 3 needed");
            }
            // A corrupt count is a truncation, not a limit problem, when the data cannot hold it.
            if (!source.can_hold(static_cast<std::uint64_t>(n), property.type)) return ended(i);
            if (auto e = check_triangle_budget(ctx, mesh.triangles.size() + static_cast<std::uint64_t>(n) - 2,
                                               "faces triangulate to at least")) {
              return e;
            }
            fan.begin();
            for (std::int64_t k = 0; k < n; ++k) {
              std::int64_t index = 0;
              if (const ReadStatus s = source.integer(property.type, index); s != ReadStatus::kOk) {
                return failure(s, i);
              }
              if (index < 0 || static_cast<std::uint64_t>(index) >= header.vertex_count) {
                return ctx.parse("face " + str(i) + source.where() + ": vertex index " + str(index) +
                                 " out of range [0, " + str(header.vertex_count) + ")");
              }
              fan.add(static_cast<std::uint32_t>(index));
            }
          } else {
            if (n < 0) {
              return ctx.parse(element.singular() + " " + str(i) + source.where() + ": list '" +
                               property.name + "' has negative length " + str(n));
            }
            if (const ReadStatus s = source.skip(property.type, static_cast<std::uint64_t>(n));
                s != ReadStatus::kOk) {
              return failure(s, i);
            }
          }
        } else if (property.role == PlyRole::kX || property.role == PlyRole::kY || property.role == PlyRole::kZ) {
          if (const ReadStatus s = source.real(property.type, v[static_cast<int>(property.role) - 1]);
              s != ReadStatus::kOk) {
            return failure(s, i);
          }
        } else {
          if (const ReadStatus s = source.skip(property.type, 1); s != ReadStatus::kOk) return failure(s, i);
        }
      }
      if (element.kind == PlyKind::kVertex) {
        if (const int axis = non_finite_axis(v); axis >= 0) {
          return ctx.parse("vertex " + str(i) + source.where() + ": " + non_finite_message(v, axis));
        }
        mesh.vertices.push_back(v);
      }
    }
  }
  if (auto trailing = source.trailing()) return ctx.parse(*trailing);
  return std::nullopt;
}

Result<TriangleMesh> parse_ply(std::string_view bytes, const Context& ctx) {
  auto header = parse_ply_header(bytes, ctx);
  if (!header) return header.error();
  const std::string_view data = bytes.substr(header->data_offset);
  TriangleMesh mesh;
  std::optional<Error> error;
  if (header->encoding == PlyEncoding::kAscii) {
    AsciiSource source(data, header->data_line);
    error = read_ply_elements(source, *header, mesh, ctx);
  } else {
    const bool file_little = header->encoding == PlyEncoding::kLittleEndian;
    const bool host_little = std::endian::native == std::endian::little;
    BinarySource source(data, file_little != host_little);
    error = read_ply_elements(source, *header, mesh, ctx);
  }
  if (error) return *error;
  return mesh;
}

// ---------------------------------------------------------------------------------------------
// STL

// Merges vertices with equal coordinates (STL stores every triangle corner separately). Equality
// is bitwise after mapping -0 to +0, i.e. ordinary == on finite doubles. Open addressing keeps it
// to one flat allocation. The hash is seeded per welder (time and address) so that uploaded
// coordinates cannot be crafted to collide; the vertex order does not depend on it.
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

bool is_binary_stl_size(std::string_view bytes) {
  if (bytes.size() < 84) return false;
  const auto count = load<std::uint32_t>(bytes.data() + 80, std::endian::native != std::endian::little);
  return 84 + 50 * std::uint64_t{count} == bytes.size();
}

bool starts_with_solid(std::string_view bytes) {
  std::size_t i = 0;
  while (i < bytes.size() && is_space(bytes[i])) ++i;
  return bytes.size() - i >= 5 && iequals(bytes.substr(i, 5), "solid") &&
         (bytes.size() - i == 5 || is_space(bytes[i + 5]));
}

Result<TriangleMesh> parse_stl_binary(std::string_view bytes, const Context& ctx) {
  if (bytes.size() < 84) {
    return ctx.parse("not an STL file: " + str(std::uint64_t{bytes.size()}) +
                     " bytes is too short for a binary STL (84-byte header) and it does not start with 'solid'");
  }
  const auto count = load<std::uint32_t>(bytes.data() + 80, std::endian::native != std::endian::little);
  // The size rule comes first: a count the file cannot hold is corruption (kParse), and only a
  // consistent file that is really that large is a limit problem.
  const std::uint64_t available = (bytes.size() - 84) / 50;
  if (available < count) {
    return ctx.parse("binary STL: expected " + str(std::uint64_t{count}) + " triangles, data ends at triangle " +
                     str(available));
  }
  if (available > count || (bytes.size() - 84) % 50 != 0) {
    return ctx.parse("binary STL: header announces " + str(std::uint64_t{count}) + " triangles (" +
                     str(84 + 50 * std::uint64_t{count}) + " bytes) but the file has " +
                     str(std::uint64_t{bytes.size()}) + " bytes");
  }
  if (auto e = check_triangle_budget(ctx, count, "binary STL header announces")) return *e;
  TriangleMesh mesh;
  mesh.triangles.reserve(count);
  mesh.vertices.reserve(std::min<std::size_t>(count / 2 + 16, ctx.limits.max_vertices));
  VertexWelder welder(mesh.vertices);
  welder.reserve(count / 2 + 16);  // a closed mesh has about T/2 vertices
  const bool swap = std::endian::native != std::endian::little;
  const char* p = bytes.data() + 84;
  for (std::uint32_t t = 0; t < count; ++t, p += 50) {
    Triangle triangle{};
    for (int corner = 0; corner < 3; ++corner) {
      const char* q = p + 12 + 12 * corner;  // skip the facet normal
      const Vec3 v{load<float>(q, swap), load<float>(q + 4, swap), load<float>(q + 8, swap)};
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

Result<TriangleMesh> parse_stl_ascii(std::string_view bytes, const Context& ctx) {
  TextCursor cursor(bytes, 1, false);
  TriangleMesh mesh;
  VertexWelder welder(mesh.vertices);
  FanBuilder fan(mesh.triangles);
  std::string_view token;
  const auto where = [&] { return "line " + str(std::uint64_t{cursor.line()}) + ": "; };
  const auto expect = [&](std::string_view keyword) -> std::optional<Error> {
    if (!cursor.next(token)) return ctx.parse("data ends where '" + std::string(keyword) + "' was expected" + at_line(cursor.line()));
    if (!iequals(token, keyword)) return ctx.parse(where() + "expected '" + std::string(keyword) + "', got " + quote_token(token));
    return std::nullopt;
  };

  if (auto e = expect("solid")) return *e;
  cursor.skip_line();  // solid name
  std::uint64_t facet = 0;
  while (true) {
    if (!cursor.next(token)) return ctx.parse("data ends inside a solid (no 'endsolid')" + at_line(cursor.line()));
    if (iequals(token, "endsolid")) {
      cursor.skip_line();
      if (!cursor.next(token)) break;
      // Several solids may be concatenated in one file.
      if (!iequals(token, "solid")) return ctx.parse(where() + "expected 'solid' or the end of the file, got " + quote_token(token));
      cursor.skip_line();
      continue;
    }
    if (!iequals(token, "facet")) return ctx.parse(where() + "expected 'facet' or 'endsolid', got " + quote_token(token));
    if (auto e = expect("normal")) return *e;
    for (int i = 0; i < 3; ++i) {
      double ignored = 0;  // the normal is recomputed from the vertices, so nan here is harmless
      if (!cursor.next(token)) return ctx.parse("data ends inside facet " + str(facet) + at_line(cursor.line()));
      if (!parse_double(token, ignored)) return ctx.parse(where() + "expected a number, got " + quote_token(token));
    }
    if (auto e = expect("outer")) return *e;
    if (auto e = expect("loop")) return *e;
    fan.begin();
    std::uint64_t corners = 0;
    while (true) {
      if (!cursor.next(token)) return ctx.parse("data ends inside facet " + str(facet) + at_line(cursor.line()));
      if (iequals(token, "endloop")) break;
      if (!iequals(token, "vertex")) return ctx.parse(where() + "expected 'vertex' or 'endloop', got " + quote_token(token));
      Vec3 v;
      for (int axis = 0; axis < 3; ++axis) {
        if (!cursor.next(token)) return ctx.parse("data ends inside facet " + str(facet) + at_line(cursor.line()));
        if (!parse_double(token, v[axis])) return ctx.parse(where() + "expected a number, got " + quote_token(token));
      }
      if (const int axis = non_finite_axis(v); axis >= 0) {
        return ctx.parse("facet " + str(facet) + at_line(cursor.line()) + ": " + non_finite_message(v, axis));
      }
      fan.add(welder.index_of(v));
      if (auto e = check_vertex_budget(ctx, mesh.vertices.size(), "ASCII STL has at least")) return *e;
      if (auto e = check_triangle_budget(ctx, mesh.triangles.size(), "ASCII STL has at least")) return *e;
      ++corners;
    }
    if (corners < 3) {
      return ctx.parse("facet " + str(facet) + at_line(cursor.line()) + ": has " + str(corners) +
                       " vertices, at least 3 needed");
    }
    if (auto e = expect("endfacet")) return *e;
    ++facet;
  }
  if (mesh.triangles.empty()) return ctx.parse("ASCII STL has no facets");
  return mesh;
}

Result<TriangleMesh> parse_stl(std::string_view bytes, const Context& ctx) {
  if (is_binary_stl_size(bytes)) return parse_stl_binary(bytes, ctx);
  // A binary header may start with "solid" too; ASCII STL is text, and a binary count field
  // below 2^24 triangles always holds a zero byte.
  const std::string_view head = bytes.substr(0, 1024);
  if (starts_with_solid(bytes) && head.find('\0') == std::string_view::npos) return parse_stl_ascii(bytes, ctx);
  return parse_stl_binary(bytes, ctx);
}

// ---------------------------------------------------------------------------------------------
// OBJ

Result<TriangleMesh> parse_obj(std::string_view bytes, const Context& ctx) {
  // Statements that carry no geometry for a polygonal solid.
  static constexpr std::string_view kIgnored[] = {
      "vn", "vt", "vp", "g", "o", "s", "usemtl", "mtllib", "l", "p", "mg", "bevel", "c_interp",
      "d_interp", "lod", "usemap", "maplib", "shadow_obj", "trace_obj", "ctech", "stech"};
  // Free-form geometry would change the surface; refusing is better than dropping it silently.
  static constexpr std::string_view kFreeForm[] = {"cstype", "deg", "bmat", "step", "curv", "curv2", "surf",
                                                   "parm", "trim", "hole", "scrv", "sp", "end", "con"};

  TriangleMesh mesh;
  FanBuilder fan(mesh.triangles);
  struct ForwardReference {
    std::uint64_t face;
    std::size_t line;
    std::int64_t written;  // as in the file (1-based)
  };
  std::vector<ForwardReference> forward;  // positive indices to vertices not yet defined
  std::uint64_t face_number = 0;
  std::size_t line_number = 0;
  std::vector<std::string_view> words;
  bool any_statement = false;

  for (std::size_t pos = 0; pos < bytes.size();) {
    const std::size_t newline = bytes.find('\n', pos);
    const std::size_t end = newline == std::string_view::npos ? bytes.size() : newline;
    std::string_view line = bytes.substr(pos, end - pos);
    pos = end + 1;
    ++line_number;
    if (const std::size_t hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);

    words.clear();
    for (std::size_t i = 0; i < line.size();) {
      while (i < line.size() && is_blank(line[i])) ++i;
      const std::size_t start = i;
      while (i < line.size() && !is_blank(line[i])) ++i;
      if (i > start) words.push_back(line.substr(start, i - start));
    }
    if (words.empty()) continue;
    any_statement = true;
    const std::string_view keyword = words[0];
    const std::string at = at_line(line_number);

    if (keyword == "v") {
      const std::uint64_t index = mesh.vertices.size();
      if (words.size() < 4) {
        return ctx.parse("vertex " + str(index) + at + ": expected 3 coordinates, got " + str(std::uint64_t{words.size() - 1}));
      }
      Vec3 v;
      for (int axis = 0; axis < 3; ++axis) {
        if (!parse_double(words[1 + axis], v[axis])) {
          return ctx.parse("vertex " + str(index) + at + ": expected a number, got " + quote_token(words[1 + axis]));
        }
      }
      if (const int axis = non_finite_axis(v); axis >= 0) {
        return ctx.parse("vertex " + str(index) + at + ": " + non_finite_message(v, axis));
      }
      if (auto e = check_vertex_budget(ctx, index + 1, "OBJ file has at least")) return *e;
      mesh.vertices.push_back(v);  // an optional w or vertex colour after x y z is ignored
    } else if (keyword == "f") {
      const std::string where = "face " + str(face_number) + at + ": ";
      if (words.size() < 4) {
        return ctx.parse(where + "has " + str(std::uint64_t{words.size() - 1}) + " vertices, at least 3 needed");
      }
      if (auto e = check_triangle_budget(ctx, mesh.triangles.size() + words.size() - 3, "faces triangulate to at least")) {
        return *e;
      }
      const auto defined = static_cast<std::int64_t>(mesh.vertices.size());
      fan.begin();
      for (std::size_t k = 1; k < words.size(); ++k) {
        // "v", "v/vt", "v//vn", "v/vt/vn": only the vertex index matters.
        const std::string_view corner = words[k];
        const std::string_view written_text = corner.substr(0, corner.find('/'));
        std::int64_t written = 0;
        if (!parse_integer(written_text, written)) {
          return ctx.parse(where + "expected a vertex index, got " + quote_token(corner));
        }
        std::int64_t index = 0;
        if (written > 0) {
          index = written - 1;
          if (index >= defined) {
            if (index > std::numeric_limits<std::uint32_t>::max()) {
              return ctx.parse(where + "vertex index " + str(written) + " out of range");
            }
            forward.push_back({face_number, line_number, written});
          }
        } else if (written < 0) {
          index = defined + written;  // -1 is the most recently defined vertex
          if (index < 0) {
            return ctx.parse(where + "relative vertex index " + str(written) + " refers before the first vertex (" +
                             str(defined) + " defined so far)");
          }
        } else {
          return ctx.parse(where + "vertex index 0 is invalid (OBJ indices start at 1)");
        }
        fan.add(static_cast<std::uint32_t>(index));
      }
      ++face_number;
    } else if (std::find(std::begin(kIgnored), std::end(kIgnored), keyword) != std::end(kIgnored)) {
      continue;
    } else if (std::find(std::begin(kFreeForm), std::end(kFreeForm), keyword) != std::end(kFreeForm)) {
      return ctx.parse("line " + str(std::uint64_t{line_number}) + ": OBJ free-form geometry (" + quote_token(keyword) +
                       ") is not supported");
    } else {
      return ctx.parse("line " + str(std::uint64_t{line_number}) + ": unknown OBJ statement " + quote_token(keyword));
    }
  }
  if (!any_statement) return ctx.parse("empty input (no OBJ statements)");
  const auto total = static_cast<std::int64_t>(mesh.vertices.size());
  for (const ForwardReference& ref : forward) {
    if (ref.written > total) {
      return ctx.parse("face " + str(ref.face) + at_line(ref.line) + ": vertex index " + str(ref.written) +
                       " out of range [1, " + str(total) + "]");
    }
  }
  if (mesh.triangles.empty()) return ctx.parse("OBJ file has no faces");
  return mesh;
}

// ---------------------------------------------------------------------------------------------
// Format detection

MeshFormat sniff(std::string_view bytes) {
  if (bytes.starts_with("ply\n") || bytes.starts_with("ply\r\n")) return MeshFormat::kPly;
  {
    TextCursor cursor(bytes.substr(0, 4096), 1, true);
    std::string_view token;
    if (cursor.next(token) && is_off_keyword(token)) return MeshFormat::kOff;
  }
  if (is_binary_stl_size(bytes) || starts_with_solid(bytes)) return MeshFormat::kStl;
  // OBJ is the fallback for text; binary bytes are nothing we know.
  const std::string_view head = bytes.substr(0, 4096);
  const bool binary = std::any_of(head.begin(), head.end(), [](char c) {
    const auto u = static_cast<unsigned char>(c);
    return u < 0x20 && !is_space(c);
  });
  return binary ? MeshFormat::kUnknown : MeshFormat::kObj;
}

// ---------------------------------------------------------------------------------------------
// Writing

void append_le(std::string& out, const void* value, std::size_t size) {
  const auto* bytes = static_cast<const char*>(value);
  if constexpr (std::endian::native == std::endian::little) {
    out.append(bytes, size);
  } else {
    for (std::size_t i = size; i-- > 0;) out.push_back(bytes[i]);
  }
}

std::string ply_bytes(const TriangleMesh& mesh, bool as_float) {
  std::string out = "ply\nformat binary_little_endian 1.0\ncomment written by chihat\n";
  out += "element vertex " + std::to_string(mesh.vertices.size()) + "\n";
  const char* type = as_float ? "float" : "double";
  for (const char* axis : {"x", "y", "z"}) out += std::string("property ") + type + " " + axis + "\n";
  out += "element face " + std::to_string(mesh.triangles.size()) + "\n";
  out += "property list uchar uint vertex_indices\nend_header\n";
  out.reserve(out.size() + mesh.vertices.size() * (as_float ? 12 : 24) + mesh.triangles.size() * 13);
  for (const Vec3& v : mesh.vertices) {
    for (int axis = 0; axis < 3; ++axis) {
      if (as_float) {
        const auto f = static_cast<float>(v[axis]);
        append_le(out, &f, sizeof f);
      } else {
        const double d = v[axis];
        append_le(out, &d, sizeof d);
      }
    }
  }
  for (const Triangle& t : mesh.triangles) {
    out.push_back(3);
    for (const std::uint32_t index : t) append_le(out, &index, sizeof index);
  }
  return out;
}

std::string obj_bytes(const TriangleMesh& mesh) {
  std::string out = "# written by chihat\n";
  out.reserve(mesh.vertices.size() * 72 + mesh.triangles.size() * 24);
  char buffer[32];
  for (const Vec3& v : mesh.vertices) {
    out += 'v';
    for (int axis = 0; axis < 3; ++axis) {
      // to_chars with precision 17 is %.17g without the locale: every double round-trips.
      const auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, v[axis], std::chars_format::general, 17);
      out += ' ';
      out.append(buffer, ec == std::errc() ? end : buffer);
    }
    out += '\n';
  }
  for (const Triangle& t : mesh.triangles) {
    out += 'f';
    for (const std::uint32_t index : t) {
      out += ' ';
      out += std::to_string(std::uint64_t{index} + 1);
    }
    out += '\n';
  }
  return out;
}

std::string errno_text(int error_number) { return std::generic_category().message(error_number); }

}  // namespace

MeshFormat format_from_extension(const std::filesystem::path& path) {
  std::string extension = path.extension().string();
  for (char& c : extension) {
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c + 32);
  }
  if (extension == ".obj") return MeshFormat::kObj;
  if (extension == ".off") return MeshFormat::kOff;
  if (extension == ".ply") return MeshFormat::kPly;
  if (extension == ".stl") return MeshFormat::kStl;
  return MeshFormat::kUnknown;
}

const char* to_string(MeshFormat format) noexcept {
  switch (format) {
    case MeshFormat::kUnknown: return "unknown";
    case MeshFormat::kObj: return "obj";
    case MeshFormat::kOff: return "off";
    case MeshFormat::kPly: return "ply";
    case MeshFormat::kStl: return "stl";
  }
  return "unknown";
}

Result<TriangleMesh> parse_mesh(std::string_view bytes, MeshFormat format, std::string_view name,
                                const MeshLimits& limits) {
  const Context ctx{name, limits};
  if (bytes.size() > limits.max_file_bytes) {
    return ctx.limit("input is " + str(std::uint64_t{bytes.size()}) + " bytes, more than the limit of " +
                     str(std::uint64_t{limits.max_file_bytes}));
  }
  if (bytes.empty()) return ctx.parse("empty input");
  const bool sniffed = format == MeshFormat::kUnknown;
  if (sniffed) {
    format = sniff(bytes);
    if (format == MeshFormat::kUnknown) {
      return ctx.parse("unrecognised mesh format: binary data that is not PLY, OFF or binary STL");
    }
  }
  Result<TriangleMesh> result = [&]() -> Result<TriangleMesh> {
    switch (format) {
      case MeshFormat::kObj: return parse_obj(bytes, ctx);
      case MeshFormat::kOff: return parse_off(bytes, ctx);
      case MeshFormat::kPly: return parse_ply(bytes, ctx);
      case MeshFormat::kStl: return parse_stl(bytes, ctx);
      case MeshFormat::kUnknown: break;
    }
    return ctx.parse("unrecognised mesh format");
  }();
  if (!result.ok() && sniffed && result.error().code == ErrorCode::kParse) {
    // Say which reader was guessed, since the message is phrased in that format's terms.
    return make_error(ErrorCode::kParse, result.error().message + " (format detected from content: " +
                                             to_string(format) + ")");
  }
  return result;
}

Result<TriangleMesh> read_mesh(const std::filesystem::path& path, const MeshLimits& limits) {
  const std::string name = path.string();
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) {
    return make_error(ErrorCode::kIo, name + ": cannot open: " + (ec ? ec.message() : "no such file"));
  }
  if (!std::filesystem::is_regular_file(status)) return make_error(ErrorCode::kIo, name + ": not a regular file");
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) return make_error(ErrorCode::kIo, name + ": cannot read the size: " + ec.message());
  if (size > limits.max_file_bytes) {
    return make_error(ErrorCode::kLimit, name + ": file is " + std::to_string(size) +
                                             " bytes, more than the limit of " + std::to_string(limits.max_file_bytes));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return make_error(ErrorCode::kIo, name + ": cannot open: " + errno_text(errno));
  std::string bytes(static_cast<std::size_t>(size), '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(size));
  if (static_cast<std::uintmax_t>(in.gcount()) != size) {
    return make_error(ErrorCode::kIo, name + ": read " + std::to_string(in.gcount()) + " of " +
                                          std::to_string(size) + " bytes");
  }
  // A file that grew since the size was taken would be read partially; refuse rather than guess.
  if (in.peek() != std::char_traits<char>::eof()) {
    return make_error(ErrorCode::kIo, name + ": file changed while it was read");
  }
  return parse_mesh(bytes, format_from_extension(path), name, limits);
}

Result<std::string> encode_mesh(const TriangleMesh& mesh, MeshFormat format, bool as_float) {
  if (format == MeshFormat::kPly) return ply_bytes(mesh, as_float);
  if (format == MeshFormat::kObj) return obj_bytes(mesh);
  return make_error(ErrorCode::kInvalidArgument,
                    std::string("cannot encode a mesh as ") + to_string(format) + " (use ply or obj)");
}

Result<bool> write_mesh(const TriangleMesh& mesh, const std::filesystem::path& path, bool as_float) {
  const MeshFormat format = format_from_extension(path);
  if (format == MeshFormat::kPly) return write_file_atomically(path, ply_bytes(mesh, as_float));
  if (format == MeshFormat::kObj) return write_file_atomically(path, obj_bytes(mesh));
  return make_error(ErrorCode::kInvalidArgument,
                    path.string() + ": unsupported output format (use .ply or .obj)");
}

}  // namespace chihat
