#include "chihat/store/model_edit.hpp"

#include <algorithm>
#include <string>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/content_hash.hpp"
#include "chihat/mesh/mesh_check.hpp"

namespace chihat {

namespace {

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, "mesh edit: " + std::move(message)); }

}  // namespace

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
