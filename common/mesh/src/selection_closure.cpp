// selected_triangles and close_selection (selection.hpp): a selection's triangles alone, and
// those plus the cone triangles over its boundary. Why the closure works: the fan of S from p is Σ_{t∈S} tet(p, t); the side faces of two
// tetrahedra over a shared edge cancel, so the fan's boundary surface is S plus (p, b, a) for each
// boundary edge a→b, a closed chain to which the divergence theorem applies.
#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <utility>
#include <vector>

#include "chihat/mesh/selection.hpp"

namespace chihat {

namespace {

// The selected triangles with only the vertices they use, renumbered in order of first use;
// `renumber` maps the mesh's vertex indices to the result's (UINT32_MAX: unused).
TriangleMesh compact_selection(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles,
                               std::vector<std::uint32_t>& renumber) {
  renumber.assign(mesh.vertices.size(), UINT32_MAX);
  TriangleMesh out;
  out.triangles.reserve(triangles.size());
  const auto vertex = [&](std::uint32_t v) {
    if (renumber[v] == UINT32_MAX) {
      renumber[v] = static_cast<std::uint32_t>(out.vertices.size());
      out.vertices.push_back(mesh.vertices[v]);
    }
    return renumber[v];
  };
  for (const std::uint32_t t : triangles) {
    const Triangle& tri = mesh.triangles[t];
    out.triangles.push_back({vertex(tri[0]), vertex(tri[1]), vertex(tri[2])});
  }
  return out;
}

}  // namespace

TriangleMesh selected_triangles(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles) {
  std::vector<std::uint32_t> renumber;
  return compact_selection(mesh, triangles, renumber);
}

TriangleMesh close_selection(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles, Vec3 apex) {
  // Directed edges as (min, max) with +1 for min→max and −1 for max→min; sorted, their sums per
  // undirected edge are the boundary (an edge two selected triangles share sums to 0).
  struct Edge {
    std::uint32_t lo, hi;
    int sign;
  };
  std::vector<Edge> edges;
  edges.reserve(3 * triangles.size());
  std::vector<std::uint32_t> renumber;
  TriangleMesh out = compact_selection(mesh, triangles, renumber);
  for (const std::uint32_t t : triangles) {
    const Triangle& tri = mesh.triangles[t];
    for (int j = 0; j < 3; ++j) {
      const std::uint32_t a = tri[static_cast<std::size_t>(j)], b = tri[static_cast<std::size_t>((j + 1) % 3)];
      edges.push_back(a < b ? Edge{a, b, 1} : Edge{b, a, -1});
    }
  }
  std::sort(edges.begin(), edges.end(), [](const Edge& x, const Edge& y) {
    return x.lo != y.lo ? x.lo < y.lo : x.hi < y.hi;
  });
  const auto p = static_cast<std::uint32_t>(out.vertices.size());
  out.vertices.push_back(apex);
  for (std::size_t i = 0; i < edges.size();) {
    std::size_t j = i;
    int net = 0;
    for (; j < edges.size() && edges[j].lo == edges[i].lo && edges[j].hi == edges[i].hi; ++j) net += edges[j].sign;
    // net > 0: lo→hi is on the boundary net times, closed by (p, hi, lo); net < 0: hi→lo, by (p, lo, hi).
    const std::uint32_t lo = renumber[edges[i].lo], hi = renumber[edges[i].hi];
    for (int n = 0; n < std::abs(net); ++n) out.triangles.push_back(net > 0 ? Triangle{p, hi, lo} : Triangle{p, lo, hi});
    i = j;
  }
  return out;
}

}  // namespace chihat
