// The full-spectrum engine and its quadrature: Gauss–Legendre and Duffy rules (exact on
// monomials), the quadrature error model (against exact triangle integrals) and the engine
// (against closed forms and the exact engine). The NUFFT's own tests: nufft_test.cpp.
#include "chihat/spectrum/spectrum_engine.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <numeric>
#include <random>

#include "chihat/exact/divided_difference.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/spectrum/nufft.hpp"
#include "chihat/spectrum/triangle_quadrature.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

constexpr double kPi = std::numbers::pi;

double factorial(int n) { return std::tgamma(n + 1.0); }

TEST(QuadratureGaussLegendre, IntegratesMonomialsExactly) {
  for (int n = 1; n <= 40; ++n) {
    const GaussRule rule = gauss_legendre01(n);
    ASSERT_EQ(rule.nodes.size(), static_cast<std::size_t>(n));
    double sum = 0;
    for (double w : rule.weights) {
      EXPECT_GT(w, 0);
      sum += w;
    }
    EXPECT_NEAR(sum, 1.0, 2e-15) << n;
    for (int d = 0; d <= 2 * n - 1; ++d) {
      long double q = 0;
      for (int i = 0; i < n; ++i) q += rule.weights[static_cast<std::size_t>(i)] * std::pow(static_cast<long double>(rule.nodes[static_cast<std::size_t>(i)]), d);
      EXPECT_NEAR(static_cast<double>(q), 1.0 / (d + 1), 4e-16 * (1 + n / 8.0)) << "n=" << n << " degree " << d;
    }
    for (std::size_t i = 1; i < rule.nodes.size(); ++i) EXPECT_LT(rule.nodes[i - 1], rule.nodes[i]);
  }
}

// The Duffy rule n_s × n_t integrates x^a y^b over the unit triangle exactly when the collapsed
// integrand s^{a+b+1}(1 − t)^a t^b fits: a + b + 1 <= 2n_s − 1 in s and a + b <= 2n_t − 1 in t.
TEST(QuadratureDuffy, IntegratesTriangleMonomialsExactly) {
  for (int ns = 1; ns <= 10; ++ns) {
    for (int nt = 1; nt <= 10; ++nt) {
      const GaussRule rs = gauss_legendre01(ns), rt = gauss_legendre01(nt);
      // Triangle A = (0,0), B = (1,0), C = (0,1): x(s,t) = s(1 − t), y = s t, area 1/2.
      for (int a = 0; a <= 2 * ns - 2; ++a) {
        for (int b = 0; a + b + 1 <= 2 * ns - 1 && a + b <= 2 * nt - 1; ++b) {
          long double q = 0;
          for (int i = 0; i < ns; ++i)
            for (int j = 0; j < nt; ++j) {
              const long double s = rs.nodes[static_cast<std::size_t>(i)], t = rt.nodes[static_cast<std::size_t>(j)];
              q += rs.weights[static_cast<std::size_t>(i)] * rt.weights[static_cast<std::size_t>(j)] * s *
                   std::pow(s * (1 - t), a) * std::pow(s * t, b);
            }
          const double exact = factorial(a) * factorial(b) / factorial(a + b + 2);  // ∫ x^a y^b dA
          EXPECT_NEAR(static_cast<double>(q), exact, 1e-15) << ns << "x" << nt << " a=" << a << " b=" << b;
        }
      }
    }
  }
}

TEST(QuadratureErrorModel, EnvelopesAreMonotoneAndSpansGrowWithPoints) {
  const QuadratureErrorModel model;
  for (double eps : {1e-8, 1e-11, 1e-13}) {
    const DuffyRuleChooser chooser(model, eps);
    int last = 1;
    for (double theta = 0; theta <= 20; theta += 0.37) {
      const int n = chooser.line_points(theta);
      EXPECT_GE(n, last);
      last = n;
      ASSERT_LE(n, QuadratureErrorModel::kMaxPoints);
      // The chosen rule meets eps at θ (sampled finely, between grid points too).
      EXPECT_LE(gauss_line_error(model.rules().rule(n), theta), eps) << theta;
      EXPECT_LE(gauss_ramp_error(model.rules().rule(chooser.ramp_points(theta)), theta), eps) << theta;
    }
  }
  // About one extra point per 1.2 rad of span at 1e-13: spans grow linearly with n.
  EXPECT_GT(model.line_span(20, 1e-13), 14.0);
}

// ∫_T exp(−2πi w·x) dA = −2·area·g[x0, x1, x2] with x_j = 2π w·v_j and g the divided difference
// of exp(−ix) (two divisions by −i(x_j − x_k)).
std::complex<double> exact_triangle(Vec3 a, Vec3 b, Vec3 c, Vec3 w) {
  PhaseNode nodes[3];
  const Vec3 v[3] = {a, b, c};
  for (int j = 0; j < 3; ++j) {
    const double x = 2 * kPi * dot(w, v[j]);
    nodes[j].hi = x;
    nodes[j].phase = {std::cos(x), -std::sin(x)};
  }
  const double area = 0.5 * norm(cross(b - a, c - a));
  return -2 * area * exp_divided_difference(nodes, 3);
}

TEST(QuadratureErrorModel, DuffyRulesMeetTheModelOnRandomTriangles) {
  const QuadratureErrorModel model;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  for (double eps : {1e-9, 1e-12}) {
    const DuffyRuleChooser chooser(model, eps);
    double worst_ratio = 0;
    for (int trial = 0; trial < 300; ++trial) {
      const double size = std::exp(2.5 * u(rng));  // 0.08 .. 12 wavelengths
      const Vec3 a{u(rng), u(rng), u(rng)};
      const Vec3 b = a + size * Vec3{u(rng), u(rng), u(rng)};
      const Vec3 c = a + size * Vec3{u(rng), u(rng), u(rng)} * (trial % 3 == 0 ? 0.05 : 1.0);  // slivers too
      const double K = 1.0;  // frequencies |w|∞ <= 1 cycle per unit
      // Spans at the worst frequency of the cube, as the engine computes them.
      const double kappa = 2 * kPi * K;
      auto l1 = [](Vec3 d) { return std::abs(d.x) + std::abs(d.y) + std::abs(d.z); };
      const Vec3 p[3] = {a, b, c};
      int best = 1 << 30, apex = 0, ns = 0, nt = 0;
      for (int A = 0; A < 3; ++A) {
        const Vec3 pa = p[A], pb = p[(A + 1) % 3], pc = p[(A + 2) % 3];
        const int t = chooser.line_points(kappa * l1(pc - pb));
        const int s = chooser.ramp_points(kappa * std::max(l1(pb - pa), l1(pc - pa)));
        if (s * t < best) best = s * t, apex = A, ns = s, nt = t;
      }
      if (ns > QuadratureErrorModel::kMaxPoints || nt > QuadratureErrorModel::kMaxPoints) continue;
      const Vec3 pa = p[apex], pb = p[(apex + 1) % 3], pc = p[(apex + 2) % 3];
      const Vec3 normal = cross(pb - pa, pc - pa);
      const GaussRule& rs = model.rules().rule(ns);
      const GaussRule& rt = model.rules().rule(nt);
      // The 8 corners of the frequency cube (where the spans are largest) and a random inside one.
      std::vector<Vec3> ws = {{K * u(rng), K * u(rng), K * u(rng)}};
      for (int corner = 0; corner < 8; ++corner) ws.push_back({corner & 1 ? K : -K, corner & 2 ? K : -K, corner & 4 ? K : -K});
      for (const Vec3& w : ws) {
        std::complex<double> q = 0;
        for (int i = 0; i < ns; ++i)
          for (int j = 0; j < nt; ++j) {
            const double s = rs.nodes[static_cast<std::size_t>(i)], t = rt.nodes[static_cast<std::size_t>(j)];
            const Vec3 x = pa + s * (pb - pa) + (s * t) * (pc - pb);
            const double phase = 2 * kPi * dot(w, x);
            q += rs.weights[static_cast<std::size_t>(i)] * s * rt.weights[static_cast<std::size_t>(j)] *
                 std::complex<double>(std::cos(phase), -std::sin(phase));
          }
        q *= norm(normal);  // 2·area
        const double area = 0.5 * norm(normal);
        const double err = std::abs(q - exact_triangle(pa, pb, pc, w)) / area;
        // The model: E_line + E_ramp <= 2·eps relative to the area (measured: up to ~0.5 of it at
        // the cube's corners, ~0.01–0.1 inside), plus rounding of the phases (~1e-15 per wavelength).
        const double bound = 2 * eps + 4e-16 * (1 + 2 * kPi * size);
        worst_ratio = std::max(worst_ratio, err / (2 * eps));
        EXPECT_LE(err, bound) << "trial " << trial << " size " << size;
      }
    }
    std::printf("[          ] eps %.0e: worst error / (E_line + E_ramp bound) = %.3f\n", eps, worst_ratio);
  }
}

SpectrumOptions quick(double tol = 1e-12, int threads = 0) {
  SpectrumOptions o;
  o.tolerance = tol;
  o.threads = threads;
  o.fft_effort = nufft::FftEffort::kEstimate;  // tests: no FFTW_MEASURE planning time
  return o;
}

// Max |c − c_exact| / (V/L³) over ks.
double max_error(const CoefficientGrid& grid, const TriangleMesh& mesh, const ModelFrame& frame,
                 const std::vector<Wavenumber>& ks, double volume) {
  std::vector<std::uint32_t> all(mesh.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  const ExactTransform exact(mesh, all, frame.centre());
  const auto c = fourier_coefficients(exact, frame, ks);
  const double l = frame.period();
  const double scale = volume / (l * l * l);
  double worst = 0;
  for (std::size_t i = 0; i < ks.size(); ++i) worst = std::max(worst, std::abs(c[i] - grid.at(ks[i])) / scale);
  return worst;
}

std::vector<Wavenumber> all_wavenumbers(int K) {
  std::vector<Wavenumber> ks;
  for (int a = -K; a <= K; ++a)
    for (int b = -K; b <= K; ++b)
      for (int c = -K; c <= K; ++c) ks.push_back({a, b, c});
  return ks;
}

std::vector<Wavenumber> sampled_wavenumbers(int K, int count, int low, std::uint64_t seed) {
  std::vector<Wavenumber> ks;
  for (int a = -low; a <= low; ++a)
    for (int b = -low; b <= low; ++b)
      for (int c = -low; c <= low; ++c) ks.push_back({a, b, c});
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> u(-K, K);
  for (int i = 0; i < count; ++i) ks.push_back({u(rng), u(rng), u(rng)});
  ks.push_back({K, K, K});
  ks.push_back({-K, K, 0});
  return ks;
}

TEST(SpectrumEngine, UnitCubeMatchesTheClosedForm) {
  // A box away from the origin, frame around it: c_k = Π_i sinc-products with the frame phase.
  const Vec3 lo{0.25, -1.5, 2}, hi{1.25, -0.5, 3};
  const TriangleMesh box = test::make_box(lo, hi);
  auto frame = ModelFrame::around(bounding_box(box));
  ASSERT_TRUE(frame);
  const int K = 10;
  SpectrumStats stats;
  auto grid = SpectrumEngine(quick()).coefficients(box, *frame, K, &stats);
  ASSERT_TRUE(grid) << grid.error().message;
  const double l = frame->period();
  const Vec3 c = frame->centre();
  auto segment = [&](double a, double b, int k) {
    // ∫_a^b e^{−2πi k (x − c)/L} dx
    const double w = k / l, len = b - a, mid = 0.5 * (a + b);
    const double arg = kPi * w * len;
    const double sinc = arg == 0 ? 1.0 : std::sin(arg) / arg;
    return len * sinc * std::polar(1.0, -2 * kPi * w * mid);
  };
  double worst = 0;
  for (const Wavenumber& k : all_wavenumbers(K)) {
    const std::complex<double> expected = segment(lo.x - c.x, hi.x - c.x, k[0]) * segment(lo.y - c.y, hi.y - c.y, k[1]) *
                                          segment(lo.z - c.z, hi.z - c.z, k[2]) / (l * l * l);
    worst = std::max(worst, std::abs(grid->at(k) - expected) * l * l * l);
  }
  std::printf("[          ] unit cube K=%d: max |ΔF|/V = %.2e (w=%d, M=%zu)\n", K, worst, stats.width, stats.points);
  EXPECT_LE(worst, 1e-12);
  EXPECT_NEAR(grid->at({0, 0, 0}).real() * l * l * l, 1.0, 1e-15);
}

TEST(SpectrumEngine, ReferenceSolidsMatchTheExactEngineOnEveryCoefficient) {
  for (const char* name : {"tetrahedron.off", "rotated-box.off", "icosphere2.off", "torus-32x16.off", "polycube-t.off"}) {
    auto mesh = read_mesh(test::data_dir() / "reference" / name);
    ASSERT_TRUE(mesh) << mesh.error().message;
    auto frame = ModelFrame::around(bounding_box(*mesh));
    ASSERT_TRUE(frame);
    const int K = 8;
    SpectrumStats stats;
    auto grid = SpectrumEngine(quick()).coefficients(*mesh, *frame, K, &stats);
    ASSERT_TRUE(grid) << grid.error().message;
    const double err = max_error(*grid, *mesh, *frame, all_wavenumbers(K), std::abs(stats.volume));
    std::printf("[          ] %-16s T=%5zu K=%d all %d coefficients: max |ΔF|/V = %.2e (w=%d M=%zu low band %zu)\n", name,
                mesh->triangles.size(), K, (2 * K + 1) * (2 * K + 1) * (2 * K + 1), err, stats.width, stats.points,
                stats.low_band_modes);
    EXPECT_LE(err, 1e-12) << name;
  }
}

// ErrorSum::kPlanes: few planes (a box's six faces) keep the worst case; many small planes (a
// scan) add with independent phases, so the bounds scale with a smaller area, never a larger one;
// and the looser budget still meets the tolerance on every coefficient.
TEST(SpectrumEngine, PlaneErrorSumKeepsTheWorstCaseForFewPlanes) {
  for (const char* name : {"rotated-box.off", "icosphere2.off", "knight-1k.ply"}) {
    auto mesh = read_mesh(test::data_dir() / "reference" / name);
    ASSERT_TRUE(mesh) << mesh.error().message;
    auto frame = ModelFrame::around(bounding_box(*mesh));
    ASSERT_TRUE(frame);
    SpectrumOptions aligned = quick();
    aligned.error_sum = ErrorSum::kAligned;
    SpectrumStats a, p;
    auto worst = SpectrumEngine(aligned).coefficients(*mesh, *frame, 8, &a);
    auto planes = SpectrumEngine(quick()).coefficients(*mesh, *frame, 8, &p);
    ASSERT_TRUE(worst && planes);
    EXPECT_EQ(a.error_area, a.area) << name;
    EXPECT_LE(p.error_area, p.area) << name;
    EXPECT_LE(p.points, a.points) << name;
    const double err = max_error(*planes, *mesh, *frame, all_wavenumbers(8), std::abs(p.volume));
    std::printf("[          ] %-16s %zu planes, S/S_err = %.2f, points %zu vs %zu aligned, max |ΔF|/V = %.2e\n", name,
                p.plane_groups, p.area / p.error_area, p.points, a.points, err);
    EXPECT_LE(err, 1e-12) << name;
    if (std::string(name) == "rotated-box.off") {
      EXPECT_EQ(p.plane_groups, 6u);
      EXPECT_NEAR(p.error_area, p.area, 1e-12 * p.area) << "six faces can all come into phase";
    }
    if (std::string(name) == "knight-1k.ply") {
      EXPECT_GT(p.area / p.error_area, 2) << "a thousand small planes";
    }
  }
}

TEST(SpectrumEngine, KnightMatchesTheExactEngineAtK16) {
  auto mesh = read_mesh(test::data_dir() / "reference" / "knight-1k.ply");
  ASSERT_TRUE(mesh) << mesh.error().message;
  auto frame = ModelFrame::around(bounding_box(*mesh));
  ASSERT_TRUE(frame);
  const int K = 16;
  SpectrumStats stats;
  auto grid = SpectrumEngine(quick()).coefficients(*mesh, *frame, K, &stats);
  ASSERT_TRUE(grid) << grid.error().message;
  const double err = max_error(*grid, *mesh, *frame, sampled_wavenumbers(K, 400, 3, 2), std::abs(stats.volume));
  std::printf("[          ] knight-1k K=%d (low band + 400 sampled): max |ΔF|/V = %.2e, predicted bound %.2e\n", K, err,
              stats.predicted_error);
  EXPECT_LE(err, 1e-12);
  EXPECT_LE(err, stats.predicted_error);
}

TEST(SpectrumEngine, LooserToleranceIsCheaperAndStillMet) {
  auto mesh = read_mesh(test::data_dir() / "reference" / "icosphere2.off");
  ASSERT_TRUE(mesh);
  auto frame = ModelFrame::around(bounding_box(*mesh));
  ASSERT_TRUE(frame);
  const int K = 12;
  std::size_t last_points = std::numeric_limits<std::size_t>::max();
  for (double tol : {1e-13, 1e-10, 1e-7, 1e-4}) {
    SpectrumStats stats;
    auto grid = SpectrumEngine(quick(tol)).coefficients(*mesh, *frame, K, &stats);
    ASSERT_TRUE(grid);
    const double err = max_error(*grid, *mesh, *frame, sampled_wavenumbers(K, 300, 2, 3), std::abs(stats.volume));
    std::printf("[          ] tol %.0e: max |ΔF|/V = %.2e, w=%d, M=%zu\n", tol, err, stats.width, stats.points);
    EXPECT_LE(err, tol);
    EXPECT_LE(stats.points, last_points);
    last_points = stats.points;
  }
}

TEST(SpectrumEngine, SymmetryVolumeThreadsAndFrames) {
  auto mesh = read_mesh(test::data_dir() / "reference" / "torus-32x16.off");
  ASSERT_TRUE(mesh);
  auto frame = ModelFrame::around(bounding_box(*mesh));
  ASSERT_TRUE(frame);
  const int K = 9;
  SpectrumStats stats;
  auto one = SpectrumEngine(quick(1e-12, 1)).coefficients(*mesh, *frame, K, &stats);
  auto two = SpectrumEngine(quick(1e-12, 2)).coefficients(*mesh, *frame, K);
  ASSERT_TRUE(one);
  ASSERT_TRUE(two);
  const double l = frame->period();
  EXPECT_NEAR(one->at({0, 0, 0}).real(), stats.volume / (l * l * l), 1e-17);
  for (const Wavenumber& k : all_wavenumbers(K)) {
    const Wavenumber m{-k[0], -k[1], -k[2]};
    EXPECT_NEAR(std::abs(one->at(m) - std::conj(one->at(k))), 0, 1e-15 * stats.volume / (l * l * l));
    // Different spreading modes sum in different orders: rounding-level differences only.
    EXPECT_NEAR(std::abs(one->at(k) - two->at(k)), 0, 1e-13 * stats.volume / (l * l * l));
  }
  // A frame not centred on the solid (and a solid partly outside the period cube) still gives
  // F(k/L)·e^{2πik·c/L}/L³: the transform wraps periodically, phases included.
  auto shifted = ModelFrame::from(frame->centre() + Vec3{0.3 * l, -0.2 * l, 0.1}, l);
  ASSERT_TRUE(shifted);
  auto grid = SpectrumEngine(quick()).coefficients(*mesh, *shifted, K, &stats);
  ASSERT_TRUE(grid);
  EXPECT_LE(max_error(*grid, *mesh, *shifted, sampled_wavenumbers(K, 200, 2, 4), std::abs(stats.volume)), 1e-12);
}

TEST(SpectrumEngine, RejectsBadInput) {
  const TriangleMesh box = test::make_box({0, 0, 0}, {1, 1, 1});
  auto frame = ModelFrame::around(bounding_box(box));
  ASSERT_TRUE(frame);
  const SpectrumEngine engine(quick());
  EXPECT_FALSE(engine.coefficients(box, *frame, -1));
  EXPECT_FALSE(engine.coefficients(box, *frame, SpectrumEngine::kMaxBand + 1));
  EXPECT_FALSE(engine.coefficients(TriangleMesh{}, *frame, 4));
  TriangleMesh bad = box;
  bad.triangles[0][1] = 99;
  EXPECT_FALSE(engine.coefficients(bad, *frame, 4));
  SpectrumOptions negative = quick(-1);
  EXPECT_FALSE(SpectrumEngine(negative).coefficients(box, *frame, 4));
  SpectrumOptions tiny = quick();
  tiny.max_memory_bytes = 1024;
  auto limited = SpectrumEngine(tiny).coefficients(box, *frame, 8);
  ASSERT_FALSE(limited);
  EXPECT_EQ(limited.error().code, ErrorCode::kLimit);
  // K = 0: just the volume.
  auto zero = engine.coefficients(box, *frame, 0);
  ASSERT_TRUE(zero);
  ASSERT_EQ(zero->values.size(), 1u);
  const double l = frame->period();
  EXPECT_NEAR(zero->values[0].real(), 1 / (l * l * l), 1e-17);
}

TEST(SpectrumEngine, PartsInTheWholeFrameSumToTheWhole) {
  // chihat-fill's split: contiguous thirds of the knight's triangles (open surfaces), each in the
  // whole knight's frame with a third of its volume as reference; their sum must be the knight's
  // spectrum within the tolerance, the low band and k = 0 included.
  auto mesh = read_mesh(test::data_dir() / "reference" / "knight-1k.ply");
  ASSERT_TRUE(mesh) << mesh.error().message;
  auto frame = ModelFrame::around(bounding_box(*mesh));
  ASSERT_TRUE(frame);
  const int K = 16, parts = 3;
  SpectrumStats whole_stats;
  ASSERT_TRUE(SpectrumEngine(quick()).coefficients(*mesh, *frame, 0, &whole_stats));
  const double volume = std::abs(whole_stats.volume);
  SpectrumOptions options = quick();
  options.reference_volume = volume / parts;
  const SpectrumEngine engine(options);
  CoefficientGrid sum;
  const std::size_t T = mesh->triangles.size();
  for (int p = 0; p < parts; ++p) {
    TriangleMesh part;
    part.vertices = mesh->vertices;
    part.triangles.assign(mesh->triangles.begin() + static_cast<std::ptrdiff_t>(T * p / parts),
                          mesh->triangles.begin() + static_cast<std::ptrdiff_t>(T * (p + 1) / parts));
    SpectrumStats stats;
    auto grid = engine.coefficients(part, *frame, K, &stats);
    ASSERT_TRUE(grid) << grid.error().message;
    EXPECT_FALSE(stats.low_band_exact) << "part " << p << ": the fan's share is not the surface form's";
    if (p == 0) {
      sum = std::move(*grid);
    } else {
      for (std::size_t i = 0; i < sum.values.size(); ++i) sum.values[i] += grid->values[i];
    }
  }
  const double err = max_error(sum, *mesh, *frame, sampled_wavenumbers(K, 400, 3, 5), volume);
  std::printf("[          ] knight-1k in %d parts, K=%d: max |ΔF|/V of the sum = %.2e\n", parts, K, err);
  EXPECT_LE(err, 1e-12);
  const double l = frame->period();
  EXPECT_NEAR(sum.at({0, 0, 0}).real(), whole_stats.volume / (l * l * l), 1e-15 * volume / (l * l * l));
}

TEST(SpectrumEngine, ZeroVolumePartNeedsAReferenceVolume) {
  // A square through the frame centre: its fan from the centre is flat, so it bounds no volume.
  TriangleMesh square;
  square.vertices = {{-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}};
  square.triangles = {{0, 1, 2}, {0, 2, 3}};
  auto frame = ModelFrame::from({0, 0, 0}, 4);
  ASSERT_TRUE(frame);
  auto refused = SpectrumEngine(quick()).coefficients(square, *frame, 4);
  ASSERT_FALSE(refused);
  EXPECT_EQ(refused.error().code, ErrorCode::kInvalidMesh);
  SpectrumOptions options = quick();
  options.reference_volume = 1;
  auto share = SpectrumEngine(options).coefficients(square, *frame, 4);
  ASSERT_TRUE(share) << share.error().message;
  EXPECT_EQ(share->at({0, 0, 0}), std::complex<double>(0));
  options.reference_volume = -1;
  EXPECT_FALSE(SpectrumEngine(options).coefficients(square, *frame, 4));
}

TEST(SpectrumEngine, CostModelPrefersTheExactEngineForFewCoefficients) {
  auto mesh = read_mesh(test::data_dir() / "reference" / "knight-1k.ply");
  ASSERT_TRUE(mesh);
  auto frame = ModelFrame::around(bounding_box(*mesh));
  ASSERT_TRUE(frame);
  const SpectrumEngine engine(quick());
  EXPECT_FALSE(engine.prefer_spectrum(*mesh, *frame, 32, 10, 2));
  EXPECT_TRUE(engine.prefer_spectrum(*mesh, *frame, 32, 65 * 65 * 65, 2));
  EXPECT_GT(SpectrumEngine::estimated_exact_seconds(1000, 1000, 1), 0);
}

}  // namespace
}  // namespace chihat
