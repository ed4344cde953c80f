#pragma once
// The coefficients of bands 0..B of one solid in one model frame (bands.hpp, model_frame.hpp),
// their check, their computation with the exact frame engine, and the band energy.
//
// Units: coefficients dimensionless (mesh units³ / L³), times in seconds (wall clock).
// Ownership: inputs borrowed, outputs owned by the caller. Thread safety: all functions may run
// concurrently. Complexity: as stated per function; C = cumulative_size(B) coefficients.

#include <complex>
#include <cstddef>
#include <functional>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/mesh/mesh.hpp"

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

}  // namespace chihat
