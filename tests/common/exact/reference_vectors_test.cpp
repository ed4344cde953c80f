// The reference values of ../shared/reference (50-digit independent implementation, copied to
// tests/data/reference): |F - F_ref| <= 1e-13·V on every file, singular frequencies included.
#include <gtest/gtest.h>

#include <cstdio>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

class ReferenceVectors : public ::testing::TestWithParam<std::string> {};

TEST_P(ReferenceVectors, WithinOneEMinus13OfTheVolume) {
  const auto dir = test::data_dir() / "reference";
  const test::ReferenceVector ref = test::read_reference(dir / (GetParam() + ".txt"));
  ASSERT_FALSE(ref.w.empty());
  std::filesystem::path mesh_path = dir / (GetParam() + ".off");
  if (!std::filesystem::exists(mesh_path)) mesh_path = dir / (GetParam() + ".ply");
  auto solid = load_solid(mesh_path);
  ASSERT_TRUE(solid) << solid.error().message;
  EXPECT_NEAR(solid->report.volume, ref.volume, 1e-14 * ref.volume);

  const ExactTransform f(solid->mesh);
  const auto values = f.evaluate(ref.w);
  double worst = 0;
  std::size_t worst_index = 0;
  for (std::size_t i = 0; i < ref.w.size(); ++i) {
    const double e = std::abs(values[i] - ref.f[i]) / ref.volume;
    if (e > worst) worst = e, worst_index = i;
    EXPECT_LE(e, 1e-13) << GetParam() << " w = " << ref.w[i].x << " " << ref.w[i].y << " " << ref.w[i].z;
  }
  std::printf("[ reference ] %-16s %3zu frequencies, max |F - F_ref|/V = %.2e (at line %zu)\n",
              GetParam().c_str(), ref.w.size(), worst, worst_index + 2);
  RecordProperty("max_relative_error", std::to_string(worst));
}

INSTANTIATE_TEST_SUITE_P(All, ReferenceVectors,
                         ::testing::Values("unit-cube", "rotated-box", "tetrahedron", "icosphere2", "torus-32x16",
                                           "polycube-t", "knight-1k", "plate-holes-1k", "spot-6k"),
                         [](const auto& param_info) {
                           std::string name = param_info.param;
                           for (char& c : name) if (c == '-') c = '_';
                           return name;
                         });

}  // namespace
}  // namespace chihat
