// The divided-difference primitive against an independent long-double series.
#include "chihat/exact/divided_difference.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

namespace chihat {
namespace {

// g[x_0..x_n] of exp(-i x) as e^{-i x_0} Σ_m (-i)^{n+m} h_m(x - x_0)/(n+m)!, 200 terms in long
// double: exact to ~1e-17 for spreads up to 10 (largest term 10^10/10! ~ 3e3).
std::complex<long double> reference(std::vector<long double> x) {
  const std::size_t n = x.size() - 1;
  const long double x0 = x[0];
  std::vector<long double> h(201, 0.0L);
  h[0] = 1;
  for (std::size_t j = 1; j <= n; ++j) {
    for (int m = 1; m <= 200; ++m) h[m] += (x[j] - x0) * h[m - 1];
  }
  long double re = 0, im = 0, f = 1;
  for (std::size_t k = 1; k <= n; ++k) f /= k;
  for (int m = 0; m <= 200; ++m) {
    const long double t = h[m] * f;
    switch ((n + m) % 4) {
      case 0: re += t; break;
      case 1: im -= t; break;
      case 2: re -= t; break;
      default: im += t; break;
    }
    f /= (n + m + 1);
  }
  const std::complex<long double> e(std::cos(x0), -std::sin(x0));
  return e * std::complex<long double>(re, im);
}

std::complex<double> evaluate(const std::vector<long double>& x) {
  std::vector<PhaseNode> nodes;
  for (long double v : x) {
    PhaseNode p;
    p.hi = static_cast<double>(v);
    p.lo = static_cast<double>(v - p.hi);
    p.phase = {static_cast<double>(std::cos(v)), static_cast<double>(-std::sin(v))};
    nodes.push_back(p);
  }
  return exp_divided_difference(nodes.data(), nodes.size());
}

double error_in_natural_scale(const std::vector<long double>& x) {
  const std::complex<long double> ref = reference(x);
  const std::complex<double> got = evaluate(x);
  double factorial = 1;
  for (std::size_t k = 2; k < x.size(); ++k) factorial *= static_cast<double>(k);
  return std::abs(std::complex<double>(got.real() - static_cast<double>(ref.real()),
                                       got.imag() - static_cast<double>(ref.imag()))) *
         factorial;
}

TEST(DividedDifference, CoincidentNodesGiveTheConfluentLimit) {
  // g[x, x, x, x] = (-i)^3 e^{-ix} / 3!
  for (double x : {0.0, 1e-9, 0.7, -3.0, 100.0}) {
    const std::complex<double> g = evaluate({x, x, x, x});
    const std::complex<double> expected = std::complex<double>(0, 1) * std::exp(std::complex<double>(0, -x)) / 6.0;
    EXPECT_NEAR(g.real(), expected.real(), 1e-16) << x;
    EXPECT_NEAR(g.imag(), expected.imag(), 1e-16) << x;
  }
}

TEST(DividedDifference, SingleAndTwoNodes) {
  EXPECT_NEAR(evaluate({0.3}).real(), std::cos(0.3), 1e-16);
  // g[0, y] = (e^{-iy} - 1)/y
  for (double y : {1e-12, 1e-5, 0.5, 1.0, 1.0000001, 2.0, 50.0}) {
    const std::complex<double> expected = (std::exp(std::complex<double>(0, -y)) - 1.0) / y;
    const std::complex<double> g = evaluate({0.0, y});
    EXPECT_NEAR(g.real(), expected.real(), 4e-16 + 1e-16 / y) << y;
    EXPECT_NEAR(g.imag(), expected.imag(), 4e-16) << y;
  }
}

TEST(DividedDifference, RandomClustersAgreeWithLongDoubleSeries) {
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  double worst = 0;
  // Clusters of every scale: from rounding-level gaps to spreads of 10 rad, around centres up
  // to 200 rad away (the reference series is exact to ~1e-17 for spreads below ~6), with 1..3 nodes pinned at the origin-like apex.
  for (int trial = 0; trial < 20000; ++trial) {
    const int n = 2 + trial % 3;  // 2..4 nodes
    const double scale = std::pow(10.0, -16 + 16.5 * std::abs(unit(rng)));  // spreads up to ~6
    const long double centre = 200.0L * unit(rng) * (trial % 5 == 0 ? 0 : 1);
    std::vector<long double> x;
    for (int j = 0; j < n; ++j) x.push_back(centre + static_cast<long double>(scale * unit(rng)));
    if (trial % 7 == 0) x[1] = x[0];  // exact coincidence
    worst = std::max(worst, error_in_natural_scale(x));
  }
  EXPECT_LT(worst, 2e-15);
}

TEST(DividedDifference, ContinuousAcrossTheSeriesSwitch) {
  // Spreads just below and above the 1-rad switch give the same value to rounding.
  for (double inner : {0.0, 1e-9, 0.3}) {
    for (double s : {1.0 - 1e-12, 1.0, 1.0 + 1e-12}) {
      const std::vector<long double> x = {0.0L, inner, 0.5L, s};
      EXPECT_LT(error_in_natural_scale(x), 2e-15) << inner << " " << s;
    }
  }
}

}  // namespace
}  // namespace chihat
