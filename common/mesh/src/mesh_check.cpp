#include "chihat/mesh/mesh_check.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <numeric>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace chihat {
namespace {

// Neumaier's compensated sum: the volume of a large fine mesh is a sum of millions of small terms
// of both signs, where naive summation loses digits that the transform tests compare against.
class CompensatedSum {
 public:
  void add(double x) {
    const double t = sum_ + x;
    compensation_ += std::abs(sum_) >= std::abs(x) ? (sum_ - t) + x : (x - t) + sum_;
    sum_ = t;
  }
  double value() const { return sum_ + compensation_; }

 private:
  double sum_ = 0, compensation_ = 0;
};

class UnionFind {
 public:
  explicit UnionFind(std::size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), std::uint32_t{0}); }

  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];  // path halving keeps the trees shallow without recursion
      x = parent_[x];
    }
    return x;
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a != b) parent_[std::max(a, b)] = std::min(a, b);
  }

 private:
  std::vector<std::uint32_t> parent_;
};

// One directed use of an undirected edge: key = (min << 32) | max, tag = (triangle << 2) | corner.
// Sorting (key, tag) groups the uses of each edge, in triangle order within the group, with one
// flat allocation instead of a map of per-edge lists.
struct EdgeUse {
  std::uint64_t key;
  std::uint64_t tag;
  friend bool operator<(const EdgeUse& a, const EdgeUse& b) {
    return a.key != b.key ? a.key < b.key : a.tag < b.tag;
  }
};

std::string str(std::uint64_t value) { return std::to_string(value); }

std::string number(double value) {
  char buffer[32];
  const auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, value);
  return ec == std::errc() ? std::string(buffer, end) : std::string("?");
}

// snprintf rather than operator+: GCC 12 -O3 reports a false -Wrestrict on short concatenations.
std::string edge_text(std::uint32_t u, std::uint32_t v) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "(%u, %u)", static_cast<unsigned>(u), static_cast<unsigned>(v));
  return buffer;
}

std::string plural(std::uint64_t n, const char* one, const char* many) {
  return str(n) + " " + (n == 1 ? one : many);
}

enum class EdgeProblem : std::uint8_t { kNone, kBoundary, kOrientation, kNonManifold };

// ---------------------------------------------------------------------------------------------
// Stage 1: what the readers guarantee but a hand-built TriangleMesh may lack.

std::optional<std::string> check_vertices(const TriangleMesh& mesh) {
  const std::size_t vertex_count = mesh.vertices.size();
  if (vertex_count > std::numeric_limits<std::uint32_t>::max()) {
    return "too many vertices (" + str(vertex_count) + ") for 32-bit indices";
  }
  std::size_t bad = 0, first = 0;
  int first_axis = 0;
  for (std::size_t i = 0; i < vertex_count; ++i) {
    for (int axis = 0; axis < 3; ++axis) {
      if (!std::isfinite(mesh.vertices[i][axis])) {
        if (bad++ == 0) {
          first = i;
          first_axis = axis;
        }
        break;
      }
    }
  }
  if (bad == 0) return std::nullopt;
  const double value = mesh.vertices[first][first_axis];
  return "vertex " + str(first) + ": coordinate " + "xyz"[first_axis] + " is " +
         (std::isnan(value) ? "nan" : value > 0 ? "inf" : "-inf") + "; " +
         plural(bad, "non-finite vertex", "non-finite vertices") + " in total";
}

std::optional<std::string> check_indices(const TriangleMesh& mesh) {
  const std::size_t vertex_count = mesh.vertices.size();
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    for (const std::uint32_t index : mesh.triangles[t]) {
      if (index >= vertex_count) {
        return "triangle " + str(t) + ": vertex index " + str(index) + " out of range [0, " + str(vertex_count) + ")";
      }
    }
  }
  if (mesh.triangles.empty()) return "no triangles";
  if (mesh.triangles.size() > std::numeric_limits<std::uint32_t>::max()) {
    return "too many triangles (" + str(mesh.triangles.size()) + ") for 32-bit triangle numbers";
  }
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------
// Stage 2: drop triangles with a repeated index. Returns the map from kept triangles back to the
// caller's numbering (empty when nothing was dropped: the identity), so that every message names
// the triangle as it was given.

std::vector<std::uint32_t> drop_repeated_index_triangles(TriangleMesh& mesh, MeshReport& report) {
  std::vector<std::uint32_t> original;
  std::size_t kept = 0;
  std::size_t first_dropped = 0;
  Triangle first_dropped_triangle{};
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Triangle tri = mesh.triangles[t];
    if (tri[0] == tri[1] || tri[1] == tri[2] || tri[2] == tri[0]) {
      if (report.dropped_triangles++ == 0) {
        first_dropped = t;
        first_dropped_triangle = tri;
        original.resize(t);
        std::iota(original.begin(), original.end(), std::uint32_t{0});
      }
      continue;
    }
    if (report.dropped_triangles > 0) original.push_back(static_cast<std::uint32_t>(t));
    mesh.triangles[kept++] = tri;
  }
  mesh.triangles.resize(kept);
  if (report.dropped_triangles > 0) {
    const Triangle& d = first_dropped_triangle;
    report.warnings.push_back("dropped " + plural(report.dropped_triangles, "triangle", "triangles") +
                              " with a repeated vertex index (first: triangle " + str(first_dropped) + " = (" +
                              str(d[0]) + ", " + str(d[1]) + ", " + str(d[2]) + "))");
  }
  return original;
}

// ---------------------------------------------------------------------------------------------
// Stage 3: the edge map, every directed edge use sorted by undirected edge.

class EdgeUses {
 public:
  explicit EdgeUses(const std::vector<Triangle>& triangles) : triangles_(triangles) {
    uses_.reserve(3 * triangles.size());
    for (std::size_t t = 0; t < triangles.size(); ++t) {
      const Triangle& tri = triangles[t];
      for (std::uint64_t k = 0; k < 3; ++k) {
        const std::uint32_t u = tri[k], v = tri[(k + 1) % 3];
        const std::uint64_t key = (std::uint64_t{std::min(u, v)} << 32) | std::max(u, v);
        uses_.push_back({key, (std::uint64_t{t} << 2) | k});
      }
    }
    std::sort(uses_.begin(), uses_.end());
  }

  std::size_t size() const { return uses_.size(); }
  const EdgeUse& operator[](std::size_t i) const { return uses_[i]; }
  static std::uint64_t triangle(const EdgeUse& e) { return e.tag >> 2; }
  std::uint32_t from(const EdgeUse& e) const { return triangles_[e.tag >> 2][e.tag & 3]; }
  std::uint32_t to(const EdgeUse& e) const { return triangles_[e.tag >> 2][((e.tag & 3) + 1) % 3]; }
  const Triangle& corners(const EdgeUse& e) const { return triangles_[e.tag >> 2]; }

 private:
  const std::vector<Triangle>& triangles_;
  std::vector<EdgeUse> uses_;
};

// ---------------------------------------------------------------------------------------------
// Stage 4: the manifold and orientation check. Every undirected edge must have exactly two uses in
// opposite directions; the census counts each kind of failure and keeps the group of the one met
// first in triangle order.

struct EdgeCensus {
  std::size_t boundary = 0, orientation = 0, non_manifold = 0;
  EdgeProblem first_problem = EdgeProblem::kNone;
  std::size_t first_begin = 0, first_end = 0;  // the uses [begin, end) of the first bad edge
};

EdgeCensus classify_edges(const EdgeUses& edges) {
  EdgeCensus census;
  std::uint64_t first_tag = std::numeric_limits<std::uint64_t>::max();
  for (std::size_t begin = 0; begin < edges.size();) {
    std::size_t end = begin + 1;
    std::size_t forward = edges.from(edges[begin]) < edges.to(edges[begin]) ? 1 : 0;
    while (end < edges.size() && edges[end].key == edges[begin].key) {
      forward += edges.from(edges[end]) < edges.to(edges[end]) ? 1 : 0;
      ++end;
    }
    const std::size_t uses = end - begin;
    EdgeProblem problem = EdgeProblem::kNone;
    if (uses == 1) {
      problem = EdgeProblem::kBoundary;
      ++census.boundary;
    } else if (uses > 2) {
      problem = EdgeProblem::kNonManifold;
      ++census.non_manifold;
    } else if (forward != 1) {
      problem = EdgeProblem::kOrientation;
      ++census.orientation;
    }
    // The group's first use has its smallest tag, i.e. its first triangle and corner.
    if (problem != EdgeProblem::kNone && edges[begin].tag < first_tag) {
      first_tag = edges[begin].tag;
      census.first_problem = problem;
      census.first_begin = begin;
      census.first_end = end;
    }
    begin = end;
  }
  return census;
}

// The message for a census with a problem: the first bad edge in detail, then the totals.
std::string describe_edge_problem(const EdgeCensus& census, const EdgeUses& edges,
                                  const std::vector<std::uint32_t>& original) {
  const auto original_index = [&](std::uint64_t t) -> std::uint64_t { return original.empty() ? t : original[t]; };
  const EdgeUse& first = edges[census.first_begin];
  std::string message;
  if (census.first_problem == EdgeProblem::kBoundary) {
    message = "open mesh: edge " + edge_text(edges.from(first), edges.to(first)) + " of triangle " +
              str(original_index(EdgeUses::triangle(first))) + " has no opposite triangle; " +
              plural(census.boundary, "boundary edge", "boundary edges") + " in total";
  } else if (census.first_problem == EdgeProblem::kOrientation) {
    const EdgeUse& second = edges[census.first_begin + 1];
    const Triangle& a = edges.corners(first);
    const Triangle& b = edges.corners(second);
    const bool duplicate = std::is_permutation(a.begin(), a.end(), b.begin());
    message = "triangles " + str(original_index(EdgeUses::triangle(first))) + " and " +
              str(original_index(EdgeUses::triangle(second))) + " both use edge " +
              edge_text(edges.from(first), edges.to(first)) + " in the same direction: " +
              (duplicate ? "duplicate triangles" : "inconsistent orientation (flipped faces?)") + "; " +
              plural(census.orientation, "such edge", "such edges") + " in total";
  } else {
    const std::size_t begin = census.first_begin, end = census.first_end;
    message = "edge " + edge_text(edges.from(first), edges.to(first)) + " is shared by " + str(end - begin) +
              " triangles (non-manifold): triangles ";
    for (std::size_t i = begin; i < end && i < begin + 6; ++i) {
      message += (i == begin ? "" : ", ") + str(original_index(EdgeUses::triangle(edges[i])));
    }
    if (end - begin > 6) message += ", ...";
    message += "; " + plural(census.non_manifold, "non-manifold edge", "non-manifold edges") + " in total";
  }
  // Mention the other classes too, so one run shows everything that is wrong.
  std::string also;
  const auto mention = [&](EdgeProblem kind, std::size_t n, const char* one, const char* many) {
    if (kind != census.first_problem && n > 0) also += (also.empty() ? "" : ", ") + plural(n, one, many);
  };
  mention(EdgeProblem::kBoundary, census.boundary, "boundary edge", "boundary edges");
  mention(EdgeProblem::kOrientation, census.orientation, "edge used twice in one direction",
          "edges used twice in one direction");
  mention(EdgeProblem::kNonManifold, census.non_manifold, "non-manifold edge", "non-manifold edges");
  if (!also.empty()) message += "; also " + also;
  return message;
}

// ---------------------------------------------------------------------------------------------
// Stage 5: components and genus, on a mesh whose every edge joins exactly two triangles.

constexpr std::uint32_t kNoComponent = std::numeric_limits<std::uint32_t>::max();

struct Components {
  std::vector<std::uint32_t> of_triangle;  // numbered in order of first triangle
  std::size_t count = 0;
};

Components label_components(const EdgeUses& edges, std::size_t triangle_count) {
  UnionFind sets(triangle_count);
  for (std::size_t i = 0; i < edges.size(); i += 2) {
    sets.unite(static_cast<std::uint32_t>(EdgeUses::triangle(edges[i])),
               static_cast<std::uint32_t>(EdgeUses::triangle(edges[i + 1])));
  }
  Components components;
  components.of_triangle.resize(triangle_count);
  std::vector<std::uint32_t> component_of_root(triangle_count, kNoComponent);
  for (std::size_t t = 0; t < triangle_count; ++t) {
    const std::uint32_t root = sets.find(static_cast<std::uint32_t>(t));
    if (component_of_root[root] == kNoComponent) {
      component_of_root[root] = static_cast<std::uint32_t>(components.count++);
    }
    components.of_triangle[t] = component_of_root[root];
  }
  return components;
}

// Σ over components of (2 - χ_c)/2 with χ_c = V_c - E_c + F_c; also counts the vertices no
// triangle references into `unreferenced`.
long genus(const TriangleMesh& mesh, const EdgeUses& edges, const Components& components, std::size_t& unreferenced) {
  const std::vector<std::uint32_t>& component = components.of_triangle;
  std::vector<std::int64_t> euler(components.count, 0);
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) ++euler[component[t]];
  for (std::size_t i = 0; i < edges.size(); i += 2) --euler[component[EdgeUses::triangle(edges[i])]];
  // A vertex counts once in every component that references it. Vertices shared by several
  // components (touching solids) are rare, so they go to a small list sorted at the end.
  std::vector<std::uint32_t> vertex_component(mesh.vertices.size(), kNoComponent);
  std::vector<std::uint64_t> shared;
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    for (const std::uint32_t v : mesh.triangles[t]) {
      if (vertex_component[v] == kNoComponent) {
        vertex_component[v] = component[t];
        ++euler[component[t]];
      } else if (vertex_component[v] != component[t]) {
        shared.push_back((std::uint64_t{component[t]} << 32) | v);
      }
    }
  }
  std::sort(shared.begin(), shared.end());
  shared.erase(std::unique(shared.begin(), shared.end()), shared.end());
  for (const std::uint64_t entry : shared) ++euler[entry >> 32];
  unreferenced = static_cast<std::size_t>(std::count(vertex_component.begin(), vertex_component.end(), kNoComponent));
  std::int64_t twice_genus = 0;
  for (const std::int64_t chi : euler) twice_genus += 2 - chi;
  return static_cast<long>(twice_genus / 2);
}

// ---------------------------------------------------------------------------------------------
// Stage 6: volume, area, zero-area triangles; per-component volumes only to warn about negative
// parts. Summed about the bounding-box centre, compensated.

struct Measures {
  BoundingBox bbox{};
  double volume = 0;
  double area = 0;
  std::size_t zero_area_triangles = 0;
  std::vector<CompensatedSum> component_volume;  // six times the signed volume
};

Measures measure(const TriangleMesh& mesh, const Components& components) {
  Measures m;
  m.bbox = bounding_box(mesh);
  const Vec3 centre = m.bbox.centre();
  CompensatedSum volume_sum, area_sum;
  m.component_volume.resize(components.count);
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Triangle& tri = mesh.triangles[t];
    const Vec3 a = mesh.vertices[tri[0]], b = mesh.vertices[tri[1]], c = mesh.vertices[tri[2]];
    const double six_volume = det(a - centre, b - centre, c - centre);
    volume_sum.add(six_volume);
    m.component_volume[components.of_triangle[t]].add(six_volume);
    const Vec3 normal = cross(b - a, c - a);
    if (normal.x == 0 && normal.y == 0 && normal.z == 0) ++m.zero_area_triangles;
    area_sum.add(norm(normal));
  }
  m.volume = volume_sum.value() / 6;
  m.area = area_sum.value() / 2;
  return m;
}

// A volume that is not finite, zero or relatively tiny means no solid.
std::optional<std::string> check_volume(const Measures& m) {
  const Vec3 extent = m.bbox.extent();
  const double bbox_volume = extent.x * extent.y * extent.z;
  if (!std::isfinite(m.volume)) return "volume is not finite (coordinates too large)";
  if (!(std::abs(m.volume) > 1e-12 * bbox_volume)) {
    return "volume is zero: signed volume " + number(m.volume) + " against a bounding box volume of " +
           number(bbox_volume) + " (flat, or shells that cancel)";
  }
  return std::nullopt;
}

// Stage 7: outward orientation (an inside-out mesh is reversed) and the remaining warnings.
void orient_and_warn(TriangleMesh& mesh, const Measures& m, MeshReport& report) {
  report.volume = m.volume;
  if (m.volume < 0) {
    mesh = reversed(std::move(mesh));
    report.flipped = true;
    report.warnings.push_back("mesh was inside out (signed volume " + number(m.volume) + "); all triangles reversed");
    report.volume = -m.volume;
  }
  const double sign = report.flipped ? -1.0 : 1.0;
  const auto negative = static_cast<std::size_t>(
      std::count_if(m.component_volume.begin(), m.component_volume.end(),
                    [sign](const CompensatedSum& s) { return sign * s.value() < 0; }));
  if (negative > 0) {
    report.warnings.push_back(str(negative) + " of " + str(m.component_volume.size()) +
                              " components have negative signed volume (cavities, or inside-out parts)");
  }
  if (report.zero_area_triangles > 0) {
    report.warnings.push_back(plural(report.zero_area_triangles, "zero-area triangle", "zero-area triangles") +
                              " kept (they bound no area)");
  }
  if (report.unreferenced_vertices > 0) {
    report.warnings.push_back(plural(report.unreferenced_vertices, "unreferenced vertex", "unreferenced vertices") +
                              " kept");
  }
}

}  // namespace

double signed_volume(const TriangleMesh& mesh) {
  const Vec3 centre = bounding_box(mesh).centre();
  const std::size_t n = mesh.vertices.size();
  CompensatedSum sum;
  for (const Triangle& t : mesh.triangles) {
    if (t[0] >= n || t[1] >= n || t[2] >= n) continue;  // not a mesh make_solid would accept
    sum.add(det(mesh.vertices[t[0]] - centre, mesh.vertices[t[1]] - centre, mesh.vertices[t[2]] - centre));
  }
  return sum.value() / 6;
}

Result<SolidMesh> make_solid(TriangleMesh mesh, std::string_view name) {
  const auto fail = [&](const std::string& message) {
    std::string text(name);
    text.append(": ").append(message);
    return make_error(ErrorCode::kInvalidMesh, std::move(text));
  };
  MeshReport report;
  if (auto problem = check_vertices(mesh)) return fail(*problem);
  if (auto problem = check_indices(mesh)) return fail(*problem);
  const std::vector<std::uint32_t> original = drop_repeated_index_triangles(mesh, report);
  if (mesh.triangles.empty()) {
    return fail("no triangles left after dropping " + str(report.dropped_triangles) + " with a repeated vertex index");
  }

  Components components;
  {
    const EdgeUses edges(mesh.triangles);
    const EdgeCensus census = classify_edges(edges);
    if (census.first_problem != EdgeProblem::kNone) return fail(describe_edge_problem(census, edges, original));
    components = label_components(edges, mesh.triangles.size());
    report.genus = genus(mesh, edges, components, report.unreferenced_vertices);
  }  // the edge uses (48 bytes a triangle) are freed before the measuring pass

  const Measures measures = measure(mesh, components);
  report.zero_area_triangles = measures.zero_area_triangles;
  if (auto problem = check_volume(measures)) return fail(*problem);
  orient_and_warn(mesh, measures, report);

  report.vertices = mesh.vertices.size();
  report.triangles = mesh.triangles.size();
  report.components = components.count;
  report.area = measures.area;
  report.bbox = measures.bbox;
  return SolidMesh{std::move(mesh), std::move(report)};
}

Result<SolidMesh> load_solid(const std::filesystem::path& path, const MeshLimits& limits) {
  auto mesh = read_mesh(path, limits);
  if (!mesh) return mesh.error();
  return make_solid(std::move(mesh).value(), path.string());
}

}  // namespace chihat
