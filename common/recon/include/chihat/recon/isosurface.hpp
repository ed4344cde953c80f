#pragma once
// The isosurface of a sampled field as a closed, outward-oriented triangle mesh.
//
// Isosurface: marching tetrahedra on the six-tetrahedron (Kuhn) split of every grid cube, all
// cubes split the same way, so neighbouring cubes share their face diagonals and every
// crossing vertex is shared by the tetrahedra around its edge. The output is the level set of a
// piecewise-linear function with inside = value > 1/2 (a symbolic perturbation: no sample is
// ever *on* the level), which is always a closed, edge-manifold, consistently oriented surface
// (make_solid accepts it; a sample exactly at 1/2 only makes coincident vertices and zero-area
// triangles, which make_solid keeps). The outermost layer of samples is treated as outside (values there
// are clamped to <= 1/2), so the surface stays closed even if a solid reaches the frame
// boundary; with the model frame's padding this never changes the surface. OpenVDB's
// volumeToMesh was measured as the alternative: docs/reconstruction.md.
//
// Units: positions in mesh units (the field's). Ownership: output owned by the caller.
// Thread safety: may run concurrently. Complexity: O(n³) for the scan plus O(triangles) output.

#include <cstddef>

#include "chihat/mesh/mesh.hpp"
#include "chihat/recon/sampled_field.hpp"

namespace chihat {

struct IsosurfaceStats {
  std::size_t boundary_samples_clamped = 0;  // outer-layer samples above the level (see above)
  double seconds = 0;
};

// The closed, outward-oriented level set {value = iso} (inside: value > iso) of `field`, in the
// field's coordinates (mesh units). Vertices shared between triangles; empty mesh when no
// sample is inside. O(n³ + output). `stats` may be null.
TriangleMesh extract_isosurface(const SampledField& field, double iso = 0.5, IsosurfaceStats* stats = nullptr);

}  // namespace chihat
