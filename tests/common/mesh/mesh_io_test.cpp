// Mesh readers and writer: every format gives the same solid and doubles round-trip exactly.
// Hostile input (a precise error value for every class, never a crash, hang or big allocation):
// mesh_io_bad_input_test.cpp.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>
#include <vector>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "mesh_io_test_support.hpp"
#include "support/temp_dir.hpp"

namespace chihat {
namespace {

namespace fs = std::filesystem;

using test::TempDir;
using namespace test::mesh_io;  // the helpers of mesh_io_test_support.hpp

// ---------------------------------------------------------------------------------------------
// Formats

TEST(MeshIoFormats, FormatFromExtensionIsCaseInsensitive) {
  EXPECT_EQ(MeshFormat::kObj, format_from_extension("a/b.OBJ"));
  EXPECT_EQ(MeshFormat::kOff, format_from_extension("x.off"));
  EXPECT_EQ(MeshFormat::kPly, format_from_extension("x.Ply"));
  EXPECT_EQ(MeshFormat::kStl, format_from_extension("x.stl"));
  EXPECT_EQ(MeshFormat::kUnknown, format_from_extension("x.mesh"));
  EXPECT_EQ(MeshFormat::kUnknown, format_from_extension("noextension"));
  EXPECT_STREQ("ply", to_string(MeshFormat::kPly));
}

TEST(MeshIoFormats, SameSolidFromEveryDoubleFormat) {
  const TriangleMesh box = must_read(data_file("rotated-box.off"));
  ASSERT_EQ(8u, box.vertices.size());
  ASSERT_EQ(12u, box.triangles.size());
  TempDir dir;
  const std::pair<std::string, std::string> files[] = {
      {"box.obj", to_obj(box)},
      {"box.off", to_off(box)},
      {"box-ascii.ply", to_ply_ascii(box)},
      {"box-le.ply", to_ply_binary(box, false)},
      {"box-be.ply", to_ply_binary(box, true)},
  };
  for (const auto& [name, bytes] : files) {
    write_file(dir / name, bytes);
    expect_identical(box, must_read(dir / name), name);
    // Content sniffing must find the same format without the extension.
    auto sniffed = parse_mesh(bytes, MeshFormat::kUnknown, name);
    ASSERT_TRUE(sniffed.ok()) << sniffed.error().message;
    expect_identical(box, *sniffed, name + " (sniffed)");
  }
}

TEST(MeshIoFormats, SameSolidFromEveryFormatGivesTheSameTransform) {
  // The concave polycube has integer coordinates, exact in every format (STL's float too).
  const TriangleMesh solid = must_read(data_file("polycube-t.off"));
  TempDir dir;
  const std::pair<std::string, std::string> files[] = {
      {"p.obj", to_obj(solid)},          {"p.off", to_off(solid)},
      {"p-ascii.ply", to_ply_ascii(solid)}, {"p-le.ply", to_ply_binary(solid, false)},
      {"p-be.ply", to_ply_binary(solid, true)}, {"p-ascii.stl", to_stl_ascii(solid)},
      {"p-binary.stl", to_stl_binary(solid)},
  };
  const std::vector<Vec3> w = {{0, 0, 0}, {0.5, 0, 0}, {0, 1, 0}, {0.25, -0.75, 1.5}, {1e-9, 2e-9, 0}, {3.1, 2.7, -1.3}};
  const auto expected = ExactTransform(make_solid(solid, "reference")->mesh).evaluate(w);
  for (const auto& [name, bytes] : files) {
    write_file(dir / name, bytes);
    auto loaded = load_solid(dir / name);
    ASSERT_TRUE(loaded.ok()) << name << ": " << loaded.error().message;
    const auto got = ExactTransform(loaded->mesh).evaluate(w);
    for (std::size_t i = 0; i < w.size(); ++i) {
      // STL merges vertices in its own order: the same solid up to summation order.
      EXPECT_LT(std::abs(got[i] - expected[i]), 1e-15 * loaded->report.volume) << name << " w #" << i;
    }
  }
}

TEST(MeshIoFormats, StlAsciiAndBinaryMergeVerticesOfACube) {
  for (const char* name : {"rotated-box.off", "unit-cube.off"}) {
    const TriangleMesh box = must_read(data_file(name));
    TempDir dir;
    write_file(dir / "ascii.stl", to_stl_ascii(box));
    write_file(dir / "binary.stl", to_stl_binary(box));
    for (const char* file : {"ascii.stl", "binary.stl"}) {
      const TriangleMesh stl = must_read(dir / file);
      EXPECT_EQ(8u, stl.vertices.size()) << name << " " << file;
      expect_same_as_float(box, stl, std::string(name) + " " + file);
      auto solid = make_solid(stl, file);
      ASSERT_TRUE(solid.ok()) << solid.error().message;
      EXPECT_FALSE(solid->report.flipped);
    }
  }
}

TEST(MeshIoFormats, BinaryStlWhoseHeaderStartsWithSolid) {
  const TriangleMesh box = unit_cube();
  const std::string bytes = to_stl_binary(box, "solid but binary, as some exporters write");
  auto stl = parse(bytes, MeshFormat::kStl);
  ASSERT_TRUE(stl.ok()) << stl.error().message;
  EXPECT_EQ(8u, stl->vertices.size());
  expect_same_as_float(box, *stl, "binary STL with a 'solid' header");
  auto sniffed = parse(bytes, MeshFormat::kUnknown);
  ASSERT_TRUE(sniffed.ok()) << sniffed.error().message;
}

TEST(MeshIoFormats, StlMergesNegativeAndPositiveZero) {
  TriangleMesh box = unit_cube();
  std::string bytes = to_stl_ascii(box);
  // Write -0 for the first corner only; the other corners at the same point stay +0.
  const std::size_t at = bytes.find("vertex 0 0 0");
  ASSERT_NE(std::string::npos, at);
  bytes.replace(at, 12, "vertex -0 -0 -0");
  auto stl = parse(bytes, MeshFormat::kStl);
  ASSERT_TRUE(stl.ok()) << stl.error().message;
  EXPECT_EQ(8u, stl->vertices.size());
}

TEST(MeshIoFormats, MultipleSolidsInOneAsciiStl) {
  const TriangleMesh box = unit_cube();
  std::string bytes = to_stl_ascii(box);
  bytes += bytes;
  auto stl = parse(bytes, MeshFormat::kStl);
  ASSERT_TRUE(stl.ok()) << stl.error().message;
  EXPECT_EQ(24u, stl->triangles.size());
  EXPECT_EQ(8u, stl->vertices.size());
}

TEST(MeshIoFormats, SeventeenDigitValuesRoundTripExactly) {
  const TriangleMesh box = must_read(data_file("rotated-box.off"));
  // The value OpenMesh 9 turns into -0.029739240184426308 (float32).
  EXPECT_EQ(-0.029739239966596331, box.vertices[0].x);
  EXPECT_EQ(0.46055564942293475, box.vertices[1].x);
  EXPECT_EQ(-0.49173833044564585, box.vertices[0].z);
  TempDir dir;
  for (const char* name : {"out.ply", "out.obj"}) {
    auto written = write_mesh(box, dir / name);
    ASSERT_TRUE(written.ok()) << written.error().message;
    expect_identical(box, must_read(dir / name), name);
  }
  // Values that need all 17 digits, and extremes.
  TriangleMesh odd = box;
  odd.vertices[0] = {0.1, 1.0 / 3.0, std::nextafter(1.0, 2.0)};
  odd.vertices[1] = {5e-324, std::numeric_limits<double>::max(), -std::numeric_limits<double>::min()};
  odd.vertices[2] = {-0.0, 123456789.12345678, 1e-300};
  for (const char* name : {"odd.ply", "odd.obj"}) {
    ASSERT_TRUE(write_mesh(odd, dir / name).ok());
    expect_identical(odd, must_read(dir / name), name);
  }
  write_file(dir / "odd.off", to_off(odd));
  expect_identical(odd, must_read(dir / "odd.off"), "odd.off");
}

TEST(MeshIoFormats, WriteFloatPlyRoundsToFloat) {
  const TriangleMesh box = must_read(data_file("rotated-box.off"));
  TempDir dir;
  ASSERT_TRUE(write_mesh(box, dir / "f.ply", true).ok());
  EXPECT_NE(std::string::npos, read_file(dir / "f.ply").find("property float x"));
  const TriangleMesh back = must_read(dir / "f.ply");
  ASSERT_EQ(box.vertices.size(), back.vertices.size());
  for (std::size_t i = 0; i < box.vertices.size(); ++i) {
    for (int a = 0; a < 3; ++a) EXPECT_EQ(static_cast<double>(static_cast<float>(box.vertices[i][a])), back.vertices[i][a]);
  }
  EXPECT_EQ(box.triangles, back.triangles);
}

TEST(MeshIoFormats, WriteIsAtomicAndReportsErrors) {
  const TriangleMesh box = unit_cube();
  TempDir dir;
  write_file(dir / "cube.ply", "old contents");
  ASSERT_TRUE(write_mesh(box, dir / "cube.ply").ok());
  expect_identical(box, must_read(dir / "cube.ply"), "replaced");
  std::size_t entries = 0;
  for (const auto& entry : fs::directory_iterator(dir.path())) {
    ++entries;
    EXPECT_EQ(std::string::npos, entry.path().filename().string().find(".tmp.")) << entry.path();
  }
  EXPECT_EQ(1u, entries);

  auto unsupported = write_mesh(box, dir / "cube.stl");
  ASSERT_FALSE(unsupported.ok());
  EXPECT_EQ(ErrorCode::kInvalidArgument, unsupported.error().code);
  auto missing_dir = write_mesh(box, dir / "no" / "such" / "dir.ply");
  ASSERT_FALSE(missing_dir.ok());
  EXPECT_EQ(ErrorCode::kIo, missing_dir.error().code);
  EXPECT_NE(std::string::npos, missing_dir.error().message.find("dir.ply: ")) << missing_dir.error().message;
}

TEST(MeshIoFormats, QuadCubeOffIsTriangulated) {
  const std::string quads =
      "OFF\n# a cube made of quads\n8 6 12\n"
      "0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n"
      "4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n";
  auto mesh = parse(quads, MeshFormat::kOff);
  ASSERT_TRUE(mesh.ok()) << mesh.error().message;
  ASSERT_EQ(12u, mesh->triangles.size());
  EXPECT_EQ((Triangle{0, 3, 2}), mesh->triangles[0]);  // fan from the first corner
  EXPECT_EQ((Triangle{0, 2, 1}), mesh->triangles[1]);
  EXPECT_DOUBLE_EQ(1.0, signed_volume(*mesh));
  // A pentagon gives three triangles.
  auto pentagon = parse("OFF\n5 1 0\n0 0 0\n1 0 0\n2 1 0\n1 2 0\n0 1 0\n5 0 1 2 3 4\n", MeshFormat::kOff);
  ASSERT_TRUE(pentagon.ok()) << pentagon.error().message;
  EXPECT_EQ(3u, pentagon->triangles.size());
}

TEST(MeshIoFormats, OffVariantsColoursAndComments) {
  const std::string coff =
      "COFF # coloured\n"
      "# comment line\n"
      "4 4 6\n"
      "0 0 0 255 0 0 255\n"
      "1 0 0 0 255 0 255 # trailing comment\n"
      "\n"
      "0 1 0 0 0 255 255\n"
      "0 0 1 1 1 1 1\n"
      "3 0 2 1 1.0 0.0 0.0\n"
      "3 0 1 3\n"
      "3 0 3 2 255 255 255 255\n"
      "3 1 2 3\n";
  auto mesh = parse(coff, MeshFormat::kOff);
  ASSERT_TRUE(mesh.ok()) << mesh.error().message;
  const TriangleMesh tet = must_read(data_file("tetrahedron.off"));
  expect_identical(tet, *mesh, "COFF");
  // Counts on the keyword line, no edge count, CRLF line ends.
  auto compact = parse("OFF 4 4\r\n0 0 0\r\n1 0 0\r\n0 1 0\r\n0 0 1\r\n3 0 2 1\r\n3 0 1 3\r\n3 0 3 2\r\n3 1 2 3\r\n",
                       MeshFormat::kOff);
  ASSERT_TRUE(compact.ok()) << compact.error().message;
  expect_identical(tet, *compact, "compact OFF");
  expect_error(parse("4OFF\n1 1 0\n0 0 0 0\n3 0 0 0\n", MeshFormat::kOff), ErrorCode::kParse, "not supported");
  expect_error(parse("OFF BINARY\n", MeshFormat::kOff), ErrorCode::kParse, "binary OFF is not supported");
}

TEST(MeshIoFormats, ObjNegativeIndicesSlashesAndIgnoredStatements) {
  const std::string obj =
      "# tetrahedron\r\n"
      "mtllib t.mtl\n"
      "o tet\n"
      "g group1\n"
      "s off\n"
      "usemtl red\n"
      "v 0 0 0\n"
      "v 1 0 0 1.0\n"
      "v 0 1 0\n"
      "v 0 0 1 0.5 0.5 0.5\n"
      "vt 0 0\n"
      "vn 0 0 1\n"
      "vp 0.5\n"
      "f -4/1/1 -2/1/1 -3/1/1\n"
      "f 1//1 2//1 4//1\n"
      "f 1/1 4/1 3/1   # comment\n"
      "\tf -3 -2 -1\n"
      "l 1 2\n";
  auto mesh = parse(obj, MeshFormat::kObj);
  ASSERT_TRUE(mesh.ok()) << mesh.error().message;
  expect_identical(must_read(data_file("tetrahedron.off")), *mesh, "OBJ");
  // Relative indices count from the vertices defined so far, not from the end of the file.
  auto later = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nf -4 -3 -1\n", MeshFormat::kObj);
  ASSERT_TRUE(later.ok()) << later.error().message;
  EXPECT_EQ((Triangle{0, 1, 2}), later->triangles[0]);
  EXPECT_EQ((Triangle{0, 1, 3}), later->triangles[1]);
  // Faces may refer to vertices defined further down.
  auto forward = parse("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n", MeshFormat::kObj);
  ASSERT_TRUE(forward.ok()) << forward.error().message;
  // An OBJ quad is fan-triangulated.
  auto quad = parse("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n", MeshFormat::kObj);
  ASSERT_TRUE(quad.ok()) << quad.error().message;
  EXPECT_EQ(2u, quad->triangles.size());
}

// Builds a binary or ASCII PLY of the tetrahedron with extra properties and elements that the
// reader must skip by their sizes, including list properties.
std::string decorated_ply(const char* format) {
  const bool ascii = std::strcmp(format, "ascii") == 0;
  const bool big = std::strcmp(format, "binary_big_endian") == 0;
  std::string s = std::string("ply\nformat ") + format +
                  " 1.0\n"
                  "comment decorated\nobj_info anything\n"
                  "element material 2\nproperty list ushort float weights\nproperty uchar id\n"
                  "element vertex 4\nproperty short flags\nproperty float y\nproperty list uchar double extra\n"
                  "property double x\nproperty uchar red\nproperty int z\n"
                  "element edge 3\nproperty int vertex1\nproperty int vertex2\n"
                  "element face 4\nproperty uint8 pad\nproperty list uint8 uint32 vertex_index\n"
                  "property list int float texcoord\n"
                  "element empty 0\nproperty double nothing\n"
                  "end_header\n";
  const int xyz[4][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  const unsigned faces[4][3] = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  if (ascii) {
    s += "3 0.5 0.25 0.125 7\n0 8\n";
    for (const auto& v : xyz) {
      s += "-1 " + std::to_string(v[1]) + " 2 9.5 -3.25 " + std::to_string(v[0]) + " 200 " + std::to_string(v[2]) + "\n";
    }
    s += "0 1\n1 2\n2 0\n";
    for (const auto& f : faces) {
      s += "9 3 " + std::to_string(f[0]) + " " + std::to_string(f[1]) + " " + std::to_string(f[2]) + " 2 0.5 0.5\n";
    }
    return s;
  }
  put<std::uint16_t>(s, 3, big);
  for (float w : {0.5f, 0.25f, 0.125f}) put<float>(s, w, big);
  s.push_back(7);
  put<std::uint16_t>(s, 0, big);
  s.push_back(8);
  for (const auto& v : xyz) {
    put<std::int16_t>(s, -1, big);
    put<float>(s, static_cast<float>(v[1]), big);
    s.push_back(2);
    put<double>(s, 9.5, big);
    put<double>(s, -3.25, big);
    put<double>(s, v[0], big);
    s.push_back(static_cast<char>(200));
    put<std::int32_t>(s, v[2], big);
  }
  for (int e = 0; e < 3; ++e) {
    put<std::int32_t>(s, e, big);
    put<std::int32_t>(s, (e + 1) % 3, big);
  }
  for (const auto& f : faces) {
    s.push_back(9);
    s.push_back(3);
    for (unsigned i : f) put<std::uint32_t>(s, i, big);
    put<std::int32_t>(s, 2, big);
    put<float>(s, 0.5f, big);
    put<float>(s, 0.5f, big);
  }
  return s;
}

TEST(MeshIoFormats, PlySkipsOtherPropertiesAndElements) {
  const TriangleMesh tet = must_read(data_file("tetrahedron.off"));
  for (const char* format : {"ascii", "binary_little_endian", "binary_big_endian"}) {
    auto mesh = parse(decorated_ply(format), MeshFormat::kPly);
    ASSERT_TRUE(mesh.ok()) << format << ": " << mesh.error().message;
    expect_identical(tet, *mesh, format);
  }
}

TEST(MeshIoFormats, PlyIntegerCoordinatesAndPolygons) {
  std::string s =
      "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty uchar x\nproperty char y\n"
      "property ushort z\nelement face 1\nproperty list int short vertex_indices\nend_header\n";
  const int xyz[4][3] = {{0, 0, 0}, {255, 0, 0}, {255, -128, 0}, {0, 127, 65535}};
  for (const auto& v : xyz) {
    s.push_back(static_cast<char>(v[0]));
    s.push_back(static_cast<char>(v[1]));
    put<std::uint16_t>(s, static_cast<std::uint16_t>(v[2]), false);
  }
  put<std::int32_t>(s, 4, false);
  for (std::int16_t i : {0, 1, 2, 3}) put<std::int16_t>(s, i, false);
  auto mesh = parse(s, MeshFormat::kPly);
  ASSERT_TRUE(mesh.ok()) << mesh.error().message;
  ASSERT_EQ(4u, mesh->vertices.size());
  EXPECT_EQ((Vec3{255, -128, 0}), mesh->vertices[2]);
  EXPECT_EQ((Vec3{0, 127, 65535}), mesh->vertices[3]);
  EXPECT_EQ(2u, mesh->triangles.size());
}

TEST(MeshIoFormats, RealBinaryPlyFromShared) {
  const fs::path knight = shared_meshes() / "knight-1k.ply";
  if (!fs::exists(knight)) GTEST_SKIP() << knight << " not available";
  const TriangleMesh mesh = must_read(knight);
  EXPECT_EQ(1000u, mesh.triangles.size());
  EXPECT_EQ(502u, mesh.vertices.size());
  // float32 data widens exactly: every coordinate is a float.
  for (const Vec3& v : mesh.vertices) {
    for (int a = 0; a < 3; ++a) ASSERT_EQ(static_cast<double>(static_cast<float>(v[a])), v[a]);
  }
  const BoundingBox box = bounding_box(mesh);
  EXPECT_NEAR(0.228402, box.min.x, 1e-6);
  EXPECT_NEAR(0.950226, box.max.y, 1e-6);
}

TEST(MeshIoFormats, ReadMissingFileIsIoError) {
  TempDir dir;
  expect_error(read_mesh(dir / "absent.ply"), ErrorCode::kIo, "cannot open", (dir / "absent.ply").string());
  expect_error(read_mesh(dir.path()), ErrorCode::kIo, "not a regular file");
}

}  // namespace
}  // namespace chihat
