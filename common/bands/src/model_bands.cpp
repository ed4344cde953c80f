#include "chihat/bands/model_bands.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"

namespace chihat {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

}  // namespace

std::size_t ModelBands::coefficient_count() const {
  std::size_t total = 0;
  for (const auto& band : bands) total += band.size();
  return total;
}

Result<bool> check_bands(const ModelBands& bands) {
  if (bands.bands.empty()) return make_error(ErrorCode::kInvalidArgument, "bands: no bands (band 0 at least)");
  if (bands.band_count() > kMaxSupportedBand + 1) {
    return make_error(ErrorCode::kInvalidArgument, "bands: " + std::to_string(bands.band_count()) +
                                                       " bands, at most " + std::to_string(kMaxSupportedBand + 1));
  }
  for (int b = 0; b < bands.band_count(); ++b) {
    const auto& values = bands.bands[static_cast<std::size_t>(b)];
    if (values.size() != band_size(b)) {
      return make_error(ErrorCode::kInvalidArgument, "band " + std::to_string(b) + ": " +
                                                         std::to_string(values.size()) + " values, expected " +
                                                         std::to_string(band_size(b)));
    }
    for (std::size_t i = 0; i < values.size(); ++i) {
      if (!std::isfinite(values[i].real()) || !std::isfinite(values[i].imag())) {
        return make_error(ErrorCode::kInvalidArgument,
                          "band " + std::to_string(b) + ": value " + std::to_string(i) + " is not finite");
      }
    }
  }
  return true;
}

Result<ModelBands> compute_bands(const TriangleMesh& solid, const ModelFrame& frame, int max_band,
                                 const EvalOptions& options, const ComputeProgress& progress) {
  if (max_band < 0 || max_band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "bands: band " + std::to_string(max_band) +
                                                       " outside 0.." + std::to_string(kMaxSupportedBand));
  }
  if (solid.triangles.empty()) return make_error(ErrorCode::kInvalidMesh, "bands: the mesh has no triangles");
  const ExactFrameEngine engine(solid, frame, max_band);
  ModelBands out{frame, {}};
  out.bands.reserve(static_cast<std::size_t>(max_band) + 1);
  for (int b = 0; b <= max_band; ++b) {
    const Clock::time_point start = Clock::now();
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    out.bands.push_back(engine.coefficients(ks, options));
    if (progress) progress(b, ks.size(), seconds_since(start));
  }
  return out;
}

double band_energy(const ModelBands& bands, int from_band, int to_band) {
  double energy = 0;
  const int lo = std::max(from_band, 0), hi = std::min(to_band, bands.max_band());
  for (int b = lo; b <= hi; ++b) {
    for (const auto& c : bands.bands[static_cast<std::size_t>(b)]) energy += std::norm(c);
  }
  return energy;
}

}  // namespace chihat
