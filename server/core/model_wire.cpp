#include "core/model_wire.hpp"

#include <memory>
#include <utility>
#include <vector>

#include "chihat/wire/model_info.hpp"

namespace chihat::server {

wire::ModelSummary model_summary(const Model& model, int max_band) {
  wire::ModelSummary s;
  s.id = model.id;
  s.name = model.name;
  s.content_hash = model.source.content_hash;
  s.triangles = model.stats.triangles;
  s.vertices = model.stats.vertices;
  s.volume = model.stats.volume;
  s.bbox_min = model.stats.bbox.min;
  s.bbox_max = model.stats.bbox.max;
  s.frame_centre = model.source.frame.centre();
  s.frame_period = model.source.frame.period();
  s.bands_available = model.availability->available();
  s.max_band = max_band;
  return s;
}

void fill_model_info(const Model& model, int max_band, v1::ModelInfo& info) {
  wire::to_proto(model_summary(model, max_band), info);
}

Result<ResolvedSource> resolve_selection(const Model& model, const Selection& selection, std::size_t max_items) {
  ResolvedSource out{model.source, std::string(), model.stats.triangles};
  if (selection.is_all()) return out;
  SelectionOptions options;
  options.max_indices = max_items;
  auto picked = select_triangles(*model.mesh, selection, options);
  if (!picked) return picked.error();
  // Sorted and unique: as many as the mesh has is all of them.
  if (picked->size() == model.mesh->triangles.size()) return out;
  out.triangles = picked->size();
  // The key names the resolved set, not the description: equal triangle sets mean equal
  // coefficients whatever region picked them (the promise of Band.selection_hash).
  out.wire_selection_hash = selection_hash(Selection::indices(*picked));
  out.source.selection_hash = out.wire_selection_hash;
  out.source.triangles = std::make_shared<const std::vector<std::uint32_t>>(std::move(*picked));
  return out;
}

}  // namespace chihat::server
