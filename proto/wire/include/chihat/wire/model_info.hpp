#pragma once
// ModelInfo between chihat.v1.ModelInfo and wire::ModelSummary, both directions, and the
// printable excerpt used for every server-supplied string a client shows.
// Thread safety: pure functions. Complexity: O(size of the strings).

#include <string>
#include <string_view>

#include "chihat/base/result.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/model_summary.hpp"

namespace chihat::wire {

// Overwrites every field of `out`.
void to_proto(const ModelSummary& summary, v1::ModelInfo& out);

// From an untrusted message, kParse naming the field unless: the id follows the model-id rule,
// the frame centre and period are finite with period > 0, the bounding box and volume finite,
// max_band <= kMaxSupportedBand, bands_available <= max_band + 1. Name and content hash are
// passed through printable_excerpt.
Result<ModelSummary> summary_from_proto(const v1::ModelInfo& info);

// The first 200 bytes of `text` with every byte outside printable ASCII as '?' ("..." when
// cut): safe to put into a one-line message whatever the peer sent.
std::string printable_excerpt(std::string_view text);

}  // namespace chihat::wire
