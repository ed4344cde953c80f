// The solid check (solid_check.hpp): crossings through a sorted uniform grid, nesting through
// generalised winding numbers. Hand-written rather than CGAL's does_self_intersect: the Debian 12
// CGAL package cannot be installed beside Boost 1.81 (docs/mesh-input.md, "Solid check").

#include "chihat/mesh/solid_check.hpp"

#include <algorithm>
#include <atomic>
#include <array>
#include <cmath>
#include <cstdint>
#include <numeric>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

namespace chihat {

namespace {

constexpr std::size_t kMaxCountedCrossings = 1000;
constexpr double kRelativeTolerance = 1e-10;
constexpr double kPi = 3.14159265358979323846;

// det(b − a, c − a, d − a): six times the signed volume of the tetrahedron abcd.
double orient(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) { return det(b - a, c - a, d - a); }

// Does segment ab pierce triangle pqr: its endpoints strictly on either side of the plane
// (within eps, a volume), and the line through the closed triangle, its edges and corners
// included? An endpoint on the plane (a shared vertex, a touching) is not a crossing; a pierce
// through an edge is (it pierces the neighbour across that edge too: the surfaces cross there).
bool segment_crosses(const Vec3& a, const Vec3& b, const Vec3& p, const Vec3& q, const Vec3& r, double eps) {
  const double da = orient(p, q, r, a), db = orient(p, q, r, b);
  if (!((da > eps && db < -eps) || (da < -eps && db > eps))) return false;
  // The line ab meets the triangle iff it passes each edge on the same side (the signs of the
  // Plücker products with pq, qr, rp agree; zero on an edge).
  const double s1 = orient(a, b, p, q), s2 = orient(a, b, q, r), s3 = orient(a, b, r, p);
  return (s1 >= -eps && s2 >= -eps && s3 >= -eps) || (s1 <= eps && s2 <= eps && s3 <= eps);
}

bool triangles_cross(const TriangleMesh& mesh, const Triangle& s, const Triangle& t) {
  int shared = 0;
  for (std::uint32_t i : s) shared += static_cast<int>(i == t[0] || i == t[1] || i == t[2]);
  if (shared >= 2) return false;  // neighbours across an edge meet along it
  const auto& v = mesh.vertices;
  const std::array<Vec3, 3> a{v[s[0]], v[s[1]], v[s[2]]};
  const std::array<Vec3, 3> b{v[t[0]], v[t[1]], v[t[2]]};
  double longest = 0;
  for (int i = 0; i < 3; ++i) {
    longest = std::max({longest, norm(a[(i + 1) % 3] - a[i]), norm(b[(i + 1) % 3] - b[i])});
  }
  const double eps = kRelativeTolerance * longest * longest * longest;
  for (int i = 0; i < 3; ++i) {
    if (segment_crosses(a[i], a[(i + 1) % 3], b[0], b[1], b[2], eps)) return true;
    if (segment_crosses(b[i], b[(i + 1) % 3], a[0], a[1], a[2], eps)) return true;
  }
  return false;
}

struct CellRange {
  std::array<std::int64_t, 3> lo{}, hi{};
  std::array<double, 3> min{}, max{};  // the triangle's box
};

bool boxes_overlap(const CellRange& a, const CellRange& b) {
  for (std::size_t k = 0; k < 3; ++k) {
    if (a.max[k] < b.min[k] || b.max[k] < a.min[k]) return false;
  }
  return true;
}

// Triangles that cross: each triangle is entered in the grid cells its box overlaps; the entries
// are sorted by cell, and a pair is tested in the one cell where their ranges' overlap begins.
std::vector<std::pair<std::uint32_t, std::uint32_t>> find_crossings(const TriangleMesh& mesh, std::size_t& count) {
  std::vector<std::pair<std::uint32_t, std::uint32_t>> found;
  count = 0;
  const std::size_t n = mesh.triangles.size();
  if (n < 2) return found;
  const BoundingBox box = bounding_box(mesh);
  double total_edge = 0;
  for (const Triangle& t : mesh.triangles) {
    const Vec3 p = mesh.vertices[t[0]], q = mesh.vertices[t[1]], r = mesh.vertices[t[2]];
    total_edge += (norm(q - p) + norm(r - q) + norm(p - r)) / 3;
  }
  const Vec3 extent = box.extent();
  const double span = std::max({extent.x, extent.y, extent.z});
  // Cells of about two mean edges: a triangle overlaps a few cells, a cell holds a few triangles.
  double cell = std::max(2 * total_edge / static_cast<double>(n), span * 1e-6);
  if (!(cell > 0)) return found;
  // At most 2^20 cells per axis, so that a key packs into 64 bits.
  cell = std::max(cell, span / double(1 << 20));
  auto cell_of = [&](double x, double origin) { return static_cast<std::int64_t>(std::floor((x - origin) / cell)); };
  std::vector<CellRange> ranges(n);
  std::vector<std::pair<std::uint64_t, std::uint32_t>> entries;
  entries.reserve(n * 4);
  auto key = [](std::int64_t x, std::int64_t y, std::int64_t z) {
    return (static_cast<std::uint64_t>(x) << 42) | (static_cast<std::uint64_t>(y) << 21) | static_cast<std::uint64_t>(z);
  };
  for (std::uint32_t i = 0; i < n; ++i) {
    const Triangle& t = mesh.triangles[i];
    const Vec3 p = mesh.vertices[t[0]], q = mesh.vertices[t[1]], r = mesh.vertices[t[2]];
    CellRange& range = ranges[i];
    const double lo[3] = {std::min({p.x, q.x, r.x}), std::min({p.y, q.y, r.y}), std::min({p.z, q.z, r.z})};
    const double hi[3] = {std::max({p.x, q.x, r.x}), std::max({p.y, q.y, r.y}), std::max({p.z, q.z, r.z})};
    const double origin[3] = {box.min.x, box.min.y, box.min.z};
    for (std::size_t a = 0; a < 3; ++a) {
      range.lo[a] = cell_of(lo[a], origin[a]);
      range.hi[a] = cell_of(hi[a], origin[a]);
      range.min[a] = lo[a];
      range.max[a] = hi[a];
    }
    for (std::int64_t x = range.lo[0]; x <= range.hi[0]; ++x) {
      for (std::int64_t y = range.lo[1]; y <= range.hi[1]; ++y) {
        for (std::int64_t z = range.lo[2]; z <= range.hi[2]; ++z) entries.emplace_back(key(x, y, z), i);
      }
    }
  }
  tbb::parallel_sort(entries.begin(), entries.end());
  std::vector<std::size_t> runs;  // where each cell's run of entries begins
  for (std::size_t i = 0; i < entries.size(); ++i) {
    if (i == 0 || entries[i].first != entries[i - 1].first) runs.push_back(i);
  }
  runs.push_back(entries.size());
  // The crossing pairs of one cell's run, in entry order; `on_pair` returns false to stop.
  auto scan_run = [&](std::size_t run, auto&& on_pair) {
    const std::size_t begin = runs[run], end = runs[run + 1];
    for (std::size_t i = begin; i < end; ++i) {
      const CellRange& ri = ranges[entries[i].second];
      for (std::size_t j = i + 1; j < end; ++j) {
        const CellRange& rj = ranges[entries[j].second];
        // Only in the first cell the two share (their ranges' common low corner).
        const std::uint64_t first = key(std::max(ri.lo[0], rj.lo[0]), std::max(ri.lo[1], rj.lo[1]),
                                        std::max(ri.lo[2], rj.lo[2]));
        if (first != entries[begin].first || !boxes_overlap(ri, rj)) continue;
        const std::uint32_t s = entries[i].second, t = entries[j].second;
        if (!triangles_cross(mesh, mesh.triangles[s], mesh.triangles[t])) continue;
        if (!on_pair(s, t)) return false;
      }
    }
    return true;
  };
  // Cells are independent: counted in parallel, stopping at kMaxCountedCrossings (a hostile mesh
  // of overlapping triangles must not cost O(T²)).
  std::atomic<std::size_t> crossings{0};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, runs.size() - 1), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t run = r.begin(); run != r.end() && crossings.load() < kMaxCountedCrossings; ++run) {
      scan_run(run, [&](std::uint32_t, std::uint32_t) { return ++crossings < kMaxCountedCrossings; });
    }
  });
  // The pair reported is the first in cell order, found sequentially: which pairs the capped
  // parallel count met depends on the schedule, and the message must not (the fuzz property).
  if (crossings.load() > 0) {
    for (std::size_t run = 0; run + 1 < runs.size(); ++run) {
      const bool going = scan_run(run, [&](std::uint32_t s, std::uint32_t t) {
        found.emplace_back(std::min(s, t), std::max(s, t));
        return false;
      });
      if (!going) break;
    }
  }
  count = std::min(crossings.load(), kMaxCountedCrossings);
  return found;
}

// Vertex-connected shells: union-find over the triangles' vertices.
std::vector<std::uint32_t> shell_of_triangles(const TriangleMesh& mesh, std::size_t& shells) {
  std::vector<std::uint32_t> parent(mesh.vertices.size());
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (const Triangle& t : mesh.triangles) {
    for (int k = 1; k < 3; ++k) {
      const std::uint32_t a = find(t[0]), b = find(t[static_cast<std::size_t>(k)]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  }
  std::vector<std::uint32_t> label(mesh.vertices.size(), UINT32_MAX);
  std::vector<std::uint32_t> out(mesh.triangles.size());
  shells = 0;
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    const std::uint32_t root = find(mesh.triangles[i][0]);
    if (label[root] == UINT32_MAX) label[root] = static_cast<std::uint32_t>(shells++);
    out[i] = label[root];
  }
  return out;
}

struct Shell {
  BoundingBox box{{INFINITY, INFINITY, INFINITY}, {-INFINITY, -INFINITY, -INFINITY}};
  double volume = 0;          // signed, ×6
  double largest_area = -1;
  std::uint32_t probe = 0;    // its largest triangle: the probe point is its centroid
  std::vector<std::uint32_t> triangles;
};

// Winding number of the closed shell at p: Σ solid angles / 4π (Van Oosterom and Strackee).
double winding_number(const TriangleMesh& mesh, const Shell& shell, const Vec3& p) {
  double total = 0;
  for (std::uint32_t i : shell.triangles) {
    const Triangle& t = mesh.triangles[i];
    const Vec3 a = mesh.vertices[t[0]] - p, b = mesh.vertices[t[1]] - p, c = mesh.vertices[t[2]] - p;
    const double la = norm(a), lb = norm(b), lc = norm(c);
    const double numerator = det(a, b, c);
    // p on the triangle's plane: no solid angle. (Inside the triangle the formula gives ±2π by
    // the sign of a rounding error; 0 makes a point on a surface see ½, which is what flags it.)
    if (std::abs(numerator) <= 1e-12 * la * lb * lc) continue;
    const double denominator = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
    total += 2 * std::atan2(numerator, denominator);
  }
  return total / (4 * kPi);
}

bool inside_box(const BoundingBox& box, const Vec3& p) {
  return p.x >= box.min.x && p.x <= box.max.x && p.y >= box.min.y && p.y <= box.max.y && p.z >= box.min.z &&
         p.z <= box.max.z;
}

}  // namespace

SolidCheck check_solid(const TriangleMesh& mesh) {
  SolidCheck check;
  const auto crossings = find_crossings(mesh, check.crossing_pairs);
  if (!crossings.empty()) {
    check.problems.push_back("triangles " + std::to_string(crossings[0].first) + " and " +
                             std::to_string(crossings[0].second) + " cross: the surface passes through itself (" +
                             (check.crossing_pairs >= kMaxCountedCrossings ? "at least " : "") +
                             std::to_string(check.crossing_pairs) + " crossing pair(s))");
  }
  const std::vector<std::uint32_t> shell_index = shell_of_triangles(mesh, check.shells);
  if (check.shells < 2 || !crossings.empty()) return check;  // nesting is only defined without crossings
  std::vector<Shell> shells(check.shells);
  const Vec3 centre = bounding_box(mesh).centre();
  for (std::uint32_t i = 0; i < mesh.triangles.size(); ++i) {
    Shell& s = shells[shell_index[i]];
    const Triangle& t = mesh.triangles[i];
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    s.triangles.push_back(i);
    s.volume += det(a - centre, b - centre, c - centre);
    for (const Vec3& v : {a, b, c}) {
      s.box.min = {std::min(s.box.min.x, v.x), std::min(s.box.min.y, v.y), std::min(s.box.min.z, v.z)};
      s.box.max = {std::max(s.box.max.x, v.x), std::max(s.box.max.y, v.y), std::max(s.box.max.z, v.z)};
    }
    const double area = norm(cross(b - a, c - a));
    if (area > s.largest_area) {
      s.largest_area = area;
      s.probe = i;
    }
  }
  for (std::size_t k = 0; k < shells.size(); ++k) {
    const Triangle& t = mesh.triangles[shells[k].probe];
    const Vec3 p = (1.0 / 3) * (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]);
    double w = 0;
    // Outside a closed shell's box its winding number is 0.
    for (std::size_t other = 0; other < shells.size(); ++other) {
      if (other != k && inside_box(shells[other].box, p)) w += winding_number(mesh, shells[other], p);
    }
    const double rounded = std::round(w);
    const std::string name = "shell " + std::to_string(k + 1) + " of " + std::to_string(shells.size()) +
                             " (triangle " + std::to_string(shells[k].probe) + ")";
    if (std::abs(w - rounded) > 0.25) {
      check.problems.push_back(name + " lies on another shell's surface: a duplicate shell, or shells touching over a face");
    } else if (shells[k].volume > 0 && rounded != 0) {
      check.problems.push_back(name + " lies inside another shell: the points inside it are counted " +
                               std::to_string(static_cast<long>(rounded) + 1) + " times");
    } else if (shells[k].volume < 0 && rounded != 1) {
      check.problems.push_back(name + " faces inward (a cavity) but is not inside exactly one outer shell");
    }
  }
  return check;
}

Result<bool> require_solid(const TriangleMesh& mesh, std::string_view name) {
  const SolidCheck check = check_solid(mesh);
  if (check.ok()) return true;
  std::string message = std::string(name) + ": not a solid: " + check.problems.front();
  if (check.problems.size() > 1) message += " (and " + std::to_string(check.problems.size() - 1) + " more)";
  return make_error(ErrorCode::kInvalidMesh, message);
}

}  // namespace chihat
