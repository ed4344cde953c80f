#include "fill/fill_plan.hpp"

#include <algorithm>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"

namespace chihat::fill {

TriangleRange triangle_range(std::size_t triangles, int ranks, int rank) {
  const auto p = static_cast<std::size_t>(ranks), r = static_cast<std::size_t>(rank);
  return {triangles * r / p, triangles * (r + 1) / p};
}

std::vector<int> band_owners(int max_band, int ranks) {
  std::vector<int> first(static_cast<std::size_t>(ranks) + 1, max_band + 1);
  first[0] = 0;
  const std::size_t total = cumulative_size(max_band);
  int r = 1;
  std::size_t before = 0;  // coefficients of bands 0..b−1
  for (int b = 0; b <= max_band && r < ranks; ++b) {
    // Band b goes to the next rank once its middle lies past r/P of the total, so each cut is
    // within half a band of the even one (a band is never split: owners write whole band files).
    while (r < ranks &&
           (2 * before + band_size(b)) * static_cast<std::size_t>(ranks) >= 2 * total * static_cast<std::size_t>(r)) {
      first[static_cast<std::size_t>(r++)] = b;
    }
    before += band_size(b);
  }
  return first;
}

TriangleMesh part_mesh(const TriangleMesh& whole, TriangleRange range) {
  TriangleMesh part;
  part.vertices = whole.vertices;
  part.triangles.assign(whole.triangles.begin() + static_cast<std::ptrdiff_t>(range.begin),
                        whole.triangles.begin() + static_cast<std::ptrdiff_t>(range.end));
  return part;
}

const char* to_string(FillEngine engine) { return engine == FillEngine::kSpectrum ? "spectrum" : "exact"; }

SpectrumOptions spectrum_options(const FillOptions& options, double reference_volume) {
  SpectrumOptions o;
  o.tolerance = options.tolerance;
  o.threads = options.threads;
  o.fft_effort = options.measure_fft ? nufft::FftEffort::kMeasure : nufft::FftEffort::kEstimate;
  o.keep_fine_grids = false;  // one fill per process
  o.reference_volume = reference_volume;
  return o;
}

FillEngine choose_engine(const TriangleMesh& part, const ModelFrame& frame, int max_band, const FillOptions& options,
                         const CostModel& cost, double* exact_seconds, double* spectrum_seconds) {
  const PlannerOptions planner;
  const std::size_t t = part.triangles.size();
  // What the fill would replace: the exact engine's construction and bands 1..max_band.
  double exact = 1e-9 * static_cast<double>(t) * cost.frame_build_ns_per_triangle;
  for (int b = 1; b <= max_band; ++b) exact += cost.exact_band_seconds(t, b, options.threads);
  if (exact_seconds) *exact_seconds = exact;
  if (spectrum_seconds) *spectrum_seconds = 0;
  const int cap = std::min(options.spectrum_max_band, SpectrumEngine::kMaxBand);
  if (!(options.tolerance > 0) || max_band < 1 || max_band > cap) return FillEngine::kExact;
  if (exact < planner.min_fill_seconds) return FillEngine::kExact;
  const SpectrumEngine engine(spectrum_options(options, 0));
  const double full = cost.spectrum_scale * engine.estimated_seconds(part, frame, max_band, options.threads);
  if (spectrum_seconds) *spectrum_seconds = full;
  return full * planner.fill_margin < exact ? FillEngine::kSpectrum : FillEngine::kExact;
}

Result<std::vector<std::complex<double>>> partial_bands(const TriangleMesh& part, const ModelFrame& frame,
                                                        int max_band, FillEngine engine, double whole_volume,
                                                        int parts, const FillOptions& options,
                                                        SpectrumStats* stats) {
  if (max_band < 0 || max_band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "fill: band " + std::to_string(max_band) + " outside 0.." +
                                                       std::to_string(kMaxSupportedBand));
  }
  std::vector<Wavenumber> ks;
  ks.reserve(cumulative_size(max_band));
  for (int b = 0; b <= max_band; ++b) {
    const std::vector<Wavenumber> band = band_wavenumbers(b);
    ks.insert(ks.end(), band.begin(), band.end());
  }
  if (part.triangles.empty()) return std::vector<std::complex<double>>(ks.size(), 0.0);  // more ranks than triangles
  if (engine == FillEngine::kExact) {
    const ExactFrameEngine exact(part, frame, max_band);
    return exact.coefficients(ks, {.threads = options.threads});
  }
  const SpectrumEngine spectrum(spectrum_options(options, whole_volume / parts));
  auto grid = spectrum.coefficients(part, frame, max_band, stats);
  if (!grid) return grid.error();
  std::vector<std::complex<double>> out;
  out.reserve(ks.size());
  for (const Wavenumber& k : ks) out.push_back(grid->at(k));
  return out;
}

}  // namespace chihat::fill
