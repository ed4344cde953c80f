// OFF reader (Geomview Object File Format, ASCII): "OFF" or a variant keyword (COFF, NOFF,
// STOFF), "V F E" counts, V vertex lines, F polygon lines "n i0 ... i(n-1)"; '#' comments.
#include <cstdint>
#include <string>

#include "formats.hpp"

namespace chihat::mesh_io_detail {
namespace {

struct OffCounts {
  std::uint64_t vertices = 0;
  std::uint64_t faces = 0;
};

// The keyword (optional, some writers omit it) and the counts line; leaves the cursor on the
// first vertex. Refuses 4D, n-dimensional and binary OFF, which need other readers.
Result<OffCounts> read_off_header(TextCursor& cursor, const Context& ctx) {
  std::string_view token;
  if (!cursor.next(token)) return ctx.parse("empty input (no OFF header)");
  if (is_off_keyword(token)) {
    const std::string_view prefix = token.substr(0, token.size() - 3);
    if (prefix.find_first_of("4n") != std::string_view::npos) {
      return ctx.parse(line_prefix(cursor.line()) + quote_token(token) +
                       " (4D or n-dimensional OFF) is not supported");
    }
    if (cursor.peek_on_line() == "BINARY") {
      return ctx.parse(line_prefix(cursor.line()) + "binary OFF is not supported");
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
      return ctx.parse(line_prefix(cursor.line()) + "expected a " + (i == 0 ? "vertex" : "face") +
                       " count, got " + quote_token(token));
    }
  }
  if (cursor.line() == counts_line) {
    const std::string_view edges = cursor.peek_on_line();
    std::int64_t ignored = 0;
    if (!edges.empty() && !parse_integer(edges, ignored)) {
      return ctx.parse(line_prefix(cursor.line()) + "expected an edge count, got " + quote_token(edges));
    }
    cursor.skip_line();
  }
  return OffCounts{static_cast<std::uint64_t>(counts[0]), static_cast<std::uint64_t>(counts[1])};
}

std::optional<Error> read_off_vertices(TextCursor& cursor, std::uint64_t vertex_count, TriangleMesh& mesh,
                                       const Context& ctx) {
  std::string_view token;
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
  return std::nullopt;
}

std::optional<Error> read_off_faces(TextCursor& cursor, std::uint64_t face_count, TriangleMesh& mesh,
                                    const Context& ctx) {
  const std::uint64_t vertex_count = mesh.vertices.size();
  std::string_view token;
  FanBuilder fan(mesh.triangles);
  for (std::uint64_t f = 0; f < face_count; ++f) {
    if (!cursor.next(token)) {
      return ctx.parse("expected " + str(face_count) + " faces, data ends at face " + str(f) +
                       at_line(cursor.line()));
    }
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
      return e;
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
  return std::nullopt;
}

}  // namespace

bool is_off_keyword(std::string_view token) {
  if (token.size() < 3 || token.substr(token.size() - 3) != "OFF") return false;
  return token.substr(0, token.size() - 3).find_first_not_of("STCN4n") == std::string_view::npos;
}

Result<TriangleMesh> parse_off(std::string_view bytes, const Context& ctx) {
  TextCursor cursor(bytes, 1, true);
  const auto counts = read_off_header(cursor, ctx);
  if (!counts) return counts.error();
  const std::uint64_t vertex_count = counts->vertices;
  const std::uint64_t face_count = counts->faces;
  if (auto e = check_vertex_budget(ctx, vertex_count, "header announces")) return *e;
  if (auto e = check_triangle_budget(ctx, face_count, "header announces at least")) return *e;
  if (face_count == 0) return ctx.parse("header announces no faces");

  TriangleMesh mesh;
  // "0 0 0\n" is the shortest vertex and "3 0 0 0\n" the shortest face: reserve only what the
  // remaining bytes can hold, so a lying header costs no memory and fails at the truncation.
  const std::uint64_t available = cursor.remaining() + 1;
  if (fits(vertex_count, 6, available) && fits(face_count, 8, available - vertex_count * 6)) {
    mesh.vertices.reserve(vertex_count);
    mesh.triangles.reserve(face_count);
  }
  if (auto e = read_off_vertices(cursor, vertex_count, mesh, ctx)) return *e;
  if (auto e = read_off_faces(cursor, face_count, mesh, ctx)) return *e;
  std::string_view token;
  if (cursor.next(token)) {
    return ctx.parse(line_prefix(cursor.line()) + "unexpected data after the last face: " + quote_token(token));
  }
  return mesh;
}

}  // namespace chihat::mesh_io_detail
