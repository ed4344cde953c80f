#pragma once
// Triangle selections between chihat.v1.Selection and chihat::Selection, both directions.
// Thread safety: pure functions. Complexity: linear in the selection.

#include "chihat/base/result.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat::wire {

// From an untrusted message: an unset oneof is the whole model; coordinates must be finite;
// empty TriangleRanges (begin == end) select nothing and are dropped; begin > end is
// kInvalidArgument. The result is not validate()d (selection.hpp): the caller knows the limits.
Result<Selection> selection_from_proto(const v1::Selection& selection);

// Overwrites `out`; the whole model leaves the oneof unset.
void to_proto(const Selection& selection, v1::Selection& out);

}  // namespace chihat::wire
