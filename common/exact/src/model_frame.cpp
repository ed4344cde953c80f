#include "chihat/exact/model_frame.hpp"

#include "chihat/exact/phase.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace chihat {

Result<ModelFrame> ModelFrame::around(const BoundingBox& box, double padding) {
  if (box.empty()) return make_error(ErrorCode::kInvalidArgument, "model frame: empty bounding box");
  if (!(padding >= 0) || !std::isfinite(padding)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "model frame: padding must be finite and >= 0, got " + std::to_string(padding));
  }
  const Vec3 e = box.extent();
  const double extent = std::max({e.x, e.y, e.z});
  if (!(extent > 0) || !std::isfinite(extent)) {
    return make_error(ErrorCode::kInvalidArgument, "model frame: bounding box has zero or infinite size");
  }
  return ModelFrame(exact_centre(box), (1 + 2 * padding) * extent);
}

Result<ModelFrame> ModelFrame::from(Vec3 centre, double period) {
  if (!(period > 0) || !std::isfinite(period)) {
    return make_error(ErrorCode::kInvalidArgument, "model frame: period must be finite and > 0");
  }
  if (!std::isfinite(centre.x) || !std::isfinite(centre.y) || !std::isfinite(centre.z)) {
    return make_error(ErrorCode::kInvalidArgument, "model frame: centre must be finite");
  }
  return ModelFrame(centre, period);
}

std::vector<std::complex<double>> fourier_coefficients(const ExactTransform& transform,
                                                       const ModelFrame& frame,
                                                       std::span<const Wavenumber> ks,
                                                       const EvalOptions& options) {
  std::vector<Vec3> w(ks.size());
  for (std::size_t i = 0; i < ks.size(); ++i) w[i] = frame.frequency(ks[i]);
  EvalOptions relative = options;
  relative.relative_to_apex = true;
  std::vector<std::complex<double>> c = transform.evaluate(w, relative);
  // The apex-relative values are F·exp(2πi w·p); the frame wants F·exp(2πi w·c): a phase of
  // w·(c - p), which is exactly 1 when the apex is the frame centre.
  const Vec3 offset = frame.centre() - transform.apex();
  const bool same_origin = offset == Vec3{};
  const double inv_volume = 1.0 / (frame.period() * frame.period() * frame.period());
  for (std::size_t i = 0; i < ks.size(); ++i) {
    std::complex<double> phase{1.0, 0.0};
    if (!same_origin) {
      phase = std::conj(cycles_phase(dot_long(w[i], offset)));
    }
    c[i] *= phase * inv_volume;
  }
  return c;
}

}  // namespace chihat
