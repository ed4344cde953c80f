#include "chihat/spectrum/triangle_quadrature.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <numbers>
#include <stdexcept>

namespace chihat {
namespace {

// ∫_0^1 e^{iθx} dx = e^{iθ/2} sinc(θ/2): no cancellation at small θ.
std::complex<double> line_integral(double theta) {
  const double h = 0.5 * theta;
  const double sinc = h == 0 ? 1.0 : std::sin(h) / h;
  return std::polar(sinc, h);
}

// ∫_0^1 2x e^{iθx} dx. The closed form 2(e^{iθ}/(iθ) + (e^{iθ} − 1)/θ²) cancels for small θ, so
// below |θ| = 2 the series 2 Σ (iθ)^m / (m! (m + 2)) is summed instead (terms < 1e-18 by m = 25).
std::complex<double> ramp_integral(double theta) {
  if (std::abs(theta) < 2) {
    std::complex<double> sum = 0, power = 1;
    for (int m = 0; m < 30; ++m) {
      sum += power / static_cast<double>(m + 2);
      power *= std::complex<double>(0, theta) / static_cast<double>(m + 1);
    }
    return 2.0 * sum;
  }
  const std::complex<double> e = std::polar(1.0, theta);
  return 2.0 * (e / std::complex<double>(0, theta) + (e - 1.0) / (theta * theta));
}

}  // namespace

GaussRule gauss_legendre01(int n) {
  if (n < 1) throw std::invalid_argument("gauss_legendre01: n must be >= 1");
  GaussRule rule;
  rule.nodes.resize(static_cast<std::size_t>(n));
  rule.weights.resize(static_cast<std::size_t>(n));
  const long double pi = std::numbers::pi_v<long double>;
  // Roots x_i of P_n on [-1, 1] by Newton from the standard cosine guesses, in long double so
  // that the rounded double nodes and weights are correct to the last bit or so.
  for (int i = 0; i < (n + 1) / 2; ++i) {
    long double x = std::cos(pi * (static_cast<long double>(i) + 0.75L) / (static_cast<long double>(n) + 0.5L));
    long double dp = 1;
    for (int iteration = 0; iteration < 100; ++iteration) {
      long double p0 = 1, p1 = x;
      for (int k = 1; k < n; ++k) {
        const long double p2 = ((2 * k + 1) * x * p1 - k * p0) / (k + 1);
        p0 = p1;
        p1 = p2;
      }
      if (n == 1) {
        p1 = x;
        p0 = 1;
      }
      dp = n * (x * p1 - p0) / (x * x - 1);
      const long double step = p1 / dp;
      x -= step;
      if (std::abs(step) < 1e-21L) {
        // One more evaluation of the derivative at the converged root for the weight.
        long double q0 = 1, q1 = x;
        for (int k = 1; k < n; ++k) {
          const long double q2 = ((2 * k + 1) * x * q1 - k * q0) / (k + 1);
          q0 = q1;
          q1 = q2;
        }
        if (n == 1) q0 = 1, q1 = x;
        dp = n * (x * q1 - q0) / (x * x - 1);
        break;
      }
    }
    const long double w = 1 / ((1 - x * x) * dp * dp);  // half of the [-1, 1] weight 2/((1−x²)P'²)
    // x > 0 here; the mirrored pair on [0, 1] is (1 ∓ x)/2, formed in long double.
    const std::size_t lo = static_cast<std::size_t>(i), hi = static_cast<std::size_t>(n - 1 - i);
    rule.nodes[lo] = static_cast<double>((1 - x) / 2);
    rule.nodes[hi] = static_cast<double>((1 + x) / 2);
    rule.weights[lo] = rule.weights[hi] = static_cast<double>(w);
  }
  if (n % 2 == 1) {
    // The middle node is exactly 1/2; its weight from the sum rule keeps Σ w = 1 to rounding.
    const std::size_t mid = static_cast<std::size_t>(n / 2);
    rule.nodes[mid] = 0.5;
    long double rest = 0;
    for (std::size_t j = 0; j < rule.weights.size(); ++j)
      if (j != mid) rest += rule.weights[j];
    rule.weights[mid] = static_cast<double>(1 - rest);
  }
  return rule;
}

GaussLegendreTable::GaussLegendreTable(int max_points) {
  rules_.reserve(static_cast<std::size_t>(std::max(max_points, 0)));
  for (int n = 1; n <= max_points; ++n) rules_.push_back(gauss_legendre01(n));
}

double gauss_line_error(const GaussRule& rule, double theta) {
  std::complex<double> sum = 0;
  for (std::size_t i = 0; i < rule.nodes.size(); ++i) sum += rule.weights[i] * std::polar(1.0, theta * rule.nodes[i]);
  return std::abs(sum - line_integral(theta));
}

double gauss_ramp_error(const GaussRule& rule, double theta) {
  std::complex<double> sum = 0;
  for (std::size_t i = 0; i < rule.nodes.size(); ++i) {
    sum += (2 * rule.weights[i] * rule.nodes[i]) * std::polar(1.0, theta * rule.nodes[i]);
  }
  return std::abs(sum - ramp_integral(theta));
}

QuadratureErrorModel::QuadratureErrorModel() : rules_(kMaxPoints) {
  const int steps = static_cast<int>(kMaxTheta / kStep);
  line_env_.assign(kMaxPoints, std::vector<double>(static_cast<std::size_t>(steps) + 1));
  ramp_env_ = line_env_;
  for (int n = 1; n <= kMaxPoints; ++n) {
    auto& le = line_env_[static_cast<std::size_t>(n - 1)];
    auto& re = ramp_env_[static_cast<std::size_t>(n - 1)];
    double lmax = 0, rmax = 0;
    for (int j = 0; j <= steps; ++j) {
      const double theta = j * kStep;
      // Once the error is O(1) it stays so (the rule no longer resolves the wave): stop early.
      if (lmax < 1) lmax = std::max(lmax, gauss_line_error(rules_.rule(n), theta));
      if (rmax < 1) rmax = std::max(rmax, gauss_ramp_error(rules_.rule(n), theta));
      le[static_cast<std::size_t>(j)] = lmax;
      re[static_cast<std::size_t>(j)] = rmax;
    }
  }
}

namespace {
// Largest grid θ with env[j + 1] <= eps: one grid step of margin, because the envelope is
// sampled and the error between samples can exceed the sample below it.
double span_of(const std::vector<double>& env, double eps) {
  const std::size_t steps = env.size() - 1;
  for (std::size_t j = 0; j < steps; ++j) {
    if (env[j + 1] > eps) return static_cast<double>(j) * QuadratureErrorModel::kStep;
  }
  return QuadratureErrorModel::kMaxTheta;
}
double error_of(const std::vector<double>& env, double theta) {
  const double j = std::ceil(std::max(theta, 0.0) / QuadratureErrorModel::kStep);
  if (j >= static_cast<double>(env.size())) return 2.0;
  return env[static_cast<std::size_t>(j)];
}
}  // namespace

double QuadratureErrorModel::line_span(int n, double eps) const {
  return span_of(line_env_[static_cast<std::size_t>(n - 1)], eps);
}
double QuadratureErrorModel::ramp_span(int n, double eps) const {
  return span_of(ramp_env_[static_cast<std::size_t>(n - 1)], eps);
}
double QuadratureErrorModel::line_error(int n, double theta) const {
  return error_of(line_env_[static_cast<std::size_t>(n - 1)], theta);
}
double QuadratureErrorModel::ramp_error(int n, double theta) const {
  return error_of(ramp_env_[static_cast<std::size_t>(n - 1)], theta);
}

DuffyRuleChooser::DuffyRuleChooser(const QuadratureErrorModel& model, double eps) {
  double line = 0, ramp = 0;
  for (int n = 1; n <= QuadratureErrorModel::kMaxPoints; ++n) {
    // Running maxima: a larger rule is never credited with less than a smaller one.
    line = std::max(line, model.line_span(n, eps));
    ramp = std::max(ramp, model.ramp_span(n, eps));
    line_limit_[static_cast<std::size_t>(n - 1)] = line;
    ramp_limit_[static_cast<std::size_t>(n - 1)] = ramp;
  }
}

namespace {
int points_for(const std::array<double, QuadratureErrorModel::kMaxPoints>& limit, double theta) {
  const auto it = std::lower_bound(limit.begin(), limit.end(), theta);
  return static_cast<int>(it - limit.begin()) + 1;
}
}  // namespace

int DuffyRuleChooser::line_points(double theta) const { return points_for(line_limit_, theta); }
int DuffyRuleChooser::ramp_points(double theta) const { return points_for(ramp_limit_, theta); }

}  // namespace chihat
