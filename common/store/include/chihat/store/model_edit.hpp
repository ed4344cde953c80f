#pragma once
// The coefficient bands of an edited solid (mesh/mesh_edit.hpp) from those of the old one.
//
// An edit removes triangles, appends vertices and triangles, and moves vertices. The edited mesh
// is laid out deterministically: vertices = old vertices (moved ones at their new positions)
// followed by added_vertices; triangles = old triangles minus the removed ones, in their old
// order, followed by added_triangles. Unreferenced vertices are kept (indices stay stable).
//
// Because the transform is linear in the triangles and every fan shares the frame centre as its
// apex, the bands of the edited solid are the old bands minus the fan of every touched old
// triangle (removed, or incident to a moved vertex) plus the fan of every new or moved one:
// O(T) to find the touched triangles plus O(changed triangles · coefficients) to evaluate,
// instead of O(T · coefficients). Only whole-model bands (selection "all") can be updated; the
// edited mesh must again be a valid closed solid (mesh_check.hpp) for them to mean anything.
// The frame is kept: moved vertices should stay inside the old frame's cube.
//
// Units: positions in mesh units; band values as in coefficient_cache.hpp.
// Thread safety: free functions without shared state (apply_edit_cached uses the cache's own
// synchronisation).

#include <memory>
#include <span>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_edit.hpp"
#include "chihat/store/coefficient_cache.hpp"

namespace chihat {

// Whole-model bands of new_mesh (= apply_edit(old_mesh, edit)) from those of old_mesh in the same
// frame: each old band (any set of bands, each with band_size(b) values) is updated
// independently. O(T + (changed triangles) · Σ band_size). Values are accurate to rounding of
// the changed terms (~1e-16 · their magnitude), so repeated updates drift only slowly.
Result<std::vector<BandPtr>> update_bands(const TriangleMesh& old_mesh, const TriangleMesh& new_mesh,
                                          const MeshEdit& edit, const ModelFrame& frame,
                                          std::span<const BandPtr> old_bands, const EvalOptions& eval = {});

struct EditedModel {
  std::shared_ptr<const TriangleMesh> mesh;
  ModelSource source;          // new content hash, same frame, selection "all"
  std::vector<BandPtr> bands;  // bands 0..max_band of the edited model
};

// Applies `edit` to a whole-model source and stores the updated bands 0..max_band in `cache`
// under the new content's key (the old key's entries stay, for the old content). Old bands
// missing from the cache are computed first. kInvalidArgument for a source that is a selection.
Result<EditedModel> apply_edit_cached(CoefficientCache& cache, const ModelSource& old_source, const MeshEdit& edit,
                                      int max_band, const EditOptions& options = {},
                                      const EvalOptions& eval = {});

}  // namespace chihat
