#pragma once
// chihat-fill's MPI-free parts (docs/scaling.md): how the triangles and the bands are split over
// P ranks, which engine fills the bands, and one rank's partial bands.
//
// The transform is linear in the triangles: with every part in the WHOLE model's frame, the
// partial coefficients of a partition of the triangles sum to the model's. Both engines keep
// that true for open parts: ExactFrameEngine uses one formula per wavenumber for every triangle
// (the fan below |k|² = 4, the surface form above), SpectrumEngine with reference_volume set the
// surface form for every k ≠ 0 (spectrum_engine.hpp) and the fan volume at k = 0.
//
// Units: coefficients dimensionless (model_frame.hpp), times in seconds. Ownership: inputs
// borrowed, outputs owned. Thread safety: free functions without shared state; partial_bands
// runs its engine on `threads` oneTBB threads.

#include <complex>
#include <cstddef>
#include <string>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "chihat/store/band_planner.hpp"

namespace chihat::fill {

// Triangles [begin, end) of rank r of P: contiguous, sizes differing by at most one. O(1).
struct TriangleRange {
  std::size_t begin = 0, end = 0;
  std::size_t size() const { return end - begin; }
};
TriangleRange triangle_range(std::size_t triangles, int ranks, int rank);

// The bands each rank owns after the reduction: rank r owns bands first[r] .. first[r + 1] − 1
// (whole, contiguous bands; possibly none), cut where the cumulative coefficient count crosses
// r/P of the total, so every rank holds about as many coefficients. first has P + 1 entries,
// first[0] = 0, first[P] = max_band + 1. O(max_band + P).
std::vector<int> band_owners(int max_band, int ranks);

// The rank's triangles as a mesh of their own (all vertices copied, so indices stay). O(V + t).
TriangleMesh part_mesh(const TriangleMesh& whole, TriangleRange range);

enum class FillEngine { kExact, kSpectrum };
const char* to_string(FillEngine engine);

struct FillOptions {
  double tolerance = PlannerOptions{}.spectrum_tolerance;  // relative to the whole model's V/L³; 0: exact only
  int spectrum_max_band = PlannerOptions{}.spectrum_max_band;  // largest B filled by a spectrum
  int threads = 1;            // per rank
  bool measure_fft = false;   // FFTW_MEASURE instead of FFTW_ESTIMATE for the spectrum's FFT
};

// The band planner's test of a fill (band_planner.hpp: its CostModel, PlannerOptions'
// fill_margin and min_fill_seconds), for one fill of bands 1..max_band of one rank's part against
// the exact engine on them: the spectrum when it is allowed (tolerance > 0, 1 <= max_band <=
// spectrum_max_band), the exact work is at least min_fill_seconds, and the fill's estimate ×
// fill_margin is below it. (No latency test: nobody streams a batch fill.) O(t) (a sampled pass).
FillEngine choose_engine(const TriangleMesh& part, const ModelFrame& frame, int max_band, const FillOptions& options,
                         const CostModel& cost, double* exact_seconds = nullptr, double* spectrum_seconds = nullptr);

// The spectrum engine a fill of P parts runs (FillOptions; reference volume V/P when set).
SpectrumOptions spectrum_options(const FillOptions& options, double reference_volume);

// The part's partial coefficients of bands 0..max_band, concatenated in canonical band order
// (band_wavenumbers(0), then 1, ...: cumulative_size(max_band) values). whole_volume (|V| of
// the whole model, mesh units³) and parts (P) give the spectrum its budget, V/P per part, so
// the sum of P parts is within tolerance·V/L³. Errors: the engine's (kLimit for memory, say).
// O(t·C) exact, O(t + n³ log n) spectrum (spectrum_engine.hpp). `stats`, when given, receives
// the spectrum's stage timings (left untouched by the exact engine).
Result<std::vector<std::complex<double>>> partial_bands(const TriangleMesh& part, const ModelFrame& frame,
                                                        int max_band, FillEngine engine, double whole_volume,
                                                        int parts, const FillOptions& options,
                                                        SpectrumStats* stats = nullptr);

}  // namespace chihat::fill
