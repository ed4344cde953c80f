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
// plan at the same time; plans are kept per (grid, band) and executed on new arrays.
// Complexity: O(C) to place C = cumulative_size(b) coefficients (wavenumber lists generated
// once per process), O(n³ log n) for the FFT (pruned to the ball's rows: about b/n of the z and y
// passes), O(n³) for the isosurface scan plus O(triangles) output; memory
// about 16·n³ bytes at the peak (n = 270 at band 64: 0.3 GB).

#include <cstdint>
#include <optional>
#include <vector>

#include "chihat/bands/model_bands.hpp"
#include "chihat/base/result.hpp"
#include "chihat/recon/isosurface.hpp"
#include "chihat/recon/sampled_field.hpp"
#include "chihat/recon/simplify.hpp"
#include "chihat/recon/window.hpp"

namespace chihat {

// How the field is computed from the half spectrum. Both give the same samples to rounding
// (Reconstruction.PrunedTransformMatchesTheFullOne); kFull is the reference.
enum class FieldTransform : std::uint8_t {
  kPruned,  // z, y and x passes, each only over the rows that hold coefficients; plans cached per (n, b)
  kFull,    // one n³ c2r (fftw_plan_dft_c2r_3d), planned and destroyed per call
};

struct ReconstructOptions {
  int band = -1;                 // reconstruct bands 0..band; -1: every band present
  Window window = kDefaultWindow;
  double window_parameter = 0;   // <= 0: default_window_parameter(window)
  double oversampling = 2.0;     // grid rule; ignored when grid > 0
  int grid = 0;                  // samples per axis; 0: the grid rule
  double iso = 0.5;              // the level extracted
  FieldTransform transform = FieldTransform::kPruned;
  // After the isosurface: meshoptimizer's simplification, checked (simplify.hpp), its error in
  // grid spacings. Unset: the isosurface as extracted. The frontends (chihat-client, chihat-view,
  // the chihat tool) set it unless --no-simplify.
  std::optional<SimplifyOptions> simplify = std::nullopt;
  bool normals = true;           // Reconstruction::normals from the field's gradient
};

struct FieldTimings {
  int band = 0;
  int grid = 0;
  double window_seconds = 0;  // windowing and placing the coefficients in the FFT's half-spectrum
  double fft_seconds = 0;     // the inverse transform (and, for kFull or a new (n, b), its planning)
};

// χ_b on the grid (window, placement, one c2r FFT). Errors: check_bands, band > max_band(),
// a grid violating the rule above. `timings` may be null.
Result<SampledField> sample_indicator(const ModelBands& bands, const ReconstructOptions& options,
                                      FieldTimings* timings = nullptr);

struct Reconstruction {
  TriangleMesh mesh;         // closed, outward, mesh units of the frame
  // Outward unit normal per vertex of `mesh`: −∇χ_b/|∇χ_b| (SampledField::gradient), smooth
  // across triangles; empty unless options.normals.
  std::vector<Vec3> normals;
  FieldTimings timings;
  IsosurfaceStats isosurface;
  std::size_t isosurface_triangles = 0;  // before simplification
  std::optional<SimplifyStats> simplify;  // set when options.simplify was
  double normal_seconds = 0;
};

// −∇χ/|∇χ| of `field` at each vertex (the level set's outward normal; inside is χ > level);
// where the gradient vanishes, the vertex's area-weighted triangle normal. O(V + T).
std::vector<Vec3> field_normals(const SampledField& field, const TriangleMesh& mesh);

// sample_indicator + extract_isosurface (+ simplify_level, + field_normals). The mesh is empty (not an error) if χ_b stays below
// the level everywhere, as for a solid far thinner than the shortest wavelength.
Result<Reconstruction> reconstruct(const ModelBands& bands, const ReconstructOptions& options = {});

}  // namespace chihat
