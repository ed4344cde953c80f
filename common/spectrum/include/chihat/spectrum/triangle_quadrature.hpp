#pragma once
// Quadrature of oscillatory integrands exp(-2πi w·x) over triangles, for the surface form of the
// full-spectrum engine (spectrum_engine.hpp).
//
// Rule: the Duffy (collapsed) tensor Gauss–Legendre rule. A triangle (A, B, C) is the image of
// the unit square under x(s, t) = A + s·(B − A) + s·t·(C − B), with dA = 2·area·s ds dt, so
//
//   ∫_T f dA = 2·area · ∫_0^1 ∫_0^1 f(x(s, t)) · s dt ds  ≈  2·area · Σ_i Σ_j ω_i s_i ν_j f(x(s_i, t_j))
//
// with n_s Gauss–Legendre points (ω_i, s_i) in s and n_t points (ν_j, t_j) in t. The rule is
// generated exactly at any order (Newton on the Legendre polynomials in long double), all weights
// are positive, and n_s and n_t are chosen separately from the phase spans along the two
// directions, so elongated triangles get anisotropic rules.
//
// Error model (measured, not a bound on derivatives): along t the integrand is exp(i·c·t) with
// |c| ≤ θ_t = the phase span of the edge B→C; along s it is s·exp(i·c·s) with |c| ≤ θ_s = the
// larger span of the edges A→B and A→C. The relative error of the triangle integral (relative
// to its area) is at most E_line(n_t, θ_t) + E_ramp(n_s, θ_s), where
//   E_line(n, θ) = max_{θ' ≤ θ} |GL_n[e^{iθ'x}] − ∫_0^1 e^{iθ'x} dx|,
//   E_ramp(n, θ) = max_{θ' ≤ θ} |GL_n[2x·e^{iθ'x}] − ∫_0^1 2x·e^{iθ'x} dx|,
// tabulated by QuadratureErrorModel on a θ grid (step 1/8 rad) in double. The inner rule's error
// is uniform in s (its span s·θ_t ≤ θ_t) and the outer rule sees a convex combination of
// exponentials whose frequencies lie between those of A→B and A→C, hence the sum.
// SpectrumQuadrature.* tests compare rules with the exact triangle integral (divided differences).
//
// Thread safety: all types are immutable after construction. Complexity: GaussLegendreTable(n)
// is O(n³) once; QuadratureErrorModel's construction O(n_max² · θ_max / step) (~10 ms).

#include <array>
#include <vector>

namespace chihat {

// Gauss–Legendre rule on [0, 1]: nodes ascending, weights summing to 1.
struct GaussRule {
  std::vector<double> nodes;
  std::vector<double> weights;
};

// The n-point Gauss–Legendre rule on [0, 1], n >= 1 (exact for polynomials of degree 2n − 1).
GaussRule gauss_legendre01(int n);

// Rules 1..max_points, built once.
class GaussLegendreTable {
 public:
  explicit GaussLegendreTable(int max_points);
  int max_points() const { return static_cast<int>(rules_.size()); }
  const GaussRule& rule(int n) const { return rules_[static_cast<std::size_t>(n - 1)]; }

 private:
  std::vector<GaussRule> rules_;
};

// Absolute errors of the n-point rule for ∫_0^1 e^{iθx} dx ("line") and ∫_0^1 2x e^{iθx} dx
// ("ramp"); both integrals have modulus <= 1.
double gauss_line_error(const GaussRule& rule, double theta);
double gauss_ramp_error(const GaussRule& rule, double theta);

// Phase-span limits per point count for a per-direction error budget eps.
class QuadratureErrorModel {
 public:
  static constexpr int kMaxPoints = 48;      // per direction
  static constexpr double kStep = 0.125;     // rad, θ grid of the envelope tables
  static constexpr double kMaxTheta = 48.0;  // rad; longer spans are subdivided by the caller

  QuadratureErrorModel();  // tabulates the envelopes (independent of eps)

  const GaussLegendreTable& rules() const { return rules_; }

  // Largest θ (on the grid) such that E_line(n, θ') <= eps for all θ' <= θ; 0 if none.
  double line_span(int n, double eps) const;
  double ramp_span(int n, double eps) const;
  // Envelope values E_line(n, θ), E_ramp(n, θ) (the table value at the grid point above θ).
  double line_error(int n, double theta) const;
  double ramp_error(int n, double theta) const;

 private:
  GaussLegendreTable rules_;
  // envelope[n-1][j] = max over θ' <= j·kStep of the error (running maximum).
  std::vector<std::vector<double>> line_env_, ramp_env_;
};

// Point counts for one error budget: the smallest n per direction whose span limit covers θ.
class DuffyRuleChooser {
 public:
  // eps: relative error budget per direction (the triangle's error is <= 2·eps relative to area).
  DuffyRuleChooser(const QuadratureErrorModel& model, double eps);
  int line_points(double theta) const;  // kMaxPoints + 1 if no tabulated rule suffices
  int ramp_points(double theta) const;
  double max_line_span() const { return line_limit_.back(); }
  double max_ramp_span() const { return ramp_limit_.back(); }

 private:
  std::array<double, QuadratureErrorModel::kMaxPoints> line_limit_{}, ramp_limit_{};
};

}  // namespace chihat
