// Selections through the frame engine: close_selection (selection.hpp) closes a selection with
// cone triangles from the frame centre, and the cache computes its bands with ExactFrameEngine.
// The values must be the fan of the selected triangles within 1e-12·V/L³ on real meshes and
// every selection kind, including selections whose boundary runs along creases and holes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <map>
#include <numeric>
#include <string_view>
#include <utility>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

// Net count of each undirected edge's directed copies: 0 everywhere for a closed chain.
std::map<std::pair<std::uint32_t, std::uint32_t>, int> net_edges(const TriangleMesh& m) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> net;
  for (const Triangle& t : m.triangles) {
    for (int j = 0; j < 3; ++j) {
      const std::uint32_t a = t[static_cast<std::size_t>(j)], b = t[static_cast<std::size_t>((j + 1) % 3)];
      net[{std::min(a, b), std::max(a, b)}] += a < b ? 1 : -1;
    }
  }
  return net;
}

TEST(CloseSelection, IsClosedAndKeepsOnlyTheUsedVertices) {
  const TriangleMesh cube = test::subdivide4(test::make_box({0, 0, 0}, {1, 1, 1}));
  const std::vector<std::uint32_t> picked = {0, 1, 2, 3, 7, 20, 21};
  const TriangleMesh closed = close_selection(cube, picked, {0.5, 0.5, 0.5});
  for (const auto& [edge, count] : net_edges(closed)) EXPECT_EQ(count, 0) << edge.first << "-" << edge.second;
  EXPECT_EQ(closed.vertices.back(), (Vec3{0.5, 0.5, 0.5}));
  EXPECT_LT(closed.vertices.size(), cube.vertices.size()) << "unused vertices dropped";
  for (std::size_t i = 0; i < picked.size(); ++i) {
    for (int j = 0; j < 3; ++j) {
      EXPECT_EQ(closed.vertices[closed.triangles[i][static_cast<std::size_t>(j)]],
                cube.vertices[cube.triangles[picked[i]][static_cast<std::size_t>(j)]]);
    }
  }
  // The whole closed solid has no boundary: nothing is added.
  std::vector<std::uint32_t> all(cube.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  EXPECT_EQ(close_selection(cube, all, {0.5, 0.5, 0.5}).triangles.size(), cube.triangles.size());
  EXPECT_TRUE(close_selection(cube, {}, {0, 0, 0}).triangles.empty());
}

// "samples/x.ply" or "reference/x.off": a mesh of the repository.
std::filesystem::path repository_mesh(std::string_view name) {
  return name.starts_with("samples/") ? test::data_dir() / ".." / ".." / name : test::data_dir() / name;
}

// The view of bob-11k that the wire snapshot streams: front-facing triangles only, so the
// boundary runs along the silhouette.
FrustumSelection bob_view() {
  return FrustumSelection{.eye = {3, 0, 0}, .direction = {-1, 0, 0}, .up = {0, 0, 1}, .fov_y_degrees = 30,
                          .aspect = 1.5, .near = 0.5, .far = 10, .front_facing_only = true};
}

// Bands 0..6 of selections of real meshes from the cache against the fan of the same triangles.
TEST(CloseSelection, CachedSelectionBandsAreTheFanOfTheirTriangles) {
  // Meshes in the repository (samples/, tests/data/reference/), so a clean clone runs it.
  const std::vector<std::pair<const char*, std::vector<Selection>>> cases = {
      {"reference/knight-1k.ply", {Selection::box({0, 0, 0}, {1, 0.5, 1}), Selection::range(0, 500)}},
      {"samples/plate-holes-1k.ply", {Selection::sphere({100, 150, 6}, 60), Selection::box({0, 0, 0}, {100, 150, 13})}},
      {"samples/spot-6k.ply", {Selection::range(300, 2900), Selection::sphere({0, 0, 0}, 0.4)}},
      {"samples/bob-11k.ply", {Selection::box({-9, -9, -9}, {0, 9, 9}), Selection::frustum(bob_view())}},
      {"reference/polycube-t.off", {Selection::range(0, 40), Selection::indices({1, 5, 9, 30, 31, 32, 50})}},
      {"reference/torus-32x16.off", {Selection::range(100, 700)}},
  };
  int checked = 0;
  for (const auto& [name, selections] : cases) {
    const auto path = repository_mesh(name);
    if (!std::filesystem::exists(path)) {
      ADD_FAILURE() << path << " missing";
      continue;
    }
    auto solid = load_solid(path);
    ASSERT_TRUE(solid.ok()) << solid.error().message;
    auto mesh = std::make_shared<const TriangleMesh>(solid->mesh);
    const ModelFrame frame = *ModelFrame::around(solid->report.bbox);
    const double l = frame.period();
    const double bound = 1e-12 * solid->report.volume / (l * l * l);
    for (const Selection& selection : selections) {
      auto source = make_model_source(mesh, frame, selection);
      ASSERT_TRUE(source.ok()) << source.error().message;
      if (!source->triangles) continue;  // picked everything: the whole model's path
      CoefficientCache cache(CacheOptions{});
      auto bands = cache.bands(*source, 0, 6);
      ASSERT_TRUE(bands.ok()) << bands.error().message;
      const ExactTransform fan(*mesh, *source->triangles, frame.centre());
      double worst = 0;
      for (int b = 0; b <= 6; ++b) {
        const auto ks = band_wavenumbers(b);
        const auto expected = fourier_coefficients(fan, frame, ks);
        for (std::size_t i = 0; i < ks.size(); ++i) {
          worst = std::max(worst, std::abs((*bands)[static_cast<std::size_t>(b)]->values[i] - expected[i]));
        }
      }
      EXPECT_LE(worst, bound) << name << " " << canonical_text(selection) << ": worst " << worst / (bound / 1e-12)
                              << "·V/L³";
      ++checked;
    }
  }
  EXPECT_GE(checked, 10);
}

// A viewer's next view: a box selection grown by ~10 % of its triangles, and one shrunk. Their
// bands are derived from the first view's (base + added − removed: "Incremental views" in
// coefficient_cache.hpp) and must be the fan of their own triangles within 1e-12·V/L³; a
// selection far from every recent one is computed directly.
TEST(CloseSelection, NearbySelectionsAreDerivedFromRecentOnes) {
  auto solid = load_solid(repository_mesh("samples/bob-11k.ply"));
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  auto mesh = std::make_shared<const TriangleMesh>(solid->mesh);
  const ModelFrame frame = *ModelFrame::around(solid->report.bbox);
  const BoundingBox box = solid->report.bbox;
  const double l = frame.period();
  const double bound = 1e-12 * solid->report.volume / (l * l * l);
  const auto at_x = [&](double fraction) {
    return Selection::box(box.min, {box.min.x + fraction * (box.max.x - box.min.x), box.max.y, box.max.z});
  };
  CoefficientCache cache(CacheOptions{});
  const auto source = [&](const Selection& s) {
    auto r = make_model_source(mesh, frame, s);
    EXPECT_TRUE(r.ok());
    return *r;
  };
  const ModelSource first = source(at_x(0.5));
  ASSERT_TRUE(cache.bands(first, 0, 6));
  EXPECT_EQ(cache.stats().derived_bands, 0u);
  std::uint64_t derived = 0;
  for (const double fraction : {0.55, 0.45}) {
    const ModelSource next = source(at_x(fraction));
    const double change = std::abs(static_cast<double>(next.triangles->size()) - static_cast<double>(first.triangles->size())) /
                          static_cast<double>(next.triangles->size());
    EXPECT_GT(change, 0.03) << fraction;
    EXPECT_LT(change, 0.3) << fraction;
    auto bands = cache.bands(next, 0, 6);
    ASSERT_TRUE(bands.ok());
    derived += 6;  // bands 1..6; band 0 is the volume, O(T) without any engine
    EXPECT_EQ(cache.stats().derived_bands, derived) << fraction;
    const ExactTransform fan(*mesh, *next.triangles, frame.centre());
    for (int b = 0; b <= 6; ++b) {
      const auto ks = band_wavenumbers(b);
      const auto expected = fourier_coefficients(fan, frame, ks);
      for (std::size_t i = 0; i < ks.size(); ++i) {
        ASSERT_LE(std::abs((*bands)[static_cast<std::size_t>(b)]->values[i] - expected[i]), bound) << fraction << " " << b;
      }
    }
  }
  // The right half shares nothing with the left ones: computed directly.
  const ModelSource far = source(Selection::box({box.min.x + 0.6 * (box.max.x - box.min.x), box.min.y, box.min.z}, box.max));
  ASSERT_TRUE(cache.bands(far, 0, 2));
  EXPECT_EQ(cache.stats().derived_bands, derived);
}

}  // namespace
}  // namespace chihat
