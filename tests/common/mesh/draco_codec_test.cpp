// Draco round trips: lossless keeps every coordinate bit and every oriented triangle; quantized
// stays within its bound; anything that is not a Draco mesh is a precise error.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "chihat/mesh/draco_codec.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/selection.hpp"
#include "support/mesh_compare.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

using test::canonical_faces;

std::span<const std::uint8_t> as_bytes(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

TEST(DracoCodec, LosslessKeepsEveryCoordinateAndOrientation) {
  for (const char* name : {"knight-1k.ply", "plate-holes-1k.ply", "torus-32x16.off", "rotated-box.off"}) {
    const TriangleMesh mesh = test::reference_mesh(name);
    ASSERT_FALSE(mesh.triangles.empty()) << name;
    auto bytes = encode_draco(mesh);
    ASSERT_TRUE(bytes.ok()) << name << ": " << bytes.error().message;
    auto back = decode_draco(as_bytes(*bytes), name);
    ASSERT_TRUE(back.ok()) << name << ": " << back.error().message;
    EXPECT_EQ(back->vertices.size(), mesh.vertices.size()) << name;
    EXPECT_EQ(canonical_faces(*back), canonical_faces(mesh)) << name;
    EXPECT_EQ(signed_volume(*back) > 0, signed_volume(mesh) > 0) << name;
    EXPECT_TRUE(make_solid(*back, name).ok()) << name;
  }
}

// An open piece (a selection's triangles): Edgebreaker splits the vertices where the surface is
// not a disc around them, and the counts encode_draco reports are the decoded mesh's.
TEST(DracoCodec, CountsAreTheDecodedMeshsForAnOpenPiece) {
  const TriangleMesh knight = test::reference_mesh("knight-1k.ply");
  std::vector<std::uint32_t> picked;
  for (std::uint32_t t = 0; t < knight.triangles.size(); t += 3) picked.push_back(t);  // scattered: many boundaries
  const TriangleMesh piece = selected_triangles(knight, picked);
  for (const int bits : {0, 14}) {
    DracoCounts counts;
    auto bytes = encode_draco(piece, {.position_bits = bits}, &counts);
    ASSERT_TRUE(bytes.ok()) << bytes.error().message;
    auto back = decode_draco(as_bytes(*bytes), "piece");
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_EQ(counts.vertices, back->vertices.size()) << bits;
    EXPECT_EQ(counts.triangles, back->triangles.size()) << bits;
    EXPECT_EQ(counts.triangles, picked.size()) << bits;
    EXPECT_GE(counts.vertices, piece.vertices.size()) << bits;
    if (bits == 0) {
      EXPECT_EQ(canonical_faces(*back), canonical_faces(piece));
    }
  }
}

// fuzz_draco: a decoded mesh with vertices at one position did not round-trip losslessly (Draco
// builds its connectivity from positions); shared_positions counts what breaks the promise.
TEST(DracoCodec, SharedPositionsAreCounted) {
  TriangleMesh mesh = test::reference_mesh("unit-cube.off");
  EXPECT_EQ(shared_positions(mesh), 0u);
  mesh.vertices.push_back(mesh.vertices[3]);
  mesh.vertices.push_back(mesh.vertices[3]);
  mesh.vertices.push_back(mesh.vertices[5]);
  EXPECT_EQ(shared_positions(mesh), 3u);
}

TEST(DracoCodec, QuantizedPositionsStayWithinTheirBound) {
  const TriangleMesh mesh = test::reference_mesh("knight-1k.ply");
  const Vec3 extent = bounding_box(mesh).extent();
  const double largest = std::max({extent.x, extent.y, extent.z});
  std::size_t previous = 0;
  for (const int bits : {8, 11, 14}) {
    auto bytes = encode_draco(mesh, {.position_bits = bits});
    ASSERT_TRUE(bytes.ok()) << bytes.error().message;
    if (previous > 0) {
      EXPECT_GT(bytes->size(), previous) << bits << " bits";  // more bits, more bytes
    }
    previous = bytes->size();
    auto back = decode_draco(as_bytes(*bytes), "knight");
    ASSERT_TRUE(back.ok()) << back.error().message;
    ASSERT_EQ(back->triangles.size(), mesh.triangles.size());
    // Each decoded vertex lies within the quantization step of some original vertex; the
    // triangles' volume agrees to the same order.
    const double step = largest / std::ldexp(1.0, bits);
    for (const Vec3& p : back->vertices) {
      double nearest = INFINITY;
      for (const Vec3& q : mesh.vertices) nearest = std::min(nearest, norm(p - q));
      ASSERT_LE(nearest, step) << bits << " bits";
    }
    EXPECT_NEAR(signed_volume(*back) / signed_volume(mesh), 1.0, 200 * step / largest) << bits << " bits";
  }
  auto lossless = encode_draco(mesh);
  ASSERT_TRUE(lossless.ok());
  EXPECT_GT(lossless->size(), previous);
}

TEST(DracoCodec, BadInputIsAPreciseError) {
  const TriangleMesh mesh = test::reference_mesh("tetrahedron.off");
  auto bits = encode_draco(mesh, {.position_bits = 31});
  ASSERT_FALSE(bits.ok());
  EXPECT_EQ(bits.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(bits.error().message.find("position bits"), std::string::npos) << bits.error().message;
  TriangleMesh broken = mesh;
  broken.triangles[1][2] = 99;
  auto range = encode_draco(broken);
  ASSERT_FALSE(range.ok());
  EXPECT_NE(range.error().message.find("triangle 1 uses vertex 99"), std::string::npos) << range.error().message;

  const std::string garbage = "this is not a Draco mesh at all";
  auto not_draco = decode_draco(as_bytes(garbage), "upload.drc");
  ASSERT_FALSE(not_draco.ok());
  EXPECT_EQ(not_draco.error().code, ErrorCode::kParse);
  EXPECT_NE(not_draco.error().message.find("upload.drc"), std::string::npos);

  auto good = encode_draco(test::reference_mesh("knight-1k.ply"));
  ASSERT_TRUE(good.ok());
  for (const std::size_t keep : {std::size_t{0}, std::size_t{5}, good->size() / 2, good->size() - 1}) {
    auto cut = decode_draco(as_bytes(good->substr(0, keep)), "cut.drc");
    EXPECT_FALSE(cut.ok()) << keep << " bytes";
  }
  auto limited = decode_draco(as_bytes(*good), "big.drc", {.max_vertices = 10});
  ASSERT_FALSE(limited.ok());
  EXPECT_EQ(limited.error().code, ErrorCode::kLimit);
}

}  // namespace
}  // namespace chihat
