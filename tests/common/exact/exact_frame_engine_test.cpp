// The vectorised surface-form engine against the fan (ExactTransform) in the model frame.
#include "chihat/exact/exact_frame_engine.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <random>
#include <stdexcept>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

double max_error_over_volume(const TriangleMesh& mesh, int max_band) {
  auto frame = ModelFrame::around(bounding_box(mesh));
  EXPECT_TRUE(frame);
  std::vector<Wavenumber> ks;
  for (int b = 0; b <= max_band; ++b) {
    const auto band = band_wavenumbers(b);
    ks.insert(ks.end(), band.begin(), band.end());
  }
  // A few wavenumbers at the table's edge (|k_a| = max_band + 1) and negative components.
  ks.push_back({-(max_band + 1), 0, 0});
  ks.push_back({3, -(max_band + 1), -2});
  const ExactTransform fan(mesh);
  const auto expected = fourier_coefficients(fan, *frame, ks);
  const ExactFrameEngine engine(mesh, *frame, max_band);
  const auto got = engine.coefficients(ks);
  const double l3 = frame->period() * frame->period() * frame->period();
  double worst = 0;
  for (std::size_t i = 0; i < ks.size(); ++i) worst = std::max(worst, std::abs(got[i] - expected[i]) * l3);
  return worst / fan.volume();
}

TEST(ExactFrameEngine, MatchesTheFanOnReferenceSolids) {
  std::printf("[ frame engine ] kernels: %s\n", ExactFrameEngine::kernel_isa());
  for (const char* name : {"unit-cube.off", "rotated-box.off", "tetrahedron.off", "icosphere2.off",
                           "torus-32x16.off", "polycube-t.off", "knight-1k.ply", "plate-holes-1k.ply"}) {
    auto solid = load_solid(test::data_dir() / "reference" / name);
    ASSERT_TRUE(solid) << solid.error().message;
    const double e = max_error_over_volume(solid->mesh, 10);
    std::printf("[ frame engine ] %-20s bands 0..10: max |c - c_fan|·L³/V = %.2e\n", name, e);
    EXPECT_LT(e, 1e-13) << name;
  }
}

// The surface form at the smallest wavenumbers (which coefficients() sends to the fan) loses a
// few digits to cancellation, and stays far inside the spectrum engine's tolerances.
TEST(ExactFrameEngine, SurfaceFormAtTheSmallestWavenumbersStaysCloseToTheFan) {
  std::vector<Wavenumber> ks;
  for (int b = 1; b <= 2; ++b) {
    const auto band = band_wavenumbers(b);
    ks.insert(ks.end(), band.begin(), band.end());
  }
  for (const char* name : {"unit-cube.off", "tetrahedron.off", "icosphere2.off", "torus-32x16.off", "polycube-t.off",
                           "knight-1k.ply", "spot-6k.ply", "plate-holes-1k.ply"}) {
    auto solid = load_solid(test::data_dir() / "reference" / name);
    ASSERT_TRUE(solid) << solid.error().message;
    auto frame = ModelFrame::around(bounding_box(solid->mesh));
    ASSERT_TRUE(frame);
    const ExactTransform fan(solid->mesh);
    const auto expected = fourier_coefficients(fan, *frame, ks);
    const ExactFrameEngine engine(solid->mesh, *frame, 2);
    const auto got = engine.surface_form_coefficients(ks);
    const double l3 = frame->period() * frame->period() * frame->period();
    double worst = 0;
    for (std::size_t i = 0; i < ks.size(); ++i) worst = std::max(worst, std::abs(got[i] - expected[i]) * l3 / fan.volume());
    std::printf("[ frame engine ] %-20s surface form, bands 1..2: max |c - c_fan|·L³/V = %.2e\n", name, worst);
    EXPECT_LT(worst, 1e-13) << name;
  }
  const ExactFrameEngine engine(load_solid(test::data_dir() / "reference" / "tetrahedron.off")->mesh,
                                *ModelFrame::around({{0, 0, 0}, {1, 1, 1}}), 2);
  const Wavenumber zero[1] = {{0, 0, 0}};
  EXPECT_THROW(engine.surface_form_coefficients(zero), std::invalid_argument);
}

// Bands 16-64 put coarse meshes' triangles on all three paths (series, divided difference, mixed
// blocks); ~300 wavenumbers spread over each shell are checked against the fan.
TEST(ExactFrameEngine, HighBandsMatchTheFanOnEveryPath) {
  for (const char* name : {"knight-1k.ply", "plate-holes-1k.ply", "torus-32x16.off"}) {
    auto solid = load_solid(test::data_dir() / "reference" / name);
    ASSERT_TRUE(solid) << solid.error().message;
    auto frame = ModelFrame::around(bounding_box(solid->mesh));
    ASSERT_TRUE(frame);
    const ExactTransform fan(solid->mesh);
    const ExactFrameEngine engine(solid->mesh, *frame, 64);
    const double l3 = frame->period() * frame->period() * frame->period();
    for (int band : {16, 33, 64}) {
      std::vector<Wavenumber> ks;
      const auto shell = band_wavenumbers(band);
      for (std::size_t i = 0; i < shell.size(); i += shell.size() / 150) {
        ks.push_back(shell[i]);
        ks.push_back({-shell[i][0], shell[i][2], -shell[i][1]});  // other octants and orders
      }
      const auto expected = fourier_coefficients(fan, *frame, ks);
      const auto got = engine.coefficients(ks);
      double worst = 0;
      for (std::size_t i = 0; i < ks.size(); ++i) worst = std::max(worst, std::abs(got[i] - expected[i]) * l3);
      std::printf("[ frame engine ] %-20s band %2d (%zu wavenumbers): max |c - c_fan|·L³/V = %.2e\n", name, band,
                  ks.size(), worst / fan.volume());
      EXPECT_LT(worst / fan.volume(), 1e-13) << name << " band " << band;
    }
  }
}

// Blocks are runs of the engine's own triangle order: a mesh whose file order is spatially random
// (a shuffled STL, say) gets the same accuracy as a coherent one.
TEST(ExactFrameEngine, TriangleOrderDoesNotMatter) {
  auto solid = load_solid(test::data_dir() / "reference" / "spot-6k.ply");
  ASSERT_TRUE(solid) << solid.error().message;
  TriangleMesh shuffled = solid->mesh;
  std::mt19937_64 rng(3);
  std::shuffle(shuffled.triangles.begin(), shuffled.triangles.end(), rng);
  auto frame = ModelFrame::around(bounding_box(shuffled));
  ASSERT_TRUE(frame);
  const ExactTransform fan(shuffled);
  const ExactFrameEngine in_order(solid->mesh, *frame, 64), engine(shuffled, *frame, 64);
  const double l3 = frame->period() * frame->period() * frame->period();
  std::vector<Wavenumber> ks;
  for (int band : {2, 5, 40, 64}) {
    const auto shell = band_wavenumbers(band);
    for (std::size_t i = 0; i < shell.size(); i += std::max<std::size_t>(1, shell.size() / 40)) ks.push_back(shell[i]);
  }
  const auto expected = fourier_coefficients(fan, *frame, ks);
  const auto got = engine.coefficients(ks), got_in_order = in_order.coefficients(ks);
  double worst = 0, worst_in_order = 0;
  for (std::size_t i = 0; i < ks.size(); ++i) {
    worst = std::max(worst, std::abs(got[i] - expected[i]) * l3);
    worst_in_order = std::max(worst_in_order, std::abs(got_in_order[i] - expected[i]) * l3);
  }
  std::printf("[ frame engine ] spot-6k shuffled: max |c - c_fan|·L³/V = %.2e (file order: %.2e)\n",
              worst / fan.volume(), worst_in_order / fan.volume());
  EXPECT_LT(worst / fan.volume(), 1e-14);
  EXPECT_LT(worst / fan.volume(), 4 * worst_in_order / fan.volume() + 1e-15);
}

TEST(ExactFrameEngine, AxisAlignedBoxesAtEveryGridFrequency) {
  // Every axis and grid frequency of an axis-aligned box is a "singular" configuration.
  for (const TriangleMesh& m : {test::make_box({0, 0, 0}, {1, 1, 1}), test::make_box({-3, 2, 5}, {4, 2.5, 5.25}),
                                 test::subdivide4(test::make_box({0, 0, 0}, {1, 2, 3}))}) {
    EXPECT_LT(max_error_over_volume(m, 12), 1e-13);
  }
}

TEST(ExactFrameEngine, ThreadsGiveTheSameValues) {
  const TriangleMesh m = test::subdivide4(test::make_box({0, 0, 0}, {1, 2, 3}));
  auto frame = ModelFrame::around(bounding_box(m));
  ASSERT_TRUE(frame);
  const ExactFrameEngine engine(m, *frame, 6);
  const auto ks = band_wavenumbers(6);
  const auto one = engine.coefficients(ks, {.threads = 1});
  const auto all = engine.coefficients(ks, {.threads = 0});
  for (std::size_t i = 0; i < ks.size(); ++i) EXPECT_EQ(one[i], all[i]);
  const std::vector<Wavenumber> beyond = {{8, 0, 0}};
  EXPECT_THROW((void)engine.coefficients(beyond), std::out_of_range);
}

}  // namespace
}  // namespace chihat
