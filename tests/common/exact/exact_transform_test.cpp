// The exact transform against closed forms and the identities every solid satisfies.
#include "chihat/exact/exact_transform.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <numeric>
#include <random>

#include "support/test_support.hpp"

namespace chihat {
namespace {

using test::make_box;
using test::make_tetrahedron;

constexpr double kPi = std::numbers::pi;

// ∫_a^b exp(-2πi w x) dx = L sinc(π w L) exp(-2πi w c), L = b - a, c = (a + b)/2.
// The phase is formed in long double: w·c reaches 4e4 cycles for the far box.
std::complex<double> segment(double a, double b, double w) {
  const double length = b - a;
  const long double centre = 0.5L * (static_cast<long double>(a) + b);
  const double arg = kPi * w * length;
  const double sinc = arg == 0 ? 1.0 : std::sin(arg) / arg;
  const long double cycles = w * centre;
  const double reduced = static_cast<double>(2 * std::numbers::pi_v<long double> * (cycles - std::nearbyint(cycles)));
  return length * sinc * std::complex<double>(std::cos(reduced), -std::sin(reduced));
}

std::complex<double> box_transform(Vec3 lo, Vec3 hi, Vec3 w) {
  return segment(lo.x, hi.x, w.x) * segment(lo.y, hi.y, w.y) * segment(lo.z, hi.z, w.z);
}

std::vector<Vec3> probe_frequencies(double size) {
  std::vector<Vec3> w = {{0, 0, 0},       {0.5, 0, 0},    {1, 0, 0},       {0, 2, 0},        {0, 0, -3},
                         {2, 3, 0},       {1, 1, 1},      {1e-12, 0, 0},   {1e-9, 1e-9, 0},  {0.3, 1e-7, 0},
                         {2, 0, 1e-10},   {1e-19, 0, 0},  {7.25, -3.5, 11}, {0, 31.5, 0.25}, {40, 0, 0}};
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-20, 20);
  for (int i = 0; i < 40; ++i) w.push_back({u(rng), u(rng), u(rng)});
  for (auto& v : w) v = (1.0 / size) * v;
  return w;
}

double max_error(const std::vector<std::complex<double>>& a, const std::vector<std::complex<double>>& b) {
  double e = 0;
  for (std::size_t i = 0; i < a.size(); ++i) e = std::max(e, std::abs(a[i] - b[i]));
  return e;
}

TEST(ExactTransform, UnitCubeSingleNumberCheck) {
  // The one-number check of the constant: the unit cube at w = (1/2, 0, 0) is -2i/π.
  const ExactTransform f(make_box({0, 0, 0}, {1, 1, 1}));
  const std::complex<double> v = f({0.5, 0, 0});
  EXPECT_NEAR(v.real(), 0.0, 1e-16);
  EXPECT_NEAR(v.imag(), -2 / kPi, 1e-16);
}

TEST(ExactTransform, BoxMatchesProductOfSegments) {
  for (auto [lo, hi] : {std::pair<Vec3, Vec3>{{0, 0, 0}, {1, 1, 1}}, {{-0.3, 2.0, 5.0}, {1.7, 2.5, 8.0}},
                        {{1000.0, -1000.0, 0.0}, {1001.0, -999.5, 0.25}}}) {
    const TriangleMesh box = make_box(lo, hi);
    const double volume = (hi.x - lo.x) * (hi.y - lo.y) * (hi.z - lo.z);
    const ExactTransform f(box);
    const std::vector<Vec3> w = probe_frequencies(std::max({hi.x - lo.x, hi.y - lo.y, hi.z - lo.z}));
    std::vector<std::complex<double>> expected;
    for (const Vec3& v : w) expected.push_back(box_transform(lo, hi, v));
    EXPECT_LT(max_error(f.evaluate(w), expected) / volume, 1e-14);
  }
}

TEST(ExactTransform, TetrahedronMatchesLagrangeFormInLongDouble) {
  // Generic frequencies, where the Lagrange form -(3i/(4π³)) V Σ_j e^{-2πi w·v_j}/Π w·(v_j - v_k)
  // is well conditioned; evaluated in long double as an independent check of the constant.
  const Vec3 p[4] = {{0.1, -0.2, 0.05}, {1.1, 0.3, -0.2}, {-0.4, 0.9, 0.3}, {0.2, 0.1, 1.2}};
  const TriangleMesh tet = make_tetrahedron(p[0], p[1], p[2], p[3]);
  const double volume = std::abs(det(p[1] - p[0], p[2] - p[0], p[3] - p[0])) / 6;
  const ExactTransform f(tet);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-6, 6);
  for (int trial = 0; trial < 200; ++trial) {
    const Vec3 w{u(rng), u(rng), u(rng)};
    long double re = 0, im = 0;
    bool conditioned = true;
    for (int j = 0; j < 4; ++j) {
      long double denominator = 1;
      for (int k = 0; k < 4; ++k) {
        if (k == j) continue;
        const long double d = dot(w, p[j] - p[k]);
        conditioned &= std::abs(d) > 0.05L;
        denominator *= d;
      }
      const long double phase = -2 * std::numbers::pi_v<long double> * dot(w, p[j]);
      re += std::cos(phase) / denominator;
      im += std::sin(phase) / denominator;
    }
    if (!conditioned) continue;
    // -(3i/(4π³))·V·(re + i im) = (3V/(4π³))·(im - i re)
    const long double c = 3.0L * volume / (4 * std::pow(std::numbers::pi_v<long double>, 3));
    const std::complex<double> expected(static_cast<double>(c * im), static_cast<double>(-c * re));
    const std::complex<double> got = f(w);
    EXPECT_LT(std::abs(got - expected) / volume, 1e-13) << w.x << " " << w.y << " " << w.z;
  }
}

TEST(ExactTransform, ZeroFrequencyIsTheVolume) {
  const TriangleMesh box = make_box({-1, 0, 2}, {2, 0.5, 2.25});
  const ExactTransform f(box);
  const std::complex<double> v = f({0, 0, 0});
  EXPECT_NEAR(v.real(), 3 * 0.5 * 0.25, 1e-15);
  EXPECT_EQ(v.imag(), 0.0);
  EXPECT_NEAR(f.volume(), 3 * 0.5 * 0.25, 1e-15);
}

TEST(ExactTransform, HermitianSymmetry) {
  const TriangleMesh m = test::subdivide4(make_tetrahedron({0, 0, 0}, {1, 0.1, 0}, {0.2, 1, 0.1}, {0.3, 0.2, 0.9}));
  const ExactTransform f(m);
  for (const Vec3& w : probe_frequencies(1.0)) {
    const std::complex<double> a = f(w), b = f(-w);
    EXPECT_LT(std::abs(a - std::conj(b)), 1e-15) << w.x;
  }
}

TEST(ExactTransform, BatchEqualsSingleEvaluation) {
  const TriangleMesh m = test::subdivide4(make_box({0, 0, 0}, {1, 2, 3}));
  const ExactTransform f(m);
  std::vector<Vec3> w = probe_frequencies(3.0);
  const std::size_t n = w.size();
  for (std::size_t i = 0; i < n; ++i) w.push_back(-w[i]);  // partners are folded by symmetry
  for (int threads : {1, 2, 0}) {
    const auto batch = f.evaluate(w, {.threads = threads});
    for (std::size_t i = 0; i < w.size(); ++i) EXPECT_LT(std::abs(batch[i] - f(w[i])), 1e-15) << i;
  }
}

TEST(ExactTransform, TranslationIsAPhase) {
  const TriangleMesh m = test::subdivide4(make_tetrahedron({0, 0, 0}, {1, 0.1, 0}, {0.2, 1, 0.1}, {0.3, 0.2, 0.9}));
  const Vec3 t{3.25, -1.5, 0.75};
  const ExactTransform f(m), g(test::map_vertices(m, [&](Vec3 v) { return v + t; }));
  for (const Vec3& w : probe_frequencies(1.0)) {
    const std::complex<double> expected = f(w) * std::exp(std::complex<double>(0, -2 * kPi * dot(w, t)));
    EXPECT_LT(std::abs(g(w) - expected), 1e-14) << w.x;
  }
}

TEST(ExactTransform, AxisPermutationPermutesFrequency) {
  const TriangleMesh m = test::subdivide4(make_tetrahedron({0, 0, 0}, {1, 0.1, 0}, {0.2, 1, 0.1}, {0.3, 0.2, 0.9}));
  const ExactTransform f(m);
  // Cyclic (x,y,z) -> (y,z,x) keeps orientation.
  const ExactTransform cyclic(test::map_vertices(m, [](Vec3 v) { return Vec3{v.y, v.z, v.x}; }));
  // A swap reverses orientation: reverse the triangles too.
  const ExactTransform swapped(reversed(test::map_vertices(m, [](Vec3 v) { return Vec3{v.y, v.x, v.z}; })));
  for (const Vec3& w : probe_frequencies(1.0)) {
    EXPECT_LT(std::abs(cyclic({w.y, w.z, w.x}) - f(w)), 1e-15);
    EXPECT_LT(std::abs(swapped({w.y, w.x, w.z}) - f(w)), 1e-15);
  }
}

TEST(ExactTransform, ScalingLaw) {
  const TriangleMesh m = test::subdivide4(make_box({0, 0, 0}, {1, 0.5, 0.25}));
  const double s = 3.5;
  const ExactTransform f(m), g(test::map_vertices(m, [&](Vec3 v) { return s * v; }));
  for (const Vec3& w : probe_frequencies(1.0)) {
    EXPECT_LT(std::abs(g((1 / s) * w) - s * s * s * f(w)) / (s * s * s * 0.125), 1e-14);
  }
}

TEST(ExactTransform, ApexDoesNotMatterForAClosedMesh) {
  const TriangleMesh m = test::subdivide4(make_tetrahedron({0, 0, 0}, {1, 0.1, 0}, {0.2, 1, 0.1}, {0.3, 0.2, 0.9}));
  std::vector<std::uint32_t> all(m.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  const ExactTransform centred(m);
  const double volume = centred.volume();
  for (Vec3 apex : {Vec3{0, 0, 0}, Vec3{1, 1, 1}, Vec3{-0.3, 0.2, 5}, Vec3{50, -40, 30}}) {
    const ExactTransform f(m, all, apex);
    // A far apex costs digits: Σ|V_t|/V and the phases' spread grow with the distance, so the
    // error grows like its square (measured 1e-11 at 71 sizes away) — why the default apex is the
    // exact centre.
    const double tolerance = 1e-14 * (1 + norm(apex) * norm(apex));
    for (const Vec3& w : probe_frequencies(1.0)) {
      EXPECT_LT(std::abs(f(w) - centred(w)) / volume, tolerance) << apex.x;
    }
  }
}

TEST(ExactTransform, SubdividedTrianglesGiveTheSameSolid) {
  for (const TriangleMesh& m : {make_box({0, 0, 0}, {1, 1, 1}), make_box({-0.5, 0.1, 2}, {0.7, 0.6, 2.9}),
                                 make_tetrahedron({0, 0, 0}, {1, 0.1, 0}, {0.2, 1, 0.1}, {0.3, 0.2, 0.9})}) {
    const ExactTransform coarse(m), fine(test::subdivide4(test::subdivide4(m)));
    const double volume = coarse.volume();
    const std::vector<Vec3> w = probe_frequencies(1.0);
    EXPECT_LT(max_error(coarse.evaluate(w), fine.evaluate(w)) / volume, 1e-14);
  }
}

TEST(ExactTransform, ReversedOrientationFlipsTheSign) {
  const TriangleMesh m = make_box({0, 0, 0}, {1, 2, 0.5});
  const ExactTransform f(m), g(reversed(m));
  for (const Vec3& w : probe_frequencies(2.0)) EXPECT_LT(std::abs(f(w) + g(w)), 1e-15);
}

TEST(ExactTransform, PartitionOfTrianglesSumsToTheWhole) {
  const TriangleMesh m = test::subdivide4(make_box({0, 0, 0}, {1, 2, 0.5}));
  const Vec3 apex{0.25, 0.5, 0.1};
  std::vector<std::uint32_t> even, odd, all;
  for (std::uint32_t t = 0; t < m.triangles.size(); ++t) (t % 3 == 0 ? even : odd).push_back(t), all.push_back(t);
  const ExactTransform a(m, even, apex), b(m, odd, apex), whole(m, all, apex);
  for (const Vec3& w : probe_frequencies(2.0)) {
    EXPECT_LT(std::abs(a(w) + b(w) - whole(w)), 1e-15);
  }
}

TEST(ExactTransform, RelativeToApexRemovesTheShiftPhase) {
  const TriangleMesh m = make_box({10, 10, 10}, {11, 12, 13});
  const ExactTransform f(m);
  const Vec3 c = f.apex();
  const ExactTransform g(test::map_vertices(m, [&](Vec3 v) { return v - c; }));
  for (const Vec3& w : probe_frequencies(3.0)) {
    EXPECT_LT(std::abs(f(w, true) - g(w)), 1e-15);
  }
}

TEST(ExactTransform, ExactCentreMakesTranslationExact) {
  const BoundingBox box{{1e6 + 0.1, -3.3, 7.0}, {1e6 + 0.7, 2.9, 7.5}};
  const Vec3 c = exact_centre(box);
  EXPECT_NEAR(c.x, 1e6 + 0.4, 1e-9);
  for (double x : {box.min.x, box.max.x, 1e6 + 0.123456789}) {
    const double d = x - c.x;
    EXPECT_EQ(d + c.x, x);  // the difference was exact
  }
}

}  // namespace
}  // namespace chihat
