#pragma once
// Levels of detail: the band-limited indicator of a solid, reconstructed from its coefficient
// bands 0..b (bands.hpp) on a grid by one inverse FFT, and its isosurface at 1/2 as a closed,
// outward-oriented triangle mesh in the model's original coordinates.
//
//   χ_b(x) = Σ_{|k| < b+1} W(|k|/(b+1)) · c_k · exp(2πi k·(x − c)/L)        (model_frame.hpp)
//
// with c_{−k} = conj c_k for the half of the ball that is not stored. W is a radial window that
// tames Gibbs ringing (none, Lanczos σ, Gaussian); see docs/reconstruction.md for the measured
// comparison that picked kDefaultWindow.
//
// Grid rule: n samples per axis over the period cube, sample (i, j, l) at
//   x = c − L/2 + (i, j, l)·L/n,
// n = the smallest even 2^a·3^b·5^c >= max(⌈2·(b+1)·oversampling⌉, kMinGridSize), oversampling 2
// by default (four samples per shortest wavelength L/b). An explicit n must be even and
// >= 2·(b+1) (every |k_a| <= b is then below the Nyquist index n/2), and <= kMaxGridSize.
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
// Units: positions in mesh units (the frame's), coefficients dimensionless (mesh units³ / L³),
// times in seconds (wall clock). Ownership: inputs borrowed, outputs owned by the caller.
// Thread safety: all functions may run concurrently; FFTW's planner (not thread-safe) runs
// under a process-wide mutex, and FFTW's own planner lock is switched on once
// (fftw_make_planner_thread_safe) so that other FFTW users in the process (nufft.hpp) cannot
// plan at the same time. Complexity: O(C) to place C = cumulative_size(b) coefficients,
// O(n³ log n) for the FFT, O(n³) for the isosurface scan plus O(triangles) output; memory
// about 16·n³ bytes at the peak (n = 270 at band 64: 0.3 GB).

#include <complex>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string_view>
#include <utility>
#include <vector>

#include "chihat/common/exact_transform.hpp"
#include "chihat/common/mesh.hpp"
#include "chihat/common/model_frame.hpp"
#include "chihat/common/result.hpp"
#include "chihat/common/vec3.hpp"

namespace chihat {

// The coefficients of bands 0..max_band() of one solid in one model frame.
struct ModelBands {
  ModelFrame frame;
  // bands[b][i] = c_k for k = band_wavenumbers(b)[i] (canonical order); dimensionless.
  std::vector<std::vector<std::complex<double>>> bands;

  int band_count() const { return static_cast<int>(bands.size()); }
  int max_band() const { return band_count() - 1; }
  std::size_t coefficient_count() const;
};

// Checks the shape of `bands`: at least one band, at most kMaxSupportedBand + 1, band b holding
// band_size(b) values, every value finite. kInvalidArgument naming the band otherwise. O(C).
Result<bool> check_bands(const ModelBands& bands);

// Called after each band: the band, its value count and the seconds it took.
using ComputeProgress = std::function<void(int band, std::size_t values, double seconds)>;

// Bands 0..max_band of `solid` (a closed, outward solid: make_solid) in `frame`, with
// ExactFrameEngine, one band at a time. kInvalidArgument for max_band outside
// 0..kMaxSupportedBand. O(T·C) (~2–4 ns per triangle·coefficient per AVX-512 core), parallel per band.
Result<ModelBands> compute_bands(const TriangleMesh& solid, const ModelFrame& frame, int max_band,
                                 const EvalOptions& options = {}, const ComputeProgress& progress = {});

// Σ |c_k|² over the stored representatives of bands from..to (inclusive, clamped to the bands
// present): the band energy used to compare spectra. O(C).
double band_energy(const ModelBands& bands, int from_band, int to_band);

enum class Window : std::uint8_t { kNone, kLanczos, kGaussian };

// Chosen by the measurements of docs/reconstruction.md. Without a window the isosurface is the
// most accurate on average (at a jump the ringing is odd about the level 1/2), but spherical
// partial sums of a ball's indicator do not converge at its centre (Pinsky's phenomenon: the
// value there oscillates with amplitude 2/π times the window's jump at the cutoff, for every
// band), so round solids get spurious cavities — the icosphere at 6 of the bands 4..32. A
// window that reaches 0 at the cutoff removes that; Lanczos sinc^0.25 does at the lowest cost in
// Hausdorff and Chamfer distance among those measured (the level 1/2 of a blurred solid shrinks
// convex parts and erodes thin ones, so stronger windows cost more).
inline constexpr Window kDefaultWindow = Window::kLanczos;

// "none", "lanczos", "gaussian".
const char* to_string(Window window) noexcept;
Result<Window> parse_window(std::string_view name);

// The window's parameter when none is given: Lanczos, the exponent p of sinc^p (0.25; p = 1 is
// the classic σ-factor); Gaussian, the weight at the cutoff |k| = b + 1 (0.5); none, unused (0).
double default_window_parameter(Window window) noexcept;

// W(r), r = |k|/(b+1) in [0, 1): none 1; Lanczos sinc(r)^p = (sin(πr)/(πr))^p; Gaussian
// exp(ln(w_c)·r²) with w_c = the weight at r = 1. `parameter` <= 0 means the default. O(1).
double window_weight(Window window, double r, double parameter = 0) noexcept;

inline constexpr int kMinGridSize = 32;
inline constexpr int kMaxGridSize = 512;  // 512³ doubles = 1 GiB

// The grid rule above. kInvalidArgument for band < 0, oversampling not in [1, 8], or a size
// beyond kMaxGridSize. O(log n).
Result<int> grid_size_for_band(int band, double oversampling = 2.0);

struct ReconstructOptions {
  int band = -1;                 // reconstruct bands 0..band; -1: every band present
  Window window = kDefaultWindow;
  double window_parameter = 0;   // <= 0: default_window_parameter(window)
  double oversampling = 2.0;     // grid rule; ignored when grid > 0
  int grid = 0;                  // samples per axis; 0: the grid rule
  double iso = 0.5;              // the level extracted
};

// Samples of the band-limited indicator on the periodic grid of the frame. Owns its buffer
// (64-byte aligned, n³ doubles). Move-only.
class SampledField {
 public:
  // kInvalidArgument for n outside 2..kMaxGridSize or a non-positive spacing; kLimit when the
  // allocation fails.
  static Result<SampledField> create(int n, Vec3 origin, double spacing);

  int n() const { return n_; }
  Vec3 origin() const { return origin_; }    // position of sample (0, 0, 0), mesh units
  double spacing() const { return spacing_; }  // L / n, mesh units
  std::size_t size() const { return static_cast<std::size_t>(n_) * n_ * n_; }
  // Sample (x, y, z) at data()[(z·n + y)·n + x].
  double* data() { return data_.get(); }
  const double* data() const { return data_.get(); }
  double at(int x, int y, int z) const {
    return data_[(static_cast<std::size_t>(z) * n_ + static_cast<std::size_t>(y)) * n_ + static_cast<std::size_t>(x)];
  }
  Vec3 position(double x, double y, double z) const {
    return {origin_.x + x * spacing_, origin_.y + y * spacing_, origin_.z + z * spacing_};
  }

 private:
  struct Free {
    void operator()(double* p) const;
  };
  SampledField(int n, Vec3 origin, double spacing, std::unique_ptr<double[], Free> data)
      : n_(n), origin_(origin), spacing_(spacing), data_(std::move(data)) {}
  int n_ = 0;
  Vec3 origin_{};
  double spacing_ = 0;
  std::unique_ptr<double[], Free> data_;
};

struct FieldTimings {
  int band = 0;
  int grid = 0;
  double window_seconds = 0;  // windowing and placing the coefficients in the FFT's half-spectrum
  double fft_seconds = 0;     // planning (FFTW_ESTIMATE) and the complex-to-real transform
};

// χ_b on the grid (window, placement, one c2r FFT). Errors: check_bands, band > max_band(),
// a grid violating the rule above. `timings` may be null.
Result<SampledField> sample_indicator(const ModelBands& bands, const ReconstructOptions& options,
                                      FieldTimings* timings = nullptr);

struct IsosurfaceStats {
  std::size_t boundary_samples_clamped = 0;  // outer-layer samples above the level (see above)
  double seconds = 0;
};

// The closed, outward-oriented level set {value = iso} (inside: value > iso) of `field`, in the
// field's coordinates (mesh units). Vertices shared between triangles; empty mesh when no
// sample is inside. O(n³ + output). `stats` may be null.
TriangleMesh extract_isosurface(const SampledField& field, double iso = 0.5, IsosurfaceStats* stats = nullptr);

struct Reconstruction {
  TriangleMesh mesh;         // closed, outward, mesh units of the frame
  FieldTimings timings;
  IsosurfaceStats isosurface;
};

// sample_indicator + extract_isosurface. The mesh is empty (not an error) if χ_b stays below
// the level everywhere, as for a solid far thinner than the shortest wavelength.
Result<Reconstruction> reconstruct(const ModelBands& bands, const ReconstructOptions& options = {});

}  // namespace chihat
