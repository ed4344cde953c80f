#pragma once
// Type-1 non-uniform FFT (non-uniform points → uniform modes) for three real strength sets that
// share their points, the numerical core of the full-spectrum engine (spectrum_engine.hpp):
//
//   G_c(k) = Σ_j s_{j,c} · exp(−i k·x_j),   c = 0, 1, 2,   k ∈ [−K, K]³,  x_j in radians (2π-periodic).
//
// Method (Barnett, Magland & af Klinteberg, SISC 2019, "FINUFFT"): spread each point onto a fine
// periodic grid of n ≥ σ·(2K+1) points per axis with the exponential-of-semicircle kernel
// φ(z) = exp(β(√(1 − z²) − 1)), |z| < 1, of width w grid cells; one in-place real-to-complex FFT
// per strength set (FFTW 3, one plan for all three); divide each kept mode by the kernel's Fourier
// transform p(k), computed by Gauss–Legendre quadrature of φ. Kernel values are evaluated by
// per-cell polynomials fitted at construction (Horner, vectorisable over the w cells), not by exp.
//
// Error model (measured by NufftAccuracy.* and docs/spectrum-engine.md): for every mode,
//   |ΔG_c(k)| <= predicted_error(w, σ) · Σ_j |s_{j,c}|,
// predicted_error(w, σ) = C·exp(−π·w·√(1 − 1/σ)) + 5e-15 (C = 4 for σ >= 1.9, else 8: measured),
// β = 0.97·π·w·(1 − 1/(2σ)) (2.29·w at σ = 2).
//
// The pieces below (kernel, fine grid, FFT) are put together by Type1Plan (nufft_plan.hpp:
// make → set_points → execute), which the engine and the reference driver type1_real3 use.
//
// Units: grid coordinates u = x·n/(2π) (cells); the engine spreads in cells directly.
// Ownership: FineGrid owns its buffer (3·n²·(n + 16) doubles, 64-byte aligned).
// Thread safety: EsKernel is immutable. A FineGrid is used by one computation at a time
// (spreading threads write disjoint cells by construction of the caller). The FFTW plan cache is
// the one process-wide global of chihat::common: a map from grid shape and planner settings to
// plans, guarded by a mutex, because FFTW's planner is not thread-safe (execution of a plan on
// new arrays is, and is done outside the lock). Plans live until process exit.
// Complexity: spreading O(M·w³), FFT O(n³ log n), deconvolution O(K³).

#include <array>
#include <cmath>
#include <complex>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/base/vec3.hpp"

namespace chihat::nufft {

inline constexpr int kMaxWidth = 16;
inline constexpr int kPad = 16;        // kernel values per axis, padded (zeros past the width)
inline constexpr int kMaxDegree = 31;  // per-cell polynomial degree

// Predicted max error per unit ℓ1 strength (see above), and the kernel shape parameter.
double predicted_error(int width, double sigma);
double es_beta(int width, double sigma);
// Smallest width in [2, kMaxWidth] with predicted_error <= eps (kMaxWidth if none).
int choose_width(double eps, double sigma);
// Even, 2·3·5-smooth fine grid size >= max(sigma·modes, 2·width).
int fine_grid_size(int modes, double sigma, int width);

class EsKernel {
 public:
  EsKernel(int width, double beta);

  int width() const { return width_; }
  double beta() const { return beta_; }
  int degree() const { return degree_; }
  // The kernel itself, φ(z) for |z| < 1, 0 outside.
  double value(double z) const;
  // Max |polynomial − φ| over the cells, measured at construction on 129 points per cell.
  double fit_error() const { return fit_error_; }
  // Row m (kPad values, cells j >= width zero) of the monomial coefficients in τ = 2t − 1.
  const double* coefficients(int m) const { return coef_[m]; }

  // Weights of the w cells i0 .. i0 + w − 1 for a point at i0 − w/2 + ... : with t ∈ [0, 1) the
  // distance from the point's left support edge to i0, out[j] = φ((2(j + t) − w)/w), j < w, and
  // out[j] = 0 for w <= j < kPad.
  inline void weights(double t, double* out) const {
    const double tau = 2 * t - 1;
    for (int j = 0; j < kPad; ++j) out[j] = coef_[degree_][j];
    for (int m = degree_ - 1; m >= 0; --m) {
      for (int j = 0; j < kPad; ++j) out[j] = out[j] * tau + coef_[m][j];
    }
  }

  // p(k) for k = 0..kmax on a grid of n cells: Σ_g φ((g − u)/(w/2)) e^{−2πikg/n} ≈ p(k)·e^{−2πiku/n},
  // p(k) = w ∫_0^1 φ(z) cos(π k w z / n) dz.
  std::vector<double> fourier_factors(int n, int kmax) const;

 private:
  int width_;
  double beta_;
  int degree_ = 0;
  double fit_error_ = 0;
  alignas(64) double coef_[kMaxDegree + 1][kPad] = {};
};

enum class FftEffort { kEstimate, kMeasure, kPatient };

struct FftOptions {
  FftEffort effort = FftEffort::kMeasure;
  int threads = 0;          // 0: the current oneTBB arena's concurrency
  std::string wisdom_file;  // empty: none; else imported once, exported after each new plan
  // Only modes with every |k_i| <= max_mode are wanted (−1: all). The transform then runs as
  // three 1D passes and skips the y columns with k_x > max_mode and the z columns outside
  // |k_x|, |k_y| <= max_mode (at K = 64 on 270³: 57 % of the full 3D transform's work); the
  // other modes are left undefined.
  int max_mode = -1;
};

// Three real n³ grids (components) in FFTW's in-place r2c layout: component c, plane z, row y,
// column x at data()[c·component_stride() + z·plane_stride() + y·row_stride() + x], x < n, plus
// 16 columns of padding per row that spreading may overrun into (fold_x_overrun adds them back).
class FineGrid {
 public:
  // `reuse`: take a released grid of the same size if one is pooled, and pool this one when it is
  // destroyed (at most kPooledGrids grids of at most kPooledBytes each, process-wide, guarded
  // by a mutex). A pooled grid's pages are already mapped, which saves the first-touch page
  // faults of the next call (~0.12 s for the 0.5 GB grid at K = 64 on 2 cores); the price is
  // that memory stays allocated after the call. release_pooled_grids() frees the pool.
  static constexpr std::size_t kPooledGrids = 2;
  static constexpr std::size_t kPooledBytes = std::size_t{1} << 30;
  static Result<FineGrid> create(int n, bool reuse = false);
  static void release_pooled_grids();
  int n() const { return n_; }
  std::size_t row_stride() const { return row_; }
  std::size_t plane_stride() const { return row_ * static_cast<std::size_t>(n_); }
  std::size_t component_stride() const { return plane_stride() * static_cast<std::size_t>(n_); }
  std::size_t bytes() const { return bytes_for(n_); }
  // The size of an n-grid, 3·n²·(n + kPad) doubles (a multiple of 64 bytes for even n).
  static std::size_t bytes_for(int n) {
    const std::size_t m = static_cast<std::size_t>(n);
    return 3 * m * m * (m + kPad) * sizeof(double);
  }
  double* data() { return data_.get(); }
  const double* data() const { return data_.get(); }

  // Sets every value to 0, in parallel (this also first-touches the pages in parallel).
  void zero();
  // Adds the overrun columns x = n .. n + 15 onto x − n and clears them (periodic wrap in x).
  void fold_x_overrun();
  // In-place r2c of the three components. Plans (and, with kMeasure, overwrites) on the first
  // call for a shape, so call prepare() before filling the grid.
  Result<bool> prepare(const FftOptions& options);
  Result<bool> forward(const FftOptions& options);
  // Mode k (each |k_i| < n/2) of component c after forward(), Hermitian symmetry for k_x < 0.
  std::complex<double> mode(int c, int kx, int ky, int kz) const {
    const bool flip = kx < 0;
    if (flip) kx = -kx, ky = -ky, kz = -kz;
    const int y = ky < 0 ? ky + n_ : ky, z = kz < 0 ? kz + n_ : kz;
    const double* p = data_.get() + static_cast<std::size_t>(c) * component_stride() +
                      static_cast<std::size_t>(z) * plane_stride() + static_cast<std::size_t>(y) * row_ +
                      2 * static_cast<std::size_t>(kx);
    return flip ? std::complex<double>(p[0], -p[1]) : std::complex<double>(p[0], p[1]);
  }

 private:
  struct Free {
    std::size_t bytes = 0;
    bool pool = false;
    void operator()(double* p) const;
  };
  FineGrid(int n, std::size_t row, std::unique_ptr<double[], Free> data)
      : n_(n), row_(row), data_(std::move(data)) {}
  int n_ = 0;
  std::size_t row_ = 0;
  std::unique_ptr<double[], Free> data_;
};

// Kernel weights and first cells of one point (grid coordinates u, any real) on an n-grid; the
// reference spreader of nufft_plan.hpp adds them into a grid.
struct PointWeights {
  alignas(64) double w[3][kPad];
  int start[3];  // first cell per axis, in [0, n)
};

inline void point_weights(const EsKernel& kernel, int n, const double u[3], PointWeights& out) {
  const double half = 0.5 * kernel.width();
  for (int d = 0; d < 3; ++d) {
    const double left = u[d] - half;
    const double i0 = std::ceil(left);
    kernel.weights(i0 - left, out.w[d]);
    long long s = static_cast<long long>(i0) % n;
    if (s < 0) s += n;
    out.start[d] = static_cast<int>(s);
  }
}

}  // namespace chihat::nufft
