#pragma once
// ExactFrameEngine: the exact coefficients c_k of a closed mesh in its model frame, vectorised.
//
// Same values as fourier_coefficients(ExactTransform(mesh), frame, ks) (model_frame.hpp) to
// rounding, computed through the divergence theorem on the surface,
//   F(w) = -(i / (2π|w|²)) Σ_T (w·N_T) g_T,   N_T = (v1-v0)×(v2-v0),
//   g_T = divided difference of exp(-ix) at x_j = 2π w·(v_j - c),
// which needs three nodes per triangle instead of four, with per-vertex phases built from
// per-axis tables (no trigonometry per frequency) and the stable divided differences of
// divided_difference.hpp written branch-free over blocks of 8 triangles (vector extensions; the
// CPU's widest ISA is picked at run time). The surface form loses digits as |w| -> 0, so
// |k|² < kFanBelowSquaredK uses the fan (ExactTransform).
//
// Only for closed meshes (the divergence theorem needs a closed surface): selections and edits,
// which are open triangle sets, use ExactTransform.
//
// Accuracy: within a few 1e-15·V of the fan on the reference meshes (tests: <= 1e-13·V/L³ per
// coefficient). Memory: 3·(max_band+2)·V·16 bytes of phase tables plus 12·8 bytes per triangle.
// Thread safety: const methods may run concurrently. Complexity O(T) per coefficient, parallel
// over coefficients; construction O(V·max_band).

#include <complex>
#include <cstdint>
#include <span>
#include <vector>

#include "chihat/common/exact_transform.hpp"
#include "chihat/common/mesh.hpp"
#include "chihat/common/model_frame.hpp"

namespace chihat {

namespace detail {
struct TriangleBlock;  // 8 triangles, structure of arrays (exact_frame_engine.cpp)
}

class ExactFrameEngine {
 public:
  static constexpr int kFanBelowSquaredK = 4;  // |k|² < 4 (27 wavenumbers) go through the fan

  // `mesh` must be a closed, consistently oriented solid (make_solid); `max_band` bounds |k_a| for
  // every axis of the wavenumbers asked for later (a band b needs max_band >= b).
  ExactFrameEngine(const TriangleMesh& mesh, const ModelFrame& frame, int max_band);
  ~ExactFrameEngine();
  ExactFrameEngine(ExactFrameEngine&&) noexcept;
  ExactFrameEngine& operator=(ExactFrameEngine&&) noexcept;

  // c_k for each k (|k_a| <= max_band + 1, else std::out_of_range).
  std::vector<std::complex<double>> coefficients(std::span<const Wavenumber> ks,
                                                 const EvalOptions& options = {}) const;

  int max_band() const { return max_band_; }
  std::size_t triangle_count() const { return triangle_count_; }

 private:
  // exp(-2πi k·(v - c)/L) for every vertex, from the per-axis tables. O(V).
  void fill_vertex_phases(const Wavenumber& k, double* phase_re, double* phase_im) const;

  ModelFrame frame_;
  int max_band_ = 0;
  int table_size_ = 0;  // entries per axis: |k_a| in 0..max_band+1
  std::size_t triangle_count_ = 0;
  std::size_t vertex_count_ = 0;
  ExactTransform fan_;
  // Per-axis phase tables exp(-2πi k u_a / L), u = v - c, as [axis][k][vertex] re and im.
  std::vector<double> table_re_, table_im_;
  // Triangles in blocks of 8, structure of arrays (padded with zero-area triangles).
  std::vector<detail::TriangleBlock> blocks_;
};

}  // namespace chihat
