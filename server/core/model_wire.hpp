#pragma once
// The server's Model in wire terms: its ModelInfo (through chihat::wire) and a requested
// selection resolved to the cache source that serves it. The message conversions themselves are
// chihat::wire's (proto/wire/); this adds only what needs the catalog's Model.
// Thread safety: pure functions over an immutable Model.

#include <cstddef>
#include <string>

#include "chihat/base/result.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/model_summary.hpp"
#include "core/catalog.hpp"

namespace chihat::server {

// What ModelInfo says of `model` served up to `max_band` (bands_available read now). O(1).
wire::ModelSummary model_summary(const Model& model, int max_band);
void fill_model_info(const Model& model, int max_band, v1::ModelInfo& info);

// A whole-model or selection source for `model`, keyed by its resolved triangle set (so two
// descriptions that pick the same triangles share cache entries): a selection that resolves to
// every triangle is the whole model. O(T) for regions, O(n log n) for indices.
struct ResolvedSource {
  ModelSource source;
  std::string wire_selection_hash;  // Band.selection_hash: empty for the whole model
  std::size_t triangles = 0;        // in the selection
};
Result<ResolvedSource> resolve_selection(const Model& model, const Selection& selection, std::size_t max_items);

}  // namespace chihat::server
