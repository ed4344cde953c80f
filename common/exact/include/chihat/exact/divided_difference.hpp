#pragma once
// Divided differences of f(x) = exp(-i x) at up to four real nodes: the primitive of the exact
// transform (a tetrahedron's integral is 6·V·(-i)·g[0, x_a, x_b, x_c]; see docs/transform.md).
//
// Accuracy: absolute error within a few ulps of the natural scale 1/n! for every node
// configuration, coincident and nearly coincident nodes included (no special cases): nodes are
// sorted; a range whose spread is <= 1 rad is summed as a shifted Taylor series with a
// bound-chosen order, a wider range uses the recurrence on its widest pair, whose divisor is then
// > 1 so no cancellation is amplified. Complexity O(1) (at most 6 sub-ranges, <= 20 terms each).
// Thread safety: pure functions.

#include <complex>
#include <cstddef>

namespace chihat {

// A node of the divided difference: its position x (radians) given as an unevaluated sum
// hi + lo (so that differences of large, close positions keep their digits), and exp(-i x).
struct PhaseNode {
  double hi = 0;
  double lo = 0;
  std::complex<double> phase{1.0, 0.0};
};

// g[x_0, ..., x_{n-1}] of exp(-i x), n in 1..4. The nodes are reordered in place.
std::complex<double> exp_divided_difference(PhaseNode* nodes, std::size_t n);

}  // namespace chihat
