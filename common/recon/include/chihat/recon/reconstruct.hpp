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
// Grid rule: sampled_field.hpp. Window: window.hpp.
//
// Isosurface: isosurface.hpp (marching tetrahedra, always a closed, edge-manifold,
// consistently oriented surface).
//
// Units: positions in mesh units (the frame's), coefficients dimensionless (mesh units³ / L³),
// times in seconds (wall clock). Ownership: inputs borrowed, outputs owned by the caller.
// Thread safety: all functions may run concurrently; FFTW's planner (not thread-safe) runs
// under a process-wide mutex, and FFTW's own planner lock is switched on once
// (fftw_make_planner_thread_safe) so that other FFTW users in the process (nufft.hpp) cannot
// plan at the same time. Complexity: O(C) to place C = cumulative_size(b) coefficients,
// O(n³ log n) for the FFT, O(n³) for the isosurface scan plus O(triangles) output; memory
// about 16·n³ bytes at the peak (n = 270 at band 64: 0.3 GB).

#include "chihat/bands/model_bands.hpp"
#include "chihat/base/result.hpp"
#include "chihat/recon/isosurface.hpp"
#include "chihat/recon/sampled_field.hpp"
#include "chihat/recon/window.hpp"

namespace chihat {

struct ReconstructOptions {
  int band = -1;                 // reconstruct bands 0..band; -1: every band present
  Window window = kDefaultWindow;
  double window_parameter = 0;   // <= 0: default_window_parameter(window)
  double oversampling = 2.0;     // grid rule; ignored when grid > 0
  int grid = 0;                  // samples per axis; 0: the grid rule
  double iso = 0.5;              // the level extracted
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

struct Reconstruction {
  TriangleMesh mesh;         // closed, outward, mesh units of the frame
  FieldTimings timings;
  IsosurfaceStats isosurface;
};

// sample_indicator + extract_isosurface. The mesh is empty (not an error) if χ_b stays below
// the level everywhere, as for a solid far thinner than the shortest wavelength.
Result<Reconstruction> reconstruct(const ModelBands& bands, const ReconstructOptions& options = {});

}  // namespace chihat
