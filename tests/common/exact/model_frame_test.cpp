// The model frame: Fourier-series coefficients c_k = F(k/L) exp(2πi k·c/L) / L³.
#include "chihat/exact/model_frame.hpp"

#include <gtest/gtest.h>

#include <numbers>
#include <numeric>

#include "support/test_support.hpp"

namespace chihat {
namespace {

TEST(ModelFrame, PeriodAndCentre) {
  auto frame = ModelFrame::around({{0, 0, 0}, {2, 1, 4}});
  ASSERT_TRUE(frame);
  EXPECT_DOUBLE_EQ(frame->period(), 4 * 1.25);
  EXPECT_EQ(frame->centre(), (Vec3{1, 0.5, 2}));
  EXPECT_FALSE(ModelFrame::around({{0, 0, 0}, {0, 0, 0}}));
  EXPECT_FALSE(ModelFrame::around({{0, 0, 0}, {1, 1, 1}}, -1));
  EXPECT_FALSE(ModelFrame::from({0, 0, 0}, 0));
}

TEST(ModelFrame, CoefficientsAreTheFormulaOfTheDocs) {
  const TriangleMesh box = test::make_box({3, -1, 0.5}, {4, 1, 1.5});
  auto frame = ModelFrame::around(bounding_box(box));
  ASSERT_TRUE(frame);
  const ExactTransform centred(box);  // apex = exact centre = frame centre
  std::vector<std::uint32_t> all(box.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  const ExactTransform elsewhere(box, all, {0, 0, 0});
  std::vector<Wavenumber> ks;
  for (int a = -3; a <= 3; ++a)
    for (int b = -2; b <= 2; ++b) ks.push_back({a, b, a - b});
  const auto c1 = fourier_coefficients(centred, *frame, ks);
  const auto c2 = fourier_coefficients(elsewhere, *frame, ks);
  const double l = frame->period();
  for (std::size_t i = 0; i < ks.size(); ++i) {
    const Vec3 w = frame->frequency(ks[i]);
    const std::complex<double> expected =
        centred(w) * std::exp(std::complex<double>(0, 2 * std::numbers::pi * dot(w, frame->centre()))) / (l * l * l);
    EXPECT_LT(std::abs(c1[i] - expected), 1e-15);
    EXPECT_LT(std::abs(c2[i] - c1[i]), 1e-15);
  }
  // c_0 is the volume fraction of the period cube.
  EXPECT_NEAR(c1[ks.size() / 2].real(), 2.0 / (l * l * l), 1e-16);
}

TEST(ModelFrame, SeriesReproducesTheIndicator) {
  // Partial sums of the series converge to 1 inside and 0 outside (away from the surface).
  const TriangleMesh box = test::make_box({-0.5, -0.5, -0.5}, {0.5, 0.5, 0.5});
  auto frame = ModelFrame::around(bounding_box(box));
  ASSERT_TRUE(frame);
  std::vector<Wavenumber> ks;
  const int kmax = 24;
  for (int a = -kmax; a <= kmax; ++a)
    for (int b = -kmax; b <= kmax; ++b)
      for (int c = -kmax; c <= kmax; ++c) ks.push_back({a, b, c});
  const auto coeff = fourier_coefficients(ExactTransform(box), *frame, ks);
  auto series = [&](Vec3 x) {
    std::complex<double> s = 0;
    for (std::size_t i = 0; i < ks.size(); ++i) {
      const double phase = 2 * std::numbers::pi * (ks[i][0] * x.x + ks[i][1] * x.y + ks[i][2] * x.z) / frame->period();
      s += coeff[i] * std::exp(std::complex<double>(0, phase));
    }
    return s.real();
  };
  EXPECT_NEAR(series({0, 0, 0}), 1.0, 0.02);
  EXPECT_NEAR(series({0.2, -0.1, 0.15}), 1.0, 0.05);
  EXPECT_NEAR(series({0.6, 0.0, 0.0}), 0.0, 0.05);
}

}  // namespace
}  // namespace chihat
