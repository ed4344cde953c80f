#pragma once
// Comparing meshes whatever the order of their vertices and triangles (a Draco round trip, a
// final mesh against the model it came from). Thread safety: pure functions. Complexity:
// O(T log T).

#include <algorithm>
#include <array>
#include <span>
#include <vector>

#include "chihat/mesh/mesh.hpp"

namespace chihat::test {

using Corner = std::array<double, 3>;
using Face = std::array<Corner, 3>;

// The triangles `which` of `mesh` (all of them when empty) as coordinate triples, each rotated to
// start at its smallest corner (the orientation is kept), sorted: equal for two meshes with the
// same oriented triangles, coordinates bit for bit, whatever the order of vertices and triangles.
inline std::vector<Face> canonical_faces(const TriangleMesh& mesh, std::span<const std::uint32_t> which = {}) {
  std::vector<Face> faces;
  auto add = [&](const Triangle& t) {
    Face f;
    for (std::size_t c = 0; c < 3; ++c) {
      const Vec3& p = mesh.vertices[t[c]];
      f[c] = {p.x, p.y, p.z};
    }
    std::rotate(f.begin(), std::min_element(f.begin(), f.end()), f.end());
    faces.push_back(f);
  };
  if (which.empty()) {
    for (const Triangle& t : mesh.triangles) add(t);
  } else {
    for (const std::uint32_t t : which) add(mesh.triangles[t]);
  }
  std::sort(faces.begin(), faces.end());
  return faces;
}

}  // namespace chihat::test
