// Geometric texture transfer: the coefficient combination, and what it does to the solid.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/recon/transfer.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

using test::bands_of;
using test::reference_mesh;

ReconstructOptions small_grid(int band) {
  ReconstructOptions o;
  o.band = band;
  o.window = Window::kNone;
  o.grid = 24;
  return o;
}

TEST(Transfer, BandsCombineLinearly) {
  const ModelBands target = bands_of(test::make_box({0, 0, 0}, {1, 1, 1}), 6);
  const ModelBands source = bands_of(reference_mesh("tetrahedron.off"), 7);
  auto r = transfer_bands(target, source, 3, 6, 0.25);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r->frame.centre(), target.frame.centre());
  EXPECT_EQ(r->frame.period(), target.frame.period());
  ASSERT_EQ(r->max_band(), 6);
  for (int b = 0; b <= 6; ++b) {
    for (std::size_t i = 0; i < band_size(b); ++i) {
      const auto expected = b < 3 ? target.bands[b][i] : target.bands[b][i] + 0.25 * source.bands[b][i];
      ASSERT_EQ(r->bands[b][i], expected) << b << " " << i;
    }
  }
  EXPECT_FALSE(transfer_bands(target, source, 4, 3, 1).ok());   // not a range
  EXPECT_FALSE(transfer_bands(target, source, 3, 7, 1).ok());   // past the target's bands
  EXPECT_FALSE(transfer_bands(target, source, -1, 3, 1).ok());
  EXPECT_FALSE(transfer_bands(target, source, 3, 6, std::nan("")).ok());
  EXPECT_EQ(*parse_placement("fit"), Placement::kFit);
  EXPECT_EQ(*parse_placement("as-given"), Placement::kAsGiven);
  EXPECT_FALSE(parse_placement("stretch").ok());
}

TEST(Transfer, GainZeroIsTheTargetsOwnReconstruction) {
  const TriangleMesh target = reference_mesh("torus-32x16.off");
  const TriangleMesh source = reference_mesh("polycube-t.off");
  auto bands = transfer(source, target, {.from_band = 3, .to_band = 8, .gain = 0.0});
  ASSERT_TRUE(bands.ok()) << bands.error().message;
  auto mixed = reconstruct(*bands, small_grid(8));
  auto own = reconstruct(bands_of(target, 8), small_grid(8));
  ASSERT_TRUE(mixed.ok() && own.ok());
  EXPECT_EQ(mixed->mesh.vertices, own->mesh.vertices);
  EXPECT_EQ(mixed->mesh.triangles, own->mesh.triangles);
}

// The share of the energy in bands B0..B1, and the correlation with the source there, of the
// *result solid* (its reconstructed mesh transformed again) move from the target's toward the
// source's as the gain grows: the source's detail is really carried over.
TEST(Transfer, HighBandsMoveTowardTheSourceAsTheGainGrows) {
  const TriangleMesh target = reference_mesh("icosphere2.off");   // smooth: little high-band energy
  const TriangleMesh source = reference_mesh("knight-1k.ply");    // detailed
  const int b0 = 4, b1 = 8;
  const ModelBands source_bands = bands_of(source, b1);
  const ModelBands target_bands = bands_of(target, b1);
  auto share = [&](const ModelBands& m) { return band_energy(m, b0, b1) / band_energy(m, 0, b1); };
  const double source_share = share(source_bands), target_share = share(target_bands);
  std::vector<double> shares, correlations;
  for (const double gain : {0.0, 1.0, 2.0}) {
    auto bands = transfer_bands(target_bands, source_bands, b0, b1, gain);
    ASSERT_TRUE(bands.ok());
    auto r = reconstruct(*bands, small_grid(b1));
    ASSERT_TRUE(r.ok());
    auto solid = make_solid(r->mesh, "transfer");
    ASSERT_TRUE(solid.ok()) << solid.error().message;
    auto result = compute_bands(solid->mesh, target_bands.frame, b1);
    ASSERT_TRUE(result.ok());
    double dot = 0;
    for (int b = b0; b <= b1; ++b) {
      for (std::size_t i = 0; i < band_size(b); ++i) dot += std::real(result->bands[b][i] * std::conj(source_bands.bands[b][i]));
    }
    shares.push_back(share(*result));
    correlations.push_back(dot / std::sqrt(band_energy(*result, b0, b1) * band_energy(source_bands, b0, b1)));
    std::printf("  gain %.1f: high-band share %.4f (target %.4f, source %.4f), correlation with the source %.3f\n",
                gain, shares.back(), target_share, source_share, correlations.back());
  }
  EXPECT_NEAR(shares[0], target_share, 0.1 * target_share);  // gain 0: the target's own spectrum
  for (std::size_t i = 1; i < shares.size(); ++i) {
    EXPECT_GT(shares[i], shares[i - 1]);
    EXPECT_GT(correlations[i], correlations[i - 1]);
    EXPECT_LT(std::abs(shares[i] - source_share), std::abs(shares[i - 1] - source_share));
  }
}

TEST(Transfer, PlacementAsGivenNeedsTheSourceInsideTheTargetsCube) {
  const TriangleMesh target = test::make_box({0, 0, 0}, {1, 1, 1});
  const TriangleMesh inside = test::make_box({0.2, 0.2, 0.2}, {0.6, 0.6, 0.6});
  const TriangleMesh far = test::make_box({5, 0, 0}, {6, 1, 1});
  EXPECT_TRUE(transfer(inside, target, {.from_band = 1, .to_band = 3, .placement = Placement::kAsGiven}).ok());
  auto refused = transfer(far, target, {.from_band = 1, .to_band = 3, .placement = Placement::kAsGiven});
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("period cube"), std::string::npos);
  // Fit places any source: the far box becomes the target's own box, so the transfer with gain 1
  // doubles the target's coefficients from band 1 on.
  auto fit = transfer(far, target, {.from_band = 1, .to_band = 3, .gain = 1.0});
  ASSERT_TRUE(fit.ok());
  const ModelBands own = bands_of(target, 3);
  for (int b = 1; b <= 3; ++b) {
    for (std::size_t i = 0; i < band_size(b); ++i) {
      EXPECT_NEAR(std::abs(fit->bands[b][i] - 2.0 * own.bands[b][i]), 0, 1e-14);
    }
  }
}

}  // namespace
}  // namespace chihat
