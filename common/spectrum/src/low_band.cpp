#include "low_band.hpp"

#include <algorithm>
#include <cmath>

#include "spread_pieces.hpp"

namespace chihat::spectrum_detail {

void low_band_chunk(const TriangleMesh& mesh, Vec3 centre, double period, const DuffyRuleChooser& chooser,
                    const GaussLegendreTable& rules, int radius_box, std::span<const Wavenumber> modes,
                    std::size_t t0, std::size_t t1, std::vector<std::complex<double>>& acc, std::size_t& points) {
  const int R = radius_box;
  const double kappa = 2 * kPi * R / period;  // rad per mesh unit of ℓ1 at the band's corner
  const double cap = 0.9 * std::min(chooser.max_line_span(), chooser.max_ramp_span());
  std::vector<std::complex<double>> px(static_cast<std::size_t>(2 * R + 1)), py(px.size()), pz(px.size());
  for (std::size_t t = t0; t < t1; ++t) {
    const Triangle& tri = mesh.triangles[t];
    double q[3][3];
    Vec3 v[3];
    for (int j = 0; j < 3; ++j) v[j] = mesh.vertices[tri[static_cast<std::size_t>(j)]] - centre;
    const Vec3 normal = cross(v[1] - v[0], v[2] - v[0]);
    if (normal == Vec3{}) continue;
    for (int j = 0; j < 3; ++j) q[j][0] = v[j].x, q[j][1] = v[j].y, q[j][2] = v[j].z;
    const double longest = kappa * std::max({l1(q[0], q[1]), l1(q[1], q[2]), l1(q[2], q[0])});
    const int m = std::max(1, static_cast<int>(std::ceil(longest / cap)));
    for (std::uint32_t sub = 0; sub < static_cast<std::uint32_t>(m * m); ++sub) {
      Piece piece;
      make_piece(q, normal, m, sub, 0, piece);  // physical coordinates, no wrap
      const RuleChoice rule = choose_rule(piece.p, kappa, chooser);
      for_each_duffy_node(piece, rule, rules, [&](const double (&x)[3], double wgt) {
        std::vector<std::complex<double>>* tables[3] = {&px, &py, &pz};
        for (int d = 0; d < 3; ++d) {
          const double cycles = x[d] / period;
          const double angle = 2 * kPi * (cycles - std::nearbyint(cycles));
          const std::complex<double> e(std::cos(angle), -std::sin(angle));
          auto& table = *tables[d];
          table[static_cast<std::size_t>(R)] = 1;
          for (int k = 1; k <= R; ++k) {
            table[static_cast<std::size_t>(R + k)] = table[static_cast<std::size_t>(R + k - 1)] * e;
            table[static_cast<std::size_t>(R - k)] = std::conj(table[static_cast<std::size_t>(R + k)]);
          }
        }
        const double s[3] = {piece.normal.x * wgt, piece.normal.y * wgt, piece.normal.z * wgt};
        for (std::size_t mi = 0; mi < modes.size(); ++mi) {
          const Wavenumber& k = modes[mi];
          const std::complex<double> phase = px[static_cast<std::size_t>(R + k[0])] *
                                             py[static_cast<std::size_t>(R + k[1])] *
                                             pz[static_cast<std::size_t>(R + k[2])];
          acc[3 * mi] += s[0] * phase;
          acc[3 * mi + 1] += s[1] * phase;
          acc[3 * mi + 2] += s[2] * phase;
        }
        ++points;
      });
    }
  }
}

}  // namespace chihat::spectrum_detail
