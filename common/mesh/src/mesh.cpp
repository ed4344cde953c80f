#include "chihat/mesh/mesh.hpp"

#include <algorithm>
#include <limits>
#include <utility>

namespace chihat {

BoundingBox bounding_box(const TriangleMesh& mesh) {
  if (mesh.vertices.empty()) {
    // min > max marks the box as empty (BoundingBox::empty()), and any vertex would extend it.
    constexpr double kInf = std::numeric_limits<double>::infinity();
    return BoundingBox{{kInf, kInf, kInf}, {-kInf, -kInf, -kInf}};
  }
  BoundingBox box{mesh.vertices.front(), mesh.vertices.front()};
  for (const Vec3& v : mesh.vertices) {
    box.min = {std::min(box.min.x, v.x), std::min(box.min.y, v.y), std::min(box.min.z, v.z)};
    box.max = {std::max(box.max.x, v.x), std::max(box.max.y, v.y), std::max(box.max.z, v.z)};
  }
  return box;
}

TriangleMesh reversed(TriangleMesh mesh) {
  // Swapping two indices reverses the orientation while keeping the first vertex, so triangle
  // numbering and "first vertex" references in messages stay meaningful.
  for (Triangle& t : mesh.triangles) std::swap(t[1], t[2]);
  return mesh;
}

}  // namespace chihat
