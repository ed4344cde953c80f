// Mesh readers and writer: every format gives the same solid, doubles round-trip exactly, and
// every class of hostile input gives a precise error value (never a crash, hang or big allocation).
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
#include "support/temp_dir.hpp"

namespace chihat {
namespace {

namespace fs = std::filesystem;

// The reference solids live in tests/data/reference (shared with the transform tests); a copy in
// tests/data itself is accepted too.
fs::path data_file(const std::string& name) {
  const fs::path data = CHIHAT_TEST_DATA_DIR;
  if (fs::exists(data / "reference" / name)) return data / "reference" / name;
  return data / name;
}

fs::path shared_meshes() { return fs::path(CHIHAT_SHARED_DIR) / "meshes"; }

using test::TempDir;

void write_file(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << path;
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TriangleMesh must_read(const fs::path& path, const MeshLimits& limits = {}) {
  auto mesh = read_mesh(path, limits);
  EXPECT_TRUE(mesh.ok()) << (mesh.ok() ? "" : mesh.error().message);
  return mesh.ok() ? std::move(mesh).value() : TriangleMesh{};
}

// ---- small independent writers (the library only writes PLY and OBJ)

std::string g17(double x) {
  char buffer[40];
  std::snprintf(buffer, sizeof buffer, "%.17g", x);
  return buffer;
}

std::string to_off(const TriangleMesh& m) {
  std::string s = "OFF\n" + std::to_string(m.vertices.size()) + " " + std::to_string(m.triangles.size()) + " 0\n";
  for (const Vec3& v : m.vertices) s += g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) {
    s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  }
  return s;
}

std::string to_obj(const TriangleMesh& m) {
  std::string s = "# test\nmtllib x.mtl\no box\n";
  for (const Vec3& v : m.vertices) s += "v " + g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) {
    s += "f " + std::to_string(t[0] + 1) + " " + std::to_string(t[1] + 1) + " " + std::to_string(t[2] + 1) + "\n";
  }
  return s;
}

std::string ply_header(const char* format, const TriangleMesh& m, const char* coordinate_type) {
  return std::string("ply\nformat ") + format + " 1.0\ncomment test\nelement vertex " +
         std::to_string(m.vertices.size()) + "\nproperty " + coordinate_type + " x\nproperty " + coordinate_type +
         " y\nproperty " + coordinate_type + " z\nelement face " + std::to_string(m.triangles.size()) +
         "\nproperty list uchar int vertex_indices\nend_header\n";
}

std::string to_ply_ascii(const TriangleMesh& m) {
  std::string s = ply_header("ascii", m, "double");
  for (const Vec3& v : m.vertices) s += g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) {
    s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  }
  return s;
}

template <class T>
void put(std::string& out, T value, bool big_endian) {
  char raw[sizeof(T)];
  std::memcpy(raw, &value, sizeof(T));
  const bool host_big = std::endian::native == std::endian::big;
  if (big_endian != host_big) std::reverse(std::begin(raw), std::end(raw));
  out.append(raw, sizeof(T));
}

std::string to_ply_binary(const TriangleMesh& m, bool big_endian) {
  std::string s = ply_header(big_endian ? "binary_big_endian" : "binary_little_endian", m, "double");
  for (const Vec3& v : m.vertices) {
    for (int a = 0; a < 3; ++a) put<double>(s, v[a], big_endian);
  }
  for (const Triangle& t : m.triangles) {
    s.push_back(3);
    for (const std::uint32_t i : t) put<std::int32_t>(s, static_cast<std::int32_t>(i), big_endian);
  }
  return s;
}

std::string to_stl_ascii(const TriangleMesh& m) {
  std::string s = "solid test\n";
  for (const Triangle& t : m.triangles) {
    s += "  facet normal 0 0 0\n    outer loop\n";
    for (const std::uint32_t i : t) {
      const Vec3& v = m.vertices[i];
      s += "      vertex " + g17(static_cast<float>(v.x)) + " " + g17(static_cast<float>(v.y)) + " " +
           g17(static_cast<float>(v.z)) + "\n";
    }
    s += "    endloop\n  endfacet\n";
  }
  return s + "endsolid test\n";
}

std::string to_stl_binary(const TriangleMesh& m, const std::string& header = "binary test") {
  std::string s = header;
  s.resize(80, ' ');
  put<std::uint32_t>(s, static_cast<std::uint32_t>(m.triangles.size()), false);
  for (const Triangle& t : m.triangles) {
    for (int k = 0; k < 3; ++k) put<float>(s, 0.0f, false);
    for (const std::uint32_t i : t) {
      for (int a = 0; a < 3; ++a) put<float>(s, static_cast<float>(m.vertices[i][a]), false);
    }
    s.append(2, '\0');
  }
  return s;
}

void expect_identical(const TriangleMesh& expected, const TriangleMesh& actual, const std::string& what) {
  ASSERT_EQ(expected.vertices.size(), actual.vertices.size()) << what;
  ASSERT_EQ(expected.triangles.size(), actual.triangles.size()) << what;
  for (std::size_t i = 0; i < expected.vertices.size(); ++i) {
    EXPECT_EQ(expected.vertices[i], actual.vertices[i]) << what << " vertex " << i;
  }
  for (std::size_t i = 0; i < expected.triangles.size(); ++i) {
    EXPECT_EQ(expected.triangles[i], actual.triangles[i]) << what << " triangle " << i;
  }
}

// STL has float coordinates and no shared vertices: compare corner by corner against the
// float-rounded original, which the reader must reproduce exactly (widening is exact).
void expect_same_as_float(const TriangleMesh& expected, const TriangleMesh& actual, const std::string& what) {
  ASSERT_EQ(expected.triangles.size(), actual.triangles.size()) << what;
  for (std::size_t t = 0; t < expected.triangles.size(); ++t) {
    for (int k = 0; k < 3; ++k) {
      const Vec3 e = expected.vertices[expected.triangles[t][k]];
      const Vec3 a = actual.vertices[actual.triangles[t][k]];
      for (int axis = 0; axis < 3; ++axis) {
        EXPECT_EQ(static_cast<double>(static_cast<float>(e[axis])), a[axis]) << what << " triangle " << t;
        EXPECT_NEAR(e[axis], a[axis], 1e-7 * (1 + std::abs(e[axis]))) << what;
      }
    }
  }
}

// Errors: the expected code, "name: " prefix, one line, and a telling substring.
void expect_error(const Result<TriangleMesh>& result, ErrorCode code, const std::string& substring,
                  const std::string& name = "") {
  ASSERT_FALSE(result.ok()) << "expected an error containing: " << substring;
  const Error& error = result.error();
  EXPECT_EQ(code, error.code) << to_string(error.code) << ": " << error.message;
  EXPECT_NE(std::string::npos, error.message.find(substring)) << error.message;
  EXPECT_EQ(std::string::npos, error.message.find('\n')) << error.message;
  if (!name.empty()) {
    EXPECT_EQ(0u, error.message.rfind(name + ": ", 0)) << error.message;
  }
}

Result<TriangleMesh> parse(const std::string& bytes, MeshFormat format, const MeshLimits& limits = {}) {
  return parse_mesh(bytes, format, "input", limits);
}

TriangleMesh unit_cube() { return must_read(data_file("unit-cube.off")); }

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

// ---------------------------------------------------------------------------------------------
// Hostile input: one test per class.

TEST(MeshIoBadInput, EmptyFile) {
  TempDir dir;
  for (const char* name : {"empty.off", "empty.obj", "empty.ply", "empty.stl", "empty.mesh"}) {
    write_file(dir / name, "");
    expect_error(read_mesh(dir / name), ErrorCode::kParse, "empty input", (dir / name).string());
  }
  expect_error(parse("  \n\n", MeshFormat::kOff), ErrorCode::kParse, "empty input");
  expect_error(parse("# only a comment\n", MeshFormat::kObj), ErrorCode::kParse, "empty input");
}

TEST(MeshIoBadInput, GarbageBytes) {
  std::string garbage;
  std::uint32_t state = 12345;
  for (int i = 0; i < 4096; ++i) {
    state = state * 1664525u + 1013904223u;
    garbage.push_back(static_cast<char>(state >> 24));
  }
  garbage[0] = '\0';
  expect_error(parse(garbage, MeshFormat::kUnknown), ErrorCode::kParse, "unrecognised mesh format");
  expect_error(parse(garbage, MeshFormat::kPly), ErrorCode::kParse, "not a PLY file");
  expect_error(parse(garbage, MeshFormat::kOff), ErrorCode::kParse, "expected a vertex count");
  expect_error(parse(garbage, MeshFormat::kObj), ErrorCode::kParse, "unknown OBJ statement");
  expect_error(parse(garbage, MeshFormat::kStl), ErrorCode::kParse, "binary STL");
  // Every prefix of a valid file, and random single-byte corruptions, give values, never crashes.
  const std::string valid = to_ply_binary(unit_cube(), false);
  for (std::size_t n = 0; n < valid.size(); ++n) {
    auto prefix = parse(valid.substr(0, n), MeshFormat::kPly);
    EXPECT_FALSE(prefix.ok()) << n;
  }
  for (const std::string& source : {valid, to_off(unit_cube()), to_obj(unit_cube()), to_stl_binary(unit_cube()),
                                    to_stl_ascii(unit_cube()), to_ply_ascii(unit_cube())}) {
    for (int i = 0; i < 300; ++i) {
      std::string copy = source;
      state = state * 1664525u + 1013904223u;
      copy[state % copy.size()] = static_cast<char>(state >> 24);
      auto result = parse_mesh(copy, MeshFormat::kUnknown, "fuzz");
      if (!result.ok()) {
        EXPECT_EQ(std::string::npos, result.error().message.find('\n')) << result.error().message;
      }
    }
  }
}

TEST(MeshIoBadInput, UnknownExtensionWithNonMeshContent) {
  const fs::path path = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "hello.xyz";
  expect_error(read_mesh(path), ErrorCode::kParse, "line 1: unknown OBJ statement 'hello'", path.string());
  expect_error(read_mesh(path), ErrorCode::kParse, "(format detected from content: obj)");
  // Control bytes in a token are escaped so the message stays one line.
  expect_error(parse("v 1 2 \x01x\n", MeshFormat::kObj), ErrorCode::kParse, "got '\\x01x'");
  expect_error(parse("surf 0 1 0 1 1 2 3\n", MeshFormat::kObj), ErrorCode::kParse, "free-form");
}

TEST(MeshIoBadInput, PlyHeaderBombFailsFast) {
  const auto start = std::chrono::steady_clock::now();
  const std::string header =
      "ply\nformat binary_little_endian 1.0\nelement vertex 2000000000\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
  const std::string bytes = header + std::string(1024 - header.size(), '\0');
  expect_error(parse(bytes, MeshFormat::kPly), ErrorCode::kLimit, "2000000000 vertices, more than the limit");
  // With limits that allow the count, the data size exposes the lie before anything is reserved.
  MeshLimits generous;
  generous.max_vertices = std::size_t{4'000'000'000};
  expect_error(parse(bytes, MeshFormat::kPly, generous), ErrorCode::kParse,
               "expected 2000000000 vertices, data ends at vertex 70");
  // ASCII headers and the other counting formats.
  const std::string ascii_bomb =
      "ply\nformat ascii 1.0\nelement vertex 40000000\nproperty double x\nproperty double y\nproperty double z\n"
      "element face 90000000\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n";
  expect_error(parse(ascii_bomb, MeshFormat::kPly), ErrorCode::kParse, "expected 40000000 vertices, data ends at vertex 1");
  expect_error(parse("OFF\n40000000 90000000 0\n0 0 0\n", MeshFormat::kOff), ErrorCode::kParse,
               "expected 40000000 vertices, data ends at vertex 1");
  expect_error(parse("OFF\n3 99999999999 0\n", MeshFormat::kOff), ErrorCode::kLimit, "more than the limit");
  expect_error(parse("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2000000000 0 1 2\n", MeshFormat::kOff), ErrorCode::kParse,
               "more than the data holds");
  std::string stl_bomb(80, 'x');
  put<std::uint32_t>(stl_bomb, 4'000'000'000u, false);
  expect_error(parse(stl_bomb, MeshFormat::kStl), ErrorCode::kParse, "expected 4000000000 triangles, data ends at triangle 0");
  std::string stl_lie(80, 'x');
  put<std::uint32_t>(stl_lie, 90'000'000u, false);
  stl_lie += std::string(500, '\0');
  expect_error(parse(stl_lie, MeshFormat::kStl), ErrorCode::kParse, "expected 90000000 triangles, data ends at triangle 10");
  // Elements the reader skips: a huge count of empty records, and of records with lists.
  const std::string skip_bomb =
      "ply\nformat binary_little_endian 1.0\nelement nothing 9000000000000000000\n"
      "element junk 9000000000000000000\nproperty list uchar int stuff\n"
      "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n" + std::string(100, '\0');
  expect_error(parse(skip_bomb, MeshFormat::kPly), ErrorCode::kParse,
               "expected 9000000000000000000 'junk' elements, data ends at 'junk' element 100");
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "ply-header-bomb.ply";
  expect_error(read_mesh(file), ErrorCode::kLimit, "2000000000 vertices");
  const fs::path faces = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "ply-face-bomb.ply";
  expect_error(read_mesh(faces), ErrorCode::kParse, "expected 90000000 faces, data ends at face 1");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_LT(seconds, 2.0);
}

TEST(MeshIoBadInput, TruncatedBinaryPly) {
  for (const bool big : {false, true}) {
    const std::string full = to_ply_binary(unit_cube(), big);
    const std::size_t header = full.find("end_header\n") + 11;
    // Cut inside face 5 (vertices are 24 bytes each, faces 13).
    expect_error(parse(full.substr(0, header + 8 * 24 + 5 * 13 + 7), MeshFormat::kPly), ErrorCode::kParse,
                 "expected 12 faces, data ends at face 5");
    expect_error(parse(full.substr(0, header + 3 * 24 + 5), MeshFormat::kPly), ErrorCode::kParse,
                 "expected 8 vertices, data ends at vertex 3");
    // Extra bytes mean the header does not describe the data.
    expect_error(parse(full + "junk", MeshFormat::kPly), ErrorCode::kParse, "unexpected data after the last element");
    auto newline = parse(full + "\n", MeshFormat::kPly);
    EXPECT_TRUE(newline.ok());
  }
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "truncated-le.ply";
  expect_error(read_mesh(file), ErrorCode::kParse, "expected 12 faces, data ends at face 5");
  // A real file cut at face 17.
  const fs::path knight = shared_meshes() / "knight-1k.ply";
  if (fs::exists(knight)) {
    const std::string bytes = read_file(knight);
    const std::size_t header = bytes.find("end_header\n") + 11;
    expect_error(parse(bytes.substr(0, header + 502 * 12 + 17 * 13 + 6), MeshFormat::kPly), ErrorCode::kParse,
                 "expected 1000 faces, data ends at face 17");
  }
}

TEST(MeshIoBadInput, TruncatedBinaryStl) {
  const std::string full = to_stl_binary(unit_cube());
  expect_error(parse(full.substr(0, 84 + 7 * 50 + 20), MeshFormat::kStl), ErrorCode::kParse,
               "expected 12 triangles, data ends at triangle 7");
  expect_error(parse(full + "xy", MeshFormat::kStl), ErrorCode::kParse, "but the file has");
  expect_error(parse(full.substr(0, 60), MeshFormat::kStl), ErrorCode::kParse, "too short");
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "truncated.stl";
  expect_error(read_mesh(file), ErrorCode::kParse, "expected 12 triangles, data ends at triangle 7");
  // ASCII STL cut short.
  const std::string ascii = to_stl_ascii(unit_cube());
  expect_error(parse(ascii.substr(0, ascii.size() / 2), MeshFormat::kStl), ErrorCode::kParse, "data ends inside");
  const fs::path no_end = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "missing-endsolid.stl";
  expect_error(read_mesh(no_end), ErrorCode::kParse, "no 'endsolid'");
}

TEST(MeshIoBadInput, AsciiOffWithTooFewVertices) {
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "too-few-vertices.off";
  expect_error(read_mesh(file), ErrorCode::kParse, "expected 8 vertices, data ends at vertex 2", file.string());
  std::string off = to_off(unit_cube());
  expect_error(parse(off.substr(0, off.rfind("3 3 0 4")), MeshFormat::kOff), ErrorCode::kParse,
               "expected 12 faces, data ends at face 10");
  expect_error(parse(off + "3 0 1 2\n", MeshFormat::kOff), ErrorCode::kParse, "unexpected data after the last face");
  const std::string ply = to_ply_ascii(unit_cube());
  expect_error(parse(ply.substr(0, ply.find("3 0 2 1")), MeshFormat::kPly), ErrorCode::kParse,
               "expected 12 faces, data ends at face 0");
}

TEST(MeshIoBadInput, NanAndInfCoordinates) {
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "nan-vertex.off";
  expect_error(read_mesh(file), ErrorCode::kParse, "vertex 3 (line 6): coordinate y is nan");
  expect_error(parse("OFF\n3 1 0\n0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n", MeshFormat::kOff), ErrorCode::kParse,
               "vertex 1 (line 4): coordinate y is inf");
  expect_error(parse("OFF\n3 1 0\n0 0 0\n1 0 -1e999\n0 1 0\n3 0 1 2\n", MeshFormat::kOff), ErrorCode::kParse,
               "coordinate z is -inf");
  expect_error(parse("v 0 0 0\nv NaN 0 0\nv 0 1 0\nf 1 2 3\n", MeshFormat::kObj), ErrorCode::kParse,
               "vertex 1 (line 2): coordinate x is nan");
  expect_error(parse("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 -infinity\n3 0 1 2\n",
                     MeshFormat::kPly),
               ErrorCode::kParse, "vertex 2 (line 12): coordinate z is -inf");
  TriangleMesh box = unit_cube();
  box.vertices[5].x = std::numeric_limits<double>::quiet_NaN();
  expect_error(parse(to_ply_binary(box, true), MeshFormat::kPly), ErrorCode::kParse, "vertex 5: coordinate x is nan");
  expect_error(parse(to_stl_binary(box), MeshFormat::kStl), ErrorCode::kParse, "coordinate x is nan");
  expect_error(parse(to_stl_ascii(box), MeshFormat::kStl), ErrorCode::kParse, "coordinate x is nan");
  // Subnormal and underflowing values are finite and accepted.
  auto tiny = parse("OFF\n3 1 0\n0 0 0\n1e-320 0 1e-400\n0 1 0\n3 0 1 2\n", MeshFormat::kOff);
  ASSERT_TRUE(tiny.ok()) << tiny.error().message;
  EXPECT_EQ(1e-320, tiny->vertices[1].x);
  EXPECT_EQ(0.0, tiny->vertices[1].z);
}

TEST(MeshIoBadInput, FaceIndexOutOfRange) {
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "index-out-of-range.obj";
  expect_error(read_mesh(file), ErrorCode::kParse, "face 5 (line 14): vertex index 99 out of range [1, 8]");
  expect_error(parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", MeshFormat::kObj), ErrorCode::kParse,
               "relative vertex index -4 refers before the first vertex");
  expect_error(parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", MeshFormat::kObj), ErrorCode::kParse,
               "vertex index 0 is invalid");
  std::string off = to_off(unit_cube());
  off.replace(off.find("3 0 5 4"), 7, "3 0 5 8");
  expect_error(parse(off, MeshFormat::kOff), ErrorCode::kParse, "face 5 (line 16): vertex index 8 out of range [0, 8)");
  off.replace(off.find("3 0 5 8"), 7, "3 0 -5 4");
  expect_error(parse(off, MeshFormat::kOff), ErrorCode::kParse, "vertex index -5 out of range [0, 8)");
  TriangleMesh box = unit_cube();
  box.triangles[7][1] = 4'000'000'000u;
  expect_error(parse(to_ply_binary(box, false), MeshFormat::kPly), ErrorCode::kParse,
               "face 7: vertex index -294967296 out of range [0, 8)");
}

TEST(MeshIoBadInput, FaceWithTwoVertices) {
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "two-vertex-face.off";
  expect_error(read_mesh(file), ErrorCode::kParse, "face 4 (line 15): has 2 vertices, at least 3 needed");
  expect_error(parse("v 0 0 0\nv 1 0 0\nf 1 2\n", MeshFormat::kObj), ErrorCode::kParse,
               "face 0 (line 3): has 2 vertices, at least 3 needed");
  std::string ply = to_ply_binary(unit_cube(), false);
  const std::size_t first_face = ply.find("end_header\n") + 11 + 8 * 24;
  ply[first_face + 13] = 2;
  expect_error(parse(ply, MeshFormat::kPly), ErrorCode::kParse, "face 1: has 2 vertices, at least 3 needed");
  std::string stl = to_stl_ascii(unit_cube());
  const std::size_t loop = stl.find("outer loop\n") + 11;
  stl.erase(loop, stl.find("endloop") - loop);
  expect_error(parse(stl, MeshFormat::kStl), ErrorCode::kParse, "facet 0 (line 4): has 0 vertices");
}

TEST(MeshIoBadInput, FileOverMaxFileBytes) {
  MeshLimits small;
  small.max_file_bytes = 100;
  const fs::path file = data_file("unit-cube.off");  // 155 bytes
  expect_error(read_mesh(file, small), ErrorCode::kLimit, "155 bytes, more than the limit of 100", file.string());
  expect_error(parse(read_file(file), MeshFormat::kOff, small), ErrorCode::kLimit, "more than the limit of 100");
  // Count limits, too.
  MeshLimits few;
  few.max_vertices = 4;
  few.max_triangles = 6;
  expect_error(read_mesh(file, few), ErrorCode::kLimit, "8 vertices, more than the limit of 4");
  few.max_vertices = 8;
  expect_error(read_mesh(file, few), ErrorCode::kLimit, "12 triangles, more than the limit of 6");
  expect_error(parse(to_obj(unit_cube()), MeshFormat::kObj, few), ErrorCode::kLimit, "more than the limit of 6");
  expect_error(parse(to_stl_ascii(unit_cube()), MeshFormat::kStl, few), ErrorCode::kLimit, "more than the limit of 6");
  expect_error(parse(to_stl_binary(unit_cube()), MeshFormat::kStl, few), ErrorCode::kLimit, "more than the limit of 6");
  few.max_triangles = 100;
  few.max_vertices = 7;
  expect_error(parse(to_stl_binary(unit_cube()), MeshFormat::kStl, few), ErrorCode::kLimit, "more than the limit of 7");
}

TEST(MeshIoBadInput, NonNumericToken) {
  const fs::path file = fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "not-a-number.ply";
  expect_error(read_mesh(file), ErrorCode::kParse, "vertex 1 (line 11): expected a number, got 'abc'");
  expect_error(parse("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 zero\n3 0 1 2\n", MeshFormat::kOff), ErrorCode::kParse,
               "vertex 2 (line 5): expected a number, got 'zero'");
  expect_error(parse("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n", MeshFormat::kOff), ErrorCode::kParse,
               "face 0 (line 6): expected a vertex index, got '1.5'");
  expect_error(parse("OFF\nthree 1 0\n", MeshFormat::kOff), ErrorCode::kParse, "line 2: expected a vertex count, got 'three'");
  expect_error(parse("v 0 0 0\nv 1 0x10 0\n", MeshFormat::kObj), ErrorCode::kParse,
               "vertex 1 (line 2): expected a number, got '0x10'");
  expect_error(parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 c\n", MeshFormat::kObj), ErrorCode::kParse,
               "expected a vertex index, got 'c'");
  expect_error(parse("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 one\n", MeshFormat::kStl), ErrorCode::kParse,
               "line 4: expected a number, got 'one'");
  expect_error(parse("solid x\nfacet nromal 0 0 1\n", MeshFormat::kStl), ErrorCode::kParse,
               "line 2: expected 'normal', got 'nromal'");
  // Leading '+' is accepted, as some writers emit it.
  auto plus = parse("OFF\n3 1 0\n+0 0 0\n1 +0.5e+0 0\n0 1 0\n3 0 +1 2\n", MeshFormat::kOff);
  ASSERT_TRUE(plus.ok()) << plus.error().message;
  EXPECT_EQ(0.5, plus->vertices[1].y);
}

TEST(MeshIoBadInput, MalformedPlyHeaders) {
  const std::string prefix = "ply\nformat binary_little_endian 1.0\n";
  const std::string vertex = "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n";
  const std::string face = "element face 1\nproperty list uchar int vertex_indices\n";
  expect_error(parse(read_file(fs::path(CHIHAT_TEST_DATA_DIR) / "bad" / "no-end-header.ply"), MeshFormat::kPly),
               ErrorCode::kParse, "no end_header");
  expect_error(parse(prefix + vertex + face, MeshFormat::kPly), ErrorCode::kParse, "no end_header");
  expect_error(parse("ply\n" + vertex + face + "end_header\n", MeshFormat::kPly), ErrorCode::kParse, "no format line");
  expect_error(parse("ply\nformat binary_middle_endian 1.0\n", MeshFormat::kPly), ErrorCode::kParse,
               "PLY header line 2: unknown PLY format 'binary_middle_endian'");
  expect_error(parse(prefix + "element vertex 3\nproperty float128 x\n", MeshFormat::kPly), ErrorCode::kParse,
               "PLY header line 4: unknown property type 'float128'");
  expect_error(parse(prefix + "property float x\n", MeshFormat::kPly), ErrorCode::kParse, "property before any element");
  expect_error(parse(prefix + face + "end_header\n", MeshFormat::kPly), ErrorCode::kParse, "no 'vertex' element");
  expect_error(parse(prefix + vertex + "end_header\n", MeshFormat::kPly), ErrorCode::kParse, "no 'face' element");
  expect_error(parse(prefix + "element vertex 3\nproperty float x\nproperty float y\n" + face + "end_header\n",
                     MeshFormat::kPly),
               ErrorCode::kParse, "no property 'z'");
  expect_error(parse(prefix + vertex + "element face 1\nproperty list uchar float vertex_indices\nend_header\n",
                     MeshFormat::kPly),
               ErrorCode::kParse, "integer type");
  expect_error(parse(prefix + vertex + "element face 1\nproperty list float int vertex_indices\nend_header\n",
                     MeshFormat::kPly),
               ErrorCode::kParse, "list count type must be an integer type");
  expect_error(parse(prefix + vertex + "element face 1\nproperty int vertex_indices\nend_header\n", MeshFormat::kPly),
               ErrorCode::kParse, "is not a list");
  expect_error(parse(prefix + "element vertex -3\n", MeshFormat::kPly), ErrorCode::kParse, "expected 'element <name> <count>'");
  expect_error(parse(prefix + vertex + vertex, MeshFormat::kPly), ErrorCode::kParse, "second 'vertex' element");
  expect_error(parse(prefix + "bogus line\n", MeshFormat::kPly), ErrorCode::kParse, "unknown header keyword 'bogus'");
  expect_error(parse("ply\nformat ascii 2.0\n", MeshFormat::kPly), ErrorCode::kParse, "unsupported PLY version");
  expect_error(parse(prefix + "element vertex 3\nproperty float x\nproperty float x\n", MeshFormat::kPly),
               ErrorCode::kParse, "PLY header line 5: duplicate property 'x'");
  expect_error(parse(prefix + vertex + face + "property list uchar int vertex_index\nend_header\n", MeshFormat::kPly),
               ErrorCode::kParse, "second face index list");
  // A header with very many properties is handled in O(P log P), not quadratically.
  std::string wide = prefix + vertex;
  for (int i = 0; i < 50'000; ++i) wide += "property uchar p" + std::to_string(i) + "\n";
  wide += face + "end_header\n";
  const auto start = std::chrono::steady_clock::now();
  expect_error(parse(wide, MeshFormat::kPly), ErrorCode::kParse, "expected 3 vertices, data ends at vertex 0");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 2.0);
}

// The bad-input catalogue of files (docs/RELIABILITY.md): every committed hostile file, what it
// is, and the exact error load_solid gives (after the "<path>: " prefix), checked byte for byte.
// Header bombs and 2 GB claims must also fail fast, before anything of the announced size is
// allocated.
TEST(MeshIoBadInput, CorpusOfHostileFiles) {
  struct Case {
    const char* file;
    ErrorCode code;
    const char* what;
    const char* message;
  };
  const Case cases[] = {
      {"empty.off", ErrorCode::kParse, "empty",
       "empty input"},
      {"comments-only.obj", ErrorCode::kParse, "empty",
       "empty input (no OBJ statements)"},
      {"garbage.bin", ErrorCode::kParse, "binary garbage",
       "unrecognised mesh format: binary data that is not PLY, OFF or binary STL"},
      {"hello.xyz", ErrorCode::kParse, "text that is no mesh",
       "line 1: unknown OBJ statement 'hello' (format detected from content: obj)"},
      {"ply-header-bomb.ply", ErrorCode::kLimit, "header bomb (2e9 vertices)",
       "header announces 2000000000 vertices, more than the limit of 50000000"},
      {"ply-vertex-4e9.ply", ErrorCode::kLimit, "header bomb: 'element vertex 4000000000'",
       "header announces 4000000000 vertices, more than the limit of 50000000"},
      {"ply-count-overflow.ply", ErrorCode::kParse, "count beyond 64 bits",
       "PLY header line 3: expected 'element <name> <count>'"},
      {"off-header-bomb.off", ErrorCode::kLimit, "header bomb: 2e9 vertices, 4e9 faces",
       "header announces 2000000000 vertices, more than the limit of 50000000"},
      {"ply-face-bomb.ply", ErrorCode::kParse, "2 GB claim: 9e7 faces in a small file",
       "expected 90000000 faces, data ends at face 1"},
      {"ply-list-bomb.ply", ErrorCode::kParse, "list count 4e9",
       "expected 1 faces, data ends at face 0"},
      {"stl-2g-triangles.stl", ErrorCode::kParse, "2^31 triangles claimed (107 GB)",
       "binary STL: expected 2147483648 triangles, data ends at triangle 2"},
      {"stl-max-triangles.stl", ErrorCode::kParse, "2^32-1 triangles claimed",
       "binary STL: expected 4294967295 triangles, data ends at triangle 1"},
      {"truncated-le.ply", ErrorCode::kParse, "truncated",
       "expected 12 faces, data ends at face 5"},
      {"truncated.stl", ErrorCode::kParse, "truncated",
       "binary STL: expected 12 triangles, data ends at triangle 7"},
      {"too-few-vertices.off", ErrorCode::kParse, "truncated",
       "expected 8 vertices, data ends at vertex 2 (line 5)"},
      {"missing-endsolid.stl", ErrorCode::kParse, "truncated",
       "data ends inside a solid (no 'endsolid') (line 9)"},
      {"no-end-header.ply", ErrorCode::kParse, "truncated header",
       "PLY header has no end_header line"},
      {"nan-vertex.off", ErrorCode::kParse, "NaN",
       "vertex 3 (line 6): coordinate y is nan"},
      {"nan.stl", ErrorCode::kParse, "NaN",
       "triangle 0, corner 1: coordinate x is nan"},
      {"inf-vertex.obj", ErrorCode::kParse, "infinity",
       "vertex 1 (line 2): coordinate x is inf"},
      {"not-a-number.ply", ErrorCode::kParse, "not a number",
       "vertex 1 (line 11): expected a number, got 'abc'"},
      {"nul-bytes.off", ErrorCode::kParse, "NUL bytes",
       "vertex 1 (line 4): expected a number, got '\\x00'"},
      {"index-out-of-range.obj", ErrorCode::kParse, "out-of-range index",
       "face 5 (line 14): vertex index 99 out of range [1, 8]"},
      {"obj-relative-index.obj", ErrorCode::kParse, "out-of-range index",
       "face 0 (line 4): relative vertex index -4 refers before the first vertex (3 defined so far)"},
      {"ply-index-out-of-range.ply", ErrorCode::kParse, "out-of-range index",
       "face 0: vertex index 7 out of range [0, 3)"},
      {"ply-negative-index.ply", ErrorCode::kParse, "negative index",
       "face 0: vertex index -1 out of range [0, 3)"},
      {"two-vertex-face.off", ErrorCode::kParse, "degenerate face",
       "face 4 (line 15): has 2 vertices, at least 3 needed"},
      {"open-box.off", ErrorCode::kInvalidMesh, "open",
       "open mesh: edge (2, 0) of triangle 0 has no opposite triangle; 3 boundary edges in total"},
      {"flipped-face.off", ErrorCode::kInvalidMesh, "flipped",
       "triangles 2 and 3 both use edge (6, 4) in the same direction: inconsistent orientation (flipped faces?); 3 such edges in total"},
      {"fin.off", ErrorCode::kInvalidMesh, "non-manifold",
       "edge (4, 5) is shared by 3 triangles (non-manifold): triangles 2, 5, 12; 1 non-manifold edge in total; also 2 boundary edges"},
      {"flat.off", ErrorCode::kInvalidMesh, "zero volume",
       "volume is zero: signed volume 0 against a bounding box volume of 0 (flat, or shells that cancel)"},
  };
  const fs::path bad = fs::path(CHIHAT_TEST_DATA_DIR) / "bad";
  std::size_t files = 0;
  for (const auto& entry : fs::directory_iterator(bad)) {
    ++files;
    EXPECT_LT(fs::file_size(entry.path()), 10'000u) << entry.path();
  }
  EXPECT_EQ(std::size(cases), files) << "every file in tests/data/bad needs a case here";
  for (const Case& c : cases) {
    SCOPED_TRACE(std::string(c.file) + " (" + c.what + ")");
    const fs::path path = bad / c.file;
    const auto start = std::chrono::steady_clock::now();
    auto solid = load_solid(path);
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 1.0);
    ASSERT_FALSE(solid.ok());
    EXPECT_EQ(c.code, solid.error().code) << solid.error().message;
    EXPECT_EQ(solid.error().message, path.string() + ": " + c.message);
    EXPECT_EQ(std::string::npos, solid.error().message.find('\n')) << solid.error().message;
  }
}

}  // namespace
}  // namespace chihat
