#pragma once
// SpectrumEngine: every model-frame coefficient
//
//   c_k = F(k/L) · exp(2πi k·c/L) / L³,   k ∈ [−K, K]³ (integer),
//
// of a closed, outward-oriented triangle mesh at once, to a guaranteed-by-model tolerance, in
// O(T + M·w³ + n³ log n) instead of the exact engine's O(T·K³) (model_frame.hpp). Algorithm
// (details, error model and measured accuracy: docs/spectrum-engine.md):
//
//  1. Surface form. With the frame centre c at the origin (nodes translated, so the frame phase
//     is exactly 1), the divergence theorem with u = i·w·e^{−2πi w·x}/(2π|w|²) gives
//       F_c(w) = i/(2π|w|²) · w·G(w),   G(w) = Σ_T N_T/(2A_T) ∫_T e^{−2πi w·(x − c)} dA,
//     N_T = (v1 − v0) × (v2 − v0). G is a vector of three sums over quadrature nodes x_q with
//     real strengths N_T·(weight_q).
//  2. Quadrature: Duffy-collapsed tensor Gauss–Legendre rules (triangle_quadrature.hpp), point
//     counts per direction from the measured error model for the phase spans at the largest
//     frequency; triangles reaching more than 3 fine-grid cells from their centroid are split
//     uniformly into m² pieces.
//  3. Type-1 NUFFT of the three strength sets (nufft_plan.hpp): ES kernel, σ ≈ 2, width from the error
//     budget, one FFTW r2c per component on the same fine grid, deconvolution by p(k).
//  4. Low band. The NUFFT's error is absolute in G, and F divides it by 2π|w|: the modes with
//     |k| < k_low (k_low from the error model, often < 2) come from the cheapest of direct sums
//     over a rule tuned to k_low, the exact engine, or this engine on the small band |k|∞ <= k_low;
//     k = 0 is the volume. The kernel width is chosen with the low band's cost by a cost model.
//
// Tolerance: max_k |c_k − c_k,exact| <= tolerance · V / L³ (V = |volume|, or
// SpectrumOptions::reference_volume for a part of a mesh), i.e. |ΔF| <= tolerance·V.
// The budget: the NUFFT gets 1/2 for the modes it serves, then whatever its chosen width leaves
// unused goes to the quadrature (at least 1/4); the low band's modes get their own budget.
// Each part uses a measured error model (docs/spectrum-engine.md).
//
// Ownership: coefficients() copies nothing it keeps; the returned grid owns its values.
// Thread safety: a SpectrumEngine is immutable; coefficients() may run concurrently (it uses the
// FFTW plan cache of nufft.hpp, the only global). Parallelism: oneTBB (threads = 0: the current
// arena), for spreading (colored bins or per-thread grids), the FFT and the low band.
// Memory: the fine grid, 3·n²·(n + 16) doubles with n ≈ 2(2K + 1) (K = 64: n = 270, 0.5 GB),
// one per thread when the extra grids need <= 96 MB (K <= 32 on two threads), the output
// (34 MB at K = 64), and ~14 bytes per triangle piece.

#include <array>
#include <complex>
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/spectrum/nufft.hpp"
#include "chihat/base/result.hpp"

namespace chihat {

class QuadratureErrorModel;

// How the error bounds of the triangles' parts add up at one coefficient (docs/spectrum-engine.md §6).
//  kAligned: as if every triangle's error had the same phase (a worst case: Σ_T of the bounds).
//  kPlanes: triangles in one plane are summed aligned (their errors can be coherent: the
//    quadrature's at frequencies of a regular tessellation, the NUFFT's along an axis-aligned
//    face's normal), and so are the z² largest planes (a few can always be brought into phase
//    by some wavenumber); the other planes add with independent phases, at z = kPhaseSafety
//    times their root sum of squares. Never above kAligned's sum.
enum class ErrorSum { kAligned, kPlanes };

struct SpectrumOptions {
  double tolerance = 1e-12;  // relative to V: |Δc_k| <= tolerance·V/L³
  ErrorSum error_sum = ErrorSum::kPlanes;
  int threads = 0;           // 0: the current oneTBB arena; 1: the calling thread only
  double sigma = 2.0;        // NUFFT upsampling factor (>= 1.25)
  nufft::FftEffort fft_effort = nufft::FftEffort::kMeasure;
  std::string fftw_wisdom_file;               // optional FFTW wisdom, imported once and updated
  std::size_t max_memory_bytes = std::size_t{6} << 30;  // fine grids; kLimit beyond
  // Keep the fine grids allocated between calls (nufft::FineGrid::create's pool): the next call
  // of the same K skips their first-touch page faults (~0.12 s at K = 64), at the price of up to
  // two grids (0.5 GB at K = 64) staying allocated after a call.
  bool keep_fine_grids = true;
  // The volume V the tolerance is relative to, mesh units³; 0: the input's own |volume|. When
  // set (> 0), the input may be a part of a closed mesh (an open surface, even of zero volume) and
  // the result is that part's share in `frame`: the surface form of its triangles for k ≠ 0
  // (never the fan: the two agree only summed over a closed surface), its fan volume from the
  // frame centre at k = 0. The shares of a partition, each computed in the whole mesh's frame,
  // sum to the whole's coefficients; each share is within tolerance·reference_volume/L³ (give
  // each of P parts V_whole/P to keep the sum within tolerance·V_whole/L³). Used by chihat-fill.
  double reference_volume = 0;
};

// (2K + 1)³ values c_k for |k|∞ <= K, k = (k_x, k_y, k_z), stored at
// index(k) = ((k_x + K)·N + (k_y + K))·N + (k_z + K), N = 2K + 1. Dimensionless (volume fractions).
struct CoefficientGrid {
  int K = 0;
  std::vector<std::complex<double>> values;

  int side() const { return 2 * K + 1; }
  bool contains(const Wavenumber& k) const {
    return std::abs(k[0]) <= K && std::abs(k[1]) <= K && std::abs(k[2]) <= K;
  }
  std::size_t index(const Wavenumber& k) const {
    const std::size_t n = static_cast<std::size_t>(side());
    return (static_cast<std::size_t>(k[0] + K) * n + static_cast<std::size_t>(k[1] + K)) * n +
           static_cast<std::size_t>(k[2] + K);
  }
  std::complex<double> at(const Wavenumber& k) const { return values[index(k)]; }
};

// What a computation chose and how long its parts took (seconds, wall).
struct SpectrumStats {
  int K = 0;
  double volume = 0, area = 0;    // of the mesh, mesh units³ and ²
  std::size_t plane_groups = 0;   // distinct planes (ErrorSum::kPlanes)
  double error_area = 0;          // the area the error bounds scale with (ErrorSum), mesh units²
  int width = 0;                  // ES kernel width w (cells)
  double sigma = 0;               // effective upsampling n/(2K + 1)
  int fine_grid = 0;              // n
  std::size_t pieces = 0;         // triangle pieces after subdivision
  std::size_t points = 0;         // NUFFT quadrature nodes M
  double low_band_radius = 0;     // modes with |k| < this are summed directly
  std::size_t low_band_modes = 0; // canonical (half-space) low-band modes, k = 0 excluded
  bool low_band_exact = false;    // the low band came from the exact engine
  bool low_band_nufft = false;    // ... from a second NUFFT over a coarse rule for |k|∞ <= ⌈radius⌉
  std::size_t low_band_points = 0;
  double predicted_error = 0;     // model bound on max |ΔF| / V
  double quadrature_share = 0;    // share of the tolerance given to the main rule
  int threads = 0;
  bool private_grids = false;     // spreading mode: per-thread grids (else colored bins)
  std::size_t grid_bytes = 0;     // fine-grid memory, all grids
  double seconds_setup = 0, seconds_plan = 0, seconds_spread = 0, seconds_fft = 0, seconds_low = 0,
         seconds_assemble = 0, seconds_total = 0;
};

class SpectrumEngine {
 public:
  static constexpr int kMaxBand = 160;  // K limit: the fine grid is ~ (4K)³ doubles × 3

  // Builds the quadrature error tables (~10 ms).
  explicit SpectrumEngine(SpectrumOptions options = {});

  const SpectrumOptions& options() const { return options_; }

  // All c_k with |k|∞ <= K. Errors: kInvalidArgument (K outside 0..kMaxBand, bad indices,
  // non-finite vertices, bad options), kInvalidMesh (zero volume, unless reference_volume is
  // set), kLimit (memory).
  // Complexity: O(T + M·w³ + n³ log n + T_low·k_low³); M ≈ T·(points per triangle), see the docs.
  Result<CoefficientGrid> coefficients(const TriangleMesh& mesh, const ModelFrame& frame, int K,
                                       SpectrumStats* stats = nullptr) const;

  // Cost model from constants measured on the 2-core development VM (docs/PERFORMANCE.md), for
  // its own low band's choice and the band planner's (which scales it by a calibration).
  // Exact engine: ~T·coefficients pairs at kExactNsPerPair / threads (canonical ±k halves).
  static double estimated_exact_seconds(std::size_t triangles, std::size_t coefficients, int threads);
  // This engine for K, from the mesh's size statistics (an O(T) pass, no allocation of grids).
  double estimated_seconds(const TriangleMesh& mesh, const ModelFrame& frame, int K, int threads) const;
  // True when the full spectrum (all (2K+1)³) is cheaper than `coefficients` exact evaluations.
  bool prefer_spectrum(const TriangleMesh& mesh, const ModelFrame& frame, int K, std::size_t coefficients,
                       int threads) const;

  // ErrorSum::kPlanes: the maximum over N coefficients of independent-phase sums exceeds z times
  // their root sum of squares with probability about N·exp(−z²) (2.1M coefficients at K = 64, z = 6:
  // 5e−10).
  static constexpr double kPhaseSafety = 6;

  // Measured constants of the cost model (ns, one thread of the development VM, docs/PERFORMANCE.md).
  static constexpr double kExactNsPerPair = 250;       // the fan (ExactTransform)
  static constexpr double kFrameNsPerPair = 2.5;       // ExactFrameEngine (the low band)
  static constexpr double kFrameNsPerTriangle = 200;   // its construction
  // (The choice between this engine and the exact frame engine for bands of a model is the band
  // planner's, chihat/store/band_planner.hpp, with its own calibrated cost model.)
  static constexpr double kSpreadNsPerCell = 0.30;    // per point per w³ (three components)
  static constexpr double kFftNsPerCellLog = 0.25;    // per cell per log2(cells), three r2c
  static constexpr double kPointNs = 30;              // per quadrature node besides spreading
  static constexpr double kLowNsPerPointMode = 12;    // direct low-band sum (was 4: measured 3× that, 2026-12-18)

 private:
  Result<CoefficientGrid> compute(const TriangleMesh& mesh, const ModelFrame& frame, int K, SpectrumStats* stats,
                                  int depth) const;

  SpectrumOptions options_;
  std::shared_ptr<const QuadratureErrorModel> model_;
};

}  // namespace chihat
