#pragma once
// Incremental edits of a solid: remove triangles, append vertices and triangles, move vertices.
//
// The edited mesh is laid out deterministically: vertices = old vertices (moved ones at their new
// positions) followed by added_vertices; triangles = old triangles minus the removed ones, in
// their old order, followed by added_triangles. Unreferenced vertices are kept (indices stay
// stable). The matching update of a model's coefficient bands is store/model_edit.hpp.
//
// Units: positions in mesh units. Thread safety: free functions without shared state.

#include <cstdint>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/base/result.hpp"

namespace chihat {

struct VertexMove {
  std::uint32_t vertex = 0;  // index of an existing (old) vertex
  Vec3 position{};           // new position, mesh units
};

struct MeshEdit {
  std::vector<std::uint32_t> removed_triangles;  // indices into the old triangles, no repeats
  std::vector<Vec3> added_vertices;              // appended: the i-th gets index old V + i
  std::vector<Triangle> added_triangles;         // into old vertices and added ones, outward
  std::vector<VertexMove> moved_vertices;        // at most one move per vertex
};

struct EditOptions {
  // Validate the result with make_solid (O(V + T log T)); without it only indices are checked.
  bool require_solid = true;
};

// Checks `edit` against `mesh` without applying it: kInvalidArgument for out-of-range or
// repeated indices, a triangle with a repeated vertex, a non-finite position. O(V + T + edit).
Result<bool> validate_edit(const TriangleMesh& mesh, const MeshEdit& edit);

// The edited mesh (layout above). kInvalidArgument for out-of-range or repeated indices, a
// triangle with a repeated vertex, a non-finite position; kInvalidMesh (make_solid's error) when
// the result is not a valid closed solid or would need repairs (flip, dropped triangles), since
// repairs would break the layout update_bands (store/model_edit.hpp) relies on.
Result<TriangleMesh> apply_edit(const TriangleMesh& mesh, const MeshEdit& edit, const EditOptions& options = {});

// The indices of the old triangles an edit touches (removed or incident to a moved vertex),
// sorted. O(T).
std::vector<std::uint32_t> touched_triangles(const TriangleMesh& old_mesh, const MeshEdit& edit);

}  // namespace chihat
