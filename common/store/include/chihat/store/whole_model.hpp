#pragma once
// The coefficient-cache source (coefficient_cache.hpp) of a whole model, built the one way the
// server's catalog builds it, so that every producer of its bands — the server itself, an edit,
// chihat-fill (server/fill/) — keys them alike and a server started on the same cache directory
// finds them.
//
// Ownership: the source shares the mesh. Thread safety: free functions without shared state.
// Complexity: O(V + T) (the content hash).

#include <memory>

#include "chihat/base/result.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/coefficient_cache.hpp"

namespace chihat {

// A model loaded from a validated solid (a file of --models, an upload): the frame around its
// bounding box (ModelFrame::around, default padding), its content hash, every triangle
// (selection "all"). kInvalidArgument when the box has no extent.
Result<ModelSource> whole_model_source(SolidMesh solid);

// The same in a given frame (an edit keeps its model's frame).
ModelSource whole_model_source(std::shared_ptr<const TriangleMesh> mesh, const ModelFrame& frame);

}  // namespace chihat
