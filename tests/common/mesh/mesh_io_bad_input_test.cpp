// Mesh readers against hostile input: every class of bad file gives a precise error value (never
// a crash, hang or big allocation). The formats themselves: mesh_io_test.cpp.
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
