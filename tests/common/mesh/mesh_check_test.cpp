// Solid validation: valid solids give the right statistics, and each kind of defect gives a
// precise kInvalidMesh error naming the first offending edge or vertex.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "box_meshes.hpp"

namespace chihat {
namespace {

namespace fs = std::filesystem;

fs::path data_file(const std::string& name) {
  const fs::path data = CHIHAT_TEST_DATA_DIR;
  if (fs::exists(data / "reference" / name)) return data / "reference" / name;
  return data / name;
}

using test::box;
using test::combined;

TriangleMesh unit_cube() { return box({0, 0, 0}, {1, 1, 1}); }

// Merges vertices with equal coordinates (for solids that touch).
TriangleMesh welded(const TriangleMesh& in) {
  TriangleMesh out;
  std::map<std::tuple<double, double, double>, std::uint32_t> index;
  std::vector<std::uint32_t> remap;
  for (const Vec3& v : in.vertices) {
    auto [it, added] = index.try_emplace({v.x, v.y, v.z}, static_cast<std::uint32_t>(out.vertices.size()));
    if (added) out.vertices.push_back(v);
    remap.push_back(it->second);
  }
  for (const Triangle& t : in.triangles) out.triangles.push_back({remap[t[0]], remap[t[1]], remap[t[2]]});
  return out;
}

void expect_invalid(const Result<SolidMesh>& result, const std::string& substring, const std::string& name = "mesh") {
  ASSERT_FALSE(result.ok()) << "expected an error containing: " << substring;
  EXPECT_EQ(ErrorCode::kInvalidMesh, result.error().code) << result.error().message;
  EXPECT_NE(std::string::npos, result.error().message.find(substring)) << result.error().message;
  EXPECT_EQ(0u, result.error().message.rfind(name + ": ", 0)) << result.error().message;
  EXPECT_EQ(std::string::npos, result.error().message.find('\n')) << result.error().message;
}

bool has_warning(const MeshReport& report, const std::string& substring) {
  for (const std::string& w : report.warnings) {
    if (w.find(substring) != std::string::npos) return true;
  }
  return false;
}

TEST(MeshCheck, UnitCubeIsValid) {
  auto solid = make_solid(unit_cube(), "cube");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  const MeshReport& r = solid->report;
  EXPECT_EQ(1.0, r.volume);
  EXPECT_EQ(6.0, r.area);
  EXPECT_EQ(0, r.genus);
  EXPECT_EQ(1u, r.components);
  EXPECT_EQ(8u, r.vertices);
  EXPECT_EQ(12u, r.triangles);
  EXPECT_EQ(0u, r.unreferenced_vertices);
  EXPECT_EQ(0u, r.dropped_triangles);
  EXPECT_EQ(0u, r.zero_area_triangles);
  EXPECT_FALSE(r.flipped);
  EXPECT_TRUE(r.warnings.empty());
  EXPECT_EQ((Vec3{0, 0, 0}), r.bbox.min);
  EXPECT_EQ((Vec3{1, 1, 1}), r.bbox.max);
  EXPECT_EQ(unit_cube().triangles, solid->mesh.triangles);
  // The committed OFF is the same cube.
  auto loaded = load_solid(data_file("unit-cube.off"));
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  EXPECT_EQ(1.0, loaded->report.volume);
}

TEST(MeshCheck, OpenMeshNamesTheBoundaryEdge) {
  TriangleMesh cube = unit_cube();
  cube.triangles.erase(cube.triangles.begin());
  expect_invalid(make_solid(cube, "mesh"),
                 "open mesh: edge (2, 0) of triangle 0 has no opposite triangle; 3 boundary edges in total");
  auto file = load_solid(fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "open-box.off");
  ASSERT_FALSE(file.ok());
  EXPECT_NE(std::string::npos, file.error().message.find("open-box.off: open mesh: edge (2, 0) of triangle 0"))
      << file.error().message;
}

TEST(MeshCheck, OneFlippedTriangleIsAnOrientationError) {
  TriangleMesh cube = unit_cube();
  std::swap(cube.triangles[3][1], cube.triangles[3][2]);
  expect_invalid(make_solid(cube, "mesh"),
                 "triangles 2 and 3 both use edge (6, 4) in the same direction: inconsistent orientation "
                 "(flipped faces?); 3 such edges in total");
}

TEST(MeshCheck, DuplicateTrianglesAreNamedAsSuch) {
  TriangleMesh sheet;
  sheet.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  sheet.triangles = {{0, 1, 2}, {1, 2, 0}};
  expect_invalid(make_solid(sheet, "mesh"), "triangles 0 and 1 both use edge (0, 1) in the same direction: duplicate");
}

TEST(MeshCheck, TwoCubesSharingAnEdgeAreNonManifold) {
  const TriangleMesh pair = welded(combined(unit_cube(), box({1, 1, 0}, {2, 2, 1})));
  ASSERT_EQ(14u, pair.vertices.size());
  expect_invalid(make_solid(pair, "mesh"),
                 "edge (2, 6) is shared by 4 triangles (non-manifold): triangles 6, 9, 17, 22; 1 non-manifold edge in "
                 "total");
}

TEST(MeshCheck, FinIsNonManifoldAndOtherClassesAreMentioned) {
  TriangleMesh cube = unit_cube();
  cube.vertices.push_back({0.5, 0.5, 2});
  cube.triangles.push_back({4, 5, 8});
  auto result = make_solid(cube, "mesh");
  expect_invalid(result, "edge (4, 5) is shared by 3 triangles (non-manifold): triangles 2, 5, 12");
  expect_invalid(result, "; also 2 boundary edges");
}

TEST(MeshCheck, TwoCubesSharingOnlyAVertexAreValid) {
  const TriangleMesh pair = welded(combined(unit_cube(), box({1, 1, 1}, {2, 2, 2})));
  ASSERT_EQ(15u, pair.vertices.size());
  auto solid = make_solid(pair, "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(2u, solid->report.components);
  EXPECT_EQ(0, solid->report.genus);
  EXPECT_EQ(2.0, solid->report.volume);
}

TEST(MeshCheck, InsideOutCubeIsFlipped) {
  auto solid = make_solid(reversed(unit_cube()), "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_TRUE(solid->report.flipped);
  EXPECT_EQ(1.0, solid->report.volume);
  EXPECT_TRUE(has_warning(solid->report, "inside out (signed volume -1); all triangles reversed"));
  EXPECT_EQ(unit_cube().triangles, solid->mesh.triangles);
  EXPECT_EQ(1.0, signed_volume(solid->mesh));
}

TEST(MeshCheck, RepeatedIndexTrianglesAreDroppedWithAWarning) {
  TriangleMesh cube = unit_cube();
  cube.triangles.insert(cube.triangles.begin() + 4, Triangle{0, 0, 1});
  cube.triangles.push_back({6, 6, 6});
  auto solid = make_solid(cube, "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(2u, solid->report.dropped_triangles);
  EXPECT_EQ(12u, solid->report.triangles);
  EXPECT_EQ(12u, solid->mesh.triangles.size());
  EXPECT_TRUE(has_warning(solid->report, "dropped 2 triangles with a repeated vertex index (first: triangle 4 = (0, 0, 1))"));
  EXPECT_EQ(1.0, solid->report.volume);
  // Later messages keep the caller's numbering.
  TriangleMesh open = unit_cube();
  open.triangles.erase(open.triangles.begin());
  open.triangles.insert(open.triangles.begin(), Triangle{5, 5, 7});
  expect_invalid(make_solid(open, "mesh"), "edge (2, 0) of triangle 1 has no opposite triangle");
}

TEST(MeshCheck, ZeroAreaTriangleIsKeptAndCounted) {
  // Split triangle (0, 2, 1) at the midpoint m of edge 0-2 and close the gap with the degenerate
  // triangle (2, m, 0): still closed and oriented, same volume.
  TriangleMesh cube = unit_cube();
  cube.vertices.push_back({0.5, 0.5, 0});
  const std::uint32_t m = 8;
  cube.triangles[0] = {0, m, 1};
  cube.triangles.push_back({m, 2, 1});
  cube.triangles.push_back({2, m, 0});
  auto solid = make_solid(cube, "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(1u, solid->report.zero_area_triangles);
  EXPECT_EQ(14u, solid->report.triangles);
  EXPECT_EQ(0, solid->report.genus);
  EXPECT_EQ(1.0, solid->report.volume);
  EXPECT_DOUBLE_EQ(6.0, solid->report.area);
  EXPECT_TRUE(has_warning(solid->report, "1 zero-area triangle kept"));
}

TEST(MeshCheck, ZeroVolumeIsRefused) {
  TriangleMesh sheet;
  sheet.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  sheet.triangles = {{0, 1, 2}, {0, 2, 1}};
  expect_invalid(make_solid(sheet, "flat"), "volume is zero", "flat");
  // A cube squashed flat is closed and oriented but bounds nothing.
  TriangleMesh flat = unit_cube();
  for (Vec3& v : flat.vertices) v.z = 0;
  expect_invalid(make_solid(flat, "mesh"), "volume is zero: signed volume 0");
  // A cube together with an inside-out copy of itself cancels (the copy needs its own vertices).
  expect_invalid(make_solid(combined(unit_cube(), reversed(unit_cube())), "mesh"), "volume is zero");
}

TEST(MeshCheck, TwoDisjointCubesAreTwoComponents) {
  auto solid = make_solid(combined(unit_cube(), box({3, 0, 0}, {4, 2, 1})), "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(2u, solid->report.components);
  EXPECT_EQ(0, solid->report.genus);
  EXPECT_EQ(3.0, solid->report.volume);
  EXPECT_EQ(6.0 + 10.0, solid->report.area);
  EXPECT_TRUE(solid->report.warnings.empty());
}

TEST(MeshCheck, CubeWithInwardCavityIsValid) {
  const TriangleMesh hollow = combined(unit_cube(), reversed(box({0.25, 0.25, 0.25}, {0.75, 0.75, 0.75})));
  auto solid = make_solid(hollow, "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(1.0 - 1.0 / 8.0, solid->report.volume);
  EXPECT_EQ(2u, solid->report.components);
  EXPECT_EQ(0, solid->report.genus);
  EXPECT_FALSE(solid->report.flipped);
  EXPECT_EQ(6.0 + 1.5, solid->report.area);
  EXPECT_TRUE(has_warning(solid->report, "1 of 2 components have negative signed volume"));
  // The same, entirely inside out, is flipped as a whole: the cavity stays a cavity.
  auto flipped = make_solid(reversed(hollow), "mesh");
  ASSERT_TRUE(flipped.ok()) << flipped.error().message;
  EXPECT_TRUE(flipped->report.flipped);
  EXPECT_EQ(0.875, flipped->report.volume);
  EXPECT_EQ(hollow.triangles, flipped->mesh.triangles);
  EXPECT_TRUE(has_warning(flipped->report, "1 of 2 components have negative signed volume"));
}

TEST(MeshCheck, TorusHasGenusOne) {
  auto solid = load_solid(data_file("torus-32x16.off"));
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(1, solid->report.genus);
  EXPECT_EQ(1u, solid->report.components);
  EXPECT_EQ(512u, solid->report.vertices);
  EXPECT_EQ(1024u, solid->report.triangles);
  EXPECT_GT(solid->report.volume, 0);
}

TEST(MeshCheck, ReferenceSolidsMatchTheOracleVolumes) {
  for (const char* name :
       {"unit-cube.off", "tetrahedron.off", "rotated-box.off", "icosphere2.off", "polycube-t.off", "torus-32x16.off"}) {
    const fs::path path = data_file(name);
    auto solid = load_solid(path);
    ASSERT_TRUE(solid.ok()) << solid.error().message;
    EXPECT_FALSE(solid->report.flipped) << name;
    EXPECT_TRUE(solid->report.warnings.empty()) << name;
    EXPECT_EQ(1u, solid->report.components) << name;
    fs::path reference = path;
    reference.replace_extension(".txt");
    std::ifstream in(reference);
    std::string hash, mesh_word, mesh_name, volume_word;
    double volume = 0;
    if (in >> hash >> mesh_word >> mesh_name >> volume_word >> volume && volume_word == "volume") {
      EXPECT_NEAR(volume, solid->report.volume, 4e-16 * volume) << name;
    }
  }
}

TEST(MeshCheck, NanVertexGivenDirectly) {
  TriangleMesh cube = unit_cube();
  cube.vertices[3].y = std::numeric_limits<double>::quiet_NaN();
  cube.vertices[6].z = -std::numeric_limits<double>::infinity();
  expect_invalid(make_solid(cube, "direct"), "vertex 3: coordinate y is nan; 2 non-finite vertices in total", "direct");
}

TEST(MeshCheck, IndexOutOfRangeGivenDirectly) {
  TriangleMesh cube = unit_cube();
  cube.triangles[5][2] = 99;
  expect_invalid(make_solid(cube, "mesh"), "triangle 5: vertex index 99 out of range [0, 8)");
  EXPECT_TRUE(std::isfinite(signed_volume(cube)));  // skips the bad triangle instead of reading past the end
}

TEST(MeshCheck, EmptyAndFullyDegenerateMeshes) {
  expect_invalid(make_solid(TriangleMesh{}, "mesh"), "no triangles");
  TriangleMesh degenerate;
  degenerate.vertices = {{0, 0, 0}, {1, 0, 0}};
  degenerate.triangles = {{0, 0, 1}, {1, 1, 1}};
  expect_invalid(make_solid(degenerate, "mesh"), "no triangles left after dropping 2 with a repeated vertex index");
}

TEST(MeshCheck, UnreferencedVerticesAreKeptAndCounted) {
  TriangleMesh cube = unit_cube();
  cube.vertices.push_back({5, 5, 5});
  auto solid = make_solid(cube, "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(1u, solid->report.unreferenced_vertices);
  EXPECT_EQ(9u, solid->report.vertices);
  EXPECT_EQ(9u, solid->mesh.vertices.size());
  EXPECT_TRUE(has_warning(solid->report, "1 unreferenced vertex kept"));
  EXPECT_EQ(0, solid->report.genus);
}

TEST(MeshCheck, SignedVolumeFarFromTheOrigin) {
  TriangleMesh cube = box({1e8, -1e8, 1e8}, {1e8 + 1, -1e8 + 1, 1e8 + 1});
  EXPECT_EQ(1.0, signed_volume(cube));
  auto solid = make_solid(cube, "mesh");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(1.0, solid->report.volume);
  EXPECT_EQ(-1.0, signed_volume(reversed(cube)));
  EXPECT_EQ(0.0, signed_volume(TriangleMesh{}));
}

TEST(MeshCheck, BoundingBoxAndReversed) {
  EXPECT_TRUE(bounding_box(TriangleMesh{}).empty());
  const BoundingBox b = bounding_box(box({-1, 2, -3}, {4, 5, 6}));
  EXPECT_FALSE(b.empty());
  EXPECT_EQ((Vec3{-1, 2, -3}), b.min);
  EXPECT_EQ((Vec3{4, 5, 6}), b.max);
  EXPECT_EQ((Vec3{1.5, 3.5, 1.5}), b.centre());
  const TriangleMesh r = reversed(unit_cube());
  EXPECT_EQ((Triangle{0, 1, 2}), r.triangles[0]);
  EXPECT_EQ(unit_cube().triangles, reversed(r).triangles);
}

TEST(MeshCheck, ErrorCodeNames) {
  EXPECT_STREQ("invalid_mesh", to_string(ErrorCode::kInvalidMesh));
  EXPECT_STREQ("parse", to_string(ErrorCode::kParse));
  EXPECT_STREQ("limit", to_string(ErrorCode::kLimit));
  EXPECT_STREQ("io", to_string(ErrorCode::kIo));
}

// Every shared real mesh reads and validates with the statistics of its README table.
TEST(MeshCheck, SharedMeshesMatchTheirReadme) {
  const fs::path dir = fs::path(CHIHAT_SHARED_DIR) / "meshes";
  if (!fs::exists(dir)) GTEST_SKIP() << dir << " not available";
  struct Row {
    const char* file;
    std::size_t triangles, vertices;
    long genus;
    double volume;
  };
  const Row rows[] = {
      {"plate-holes-1k.ply", 1252, 618, 5, 767362},     {"knight-1k.ply", 1000, 502, 0, 0.0244911},
      {"fixed-top-5k.ply", 4772, 2374, 7, 26449.3},     {"tray-5k.ply", 4520, 2216, 23, 347866},
      {"spot-6k.ply", 5856, 2930, 0, 0.718259},         {"fertility-9k.ply", 9000, 4494, 4, 432186},
      {"bob-11k.ply", 10688, 5344, 1, 0.688918},        {"fandisk-13k.ply", 12946, 6475, 0, 20.2434},
      {"rocker-arm-20k.ply", 20088, 10044, 1, 0.0425136}, {"bumpy-cube-40k.ply", 39936, 19970, 0, 140.357},
      {"armadillo-86k.ply", 86482, 43243, 0, 0.0686187}, {"benchy-225k.ply", 225154, 112569, 5, 15550.5},
      {"igea-269k.ply", 268686, 134345, 0, 0.000278524},
  };
  for (const Row& row : rows) {
    const fs::path path = dir / row.file;
    if (!fs::exists(path)) continue;
    auto solid = load_solid(path);
    ASSERT_TRUE(solid.ok()) << solid.error().message;
    const MeshReport& r = solid->report;
    EXPECT_EQ(row.triangles, r.triangles) << row.file;
    EXPECT_EQ(row.vertices, r.vertices) << row.file;
    EXPECT_EQ(row.genus, r.genus) << row.file;
    EXPECT_EQ(1u, r.components) << row.file;
    EXPECT_NEAR(row.volume, r.volume, 1e-5 * row.volume) << row.file;
    EXPECT_FALSE(r.flipped) << row.file;
    EXPECT_EQ(0u, r.zero_area_triangles) << row.file;
    EXPECT_EQ(0u, r.unreferenced_vertices) << row.file;
    EXPECT_TRUE(r.warnings.empty()) << row.file;
  }
}

}  // namespace
}  // namespace chihat
