#pragma once
// The type-1 NUFFT of nufft.hpp as one object with FINUFFT's life cycle:
//
//   auto plan = Type1Plan::make({.K = 16, .tolerance = 1e-12});   // kernel, grid(s), FFTW plan, p(k)
//   plan->set_points(x);                                           // positions (radians)
//   auto modes = plan->execute(s);                                 // spread, fold, FFT
//   std::complex<double> g = (*modes)(c, kx, ky, kz);              // deconvolved G_c(k)
//
// set_points takes either explicit positions (strengths per execute, spread by the scalar
// reference spreader) or a PointSource, which spreads its own points and strengths with its own
// schedule into the grids the plan hands it (the engine's binned Duffy-node pieces, spread by
// the vectorised spreader of spreader.cpp). A plan may be executed again with new strengths or
// after new set_points; the result depends only on the points, strengths and spec.
// Units: explicit positions in radians (2π-periodic); a PointSource works in grid cells.
// Ownership: the plan owns its kernel, fine grids and deconvolution factors; a PointSource is
// borrowed from set_points until the next set_points or the plan's end; Type1Modes borrows the
// plan's grid and p(k) and is valid until the next execute or the plan's end.
// Thread safety: one plan per thread (spreading, the FFT and the grids' zeroing run in parallel
// in the caller's oneTBB arena; FFTW planning goes through the process-wide plan cache).
// Complexity: make, the kernel's polynomial fit (tens of ms: 50–100 at w = 14), p(k) and FFTW
// planning (once per shape and settings, process-wide); execute O(M·w³ + n³ log n).

#include <array>
#include <complex>
#include <cstddef>
#include <span>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/base/vec3.hpp"
#include "chihat/spectrum/nufft.hpp"

namespace chihat::nufft {

struct GridOptions {
  // Fine grids: 1, one grid shared by the spreading tasks (the source keeps their cells
  // disjoint); more, private grids (e.g. one per thread) that the plan sums before the FFT. The
  // extra grids exist only while spreading.
  int count = 1;
  bool reuse = false;  // FineGrid::create's pool: take and give back released grids of this size
};

struct Type1Spec {
  int K = 0;                 // modes |k_i| <= K, 0..512
  int width = 0;             // kernel width in cells, 2..kMaxWidth; 0: from tolerance
  double tolerance = 1e-12;  // width = 0: the smallest width with predicted_error <= tolerance
  double sigma = 2.0;        // requested upsampling (>= 1.25); the kernel uses n/(2K + 1)
  int grid_size = 0;         // n (even, >= 2·width); 0: fine_grid_size(2K + 1, sigma, width)
  FftOptions fft{FftEffort::kEstimate, 1, {}};  // max_mode is set to K by the plan
  GridOptions grids{};
};

// What a PointSource spreads into: `grids` (zeroed, each 3 components in FineGrid's layout with
// the strides below, kPad overrun columns per row that the plan folds back) of n³ cells.
struct SpreadTarget {
  const EsKernel* kernel = nullptr;
  int width = 0, n = 0;
  std::size_t component_stride = 0, plane_stride = 0, row_stride = 0;
  std::span<double* const> grids;
};

// Points with their strengths that spread themselves. spread() must add every point's strengths
// times the kernel into target.grids so that the sum over the grids is the whole sum, any
// concurrent writes to one grid being to disjoint cells. Called once per execute.
class PointSource {
 public:
  virtual ~PointSource() = default;
  virtual void spread(const SpreadTarget& target) const = 0;
};

// Seconds (wall) of execute's steps, for callers that report them.
struct Type1Timings {
  double spread = 0;  // zeroing, spreading, summing private grids, folding the overrun
  double fft = 0;
};

// The modes after execute, borrowed from the plan.
class Type1Modes {
 public:
  int K() const { return K_; }
  // G_c(k) = raw / deconvolution, each |k_i| <= K.
  std::complex<double> operator()(int c, int kx, int ky, int kz) const {
    return raw(c, kx, ky, kz) / deconvolution(kx, ky, kz);
  }
  // The transform of the spread grid and p(k_x)·p(k_y)·p(k_z), for callers that fold the
  // division into their own arithmetic.
  std::complex<double> raw(int c, int kx, int ky, int kz) const { return grid_->mode(c, kx, ky, kz); }
  double deconvolution(int kx, int ky, int kz) const {
    return p_[std::abs(kx)] * p_[std::abs(ky)] * p_[std::abs(kz)];
  }
  // Every mode at ((k_x + K)·N + (k_y + K))·N + (k_z + K), N = 2K + 1. O(K³).
  std::vector<std::array<std::complex<double>, 3>> dense() const;

 private:
  friend class Type1Plan;
  Type1Modes(const FineGrid* grid, const double* p, int K) : grid_(grid), p_(p), K_(K) {}
  const FineGrid* grid_;
  const double* p_;
  int K_;
};

class Type1Plan {
 public:
  // Chooses width and n, builds the kernel, allocates the grid(s) and plans the FFT (FFTW_MEASURE
  // and PATIENT overwrite the grid, which is why planning is here). Errors: kInvalidArgument
  // (K, width, sigma, tolerance, grid size, count), kLimit (allocation), kInternal (FFTW).
  static Result<Type1Plan> make(const Type1Spec& spec);

  int K() const { return K_; }
  int n() const { return grid0().n(); }
  int width() const { return kernel_.width(); }
  double sigma() const { return sigma_; }  // n/(2K + 1)
  const EsKernel& kernel() const { return kernel_; }
  int grid_count() const { return options_.count; }
  std::size_t grid_bytes() const { return static_cast<std::size_t>(options_.count) * grid0().bytes(); }

  // Explicit positions x_j (radians); the strengths come with execute(s). O(M).
  Result<bool> set_points(std::span<const Vec3> x);
  // A source that brings its own strengths (borrowed).
  Result<bool> set_points(const PointSource& source);

  // For explicit points: s.size() must be the number of points. For a source: no strengths.
  // Errors: kInvalidArgument (before set_points, wrong kind of execute, sizes), kLimit
  // (re-allocating private grids), kInternal (FFTW).
  Result<Type1Modes> execute(std::span<const std::array<double, 3>> s, Type1Timings* timings = nullptr);
  Result<Type1Modes> execute(Type1Timings* timings = nullptr);

 private:
  Type1Plan(int K, double sigma, const EsKernel& kernel, FftOptions fft, GridOptions options);
  const FineGrid& grid0() const { return grids_.front(); }
  Result<Type1Modes> run(const PointSource& source, Type1Timings* timings);

  int K_ = 0;
  double sigma_ = 0;
  EsKernel kernel_;
  FftOptions fft_;
  GridOptions options_;
  std::vector<FineGrid> grids_;  // [0] always; the private ones only while spreading
  std::vector<double> p_;        // p(k), k = 0..K
  std::vector<double> u_;        // explicit points, 3 per point, grid cells
  const PointSource* source_ = nullptr;
  bool explicit_points_ = false;
};

// Adds strengths s (3 components) times the weights into `grid` (one of target.grids): the
// scalar reference spreader (the engine has a vectorised one with the same arithmetic). O(w³).
void spread_point(const SpreadTarget& target, double* grid, const PointWeights& pw, const double s[3]);

struct Type1Options {
  double tolerance = 1e-12;  // relative to Σ_j |s_j| per component
  double sigma = 2.0;
  FftOptions fft{FftEffort::kEstimate, 1, {}};
};

// G_c(k), c = 0..2, for |k|∞ <= K, at index ((k_x + K)·N + (k_y + K))·N + (k_z + K), N = 2K + 1,
// x_j in radians. The reference driver used by the tests: one Type1Plan, one grid, single-threaded
// spreading. Errors: K < 0, sizes, tolerance, sigma.
Result<std::vector<std::array<std::complex<double>, 3>>> type1_real3(std::span<const Vec3> x,
                                                                     std::span<const std::array<double, 3>> s,
                                                                     int K, const Type1Options& options = {});

}  // namespace chihat::nufft
