#pragma once
// Validation of a TriangleMesh as the boundary of a solid, and its descriptive statistics.
//
// A valid solid: finite coordinates, indices in range, every undirected edge used by exactly two
// triangles in opposite directions (closed, consistently oriented, edge-manifold), and positive
// total signed volume. Several components and inner shells (cavities, oriented inward) are
// valid. Policy (documented in docs/mesh-input.md):
//  - triangles with a repeated vertex index are dropped with a warning (they bound no volume and
//    add both directions of their one edge);
//  - zero-area triangles with distinct indices are kept and counted (they contribute nothing);
//  - a mesh whose total signed volume is negative (inside out) is flipped with a warning;
//  - a total volume of zero, or relatively tiny (|V| <= 1e-12 · bbox volume), is refused.
// Complexity O(V + T log T). Thread safety: free functions without shared state.

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/base/result.hpp"

namespace chihat {

struct MeshReport {
  std::size_t vertices = 0;        // after validation (unreferenced vertices are kept and counted)
  std::size_t triangles = 0;       // after dropping triangles with repeated indices
  std::size_t unreferenced_vertices = 0;
  std::size_t dropped_triangles = 0;   // repeated vertex index
  std::size_t zero_area_triangles = 0;
  std::size_t components = 0;          // edge-connected components of triangles
  long genus = 0;                      // sum over components of (2 - χ_c)/2
  double volume = 0;                   // signed volume after any flip (> 0)
  double area = 0;
  BoundingBox bbox{};
  bool flipped = false;                // the input was inside out and was reversed
  std::vector<std::string> warnings;   // human-readable, one line each
};

struct SolidMesh {
  TriangleMesh mesh;   // validated, outward oriented
  MeshReport report;
};

// Validates `mesh` (by value: it is repaired in place as described above). `name` prefixes error
// messages ("knight.ply: edge (3, 17) ..."). Errors are kInvalidMesh.
Result<SolidMesh> make_solid(TriangleMesh mesh, std::string_view name);

// Signed volume Σ det(v0, v1, v2)/6, summed about the bounding-box centre (no cancellation from a
// far-away origin). O(T).
double signed_volume(const TriangleMesh& mesh);

// Reads and validates in one step (read_mesh + make_solid).
Result<SolidMesh> load_solid(const std::filesystem::path& path, const MeshLimits& limits = {});

}  // namespace chihat
