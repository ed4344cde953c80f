#pragma once
// Small hand-made meshes of the mesh tests (mesh_check_test.cpp, solid_check_test.cpp): an
// axis-aligned box, and two meshes side by side in one. Header-only, no shared state.

#include <cstdint>

#include "chihat/mesh/mesh.hpp"

namespace chihat::test {

// Outward, with the same vertex and triangle order as tests/data/reference/unit-cube.off, so that
// messages about edges and triangles can be checked literally.
inline TriangleMesh box(Vec3 lo, Vec3 hi) {
  TriangleMesh m;
  for (const auto& c : {Vec3{0, 0, 0}, Vec3{1, 0, 0}, Vec3{1, 1, 0}, Vec3{0, 1, 0}, Vec3{0, 0, 1}, Vec3{1, 0, 1},
                        Vec3{1, 1, 1}, Vec3{0, 1, 1}}) {
    m.vertices.push_back({lo.x + c.x * (hi.x - lo.x), lo.y + c.y * (hi.y - lo.y), lo.z + c.z * (hi.z - lo.z)});
  }
  m.triangles = {{0, 2, 1}, {0, 3, 2}, {4, 5, 6}, {4, 6, 7}, {0, 1, 5}, {0, 5, 4},
                 {1, 2, 6}, {1, 6, 5}, {2, 3, 7}, {2, 7, 6}, {3, 0, 4}, {3, 4, 7}};
  return m;
}

// `b`'s vertices and triangles appended to `a`'s (no vertex shared).
inline TriangleMesh combined(TriangleMesh a, const TriangleMesh& b) {
  const auto offset = static_cast<std::uint32_t>(a.vertices.size());
  a.vertices.insert(a.vertices.end(), b.vertices.begin(), b.vertices.end());
  for (Triangle t : b.triangles) a.triangles.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
  return a;
}

}  // namespace chihat::test
