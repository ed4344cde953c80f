#include "chihat/mesh/mesh_check.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <numeric>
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
  const std::size_t vertex_count = mesh.vertices.size();
  if (vertex_count > std::numeric_limits<std::uint32_t>::max()) {
    return fail("too many vertices (" + str(vertex_count) + ") for 32-bit indices");
  }

  // Readers guarantee these two, but a TriangleMesh may have been built by hand or by an API user.
  {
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
    if (bad > 0) {
      const double value = mesh.vertices[first][first_axis];
      return fail("vertex " + str(first) + ": coordinate " + "xyz"[first_axis] + " is " +
                  (std::isnan(value) ? "nan" : value > 0 ? "inf" : "-inf") + "; " +
                  plural(bad, "non-finite vertex", "non-finite vertices") + " in total");
    }
  }
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    for (const std::uint32_t index : mesh.triangles[t]) {
      if (index >= vertex_count) {
        return fail("triangle " + str(t) + ": vertex index " + str(index) + " out of range [0, " + str(vertex_count) +
                    ")");
      }
    }
  }
  if (mesh.triangles.empty()) return fail("no triangles");
  if (mesh.triangles.size() > std::numeric_limits<std::uint32_t>::max()) {
    return fail("too many triangles (" + str(mesh.triangles.size()) + ") for 32-bit triangle numbers");
  }

  // Drop triangles with a repeated index. `original` maps kept triangles back to the caller's
  // numbering so that every message names the triangle as it was given.
  std::vector<std::uint32_t> original;
  {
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
    if (mesh.triangles.empty()) {
      return fail("no triangles left after dropping " + str(report.dropped_triangles) +
                  " with a repeated vertex index");
    }
  }
  const auto original_index = [&](std::uint64_t t) -> std::uint64_t { return original.empty() ? t : original[t]; };
  const std::size_t triangle_count = mesh.triangles.size();

  // Edge check.
  std::vector<EdgeUse> edges;
  edges.reserve(3 * triangle_count);
  for (std::size_t t = 0; t < triangle_count; ++t) {
    const Triangle& tri = mesh.triangles[t];
    for (std::uint64_t k = 0; k < 3; ++k) {
      const std::uint32_t u = tri[k], v = tri[(k + 1) % 3];
      const std::uint64_t key = (std::uint64_t{std::min(u, v)} << 32) | std::max(u, v);
      edges.push_back({key, (std::uint64_t{t} << 2) | k});
    }
  }
  std::sort(edges.begin(), edges.end());

  const auto use_triangle = [](const EdgeUse& e) { return e.tag >> 2; };
  const auto use_from = [&](const EdgeUse& e) { return mesh.triangles[e.tag >> 2][e.tag & 3]; };
  const auto use_to = [&](const EdgeUse& e) { return mesh.triangles[e.tag >> 2][((e.tag & 3) + 1) % 3]; };

  std::size_t boundary = 0, orientation = 0, non_manifold = 0, undirected = 0;
  EdgeProblem first_problem = EdgeProblem::kNone;
  std::size_t first_begin = 0, first_end = 0;
  std::uint64_t first_tag = std::numeric_limits<std::uint64_t>::max();
  for (std::size_t begin = 0; begin < edges.size();) {
    std::size_t end = begin + 1;
    std::size_t forward = use_from(edges[begin]) < use_to(edges[begin]) ? 1 : 0;
    while (end < edges.size() && edges[end].key == edges[begin].key) {
      forward += use_from(edges[end]) < use_to(edges[end]) ? 1 : 0;
      ++end;
    }
    ++undirected;
    const std::size_t uses = end - begin;
    EdgeProblem problem = EdgeProblem::kNone;
    if (uses == 1) {
      problem = EdgeProblem::kBoundary;
      ++boundary;
    } else if (uses > 2) {
      problem = EdgeProblem::kNonManifold;
      ++non_manifold;
    } else if (forward != 1) {
      problem = EdgeProblem::kOrientation;
      ++orientation;
    }
    // The group's first use has its smallest tag, i.e. its first triangle and corner.
    if (problem != EdgeProblem::kNone && edges[begin].tag < first_tag) {
      first_tag = edges[begin].tag;
      first_problem = problem;
      first_begin = begin;
      first_end = end;
    }
    begin = end;
  }

  if (first_problem != EdgeProblem::kNone) {
    const EdgeUse& first = edges[first_begin];
    std::string message;
    if (first_problem == EdgeProblem::kBoundary) {
      message = "open mesh: edge " + edge_text(use_from(first), use_to(first)) + " of triangle " +
                str(original_index(use_triangle(first))) + " has no opposite triangle; " +
                plural(boundary, "boundary edge", "boundary edges") + " in total";
    } else if (first_problem == EdgeProblem::kOrientation) {
      const EdgeUse& second = edges[first_begin + 1];
      const Triangle& a = mesh.triangles[use_triangle(first)];
      const Triangle& b = mesh.triangles[use_triangle(second)];
      const bool duplicate = std::is_permutation(a.begin(), a.end(), b.begin());
      message = "triangles " + str(original_index(use_triangle(first))) + " and " +
                str(original_index(use_triangle(second))) + " both use edge " +
                edge_text(use_from(first), use_to(first)) + " in the same direction: " +
                (duplicate ? "duplicate triangles" : "inconsistent orientation (flipped faces?)") + "; " +
                plural(orientation, "such edge", "such edges") + " in total";
    } else {
      message = "edge " + edge_text(use_from(first), use_to(first)) + " is shared by " +
                str(first_end - first_begin) + " triangles (non-manifold): triangles ";
      for (std::size_t i = first_begin; i < first_end && i < first_begin + 6; ++i) {
        message += (i == first_begin ? "" : ", ") + str(original_index(use_triangle(edges[i])));
      }
      if (first_end - first_begin > 6) message += ", ...";
      message += "; " + plural(non_manifold, "non-manifold edge", "non-manifold edges") + " in total";
    }
    // Mention the other classes too, so one run shows everything that is wrong.
    std::string also;
    const auto mention = [&](EdgeProblem kind, std::size_t n, const char* one, const char* many) {
      if (kind != first_problem && n > 0) also += (also.empty() ? "" : ", ") + plural(n, one, many);
    };
    mention(EdgeProblem::kBoundary, boundary, "boundary edge", "boundary edges");
    mention(EdgeProblem::kOrientation, orientation, "edge used twice in one direction",
            "edges used twice in one direction");
    mention(EdgeProblem::kNonManifold, non_manifold, "non-manifold edge", "non-manifold edges");
    if (!also.empty()) message += "; also " + also;
    return fail(message);
  }

  // Components and genus. Every edge now joins exactly two triangles.
  UnionFind sets(triangle_count);
  for (std::size_t i = 0; i < edges.size(); i += 2) {
    sets.unite(static_cast<std::uint32_t>(use_triangle(edges[i])), static_cast<std::uint32_t>(use_triangle(edges[i + 1])));
  }
  constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> component(triangle_count);
  std::vector<std::uint32_t> component_of_root(triangle_count, kNone);
  std::size_t component_count = 0;
  for (std::size_t t = 0; t < triangle_count; ++t) {
    const std::uint32_t root = sets.find(static_cast<std::uint32_t>(t));
    if (component_of_root[root] == kNone) component_of_root[root] = static_cast<std::uint32_t>(component_count++);
    component[t] = component_of_root[root];
  }
  component_of_root = {};
  std::vector<std::int64_t> euler(component_count, 0);  // V_c - E_c + F_c
  for (std::size_t t = 0; t < triangle_count; ++t) ++euler[component[t]];
  for (std::size_t i = 0; i < edges.size(); i += 2) --euler[component[use_triangle(edges[i])]];
  {
    // A vertex counts once in every component that references it. Vertices shared by several
    // components (touching solids) are rare, so they go to a small list sorted at the end.
    std::vector<std::uint32_t> vertex_component(vertex_count, kNone);
    std::vector<std::uint64_t> shared;
    for (std::size_t t = 0; t < triangle_count; ++t) {
      for (const std::uint32_t v : mesh.triangles[t]) {
        if (vertex_component[v] == kNone) {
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
    report.unreferenced_vertices =
        static_cast<std::size_t>(std::count(vertex_component.begin(), vertex_component.end(), kNone));
  }
  std::int64_t twice_genus = 0;
  for (const std::int64_t chi : euler) twice_genus += 2 - chi;
  edges = {};

  // Volume, area, zero-area triangles; per-component volumes only to warn about negative parts.
  const BoundingBox bbox = bounding_box(mesh);
  const Vec3 centre = bbox.centre();
  CompensatedSum volume_sum, area_sum;
  std::vector<CompensatedSum> component_volume(component_count);
  for (std::size_t t = 0; t < triangle_count; ++t) {
    const Triangle& tri = mesh.triangles[t];
    const Vec3 a = mesh.vertices[tri[0]], b = mesh.vertices[tri[1]], c = mesh.vertices[tri[2]];
    const double six_volume = det(a - centre, b - centre, c - centre);
    volume_sum.add(six_volume);
    component_volume[component[t]].add(six_volume);
    const Vec3 normal = cross(b - a, c - a);
    if (normal.x == 0 && normal.y == 0 && normal.z == 0) ++report.zero_area_triangles;
    area_sum.add(norm(normal));
  }
  double volume = volume_sum.value() / 6;
  const Vec3 extent = bbox.extent();
  const double bbox_volume = extent.x * extent.y * extent.z;
  if (!std::isfinite(volume)) return fail("volume is not finite (coordinates too large)");
  if (!(std::abs(volume) > 1e-12 * bbox_volume)) {
    return fail("volume is zero: signed volume " + number(volume) + " against a bounding box volume of " +
                number(bbox_volume) + " (flat, or shells that cancel)");
  }
  if (volume < 0) {
    mesh = reversed(std::move(mesh));
    report.flipped = true;
    report.warnings.push_back("mesh was inside out (signed volume " + number(volume) +
                              "); all triangles reversed");
    volume = -volume;
  }
  {
    const double sign = report.flipped ? -1.0 : 1.0;
    const auto negative = static_cast<std::size_t>(std::count_if(
        component_volume.begin(), component_volume.end(), [sign](const CompensatedSum& s) { return sign * s.value() < 0; }));
    if (negative > 0) {
      report.warnings.push_back(str(negative) + " of " + str(component_count) +
                                " components have negative signed volume (cavities, or inside-out parts)");
    }
  }
  if (report.zero_area_triangles > 0) {
    report.warnings.push_back(plural(report.zero_area_triangles, "zero-area triangle", "zero-area triangles") +
                              " kept (they bound no area)");
  }
  if (report.unreferenced_vertices > 0) {
    report.warnings.push_back(plural(report.unreferenced_vertices, "unreferenced vertex", "unreferenced vertices") +
                              " kept");
  }

  report.vertices = vertex_count;
  report.triangles = triangle_count;
  report.components = component_count;
  report.genus = static_cast<long>(twice_genus / 2);
  report.volume = volume;
  report.area = area_sum.value() / 2;
  report.bbox = bbox;
  return SolidMesh{std::move(mesh), std::move(report)};
}

Result<SolidMesh> load_solid(const std::filesystem::path& path, const MeshLimits& limits) {
  auto mesh = read_mesh(path, limits);
  if (!mesh) return mesh.error();
  return make_solid(std::move(mesh).value(), path.string());
}

}  // namespace chihat
