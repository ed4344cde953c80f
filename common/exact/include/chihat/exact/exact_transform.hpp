#pragma once
// Exact Fourier transform of a solid bounded by a closed, oriented triangle mesh:
//
//   F(w) = ∫_M exp(-2πi w·x) dx,   w in cycles per mesh unit, F in mesh units³,
//
// evaluated from the triangles as a signed-tetrahedron fan from an apex p:
//   F(w) = exp(-2πi w·p) · Σ_t 6 V_t · (-i) · g_t,   g_t = divided difference of exp(-i x) at
//   {0, 2π w·(v0-p), 2π w·(v1-p), 2π w·(v2-p)},   6 V_t = det(v0-p, v1-p, v2-p).
// The sum is finite and accurate at every w, the "singular" ones included (w = 0, w orthogonal to
// an edge, w parallel to a face normal): see divided_difference.hpp and docs/transform.md.
//
// Accuracy: |F - F_exact| <= ~1e-15 · Σ_t |V_t| · (1 + 2π|w|R) (R the radius about the apex);
// on the reference vectors of tests/data it stays below 1e-13 · V.
//
// The transform is linear in the triangles: an ExactTransform may hold a subset of a mesh's
// triangles (a selection, an edit's changed triangles) with any apex; for a closed mesh the
// apex does not matter, for an open subset the fan depends on it (the sum of a partition's
// subsets with one apex is the whole).
//
// Ownership: copies what it needs from the mesh (compacted vertices, triangles); the mesh may
// be discarded. Thread safety: const methods may run concurrently. Complexity: evaluation is
// O(T + V) per frequency, parallel over frequencies; construction O(T + V).

#include <complex>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/base/vec3.hpp"

namespace chihat {

struct EvalOptions {
  int threads = 0;  // 0: all hardware threads (oneTBB's default arena); 1: the calling thread only
  // false: F(w) of the solid where it lies. true: the transform of the solid translated by -apex,
  // exp(+2πi w·apex)·F(w) — what Fourier-series coefficients about a frame centre need, without
  // the rounding of a phase that would cancel.
  bool relative_to_apex = false;
};

// A point near `box`'s centre from which x - p is exact for every coordinate x inside the box:
// the centre rounded to a multiple of the largest ulp of the box's coordinates. A fan from it
// loses no digits to the translation. O(1).
Vec3 exact_centre(const BoundingBox& box);

class ExactTransform {
 public:
  // The whole mesh, fan from exact_centre(bounding_box(mesh)).
  explicit ExactTransform(const TriangleMesh& mesh);
  // The whole mesh, fan from `apex` (a model frame's centre, say).
  ExactTransform(const TriangleMesh& mesh, Vec3 apex);
  // The fan of the listed triangles (indices into mesh.triangles; repeats count twice) from `apex`.
  ExactTransform(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles, Vec3 apex);

  // F at one frequency.
  std::complex<double> operator()(Vec3 w, bool relative_to_apex = false) const;

  // F at every frequency of `w`, into `out` (same size). Frequencies that are negatives of each
  // other (or repeats) are evaluated once: F(-w) = conj F(w).
  void evaluate(std::span<const Vec3> w, std::span<std::complex<double>> out,
                const EvalOptions& options = {}) const;
  std::vector<std::complex<double>> evaluate(std::span<const Vec3> w,
                                             const EvalOptions& options = {}) const;

  Vec3 apex() const { return apex_; }
  std::size_t triangle_count() const { return triangles_.size(); }
  std::size_t vertex_count() const { return vertices_.size(); }
  // Σ_t V_t: the volume for a closed mesh.
  double volume() const;

 private:
  struct Scratch;
  std::complex<double> evaluate_relative(Vec3 w, Scratch& scratch) const;
  std::complex<double> apex_phase(Vec3 w) const;

  Vec3 apex_{};
  std::vector<Vec3> vertices_;        // relative to apex_, only those referenced
  std::vector<Triangle> triangles_;   // into vertices_
  std::vector<double> six_volumes_;   // det(v0, v1, v2) per triangle
};

}  // namespace chihat
