#include "chihat/store/whole_model.hpp"

#include <utility>

#include "chihat/mesh/content_hash.hpp"

namespace chihat {

Result<ModelSource> whole_model_source(SolidMesh solid) {
  auto frame = ModelFrame::around(solid.report.bbox);
  if (!frame) return frame.error();
  return whole_model_source(std::make_shared<const TriangleMesh>(std::move(solid.mesh)), *frame);
}

ModelSource whole_model_source(std::shared_ptr<const TriangleMesh> mesh, const ModelFrame& frame) {
  // Built by hand rather than with make_model_source: no selection to resolve, and the catalog's
  // selection sources reuse this hash instead of hashing again.
  std::string hash = content_hash(*mesh);
  return ModelSource{std::move(mesh), std::move(hash), frame, nullptr, "all"};
}

}  // namespace chihat
