// The type-1 NUFFT (nufft.hpp, nufft_plan.hpp): the kernel's fit and Fourier factors, the error
// model against direct sums, the plan's life cycle, the fine grid's sizes, pruned passes and pool.
#include "chihat/spectrum/nufft_plan.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "chihat/mesh/mesh_io.hpp"
#include "chihat/spectrum/nufft.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(NufftKernel, PolynomialFitAndFourierFactors) {
  for (int w : {4, 7, 10, 13, 16}) {
    const nufft::EsKernel kernel(w, nufft::es_beta(w, 2.0));
    // Inside the support the fit is at rounding level; in the two end cells the √ kink of φ at
    // |z| = 1 (height e^{−β}) limits it to ~0.1·e^{−β}, below the kernel's own error (and part
    // of the measured NUFFT error model).
    const double allowed = 4e-15 + 0.2 * nufft::predicted_error(w, 2.0);
    EXPECT_LT(kernel.fit_error(), allowed) << w;
    double out[nufft::kPad];
    for (double t : {0.0, 0.25, 0.5, 0.999}) {
      kernel.weights(t, out);
      for (int j = 0; j < nufft::kPad; ++j) {
        const double expected = j < w ? kernel.value((2 * (j + t) - w) / w) : 0.0;
        EXPECT_NEAR(out[j], expected, allowed) << "w=" << w << " j=" << j;
      }
    }
    // p(0) = w ∫_0^1 φ: check against a 1000-point midpoint sum (φ is smooth and ~e^{-β} at 1).
    const auto p = kernel.fourier_factors(64, 16);
    double mid = 0;
    for (int i = 0; i < 100000; ++i) mid += kernel.value((i + 0.5) / 100000);
    EXPECT_NEAR(p[0], w * mid / 100000, 1e-9 * p[0]);
    for (std::size_t k = 1; k < p.size(); ++k) EXPECT_LT(p[k], p[k - 1]);
  }
}

std::vector<std::complex<double>> direct_type1(const std::vector<Vec3>& x, const std::vector<std::array<double, 3>>& s,
                                               int c, int K) {
  const int N = 2 * K + 1;
  std::vector<std::complex<double>> out(static_cast<std::size_t>(N) * N * N);
  for (int kx = -K; kx <= K; ++kx)
    for (int ky = -K; ky <= K; ++ky)
      for (int kz = -K; kz <= K; ++kz) {
        std::complex<long double> a = 0;
        for (std::size_t j = 0; j < x.size(); ++j) {
          const long double ph = -(kx * static_cast<long double>(x[j].x) + ky * static_cast<long double>(x[j].y) +
                                   kz * static_cast<long double>(x[j].z));
          a += static_cast<long double>(s[j][static_cast<std::size_t>(c)]) * std::complex<long double>(std::cos(ph), std::sin(ph));
        }
        out[(static_cast<std::size_t>(kx + K) * N + static_cast<std::size_t>(ky + K)) * N + static_cast<std::size_t>(kz + K)] =
            std::complex<double>(a);
      }
  return out;
}

TEST(NufftAccuracy, ErrorModelHoldsAgainstDirectSums) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-kPi, kPi), us(-1.0, 1.0);
  const int K = 5, M = 400;
  std::vector<Vec3> x(M);
  std::vector<std::array<double, 3>> s(M);
  double l1[3] = {0, 0, 0};
  for (int j = 0; j < M; ++j) {
    // Points anywhere on the real line: the transform is 2π-periodic.
    x[static_cast<std::size_t>(j)] = {u(rng) + (j % 7) * 2 * kPi, u(rng), 3 * u(rng)};
    s[static_cast<std::size_t>(j)] = {us(rng), std::abs(us(rng)), us(rng)};
    for (int c = 0; c < 3; ++c) l1[c] += std::abs(s[static_cast<std::size_t>(j)][static_cast<std::size_t>(c)]);
  }
  std::vector<std::complex<double>> ref[3];
  for (int c = 0; c < 3; ++c) ref[c] = direct_type1(x, s, c, K);
  for (double sigma : {1.5, 2.0}) {
    for (int w : {5, 8, 11, 14}) {
      nufft::Type1Options options;
      options.sigma = sigma;
      options.tolerance = nufft::predicted_error(w, sigma);
      auto r = nufft::type1_real3(x, s, K, options);
      ASSERT_TRUE(r) << r.error().message;
      for (int c = 0; c < 3; ++c) {
        double e = 0;
        for (std::size_t i = 0; i < ref[c].size(); ++i) e = std::max(e, std::abs((*r)[i][static_cast<std::size_t>(c)] - ref[c][i]));
        EXPECT_LE(e, options.tolerance * l1[c]) << "sigma " << sigma << " w " << w << " component " << c;
      }
    }
  }
  EXPECT_FALSE(nufft::type1_real3(x, s, -1));
}

// ---- The plan's life cycle (nufft_plan.hpp).

std::vector<Vec3> random_points(std::mt19937_64& rng, int M) {
  std::uniform_real_distribution<double> u(-kPi, kPi);
  std::vector<Vec3> x(static_cast<std::size_t>(M));
  for (Vec3& p : x) p = {u(rng), 2 * u(rng), u(rng)};
  return x;
}
std::vector<std::array<double, 3>> random_strengths(std::mt19937_64& rng, int M) {
  std::vector<std::array<double, 3>> s;
  for (const Vec3& p : random_points(rng, M)) s.push_back({p.x / kPi, p.y / kPi, p.z / kPi});
  return s;
}

// Spreads explicit points through the interface the engine uses, into target.grids[0].
struct ListSource final : nufft::PointSource {
  std::vector<double> u;  // cells
  std::vector<std::array<double, 3>> s;
  void spread(const nufft::SpreadTarget& target) const override {
    nufft::PointWeights pw;
    for (std::size_t j = 0; j < s.size(); ++j) {
      nufft::point_weights(*target.kernel, target.n, &u[3 * j], pw);
      nufft::spread_point(target, target.grids[0], pw, s[j].data());
    }
  }
};

TEST(NufftPlan, MisuseIsAnError) {
  EXPECT_FALSE(nufft::Type1Plan::make({.K = -1}));
  EXPECT_FALSE(nufft::Type1Plan::make({.K = 4, .width = 17}));
  EXPECT_FALSE(nufft::Type1Plan::make({.K = 4, .tolerance = 0}));
  EXPECT_FALSE(nufft::Type1Plan::make({.K = 4, .sigma = 1.0}));
  EXPECT_FALSE(nufft::Type1Plan::make({.K = 20, .width = 8, .grid_size = 40}));  // n <= 2K
  EXPECT_FALSE(nufft::Type1Plan::make({.K = 4, .grids = {.count = 0}}));
  auto plan = nufft::Type1Plan::make({.K = 4, .tolerance = 1e-9});
  ASSERT_TRUE(plan) << plan.error().message;
  std::mt19937_64 rng(3);
  const auto x = random_points(rng, 20);
  const auto s = random_strengths(rng, 20);
  auto before = plan->execute(s);  // execute before set_points, either kind
  ASSERT_FALSE(before);
  EXPECT_EQ(before.error().code, ErrorCode::kInvalidArgument);
  EXPECT_FALSE(plan->execute());
  ASSERT_TRUE(plan->set_points(x));
  EXPECT_FALSE(plan->execute(std::span(s).first(19)));  // one strength short
  EXPECT_FALSE(plan->execute());                        // explicit points need strengths
  EXPECT_TRUE(plan->execute(s));
  const ListSource source{};
  ASSERT_TRUE(plan->set_points(source));
  EXPECT_FALSE(plan->execute(s));  // a source brings its own strengths
  EXPECT_TRUE(plan->execute());
}

TEST(NufftPlan, ReExecutingMatchesAFreshPlanBitForBit) {
  std::mt19937_64 rng(9);
  const int K = 6, M = 300;
  const auto x1 = random_points(rng, M), x2 = random_points(rng, M + 7);
  const auto s1 = random_strengths(rng, M), s2 = random_strengths(rng, M), s3 = random_strengths(rng, M + 7);
  auto plan = nufft::Type1Plan::make({.K = K, .tolerance = 1e-11});
  ASSERT_TRUE(plan);
  ASSERT_TRUE(plan->set_points(x1));
  ASSERT_TRUE(plan->execute(s1));
  auto again = plan->execute(s2);  // new strengths, same points
  ASSERT_TRUE(again);
  EXPECT_EQ(again->dense(), *nufft::type1_real3(x1, s2, K, {.tolerance = 1e-11}));
  ASSERT_TRUE(plan->set_points(x2));  // new points
  auto moved = plan->execute(s3);
  ASSERT_TRUE(moved);
  const auto fresh = *nufft::type1_real3(x2, s3, K, {.tolerance = 1e-11});
  EXPECT_EQ(moved->dense(), fresh);
  EXPECT_EQ((*moved)(1, -2, 3, -K), fresh[(static_cast<std::size_t>(K - 2) * 13 + 3 + K) * 13][1]);
  // The same points as a PointSource, and spread over three private grids (summed: rounding).
  ListSource source;
  const double cells_per_radian = plan->n() / (2 * kPi);  // as set_points scales
  for (const Vec3& p : x2)
    for (double c : {p.x, p.y, p.z}) source.u.push_back(c * cells_per_radian);
  source.s = s3;
  ASSERT_TRUE(plan->set_points(source));
  EXPECT_EQ(plan->execute()->dense(), fresh);
  auto private_plan = nufft::Type1Plan::make({.K = K, .tolerance = 1e-11, .grids = {.count = 3}});
  ASSERT_TRUE(private_plan);
  EXPECT_EQ(private_plan->grid_bytes(), 3 * nufft::FineGrid::bytes_for(private_plan->n()));
  ASSERT_TRUE(private_plan->set_points(x2));
  for (int run = 0; run < 2; ++run) {  // the private grids come back for the second execute
    const auto split = private_plan->execute(s3)->dense();
    for (std::size_t i = 0; i < fresh.size(); ++i)
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(std::abs(split[i][c] - fresh[i][c]), 0, 1e-12) << i;
  }
}

TEST(NufftGrid, SizesAreSmoothAndEven) {
  for (int modes = 1; modes < 300; modes += 7) {
    const int n = nufft::fine_grid_size(modes, 2.0, 8);
    EXPECT_EQ(n % 2, 0);
    EXPECT_GE(n, 2 * modes);
    int r = n;
    for (int p : {2, 3, 5})
      while (r % p == 0) r /= p;
    EXPECT_EQ(r, 1) << n;
  }
}

TEST(NufftGrid, PrunedPassesMatchTheFullTransformOnTheWantedModes) {
  // Random data through the 3D r2c and through the pruned passes (max_mode = 10 of n = 48):
  // every mode with |k_i| <= 10 must agree to rounding; the others are not computed.
  const int n = 48, m = 10;
  auto full = nufft::FineGrid::create(n);
  auto pruned = nufft::FineGrid::create(n);
  ASSERT_TRUE(full && pruned);
  nufft::FftOptions fo{nufft::FftEffort::kEstimate, 1, {}, -1};
  nufft::FftOptions po{nufft::FftEffort::kEstimate, 1, {}, m};
  ASSERT_TRUE(full->prepare(fo));
  ASSERT_TRUE(pruned->prepare(po));
  full->zero();
  pruned->zero();
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int c = 0; c < 3; ++c)
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
          const std::size_t at = c * full->component_stride() + z * full->plane_stride() + y * full->row_stride() + x;
          full->data()[at] = pruned->data()[at] = u(rng);
        }
  ASSERT_TRUE(full->forward(fo));
  ASSERT_TRUE(pruned->forward(po));
  double worst = 0, scale = 0;
  for (int c = 0; c < 3; ++c)
    for (int kx = -m; kx <= m; ++kx)
      for (int ky = -m; ky <= m; ++ky)
        for (int kz = -m; kz <= m; ++kz) {
          worst = std::max(worst, std::abs(full->mode(c, kx, ky, kz) - pruned->mode(c, kx, ky, kz)));
          scale = std::max(scale, std::abs(full->mode(c, kx, ky, kz)));
        }
  EXPECT_GT(scale, 1.0);
  EXPECT_LE(worst, 1e-12 * scale);
}

TEST(NufftGrid, PooledGridsAreReusedAndEngineResultsDoNotDependOnIt) {
  nufft::FineGrid::release_pooled_grids();
  const double* first = nullptr;
  {
    auto g = nufft::FineGrid::create(40, true);
    ASSERT_TRUE(g);
    first = g->data();
  }
  {
    auto g = nufft::FineGrid::create(40, true);  // the released one comes back
    ASSERT_TRUE(g);
    EXPECT_EQ(g->data(), first);
  }
  nufft::FineGrid::release_pooled_grids();
  // A reused grid is zeroed again: two calls with the pool and one without agree exactly.
  auto mesh = read_mesh(test::data_dir() / "reference" / "torus-32x16.off");
  ASSERT_TRUE(mesh) << mesh.error().message;
  auto frame = ModelFrame::around(bounding_box(*mesh));
  ASSERT_TRUE(frame);
  SpectrumOptions pooled = {};
  pooled.fft_effort = nufft::FftEffort::kEstimate;
  pooled.threads = 1;
  SpectrumOptions fresh = pooled;
  fresh.keep_fine_grids = false;
  const SpectrumEngine a(pooled), b(fresh);
  auto g1 = a.coefficients(*mesh, *frame, 6);
  auto g2 = a.coefficients(*mesh, *frame, 6);
  auto g3 = b.coefficients(*mesh, *frame, 6);
  ASSERT_TRUE(g1 && g2 && g3);
  EXPECT_EQ(g1->values, g2->values);
  EXPECT_EQ(g1->values, g3->values);
  nufft::FineGrid::release_pooled_grids();
}

// ---- The engine.

}  // namespace
}  // namespace chihat
