// Incremental edits (mesh_edit.hpp): the updated bands equal a recomputation from scratch, and
// the cache serves them under the new content's key.
#include "chihat/store/model_edit.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <numeric>
#include <set>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/content_hash.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

constexpr int kEditBands = 8;

using test::load_knight;

// The knight and its bands 0..8, computed once for the whole suite.
struct Fixture {
  std::shared_ptr<const TriangleMesh> mesh;
  std::optional<ModelFrame> frame;
  std::vector<BandPtr> bands;
  double scale = 0;  // V / L³: the volume fraction, the unit of the tolerances
};

std::vector<BandPtr> from_scratch(const TriangleMesh& mesh, const ModelFrame& frame, int max_band) {
  std::vector<std::uint32_t> all(mesh.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  const ExactTransform transform(mesh, all, frame.centre());
  std::vector<BandPtr> out;
  for (int b = 0; b <= max_band; ++b) {
    auto v = std::make_shared<BandValues>();
    v->band = b;
    v->values = fourier_coefficients(transform, frame, band_wavenumbers(b));
    out.push_back(std::move(v));
  }
  return out;
}

const Fixture& knight() {
  static const Fixture f = [] {
    Fixture x;
    x.mesh = std::make_shared<const TriangleMesh>(load_knight());
    if (x.mesh->triangles.empty()) return x;
    auto frame = ModelFrame::around(bounding_box(*x.mesh));
    if (!frame) return x;
    x.frame = *frame;
    x.bands = from_scratch(*x.mesh, *frame, kEditBands);
    const double l = frame->period();
    x.scale = ExactTransform(*x.mesh).volume() / (l * l * l);
    return x;
  }();
  return f;
}

double max_difference(const std::vector<BandPtr>& a, const std::vector<BandPtr>& b) {
  EXPECT_EQ(a.size(), b.size());
  double worst = 0;
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    EXPECT_EQ(a[i]->band, b[i]->band);
    EXPECT_EQ(a[i]->values.size(), b[i]->values.size());
    for (std::size_t j = 0; j < std::min(a[i]->values.size(), b[i]->values.size()); ++j) {
      worst = std::max(worst, std::abs(a[i]->values[j] - b[i]->values[j]));
    }
  }
  return worst;
}

// Small moves of a few vertices spread over the model, along a direction scaled to a hundredth
// of the shortest incident edge: the surface stays a valid, non-self-intersecting solid.
MeshEdit move_some_vertices(const TriangleMesh& mesh, std::size_t count) {
  std::vector<double> shortest(mesh.vertices.size(), std::numeric_limits<double>::infinity());
  for (const Triangle& t : mesh.triangles) {
    for (int j = 0; j < 3; ++j) {
      const double e = norm(mesh.vertices[t[j]] - mesh.vertices[t[(j + 1) % 3]]);
      shortest[t[j]] = std::min(shortest[t[j]], e);
      shortest[t[(j + 1) % 3]] = std::min(shortest[t[(j + 1) % 3]], e);
    }
  }
  MeshEdit edit;
  const std::size_t stride = mesh.vertices.size() / count;
  for (std::size_t i = 0; i < count; ++i) {
    const std::uint32_t v = static_cast<std::uint32_t>(i * stride + 7);
    const Vec3 direction{0.6, -0.48, 0.64};
    edit.moved_vertices.push_back({v, mesh.vertices[v] + 0.01 * shortest[v] * direction});
  }
  return edit;
}

// Flips the shared edge of two adjacent triangles (a, b, c) and (b, a, d) into (c, a, d) and
// (d, b, c), picking a pair whose new edge (c, d) does not exist yet.
MeshEdit flip_an_edge(const TriangleMesh& mesh, std::size_t skip) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> directed;  // (from, to) -> triangle
  std::set<std::pair<std::uint32_t, std::uint32_t>> edges;
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    const Triangle& t = mesh.triangles[i];
    for (int j = 0; j < 3; ++j) {
      directed[{t[j], t[(j + 1) % 3]}] = static_cast<std::uint32_t>(i);
      edges.insert(std::minmax(t[j], t[(j + 1) % 3]));
    }
  }
  for (std::size_t i = skip; i < mesh.triangles.size(); ++i) {
    const Triangle& t = mesh.triangles[i];
    const std::uint32_t a = t[0], b = t[1], c = t[2];
    auto other = directed.find({b, a});
    if (other == directed.end()) continue;
    const Triangle& u = mesh.triangles[other->second];
    std::uint32_t d = u[0];
    for (std::uint32_t x : u) {
      if (x != a && x != b) d = x;
    }
    if (d == c || edges.count(std::minmax(c, d))) continue;
    MeshEdit edit;
    edit.removed_triangles = {static_cast<std::uint32_t>(i), other->second};
    edit.added_triangles = {{c, a, d}, {d, b, c}};
    return edit;
  }
  ADD_FAILURE() << "no flippable edge";
  return {};
}

TEST(MeshEdit, MovedVerticesMatchRecomputation) {
  const Fixture& k = knight();
  ASSERT_TRUE(k.frame);
  const MeshEdit edit = move_some_vertices(*k.mesh, 5);
  auto edited = apply_edit(*k.mesh, edit);
  ASSERT_TRUE(edited) << edited.error().message;
  EXPECT_EQ(edited->triangles, k.mesh->triangles);
  EXPECT_EQ(edited->vertices[edit.moved_vertices[0].vertex], edit.moved_vertices[0].position);
  const auto touched = touched_triangles(*k.mesh, edit);
  EXPECT_GE(touched.size(), 5 * 3u);
  EXPECT_LE(touched.size(), 5 * 20u);
  auto updated = update_bands(*k.mesh, *edited, edit, *k.frame, k.bands);
  ASSERT_TRUE(updated) << updated.error().message;
  const double error = max_difference(*updated, from_scratch(*edited, *k.frame, kEditBands)) / k.scale;
  const double change = max_difference(*updated, k.bands) / k.scale;
  std::printf("[ mesh edit ] move 5 vertices (%zu triangles): |update - scratch| = %.2e, |change| = %.2e (V/L^3)\n",
              touched.size(), error, change);
  EXPECT_LE(error, 1e-12);
  EXPECT_GT(change, 1e3 * error) << "the edit must change the bands measurably";
}

TEST(MeshEdit, EdgeFlipMatchesRecomputation) {
  const Fixture& k = knight();
  ASSERT_TRUE(k.frame);
  const MeshEdit edit = flip_an_edge(*k.mesh, 100);
  ASSERT_EQ(edit.removed_triangles.size(), 2u);
  auto edited = apply_edit(*k.mesh, edit);
  ASSERT_TRUE(edited) << edited.error().message;
  ASSERT_EQ(edited->triangles.size(), k.mesh->triangles.size());
  EXPECT_EQ(edited->triangles.back(), edit.added_triangles.back());
  auto updated = update_bands(*k.mesh, *edited, edit, *k.frame, k.bands);
  ASSERT_TRUE(updated) << updated.error().message;
  const double error = max_difference(*updated, from_scratch(*edited, *k.frame, kEditBands)) / k.scale;
  std::printf("[ mesh edit ] flip one edge: |update - scratch| = %.2e (V/L^3)\n", error);
  EXPECT_LE(error, 1e-12);
}

TEST(MeshEdit, SplitWithANewVertexAndMovesTogether) {
  const Fixture& k = knight();
  ASSERT_TRUE(k.frame);
  // Triangle 3 split into three around a new vertex slightly outside its centroid, plus moves.
  MeshEdit edit = move_some_vertices(*k.mesh, 3);
  const Triangle t = k.mesh->triangles[3];
  const Vec3 a = k.mesh->vertices[t[0]], b = k.mesh->vertices[t[1]], c = k.mesh->vertices[t[2]];
  const Vec3 n = cross(b - a, c - a);
  const Vec3 apex = (1.0 / 3.0) * (a + b + c) + (0.01 / std::sqrt(norm(n))) * n;
  const auto p = static_cast<std::uint32_t>(k.mesh->vertices.size());
  edit.removed_triangles = {3};
  edit.added_vertices = {apex};
  edit.added_triangles = {{t[0], t[1], p}, {t[1], t[2], p}, {t[2], t[0], p}};
  auto edited = apply_edit(*k.mesh, edit);
  ASSERT_TRUE(edited) << edited.error().message;
  EXPECT_EQ(edited->vertices.size(), k.mesh->vertices.size() + 1);
  EXPECT_EQ(edited->triangles.size(), k.mesh->triangles.size() + 2);
  auto updated = update_bands(*k.mesh, *edited, edit, *k.frame, k.bands);
  ASSERT_TRUE(updated) << updated.error().message;
  EXPECT_LE(max_difference(*updated, from_scratch(*edited, *k.frame, kEditBands)) / k.scale, 1e-12);
  // Any subset of bands, in any order, updates independently.
  const std::vector<BandPtr> some{k.bands[5], k.bands[2]};
  auto partial = update_bands(*k.mesh, *edited, edit, *k.frame, some);
  ASSERT_TRUE(partial);
  EXPECT_EQ((*partial)[0]->values, (*updated)[5]->values);
  EXPECT_EQ((*partial)[1]->values, (*updated)[2]->values);
}

TEST(MeshEdit, CachedEditIsServedUnderTheNewContent) {
  const Fixture& k = knight();
  ASSERT_TRUE(k.frame);
  CoefficientCache cache(CacheOptions{});
  auto old_source = make_model_source(k.mesh, *k.frame);
  ASSERT_TRUE(old_source);
  for (const BandPtr& b : k.bands) ASSERT_TRUE(cache.put(model_key(*old_source), b));
  const MeshEdit edit = flip_an_edge(*k.mesh, 400);
  auto edited = apply_edit_cached(cache, *old_source, edit, kEditBands);
  ASSERT_TRUE(edited) << edited.error().message;
  EXPECT_EQ(cache.stats().computed_bands, 0u) << "old bands came from the cache, new ones from the update";
  EXPECT_NE(edited->source.content_hash, old_source->content_hash);
  EXPECT_EQ(edited->source.content_hash, content_hash(*edited->mesh));
  EXPECT_NE(model_key(edited->source), model_key(*old_source));
  auto served = cache.bands(edited->source, 0, kEditBands);
  ASSERT_TRUE(served);
  EXPECT_EQ(cache.stats().computed_bands, 0u);
  const auto scratch = from_scratch(*edited->mesh, *k.frame, kEditBands);
  EXPECT_LE(max_difference(*served, scratch) / k.scale, 1e-12);
  // The old content still gets its own values.
  auto old_served = cache.bands(*old_source, 0, kEditBands);
  ASSERT_TRUE(old_served);
  for (int b = 0; b <= kEditBands; ++b) EXPECT_EQ((*old_served)[b], k.bands[b]);
  // Only whole-model sources can be edited.
  auto part = make_model_source(k.mesh, *k.frame, Selection::range(0, 10));
  ASSERT_TRUE(part);
  auto refused = apply_edit_cached(cache, *part, edit, 2);
  ASSERT_FALSE(refused);
  EXPECT_EQ(refused.error().code, ErrorCode::kInvalidArgument);
}

TEST(MeshEdit, RejectsInvalidEdits) {
  const TriangleMesh box = test::make_box({0, 0, 0}, {1, 1, 1});
  auto code = [&](const MeshEdit& e) {
    auto r = apply_edit(box, e);
    return r ? std::string("ok") : std::string(to_string(r.error().code));
  };
  const std::string invalid = to_string(ErrorCode::kInvalidArgument);
  EXPECT_EQ(code(MeshEdit{}), "ok");
  EXPECT_EQ(code(MeshEdit{{12}, {}, {}, {}}), invalid);
  EXPECT_EQ(code(MeshEdit{{1, 1}, {}, {}, {}}), invalid);
  EXPECT_EQ(code(MeshEdit{{}, {}, {}, {{8, {0, 0, 0}}}}), invalid);
  EXPECT_EQ(code(MeshEdit{{}, {}, {}, {{1, {0, 0, 0}}, {1, {1, 0, 0}}}}), invalid);
  EXPECT_EQ(code(MeshEdit{{}, {}, {}, {{1, {std::nan(""), 0, 0}}}}), invalid);
  EXPECT_EQ(code(MeshEdit{{}, {}, {{0, 1, 9}}, {}}), invalid);
  EXPECT_EQ(code(MeshEdit{{}, {{2, 2, 2}}, {{0, 1, 8}}, {}}), to_string(ErrorCode::kInvalidMesh))
      << "an extra triangle leaves the surface non-manifold";
  EXPECT_EQ(code(MeshEdit{{}, {}, {{0, 1, 1}}, {}}), invalid);
  // Removing a triangle opens the surface: make_solid's error.
  EXPECT_EQ(code(MeshEdit{{0}, {}, {}, {}}), to_string(ErrorCode::kInvalidMesh));
  // Without the solid check only indices are validated.
  EXPECT_TRUE(apply_edit(box, MeshEdit{{0}, {}, {}, {}}, EditOptions{false}));
  // update_bands refuses a new mesh that is not the edit's layout, and malformed bands.
  auto frame = ModelFrame::around(bounding_box(box));
  ASSERT_TRUE(frame);
  const MeshEdit flip{{0, 1}, {}, {{2, 3, 1}, {1, 0, 2}}, {}};  // the first quad, split along its other diagonal
  auto edited = apply_edit(box, flip);
  ASSERT_TRUE(edited) << edited.error().message;
  auto bad = std::make_shared<BandValues>();
  bad->band = 1;
  EXPECT_FALSE(update_bands(box, *edited, flip, *frame, std::vector<BandPtr>{bad}));
  EXPECT_FALSE(update_bands(box, box, MeshEdit{{0}, {}, {}, {}}, *frame, std::vector<BandPtr>{}));
}

}  // namespace
}  // namespace chihat
