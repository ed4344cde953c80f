#pragma once
// Private to chihat::spectrum: the low band of SpectrumEngine, the modes |k| below the radius
// where the NUFFT's error allowance would be too small, summed directly over a rule for them.
// Units: period L and positions in mesh units. Thread safety: pure over caller-owned data.

#include <complex>
#include <cstddef>
#include <span>
#include <vector>

#include "chihat/exact/model_frame.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/spectrum/triangle_quadrature.hpp"

namespace chihat::spectrum_detail {

// Canonical representative of ±k: the first non-zero component positive.
inline bool canonical(int kx, int ky, int kz) {
  if (kx != 0) return kx > 0;
  if (ky != 0) return ky > 0;
  return kz > 0;
}

inline std::size_t norm2(int kx, int ky, int kz) {
  return static_cast<std::size_t>(kx * kx + ky * ky + kz * kz);
}

// Low band: G(k) for a few modes by direct summation over a rule tuned to their largest |k|∞.
struct LowBand {
  int radius_box = 0;               // max |k_i| of the band
  std::vector<Wavenumber> modes;    // canonical, k ≠ 0
  std::vector<std::complex<double>> c;  // c_k per mode
};

// Σ over triangles t0..t1 of the Duffy nodes of rules for the band's corner, accumulating the
// three components of G per mode into acc (3 per mode); `points` counts the nodes. O((t1 − t0)·
// nodes·modes).
void low_band_chunk(const TriangleMesh& mesh, Vec3 centre, double period, const DuffyRuleChooser& chooser,
                    const GaussLegendreTable& rules, int radius_box, std::span<const Wavenumber> modes,
                    std::size_t t0, std::size_t t1, std::vector<std::complex<double>>& acc, std::size_t& points);

}  // namespace chihat::spectrum_detail
