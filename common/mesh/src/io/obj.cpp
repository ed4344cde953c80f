// Wavefront OBJ reader (polygonal subset: "v" and "f" statements, absolute and relative indices,
// forward references) and writer.
#include <algorithm>
#include <charconv>
#include <cstdint>
#include <iterator>
#include <limits>
#include <string>
#include <vector>

#include "formats.hpp"

namespace chihat::mesh_io_detail {
namespace {

// Statements that carry no geometry for a polygonal solid.
constexpr std::string_view kIgnored[] = {
    "vn", "vt", "vp", "g", "o", "s", "usemtl", "mtllib", "l", "p", "mg", "bevel", "c_interp",
    "d_interp", "lod", "usemap", "maplib", "shadow_obj", "trace_obj", "ctech", "stech"};
// Free-form geometry would change the surface; refusing is better than dropping it silently.
constexpr std::string_view kFreeForm[] = {"cstype", "deg", "bmat", "step", "curv", "curv2", "surf",
                                          "parm", "trim", "hole", "scrv", "sp", "end", "con"};

template <std::size_t N>
bool is_one_of(std::string_view keyword, const std::string_view (&list)[N]) {
  return std::find(std::begin(list), std::end(list), keyword) != std::end(list);
}

class ObjReader {
 public:
  explicit ObjReader(const Context& ctx) : ctx_(ctx), fan_(mesh_.triangles) {}

  Result<TriangleMesh> read(std::string_view bytes) {
    LineReader lines(bytes);
    std::string_view line;
    std::vector<std::string_view> words;
    while (lines.next(line)) {
      if (const std::size_t hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);
      split_words(line, words);
      if (words.empty()) continue;
      any_statement_ = true;
      if (auto e = statement(words, lines.number())) return *e;
    }
    return finish();
  }

 private:
  struct ForwardReference {
    std::uint64_t face;
    std::size_t line;
    std::int64_t written;  // as in the file (1-based)
  };

  std::optional<Error> statement(const std::vector<std::string_view>& words, std::size_t line_number) {
    const std::string_view keyword = words[0];
    if (keyword == "v") return vertex_statement(words, at_line(line_number));
    if (keyword == "f") return face_statement(words, line_number);
    if (is_one_of(keyword, kIgnored)) return std::nullopt;
    if (is_one_of(keyword, kFreeForm)) {
      return ctx_.parse(line_prefix(line_number) + "OBJ free-form geometry (" + quote_token(keyword) +
                        ") is not supported");
    }
    return ctx_.parse(line_prefix(line_number) + "unknown OBJ statement " + quote_token(keyword));
  }

  std::optional<Error> vertex_statement(const std::vector<std::string_view>& words, const std::string& at) {
    const std::uint64_t index = mesh_.vertices.size();
    if (words.size() < 4) {
      return ctx_.parse("vertex " + str(index) + at + ": expected 3 coordinates, got " +
                        str(std::uint64_t{words.size() - 1}));
    }
    Vec3 v;
    for (int axis = 0; axis < 3; ++axis) {
      if (!parse_double(words[1 + axis], v[axis])) {
        return ctx_.parse("vertex " + str(index) + at + ": expected a number, got " + quote_token(words[1 + axis]));
      }
    }
    if (const int axis = non_finite_axis(v); axis >= 0) {
      return ctx_.parse("vertex " + str(index) + at + ": " + non_finite_message(v, axis));
    }
    if (auto e = check_vertex_budget(ctx_, index + 1, "OBJ file has at least")) return e;
    mesh_.vertices.push_back(v);  // an optional w or vertex colour after x y z is ignored
    return std::nullopt;
  }

  std::optional<Error> face_statement(const std::vector<std::string_view>& words, std::size_t line_number) {
    const std::string where = "face " + str(face_number_) + at_line(line_number) + ": ";
    if (words.size() < 4) {
      return ctx_.parse(where + "has " + str(std::uint64_t{words.size() - 1}) + " vertices, at least 3 needed");
    }
    if (auto e = check_triangle_budget(ctx_, mesh_.triangles.size() + words.size() - 3, "faces triangulate to at least")) {
      return e;
    }
    const auto defined = static_cast<std::int64_t>(mesh_.vertices.size());
    fan_.begin();
    for (std::size_t k = 1; k < words.size(); ++k) {
      // "v", "v/vt", "v//vn", "v/vt/vn": only the vertex index matters.
      const std::string_view corner = words[k];
      std::int64_t written = 0;
      if (!parse_integer(corner.substr(0, corner.find('/')), written)) {
        return ctx_.parse(where + "expected a vertex index, got " + quote_token(corner));
      }
      std::int64_t index = 0;
      if (written > 0) {
        index = written - 1;
        if (index >= defined) {
          if (index > std::numeric_limits<std::uint32_t>::max()) {
            return ctx_.parse(where + "vertex index " + str(written) + " out of range");
          }
          forward_.push_back({face_number_, line_number, written});
        }
      } else if (written < 0) {
        index = defined + written;  // -1 is the most recently defined vertex
        if (index < 0) {
          return ctx_.parse(where + "relative vertex index " + str(written) + " refers before the first vertex (" +
                            str(defined) + " defined so far)");
        }
      } else {
        return ctx_.parse(where + "vertex index 0 is invalid (OBJ indices start at 1)");
      }
      fan_.add(static_cast<std::uint32_t>(index));
    }
    ++face_number_;
    return std::nullopt;
  }

  // Forward references can only be checked once every vertex is known.
  Result<TriangleMesh> finish() {
    if (!any_statement_) return ctx_.parse("empty input (no OBJ statements)");
    const auto total = static_cast<std::int64_t>(mesh_.vertices.size());
    for (const ForwardReference& ref : forward_) {
      if (ref.written > total) {
        return ctx_.parse("face " + str(ref.face) + at_line(ref.line) + ": vertex index " + str(ref.written) +
                          " out of range [1, " + str(total) + "]");
      }
    }
    if (mesh_.triangles.empty()) return ctx_.parse("OBJ file has no faces");
    return std::move(mesh_);
  }

  const Context& ctx_;
  TriangleMesh mesh_;
  FanBuilder fan_;
  std::vector<ForwardReference> forward_;  // positive indices to vertices not yet defined
  std::uint64_t face_number_ = 0;
  bool any_statement_ = false;
};

}  // namespace

Result<TriangleMesh> parse_obj(std::string_view bytes, const Context& ctx) { return ObjReader(ctx).read(bytes); }

std::string obj_bytes(const TriangleMesh& mesh, std::span<const Vec3> normals) {
  std::string out = "# written by chihat\n";
  out.reserve(mesh.vertices.size() * (normals.empty() ? 72 : 144) + mesh.triangles.size() * (normals.empty() ? 24 : 48));
  char buffer[32];
  auto put = [&](const char* statement, Vec3 v) {
    out += statement;
    for (int axis = 0; axis < 3; ++axis) {
      // to_chars with precision 17 is %.17g without the locale: every double round-trips.
      const auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, v[axis], std::chars_format::general, 17);
      out += ' ';
      out.append(buffer, ec == std::errc() ? end : buffer);
    }
    out += '\n';
  };
  for (const Vec3& v : mesh.vertices) put("v", v);
  for (const Vec3& n : normals) put("vn", n);
  for (const Triangle& t : mesh.triangles) {
    out += 'f';
    for (const std::uint32_t index : t) {
      const std::string i = std::to_string(std::uint64_t{index} + 1);
      out += ' ';
      out += i;
      if (!normals.empty()) out += "//" + i;  // vertex i has normal i
    }
    out += '\n';
  }
  return out;
}

}  // namespace chihat::mesh_io_detail
