// Marching tetrahedra on the Kuhn split of the sample grid (isosurface.hpp explains why the
// output is always closed and manifold).
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <limits>
#include <vector>

#include "chihat/recon/isosurface.hpp"

namespace chihat {

namespace {

// Cube corners are numbered by bits: 1 = +x, 2 = +y, 4 = +z.
constexpr std::array<int, 3> corner_offset(int c) { return {c & 1, (c >> 1) & 1, (c >> 2) & 1}; }

// One polygon of a tetrahedron case: 3 or 4 crossing edges in cyclic, outward order, each as two
// cube corners.
struct TetPolygon {
  int size = 0;
  std::array<std::array<int, 2>, 4> edges{};
};

struct CaseTable {
  // The six Kuhn tetrahedra, each a chain 0 ⊂ a ⊂ a|b ⊂ 7 of cube corners, stored positively
  // oriented. Every edge of a chain joins a corner to a superset of it, so every tetrahedron
  // edge is a lattice point plus a direction in {0,1}³ \ {0}: seven edge slots per point.
  std::array<std::array<int, 4>, 6> tets{};
  std::array<std::array<TetPolygon, 16>, 6> polygons{};
};

int det_sign(const std::array<int, 4>& t) {
  const auto p0 = corner_offset(t[0]), p1 = corner_offset(t[1]), p2 = corner_offset(t[2]), p3 = corner_offset(t[3]);
  int a[3], b[3], c[3];
  for (int i = 0; i < 3; ++i) a[i] = p1[i] - p0[i], b[i] = p2[i] - p0[i], c[i] = p3[i] - p0[i];
  const int d = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
  return d > 0 ? 1 : (d < 0 ? -1 : 0);
}

bool is_even(const std::array<int, 4>& p) {
  int inversions = 0;
  for (int i = 0; i < 4; ++i) {
    for (int j = i + 1; j < 4; ++j) inversions += p[i] > p[j];
  }
  return inversions % 2 == 0;
}

CaseTable build_case_table() {
  CaseTable table;
  const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  // Even permutations of (0,1,2,3) starting with each index.
  const int even_from[4][4] = {{0, 1, 2, 3}, {1, 0, 3, 2}, {2, 0, 1, 3}, {3, 0, 2, 1}};
  for (int t = 0; t < 6; ++t) {
    const int a = 1 << perms[t][0], b = 1 << perms[t][1];
    std::array<int, 4> tet = {0, a, a | b, 7};
    if (det_sign(tet) < 0) std::swap(tet[2], tet[3]);
    table.tets[static_cast<std::size_t>(t)] = tet;
    for (int mask = 0; mask < 16; ++mask) {
      TetPolygon poly;
      const int inside = __builtin_popcount(static_cast<unsigned>(mask));
      auto edge = [&](int i, int j) { return std::array<int, 2>{tet[static_cast<std::size_t>(i)], tet[static_cast<std::size_t>(j)]}; };
      if (inside == 1 || inside == 3) {
        int lone = 0;
        for (int i = 0; i < 4; ++i) {
          if (((mask >> i) & 1) == (inside == 1 ? 1 : 0)) lone = i;
        }
        const int* q = even_from[lone];
        // Apex q[0] with (q0,q1,q2,q3) positively oriented: triangle (q0q1, q0q2, q0q3) faces
        // away from q0. That is outward when q0 is the lone inside corner; when it is the lone
        // outside corner the triangle is reversed to face it.
        poly.size = 3;
        if (inside == 1) {
          poly.edges = {edge(q[0], q[1]), edge(q[0], q[2]), edge(q[0], q[3]), {}};
        } else {
          poly.edges = {edge(q[0], q[1]), edge(q[0], q[3]), edge(q[0], q[2]), {}};
        }
      } else if (inside == 2) {
        std::array<int, 4> p{};
        int in = 0, out = 2;
        for (int i = 0; i < 4; ++i) p[static_cast<std::size_t>(((mask >> i) & 1) ? in++ : out++)] = i;
        if (!is_even(p)) std::swap(p[2], p[3]);
        // (i, j, k, l) positively oriented with i, j inside: the cycle ik, il, jl, jk faces k, l.
        poly.size = 4;
        poly.edges = {edge(p[0], p[2]), edge(p[0], p[3]), edge(p[1], p[3]), edge(p[1], p[2])};
      }
      table.polygons[static_cast<std::size_t>(t)][static_cast<std::size_t>(mask)] = poly;
    }
  }
  return table;
}

const CaseTable& case_table() {
  static const CaseTable table = build_case_table();
  return table;
}

constexpr std::uint32_t kNoVertex = std::numeric_limits<std::uint32_t>::max();

}  // namespace

TriangleMesh extract_isosurface(const SampledField& field, double iso, IsosurfaceStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  const CaseTable& table = case_table();
  const int n = field.n();
  const std::size_t nu = static_cast<std::size_t>(n);
  TriangleMesh mesh;
  std::size_t clamped = 0;

  auto on_boundary = [n](int x, int y, int z) {
    return x == 0 || y == 0 || z == 0 || x == n - 1 || y == n - 1 || z == n - 1;
  };
  // The outer layer is forced outside so that the surface cannot leave the grid open.
  auto value = [&](int x, int y, int z) {
    const double v = field.at(x, y, z);
    return on_boundary(x, y, z) ? std::min(v, iso) : v;
  };
  for (int z = 0; z < n; ++z) {
    for (int y = 0; y < n; ++y) {
      const bool whole_row = y == 0 || z == 0 || y == n - 1 || z == n - 1;
      for (int x = 0; x < n; x += (whole_row || x == n - 1) ? 1 : n - 1) {
        if (field.at(x, y, z) > iso) ++clamped;
      }
    }
  }

  // Vertex ids of the crossing edges leaving each lattice point, for the two planes z and z+1
  // of the current cube layer (planes alternate between the two halves).
  std::vector<std::uint32_t> slots(2 * nu * nu * 7, kNoVertex);
  auto slot_of = [&](int x, int y, int z, int direction) -> std::uint32_t& {
    return slots[((static_cast<std::size_t>(z & 1) * nu + static_cast<std::size_t>(y)) * nu + static_cast<std::size_t>(x)) * 7 +
                 static_cast<std::size_t>(direction - 1)];
  };

  // Inside flags (value > iso, the outer layer never) of planes z and z+1, and per row the
  // 4-bit column code of each x: bit 0 (y, z), 1 (y+1, z), 2 (y, z+1), 3 (y+1, z+1). A cube's
  // corner mask interleaves the codes of its two columns, so cubes all inside or all outside —
  // nearly all of them — are skipped without reading a sample.
  std::vector<std::uint8_t> inside(2 * nu * nu);
  auto fill_plane = [&](int z) {
    std::uint8_t* row = inside.data() + static_cast<std::size_t>(z & 1) * nu * nu;
    const double* in = field.data() + static_cast<std::size_t>(z) * nu * nu;
    for (std::size_t i = 0; i < nu * nu; ++i) row[i] = in[i] > iso;
    if (z == 0 || z == n - 1) {
      std::fill(row, row + nu * nu, std::uint8_t{0});
      return;
    }
    for (std::size_t y = 0; y < nu; ++y) row[y * nu] = row[y * nu + nu - 1] = 0;
    std::fill(row, row + nu, std::uint8_t{0});
    std::fill(row + (nu - 1) * nu, row + nu * nu, std::uint8_t{0});
  };
  // Bits 0..3 of a column code spread to the cube's corners 0, 2, 4, 6 (x + 0).
  static constexpr std::array<std::uint8_t, 16> kSpread = [] {
    std::array<std::uint8_t, 16> t{};
    for (int c = 0; c < 16; ++c) {
      t[static_cast<std::size_t>(c)] = static_cast<std::uint8_t>((c & 1) | ((c & 2) << 1) | ((c & 4) << 2) | ((c & 8) << 3));
    }
    return t;
  }();
  std::vector<std::uint8_t> code(nu);

  double v[8];
  std::uint32_t corner_vertex[8][8];
  fill_plane(0);
  for (int z = 0; z + 1 < n; ++z) {
    // Plane z+1 reuses the half of plane z-1, whose edges are all finished.
    std::fill(slots.begin() + static_cast<std::ptrdiff_t>(((z + 1) & 1) * nu * nu * 7),
              slots.begin() + static_cast<std::ptrdiff_t>((((z + 1) & 1) + 1) * nu * nu * 7), kNoVertex);
    fill_plane(z + 1);
    const std::uint8_t* lower = inside.data() + static_cast<std::size_t>(z & 1) * nu * nu;
    const std::uint8_t* upper = inside.data() + static_cast<std::size_t>((z + 1) & 1) * nu * nu;
    for (int y = 0; y + 1 < n; ++y) {
      const std::size_t r0 = static_cast<std::size_t>(y) * nu, r1 = r0 + nu;
      for (std::size_t x = 0; x < nu; ++x) {
        code[x] = static_cast<std::uint8_t>(lower[r0 + x] | (lower[r1 + x] << 1) | (upper[r0 + x] << 2) | (upper[r1 + x] << 3));
      }
      for (int x = 0; x + 1 < n; ++x) {
        const std::uint8_t c0 = code[static_cast<std::size_t>(x)], c1 = code[static_cast<std::size_t>(x) + 1];
        if (c0 == c1 && (c0 == 0 || c0 == 15)) continue;
        const int mask = kSpread[c0] | (kSpread[c1] << 1);
        for (int c = 0; c < 8; ++c) v[c] = value(x + (c & 1), y + ((c >> 1) & 1), z + ((c >> 2) & 1));
        for (auto& row : corner_vertex) std::fill(std::begin(row), std::end(row), kNoVertex);
        auto vertex = [&](int a, int b) {
          // a and b are a corner and a superset of it (in some order): the edge leaves the
          // lattice point of the smaller one.
          const int lo = (a & b) == a ? a : b, hi = lo == a ? b : a;
          std::uint32_t& cached = corner_vertex[lo][hi];
          if (cached != kNoVertex) return cached;
          const auto o = corner_offset(lo);
          std::uint32_t& slot = slot_of(x + o[0], y + o[1], z + o[2], lo ^ hi);
          if (slot == kNoVertex) {
            const double t = (iso - v[lo]) / (v[hi] - v[lo]);
            const auto d = corner_offset(lo ^ hi);
            slot = static_cast<std::uint32_t>(mesh.vertices.size());
            mesh.vertices.push_back(field.position(x + o[0] + t * d[0], y + o[1] + t * d[1], z + o[2] + t * d[2]));
          }
          cached = slot;
          return slot;
        };
        for (int t = 0; t < 6; ++t) {
          const auto& tet = table.tets[static_cast<std::size_t>(t)];
          int local = 0;
          for (int i = 0; i < 4; ++i) local |= ((mask >> tet[static_cast<std::size_t>(i)]) & 1) << i;
          const TetPolygon& poly = table.polygons[static_cast<std::size_t>(t)][static_cast<std::size_t>(local)];
          if (poly.size == 0) continue;
          std::uint32_t id[4];
          for (int e = 0; e < poly.size; ++e) {
            id[e] = vertex(poly.edges[static_cast<std::size_t>(e)][0], poly.edges[static_cast<std::size_t>(e)][1]);
          }
          if (poly.size == 3) {
            mesh.triangles.push_back({id[0], id[1], id[2]});
          } else {
            // Either diagonal keeps the surface closed (it lies inside this tetrahedron); the
            // shorter one gives the better-shaped pair.
            const Vec3 p0 = mesh.vertices[id[0]], p1 = mesh.vertices[id[1]];
            const Vec3 p2 = mesh.vertices[id[2]], p3 = mesh.vertices[id[3]];
            if (dot(p2 - p0, p2 - p0) <= dot(p3 - p1, p3 - p1)) {
              mesh.triangles.push_back({id[0], id[1], id[2]});
              mesh.triangles.push_back({id[0], id[2], id[3]});
            } else {
              mesh.triangles.push_back({id[1], id[2], id[3]});
              mesh.triangles.push_back({id[1], id[3], id[0]});
            }
          }
        }
      }
    }
  }
  if (stats) {
    stats->boundary_samples_clamped = clamped;
    stats->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return mesh;
}

}  // namespace chihat
