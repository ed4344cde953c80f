#pragma once
// Simplification of a level of detail (meshoptimizer's edge-collapse simplifier, quadric error)
// with the solid kept: closed, consistently oriented, edge-manifold, same components and genus.
//
// A level of detail's surface is only known to within its band limit: the isosurface of band b
// on a grid of spacing h = L/n carries detail down to h, and moving it by a fraction of h
// changes its distance to the original by less than the band limit does. So the error target
// is a fraction of the grid spacing (kDefaultSimplifyError, chosen by the measurements of
// docs/reconstruction.md, "Simplification"). meshoptimizer's simplifier keeps the topology of
// manifold regions but guarantees nothing (it does not check the link condition): every result
// is checked (every edge used once each way, make_solid, components and genus against the
// input). Where edges come out wrong, the isosurface around them (2, 4, 8 h) is kept as it is and
// the rest simplified with that region's rim locked; a topology change elsewhere halves the
// error; after four attempts the input is returned unsimplified (stats say which and why).
//
// Units: errors in mesh units or fractions of the spacing as named. Ownership: inputs borrowed,
// result owned by the caller. Thread safety: free functions, may run concurrently. Complexity:
// O(T log T) for T input triangles (the simplifier, then make_solid on the result).

#include <cstddef>
#include <string>

#include "chihat/base/result.hpp"
#include "chihat/mesh/mesh.hpp"

namespace chihat {

// Fraction of the grid spacing: see docs/reconstruction.md, "Simplification".
inline constexpr double kDefaultSimplifyError = 0.1;

struct SimplifyOptions {
  double error = kDefaultSimplifyError;  // target deviation, in grid spacings (> 0)
  std::size_t max_triangles = 0;         // > 0: simplify further (beyond the error) down to this many
};

struct SimplifyStats {
  std::size_t triangles_in = 0, triangles_out = 0;
  double error = 0;            // meshoptimizer's reported deviation of the result, mesh units
  int attempts = 0;            // simplifier runs (1 unless a result failed the check), at most 4
  bool unsimplified = false;   // every attempt failed the check: the input is returned
  std::string note;            // why an attempt was redone, empty if none was
  double seconds = 0;
};

// `mesh`: a closed, outward, edge-manifold surface (an isosurface). `spacing`: the grid spacing
// h its error target is measured in (mesh units, > 0). Returns the simplified mesh, its vertices
// a subset of the input's (unused ones dropped, order kept). kInvalidArgument for a
// non-positive spacing or error. `stats` may be null.
Result<TriangleMesh> simplify_level(const TriangleMesh& mesh, double spacing, const SimplifyOptions& options,
                                    SimplifyStats* stats = nullptr);

}  // namespace chihat
