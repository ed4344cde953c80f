#pragma once
// TriangleMesh: flat arrays of double-precision vertices and 0-based triangle indices.
// Coordinates are in the file's own units; triangles are counter-clockwise seen from outside
// (outward normals) for a valid solid. Plain value type, no invariants enforced here: see
// mesh_check.hpp for validation. Thread safety: const access from many threads is safe.

#include <array>
#include <cstdint>
#include <vector>

#include "chihat/base/vec3.hpp"

namespace chihat {

using Triangle = std::array<std::uint32_t, 3>;

struct BoundingBox {
  Vec3 min{}, max{};
  Vec3 centre() const { return 0.5 * (min + max); }
  Vec3 extent() const { return max - min; }
  bool empty() const { return !(min.x <= max.x && min.y <= max.y && min.z <= max.z); }
};

struct TriangleMesh {
  std::vector<Vec3> vertices;
  std::vector<Triangle> triangles;
};

// Bounding box of all vertices (an empty box when there are none). O(V).
BoundingBox bounding_box(const TriangleMesh& mesh);

// The same solid with every triangle reversed (inside-out). O(T).
TriangleMesh reversed(TriangleMesh mesh);

}  // namespace chihat
