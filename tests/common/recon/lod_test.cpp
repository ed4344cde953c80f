// Levels of detail fit for a viewer: the pruned inverse FFT against the full one, simplification
// that keeps the solid, normals from the field, and levels written with their normals.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/recon/simplify.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

using test::bands_of;
using test::reference_mesh;

ReconstructOptions at(int band, int grid = 0, FieldTransform transform = FieldTransform::kPruned) {
  ReconstructOptions o;
  o.band = band;
  o.grid = grid;
  o.transform = transform;
  return o;
}

// The pruned transform (plans cached per (n, b)) gives the samples of the full n³ c2r to
// rounding, and so the same level: same triangles, vertices equal to rounding. Grids include
// the rule's, a non-2·3·5 one and the smallest allowed (n = 2(b+1)); band 0 has no negative k_y.
TEST(LevelOfDetail, PrunedTransformMatchesTheFullOne) {
  const TriangleMesh knight = test::load_knight();
  const ModelBands bands = bands_of(knight, 12);
  const std::pair<int, int> cases[] = {{12, 0}, {12, 26}, {12, 38}, {7, 0}, {3, 8}, {0, 0}, {1, 4}};
  for (const auto& [band, grid] : cases) {
    for (int repeat = 0; repeat < 2; ++repeat) {  // the second run uses the cached plans
      auto pruned = sample_indicator(bands, at(band, grid));
      auto full = sample_indicator(bands, at(band, grid, FieldTransform::kFull));
      ASSERT_TRUE(pruned.ok() && full.ok()) << band << " " << grid;
      ASSERT_EQ(pruned->n(), full->n());
      double worst = 0;
      for (std::size_t i = 0; i < pruned->size(); ++i) worst = std::max(worst, std::abs(pruned->data()[i] - full->data()[i]));
      EXPECT_LT(worst, 1e-13) << "band " << band << " grid " << pruned->n();
      const TriangleMesh a = extract_isosurface(*pruned), b = extract_isosurface(*full);
      ASSERT_EQ(a.triangles, b.triangles) << "band " << band << " grid " << pruned->n();
      for (std::size_t v = 0; v < a.vertices.size(); ++v) {
        ASSERT_LT(norm(a.vertices[v] - b.vertices[v]), 1e-9 * pruned->spacing()) << v;
      }
    }
  }
}

// Each vertex's triangles form one fan (a disk, not two cones meeting at a point): with
// make_solid's edge check this makes the surface a 2-manifold.
bool vertex_manifold(const TriangleMesh& mesh) {
  // Per vertex: the directed edges opposite it (b → c for triangle (v, b, c)); one cycle each.
  std::vector<std::map<std::uint32_t, std::uint32_t>> next(mesh.vertices.size());
  for (const Triangle& t : mesh.triangles) {
    for (int i = 0; i < 3; ++i) next[t[i]][t[(i + 1) % 3]] = t[(i + 2) % 3];
  }
  for (const auto& ring : next) {
    if (ring.empty()) continue;
    std::size_t steps = 0;
    std::uint32_t at = ring.begin()->first;
    do {
      auto it = ring.find(at);
      if (it == ring.end()) return false;
      at = it->second;
      ++steps;
    } while (at != ring.begin()->first && steps <= ring.size());
    if (steps != ring.size()) return false;
  }
  return true;
}

// Simplified levels are solids like the isosurfaces they come from — closed, outward,
// edge- and vertex-manifold, the same components and genus (here also the original's: one
// component of its genus, except the thin knight at band 12, in three pieces before and after)
// — with far fewer triangles, within a grid spacing of the unsimplified level.
TEST(LevelOfDetail, SimplifiedLevelsStaySolids) {
  struct Case {
    const char* mesh;
    int band;
    std::size_t components;
    long genus;
  };
  const Case cases[] = {{"torus-32x16.off", 6, 1, 1}, {"torus-32x16.off", 12, 1, 1}, {"knight-1k.ply", 8, 1, 1},
                        {"knight-1k.ply", 12, 3, 0},  {"polycube-t.off", 6, 1, 0},   {"polycube-t.off", 12, 1, 0},
                        {"icosphere2.off", 4, 1, 0},  {"icosphere2.off", 12, 1, 0}};
  std::map<std::string, ModelBands> bands;
  for (const Case& c : cases) {
    if (!bands.count(c.mesh)) bands.emplace(c.mesh, bands_of(reference_mesh(c.mesh), 12));
    const ModelBands& mb = bands.at(c.mesh);
    const std::string what = std::string(c.mesh) + " band " + std::to_string(c.band);
    auto plain = reconstruct(mb, at(c.band));
    ReconstructOptions o = at(c.band);
    o.simplify = SimplifyOptions{};
    auto simplified = reconstruct(mb, o);
    ASSERT_TRUE(plain.ok() && simplified.ok()) << what;
    ASSERT_TRUE(simplified->simplify.has_value());
    EXPECT_FALSE(simplified->simplify->unsimplified) << what << ": " << simplified->simplify->note;
    EXPECT_EQ(simplified->isosurface_triangles, plain->mesh.triangles.size());
    EXPECT_LT(simplified->mesh.triangles.size(), plain->mesh.triangles.size() / 2) << what;
    auto before = make_solid(plain->mesh, c.mesh);
    auto after = make_solid(simplified->mesh, c.mesh);
    ASSERT_TRUE(before.ok() && after.ok()) << what << ": " << (after ? "" : after.error().message);
    EXPECT_FALSE(after->report.flipped);
    EXPECT_EQ(after->report.dropped_triangles, 0u);
    EXPECT_EQ(before->report.components, c.components) << what;
    EXPECT_EQ(before->report.genus, c.genus) << what;
    EXPECT_EQ(after->report.components, c.components) << what;
    EXPECT_EQ(after->report.genus, c.genus) << what;
    EXPECT_TRUE(vertex_manifold(simplified->mesh)) << what;
    const double spacing = mb.frame.period() / simplified->timings.grid;
    auto d = compare_meshes(simplified->mesh, plain->mesh, {.samples = 4000});
    ASSERT_TRUE(d.ok());
    EXPECT_LT(d->distance.hausdorff, spacing) << what;
  }
}

// Whatever meshoptimizer does with an error far above the features — a thin slab, a slab and a
// box a hair apart, a torus at 50× its spacing — the result is the same solid (same components
// and genus, manifold) or the input kept and flagged. These inputs make meshoptimizer produce
// edges of four triangles (frozen and redone), empty and flat results (error halved).
TEST(LevelOfDetail, SimplificationNeverBreaksTheSolid) {
  auto fine = [](TriangleMesh m) {
    for (int i = 0; i < 4; ++i) m = test::subdivide4(m);
    return m;
  };
  TriangleMesh slab = fine(test::make_box({0, 0, 0}, {1, 1, 0.01}));
  TriangleMesh pair = slab;
  const TriangleMesh second = fine(test::make_box({0, 0, 0.0101}, {1, 1, 0.03}));
  const std::uint32_t offset = static_cast<std::uint32_t>(pair.vertices.size());
  pair.vertices.insert(pair.vertices.end(), second.vertices.begin(), second.vertices.end());
  for (const Triangle& t : second.triangles) pair.triangles.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
  const TriangleMesh torus = reference_mesh("torus-32x16.off");
  for (const auto& [name, mesh] : {std::pair<const char*, const TriangleMesh*>{"slab", &slab}, {"pair", &pair},
                                   {"torus", &torus}}) {
    auto before = make_solid(*mesh, name);
    ASSERT_TRUE(before.ok()) << name << ": " << before.error().message;
    for (const double error : {0.5, 5.0, 50.0}) {
      SimplifyStats stats;
      auto r = simplify_level(*mesh, 0.01, {.error = error}, &stats);
      ASSERT_TRUE(r.ok()) << name;
      auto after = make_solid(*r, name);
      ASSERT_TRUE(after.ok()) << name << " error " << error << ": " << after.error().message;
      EXPECT_EQ(after->report.components, before->report.components) << name << " error " << error;
      EXPECT_EQ(after->report.genus, before->report.genus) << name << " error " << error;
      EXPECT_TRUE(vertex_manifold(*r)) << name << " error " << error;
      EXPECT_EQ(stats.triangles_out, r->triangles.size());
      EXPECT_TRUE(stats.unsimplified ? r->triangles.size() == mesh->triangles.size()
                                     : r->triangles.size() <= mesh->triangles.size())
          << name << " error " << error << ": " << stats.note;
      std::printf("  %s error %g: %zu -> %zu triangles, %d attempts%s%s\n", name, error, mesh->triangles.size(),
                  r->triangles.size(), stats.attempts, stats.note.empty() ? "" : ": ", stats.note.c_str());
    }
  }
}

TEST(LevelOfDetail, MaxTrianglesCapsTheLevel) {
  const ModelBands bands = bands_of(reference_mesh("torus-32x16.off"), 10);
  ReconstructOptions o = at(10);
  o.simplify = SimplifyOptions{.max_triangles = 400};
  auto r = reconstruct(bands, o);
  ASSERT_TRUE(r.ok());
  EXPECT_LE(r->mesh.triangles.size(), 400u) << r->simplify->note;
  auto solid = make_solid(r->mesh, "capped");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(solid->report.genus, 1);
}

TEST(LevelOfDetail, SimplifyRefusesBadArguments) {
  const TriangleMesh box = test::make_box({0, 0, 0}, {1, 1, 1});
  EXPECT_EQ(simplify_level(box, 0, {}).error().code, ErrorCode::kInvalidArgument);
  EXPECT_EQ(simplify_level(box, std::nan(""), {}).error().code, ErrorCode::kInvalidArgument);
  EXPECT_EQ(simplify_level(box, 0.1, {.error = -1}).error().code, ErrorCode::kInvalidArgument);
  auto empty = simplify_level(TriangleMesh{}, 0.1, {});
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE(empty->triangles.empty());
}

// A sphere's level: every field normal is a unit vector pointing away from the centre, within
// 4° (3.1° measured at band 10); the faceted triangle normals of marching tetrahedra are further off.
TEST(LevelOfDetail, FieldNormalsAreSmoothAndOutward) {
  const TriangleMesh sphere = reference_mesh("icosphere2.off");
  const ModelBands bands = bands_of(sphere, 10);
  auto r = reconstruct(bands, at(10));
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->normals.size(), r->mesh.vertices.size());
  const Vec3 centre = bounding_box(sphere).centre();
  double worst = 1, worst_face = 1;
  for (std::size_t v = 0; v < r->normals.size(); ++v) {
    EXPECT_NEAR(norm(r->normals[v]), 1.0, 1e-12);
    const Vec3 radial = r->mesh.vertices[v] - centre;
    worst = std::min(worst, dot(r->normals[v], (1.0 / norm(radial)) * radial));
  }
  for (const Triangle& t : r->mesh.triangles) {
    const Vec3 a = r->mesh.vertices[t[0]], b = r->mesh.vertices[t[1]], c = r->mesh.vertices[t[2]];
    const Vec3 n = cross(b - a, c - a), radial = (1.0 / 3) * (a + b + c) - centre;
    if (norm(n) > 0) worst_face = std::min(worst_face, dot((1.0 / norm(n)) * n, (1.0 / norm(radial)) * radial));
  }
  EXPECT_GT(worst, std::cos(4 * std::numbers::pi / 180)) << "worst " << std::acos(worst) * 180 / std::numbers::pi << "°";
  EXPECT_LT(worst_face, worst);
  ReconstructOptions none = at(10);
  none.normals = false;
  EXPECT_TRUE(reconstruct(bands, none)->normals.empty());
}

// The written level carries the normals (PLY nx ny nz, OBJ vn and f i//i) and reads back as the
// same solid.
TEST(LevelOfDetail, LevelsAreWrittenWithTheirNormals) {
  const test::TempDir dir("chihat-lod-normals-");
  const ModelBands bands = bands_of(reference_mesh("torus-32x16.off"), 8);
  ReconstructOptions o = at(8);
  o.simplify = SimplifyOptions{};
  auto r = reconstruct(bands, o);
  ASSERT_TRUE(r.ok());
  for (const char* name : {"torus.ply", "torus.obj"}) {
    const std::filesystem::path path = dir.path() / name;
    ASSERT_TRUE(write_mesh(r->mesh, r->normals, path).ok());
    std::ifstream in(path, std::ios::binary);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (path.extension() == ".ply") {
      EXPECT_NE(text.find("property double nx\nproperty double ny\nproperty double nz\n"), std::string::npos);
    } else {
      EXPECT_NE(text.find("\nvn "), std::string::npos);
      EXPECT_NE(text.find("//"), std::string::npos);
    }
    auto back = load_solid(path);
    ASSERT_TRUE(back.ok()) << name << ": " << back.error().message;
    EXPECT_EQ(back->mesh.triangles, r->mesh.triangles) << name;
    EXPECT_EQ(back->report.genus, 1) << name;
  }
  std::vector<Vec3> wrong(r->normals.begin(), r->normals.end() - 1);
  auto refused = write_mesh(r->mesh, wrong, dir.path() / "x.ply");
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("normals for"), std::string::npos) << refused.error().message;
}

}  // namespace
}  // namespace chihat
