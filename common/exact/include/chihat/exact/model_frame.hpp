#pragma once
// The model frame of a Fourier series: a period cube of side L centred at c around the solid.
//
//   c_k = F(k/L) · exp(2πi k·c/L) / L³   for integer k = (k_x, k_y, k_z),
//   χ(x) ≈ Σ_k c_k exp(2πi k·(x - c)/L)  for x in the cube c ± L/2,
//
// with F the transform of exact_transform.hpp. L = (1 + 2·padding) · (largest bounding-box
// extent), padding = 1/8 of that extent on each side by default, so the periodic copies of the
// solid stay apart and the ringing of a band-limited reconstruction has room. c is
// exact_centre(bbox) (the bbox centre to within one coordinate ulp), so x - c is exact.
// See docs/transform.md. Plain value type; O(1) operations; thread-safe.

#include <array>
#include <complex>
#include <span>
#include <vector>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/base/result.hpp"
#include "chihat/base/vec3.hpp"

namespace chihat {

using Wavenumber = std::array<int, 3>;  // integer frequency k of the model frame

class ModelFrame {
 public:
  static constexpr double kDefaultPadding = 0.125;

  // The frame around `box`; kInvalidArgument for an empty or zero-size box or a negative or
  // non-finite padding.
  static Result<ModelFrame> around(const BoundingBox& box, double padding = kDefaultPadding);
  // A frame given explicitly (period > 0, finite centre), e.g. decoded from the wire.
  static Result<ModelFrame> from(Vec3 centre, double period);

  Vec3 centre() const { return centre_; }
  double period() const { return period_; }
  // w = k / L, cycles per mesh unit.
  Vec3 frequency(const Wavenumber& k) const {
    return {k[0] / period_, k[1] / period_, k[2] / period_};
  }

 private:
  ModelFrame(Vec3 centre, double period) : centre_(centre), period_(period) {}
  Vec3 centre_{};
  double period_ = 1;
};

// The coefficients c_k of the fan of `transform` (whose apex should be frame.centre(), so no
// phase is rounded; any apex works) for each k. O(T · |ks|), parallel.
std::vector<std::complex<double>> fourier_coefficients(const ExactTransform& transform,
                                                       const ModelFrame& frame,
                                                       std::span<const Wavenumber> ks,
                                                       const EvalOptions& options = {});

}  // namespace chihat
