#pragma once
// Private to chihat::spectrum: the triangle pieces and Duffy rules that both the spreader
// (spreader.cpp) and the direct low-band sum (low_band.cpp) walk, and the spreader's entry point.
// Units: piece vertices in fine-grid cells (or mesh units where a function says so).
// Thread safety: pure functions over caller-owned data.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <span>

#include "chihat/mesh/mesh.hpp"
#include "chihat/spectrum/nufft.hpp"
#include "chihat/spectrum/triangle_quadrature.hpp"

#if defined(__GNUC__)
#define CHIHAT_ALWAYS_INLINE [[gnu::always_inline]] inline
#else
#define CHIHAT_ALWAYS_INLINE inline
#endif

namespace chihat::spectrum_detail {

inline constexpr double kPi = std::numbers::pi;
// Pieces are at most this far (cells, max-norm) from their centroid: it bounds the footprint a
// bin must leave to its neighbours, and keeps the rules small (spans <= ~20 rad at σ = 2).
inline constexpr double kMaxPieceRadius = 3.0;
// The spreader's batches span at most this many cells per axis (spreader.cpp explains them);
// the engine sorts the pieces of a bin by cells of this size so that batches fill up.
inline constexpr double kBatchSpan = 3.0;

struct PieceRef {
  std::uint32_t triangle;
  std::uint32_t sub;
};

// Everything the spreader needs, read-only.
struct SpreadJob {
  const TriangleMesh* mesh = nullptr;
  const std::uint16_t* split = nullptr;  // m per triangle
  Vec3 centre{};
  double scale = 1;   // cells per mesh unit, n/L
  int n = 0;
  double kappa = 0;   // rad per cell of ℓ1 displacement at the largest frequency, 2πK/n
  const DuffyRuleChooser* chooser = nullptr;
  const GaussLegendreTable* rules = nullptr;
  const nufft::EsKernel* kernel = nullptr;
  int width = 0;
  std::size_t component_stride = 0, plane_stride = 0, row_stride = 0;
};

struct Piece {
  double p[3][3];  // vertices, cells (shifted by a multiple of n so the centroid is in [0, n))
  Vec3 normal;     // (B − A) × (C − A) in mesh units²: the strength per unit rule weight
  double centroid[3];
};

// Vertex j of triangle t in cells relative to the centre.
CHIHAT_ALWAYS_INLINE void triangle_cells(const SpreadJob& job, std::uint32_t t, double q[3][3], Vec3& normal) {
  const Triangle& tri = job.mesh->triangles[t];
  Vec3 v[3];
  for (int j = 0; j < 3; ++j) v[j] = job.mesh->vertices[tri[static_cast<std::size_t>(j)]] - job.centre;
  normal = cross(v[1] - v[0], v[2] - v[0]);
  for (int j = 0; j < 3; ++j) {
    q[j][0] = v[j].x * job.scale;
    q[j][1] = v[j].y * job.scale;
    q[j][2] = v[j].z * job.scale;
  }
}

// Piece `sub` of the uniform m×m split of (q0, q1, q2): lattice P(i, j) = q0 + (i e1 + j e2)/m;
// "up" pieces (P(i,j), P(i+1,j), P(i,j+1)), i + j <= m − 1, and "down" pieces
// (P(i+1,j), P(i+1,j+1), P(i,j+1)), i + j <= m − 2, all with the parent's orientation.
CHIHAT_ALWAYS_INLINE void make_piece(const double q[3][3], const Vec3& parent_normal, int m, std::uint32_t sub,
                                     int n, Piece& out) {
  int i = 0, j = 0;
  bool up = true;
  std::uint32_t s = sub;
  for (i = 0; i < m; ++i) {
    const std::uint32_t ups = static_cast<std::uint32_t>(m - i), downs = static_cast<std::uint32_t>(m - 1 - i);
    if (s < ups) {
      j = static_cast<int>(s);
      up = true;
      break;
    }
    s -= ups;
    if (s < downs) {
      j = static_cast<int>(s);
      up = false;
      break;
    }
    s -= downs;
  }
  const double inv = 1.0 / m;
  auto lattice = [&](int a, int b, double* out3) {
    for (int d = 0; d < 3; ++d) out3[d] = q[0][d] + (a * (q[1][d] - q[0][d]) + b * (q[2][d] - q[0][d])) * inv;
  };
  if (m == 1) {
    for (int v = 0; v < 3; ++v)
      for (int d = 0; d < 3; ++d) out.p[v][d] = q[v][d];
  } else if (up) {
    lattice(i, j, out.p[0]);
    lattice(i + 1, j, out.p[1]);
    lattice(i, j + 1, out.p[2]);
  } else {
    lattice(i + 1, j, out.p[0]);
    lattice(i + 1, j + 1, out.p[1]);
    lattice(i, j + 1, out.p[2]);
  }
  out.normal = (inv * inv) * parent_normal;
  for (int d = 0; d < 3; ++d) {
    const double g = (out.p[0][d] + out.p[1][d] + out.p[2][d]) / 3;
    if (n <= 0) {  // no periodic wrap wanted (physical coordinates)
      out.centroid[d] = g;
      continue;
    }
    // A whole number of periods: the phases exp(−2πi k·x/L) do not change.
    const double shift = n * std::floor(g / n);
    for (int v = 0; v < 3; ++v) out.p[v][d] -= shift;
    out.centroid[d] = std::clamp(g - shift, 0.0, std::nextafter(static_cast<double>(n), 0.0));
  }
}

struct RuleChoice {
  int apex, ns, nt;
};

inline double l1(const double* a, const double* b) {
  return std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2]);
}

// The Duffy rule for a triangle given in units where kappa·ℓ1 is the worst phase span: the apex
// that minimises n_s·n_t (t runs along the edge opposite the apex, s from the apex).
CHIHAT_ALWAYS_INLINE RuleChoice choose_rule(const double p[3][3], double kappa, const DuffyRuleChooser& chooser) {
  const double opposite[3] = {kappa * l1(p[1], p[2]), kappa * l1(p[2], p[0]), kappa * l1(p[0], p[1])};
  RuleChoice best{0, 0, 0};
  int best_points = std::numeric_limits<int>::max();
  for (int a = 0; a < 3; ++a) {
    const int b = (a + 1) % 3, c = (a + 2) % 3;
    const int nt = chooser.line_points(opposite[a]);
    const int ns = chooser.ramp_points(std::max(opposite[b], opposite[c]));
    if (ns * nt < best_points) {
      best_points = ns * nt;
      best = {a, ns, nt};
    }
  }
  return best;
}

// Calls node(x, weight) for every node of `rule` on `piece`: x = A + s(B − A) + s·t(C − B) with
// (A, B, C) the piece's vertices from the rule's apex, weight = w_s·s·w_t (the Duffy Jacobian s
// included; times piece.normal it is the node's strength). Both the spreader and the direct
// low-band sum walk the rule through this one loop.
template <class NodeFn>
CHIHAT_ALWAYS_INLINE void for_each_duffy_node(const Piece& piece, const RuleChoice& rule, const GaussLegendreTable& rules,
                                              NodeFn&& node) {
  const double* A = piece.p[rule.apex];
  const double* B = piece.p[(rule.apex + 1) % 3];
  const double* C = piece.p[(rule.apex + 2) % 3];
  const GaussRule& rs = rules.rule(rule.ns);
  const GaussRule& rt = rules.rule(rule.nt);
  for (int i = 0; i < rule.ns; ++i) {
    const double si = rs.nodes[static_cast<std::size_t>(i)];
    const double wi = rs.weights[static_cast<std::size_t>(i)] * si;
    for (int j = 0; j < rule.nt; ++j) {
      const double tj = rt.nodes[static_cast<std::size_t>(j)];
      const double wgt = wi * rt.weights[static_cast<std::size_t>(j)];
      double x[3];
      for (int d = 0; d < 3; ++d) x[d] = A[d] + si * (B[d] - A[d]) + si * tj * (C[d] - B[d]);
      node(x, wgt);
    }
  }
}

// The widths with a compiled spreader, the only ones the cost model chooses from: fewer
// instantiations keep the compile time of the three SIMD variants reasonable (33 instead of 45).
inline constexpr int kSpreadWidths[] = {4, 6, 8, 9, 10, 11, 12, 13, 14, 15, 16};

// Spreads the pieces `refs` (all of one bin, or a contiguous chunk) into `grid` with the ES
// kernel of job.width. One variant per instruction set, chosen once by CPU feature tests.
using SpreadFn = void (*)(const SpreadJob&, std::span<const PieceRef>, double*);
SpreadFn spread_function();

}  // namespace chihat::spectrum_detail
