#include "chihat/common/mesh_edit.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "chihat/common/bands.hpp"
#include "chihat/common/content_hash.hpp"
#include "chihat/common/mesh_check.hpp"

namespace chihat {

namespace {

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, "mesh edit: " + std::move(message)); }

bool finite(Vec3 v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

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

}  // namespace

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

Result<std::vector<BandPtr>> update_bands(const TriangleMesh& old_mesh, const TriangleMesh& new_mesh,
                                          const MeshEdit& edit, const ModelFrame& frame,
                                          std::span<const BandPtr> old_bands, const EvalOptions& eval) {
  if (auto ok = validate_edit(old_mesh, edit); !ok) return ok.error();
  if (new_mesh.vertices.size() != old_mesh.vertices.size() + edit.added_vertices.size() ||
      new_mesh.triangles.size() !=
          old_mesh.triangles.size() - edit.removed_triangles.size() + edit.added_triangles.size()) {
    return invalid("new mesh does not have the layout of apply_edit(old mesh, edit)");
  }
  for (const BandPtr& b : old_bands) {
    if (!b || b->band < 0 || b->band > kMaxSupportedBand || b->values.size() != band_size(b->band)) {
      return invalid("malformed old band");
    }
  }
  // ExactTransform indexes with at(); out-of-range vertex indices must be an error, not a throw.
  for (const TriangleMesh* m : {&old_mesh, &new_mesh}) {
    for (const Triangle& t : m->triangles) {
      if (t[0] >= m->vertices.size() || t[1] >= m->vertices.size() || t[2] >= m->vertices.size()) {
        return make_error(ErrorCode::kInvalidMesh, "mesh edit: a triangle has a vertex index out of range");
      }
    }
  }

  const std::vector<std::uint32_t> old_touched = touched_triangles(old_mesh, edit);
  std::vector<std::uint32_t> removed = edit.removed_triangles;
  std::sort(removed.begin(), removed.end());
  // Kept triangles shift down by the number of removed ones before them.
  std::vector<std::uint32_t> new_touched;
  new_touched.reserve(old_touched.size() + edit.added_triangles.size());
  std::size_t removed_before = 0;
  for (std::uint32_t t : old_touched) {
    while (removed_before < removed.size() && removed[removed_before] < t) ++removed_before;
    if (removed_before < removed.size() && removed[removed_before] == t) continue;
    new_touched.push_back(static_cast<std::uint32_t>(t - removed_before));
  }
  const std::size_t kept = old_mesh.triangles.size() - removed.size();
  for (std::size_t j = 0; j < edit.added_triangles.size(); ++j) new_touched.push_back(static_cast<std::uint32_t>(kept + j));

  std::vector<Wavenumber> ks;
  for (const BandPtr& b : old_bands) {
    const std::vector<Wavenumber> band_ks = band_wavenumbers(b->band);
    ks.insert(ks.end(), band_ks.begin(), band_ks.end());
  }
  // One evaluation over all bands: parallel over every coefficient at once, each fan built once.
  // The apex is the frame centre, as for the cached bands, so an unchanged triangle's term is the
  // same in the old and new sums and only the rounding of the changed terms enters the update.
  const ExactTransform old_fan(old_mesh, old_touched, frame.centre());
  const ExactTransform new_fan(new_mesh, new_touched, frame.centre());
  const auto before = fourier_coefficients(old_fan, frame, ks, eval);
  const auto after = fourier_coefficients(new_fan, frame, ks, eval);

  std::vector<BandPtr> out;
  out.reserve(old_bands.size());
  std::size_t at = 0;
  for (const BandPtr& b : old_bands) {
    auto v = std::make_shared<BandValues>();
    v->band = b->band;
    v->values.resize(b->values.size());
    for (std::size_t i = 0; i < b->values.size(); ++i, ++at) v->values[i] = b->values[i] + (after[at] - before[at]);
    out.push_back(std::move(v));
  }
  return out;
}

Result<EditedModel> apply_edit_cached(CoefficientCache& cache, const ModelSource& old_source, const MeshEdit& edit,
                                      int max_band, const EditOptions& options, const EvalOptions& eval) {
  if (!old_source.mesh) return invalid("model source has no mesh");
  if (old_source.triangles || old_source.selection_hash != "all") {
    return invalid("only whole-model bands can be updated (the source is a selection)");
  }
  if (max_band < 0 || max_band > kMaxSupportedBand) return invalid("band " + std::to_string(max_band) + " out of range");
  auto edited = apply_edit(*old_source.mesh, edit, options);
  if (!edited) return edited.error();
  auto old_bands = cache.bands(old_source, 0, max_band);
  if (!old_bands) return old_bands.error();
  auto mesh = std::make_shared<const TriangleMesh>(std::move(edited.value()));
  auto updated = update_bands(*old_source.mesh, *mesh, edit, old_source.frame, *old_bands, eval);
  if (!updated) return updated.error();
  ModelSource source{mesh, content_hash(*mesh), old_source.frame, nullptr, "all"};
  const ModelKey key = model_key(source);
  for (const BandPtr& b : *updated) {
    if (auto stored = cache.put(key, b); !stored) return stored.error();
  }
  return EditedModel{std::move(mesh), std::move(source), std::move(updated.value())};
}

}  // namespace chihat
