#include "chihat/mesh/mesh_edit.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "chihat/mesh/mesh_check.hpp"

namespace chihat {

namespace {

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, "mesh edit: " + std::move(message)); }

bool finite(Vec3 v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

}  // namespace

Result<bool> validate_edit(const TriangleMesh& mesh, const MeshEdit& edit) {
  const std::size_t vertex_count = mesh.vertices.size();
  const std::size_t triangle_count = mesh.triangles.size();
  std::vector<bool> removed(triangle_count, false);
  for (std::uint32_t t : edit.removed_triangles) {
    if (t >= triangle_count) {
      return invalid("removed triangle " + std::to_string(t) + " out of range (" + std::to_string(triangle_count) +
                     " triangles)");
    }
    if (removed[t]) return invalid("triangle " + std::to_string(t) + " removed twice");
    removed[t] = true;
  }
  for (std::size_t i = 0; i < edit.added_vertices.size(); ++i) {
    if (!finite(edit.added_vertices[i])) return invalid("added vertex " + std::to_string(i) + " is not finite");
  }
  std::vector<bool> moved(vertex_count, false);
  for (const VertexMove& m : edit.moved_vertices) {
    if (m.vertex >= vertex_count) {
      return invalid("moved vertex " + std::to_string(m.vertex) + " out of range (" + std::to_string(vertex_count) +
                     " vertices)");
    }
    if (moved[m.vertex]) return invalid("vertex " + std::to_string(m.vertex) + " moved twice");
    moved[m.vertex] = true;
    if (!finite(m.position)) return invalid("moved vertex " + std::to_string(m.vertex) + " to a non-finite position");
  }
  const std::size_t new_vertex_count = vertex_count + edit.added_vertices.size();
  for (std::size_t i = 0; i < edit.added_triangles.size(); ++i) {
    const Triangle& t = edit.added_triangles[i];
    for (std::uint32_t v : t) {
      if (v >= new_vertex_count) {
        return invalid("added triangle " + std::to_string(i) + " refers to vertex " + std::to_string(v) +
                       " out of range (" + std::to_string(new_vertex_count) + " vertices)");
      }
    }
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) {
      return invalid("added triangle " + std::to_string(i) + " repeats a vertex");
    }
  }
  return true;
}

std::vector<std::uint32_t> touched_triangles(const TriangleMesh& old_mesh, const MeshEdit& edit) {
  const std::size_t vertex_count = old_mesh.vertices.size();
  std::vector<bool> moved(vertex_count, false);
  for (const VertexMove& m : edit.moved_vertices) {
    if (m.vertex < vertex_count) moved[m.vertex] = true;
  }
  std::vector<bool> removed(old_mesh.triangles.size(), false);
  for (std::uint32_t t : edit.removed_triangles) {
    if (t < removed.size()) removed[t] = true;
  }
  std::vector<std::uint32_t> out;
  for (std::size_t i = 0; i < old_mesh.triangles.size(); ++i) {
    bool touched = removed[i];
    for (std::uint32_t v : old_mesh.triangles[i]) touched = touched || (v < vertex_count && moved[v]);
    if (touched) out.push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

Result<TriangleMesh> apply_edit(const TriangleMesh& mesh, const MeshEdit& edit, const EditOptions& options) {
  if (auto ok = validate_edit(mesh, edit); !ok) return ok.error();
  TriangleMesh out;
  out.vertices.reserve(mesh.vertices.size() + edit.added_vertices.size());
  out.vertices.assign(mesh.vertices.begin(), mesh.vertices.end());
  for (const VertexMove& m : edit.moved_vertices) out.vertices[m.vertex] = m.position;
  out.vertices.insert(out.vertices.end(), edit.added_vertices.begin(), edit.added_vertices.end());
  std::vector<bool> removed(mesh.triangles.size(), false);
  for (std::uint32_t t : edit.removed_triangles) removed[t] = true;
  out.triangles.reserve(mesh.triangles.size() - edit.removed_triangles.size() + edit.added_triangles.size());
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    if (!removed[i]) out.triangles.push_back(mesh.triangles[i]);
  }
  out.triangles.insert(out.triangles.end(), edit.added_triangles.begin(), edit.added_triangles.end());
  if (options.require_solid) {
    // make_solid repairs by value; the repaired copy is only inspected, so the returned mesh keeps
    // the documented layout that update_bands depends on.
    auto solid = make_solid(out, "edited mesh");
    if (!solid) return solid.error();
    if (solid->report.flipped) return make_error(ErrorCode::kInvalidMesh, "edited mesh: the edit turns the solid inside out");
    if (solid->report.dropped_triangles > 0) {
      return make_error(ErrorCode::kInvalidMesh, "edited mesh: the edit leaves degenerate triangles");
    }
  }
  return out;
}

}  // namespace chihat
