#pragma once
// ExactFrameEngine: the exact coefficients c_k of a closed mesh in its model frame, vectorised.
//
// Same values as fourier_coefficients(ExactTransform(mesh), frame, ks) (model_frame.hpp) to
// rounding, computed through the divergence theorem on the surface,
//   F(w) = -(i / (2π|w|²)) Σ_T (w·N_T) g_T,   N_T = (v1-v0)×(v2-v0),
//   g_T = divided difference of exp(-ix) at x_j = 2π w·(v_j - c),
// which needs three nodes per triangle instead of four. Triangles go in blocks of 8 (structure of
// arrays); the phase of node 0 is an exact root of unity at a lattice point near the block times
// exp(-i·offset) of a small offset, so no per-vertex tables and no trigonometry from libm; g_T is
// a Taylor series (Clenshaw) for small spreads and a divided difference of expm1-accurate
// φ(x) = (exp(-ix) - 1)/x above, per block (docs/exact-engine.md). Kernels for AVX-512, AVX2 and
// SSE2 are compiled and the CPU's widest is picked at run time (kernel_isa()). The surface form
// loses digits as |w| -> 0, so |k|² < kFanBelowSquaredK uses the fan (ExactTransform).
//
// Only for closed meshes (the divergence theorem needs a closed surface, which may be
// self-intersecting or non-manifold): a selection is closed first by cone triangles from the
// frame centre (close_selection, selection.hpp); edits use ExactTransform. A part of a closed
// mesh's triangles in the whole mesh's frame gives that part's share instead (chihat-fill): the
// shares of a partition sum to the whole's values, since a wavenumber takes the same formula (fan
// or surface form, by |k|² alone) for every triangle.
//
// Accuracy: within a few 1e-15·V of the fan on the reference meshes (tests: <= 1e-13·V/L³ per
// coefficient). Memory: ~110 bytes per triangle plus the fan's copy of the mesh. Speed: 2-4 ns
// per triangle·wavenumber pair on one AVX-512 core (bench/exact_bench; docs/exact-engine.md §6).
// Thread safety: const methods may run concurrently. Complexity O(T) per coefficient, parallel
// over groups of 8 coefficients; construction O(T log T).

#include <complex>
#include <cstdint>
#include <span>
#include <vector>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/exact/model_frame.hpp"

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
  // The same through the surface form for every k, also |k|² < kFanBelowSquaredK, at the
  // surface form's cost per mode (~1 % of the fan's): a few digits fewer there (cancellation of
  // O(S·L/V) terms; measured <= 3e−15·V on the reference meshes at |k| = 1), for callers whose
  // tolerance allows it (the spectrum engine's low band). k = 0: std::invalid_argument.
  std::vector<std::complex<double>> surface_form_coefficients(std::span<const Wavenumber> ks,
                                                              const EvalOptions& options = {}) const;

  int max_band() const { return max_band_; }
  std::size_t triangle_count() const { return triangle_count_; }
  // The instruction set the kernels run with ("x86-64-v4 (AVX-512)", "x86-64-v3 (AVX2, FMA)" or
  // "baseline"): the CPU's widest, or a narrower one named by the environment variable
  // CHIHAT_EXACT_ISA (baseline | x86-64-v3), read once per process.
  static const char* kernel_isa();

 private:
  std::vector<std::complex<double>> evaluate(std::span<const Wavenumber> ks, const EvalOptions& options,
                                             long fan_below_squared_k) const;

  ModelFrame frame_;
  int max_band_ = 0;
  int component_limit_ = 0;  // max_band + 2: |k_a| below it (the contract; nothing is tabulated by k)
  std::size_t triangle_count_ = 0;
  ExactTransform fan_;
  std::vector<double> roots_re_, roots_im_;  // exp(-2πi m/G), m = 0..G-1 (reference phases)
  // Triangles in blocks of 8, structure of arrays (padded with zero-area triangles).
  std::vector<detail::TriangleBlock> blocks_;
  std::vector<double> chunk_edge_;  // longest triangle edge in each chunk of blocks
};

}  // namespace chihat
