#pragma once
// The mesh reader tests' helpers (mesh_io_test.cpp: formats; mesh_io_bad_input_test.cpp: hostile
// input): where the reference solids are, file and parse helpers, small independent writers of
// every format (the library itself only writes PLY and OBJ) and the comparisons. Header-only,
// no shared state.

#include <gtest/gtest.h>

#include <bit>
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

#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "support/test_support.hpp"

namespace chihat::test::mesh_io {

namespace fs = std::filesystem;

// The reference solids live in tests/data/reference (shared with the transform tests); a copy in
// tests/data itself is accepted too.
inline fs::path data_file(const std::string& name) {
  const fs::path data = data_dir();
  if (fs::exists(data / "reference" / name)) return data / "reference" / name;
  return data / name;
}

inline fs::path shared_meshes() { return shared_dir() / "meshes"; }

inline void write_file(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << path;
}

inline std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

inline TriangleMesh must_read(const fs::path& path, const MeshLimits& limits = {}) {
  auto mesh = read_mesh(path, limits);
  EXPECT_TRUE(mesh.ok()) << (mesh.ok() ? "" : mesh.error().message);
  return mesh.ok() ? std::move(mesh).value() : TriangleMesh{};
}

// ---- small independent writers (the library only writes PLY and OBJ)

inline std::string g17(double x) {
  char buffer[40];
  std::snprintf(buffer, sizeof buffer, "%.17g", x);
  return buffer;
}

inline std::string to_off(const TriangleMesh& m) {
  std::string s = "OFF\n" + std::to_string(m.vertices.size()) + " " + std::to_string(m.triangles.size()) + " 0\n";
  for (const Vec3& v : m.vertices) s += g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) {
    s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  }
  return s;
}

inline std::string to_obj(const TriangleMesh& m) {
  std::string s = "# test\nmtllib x.mtl\no box\n";
  for (const Vec3& v : m.vertices) s += "v " + g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) {
    s += "f " + std::to_string(t[0] + 1) + " " + std::to_string(t[1] + 1) + " " + std::to_string(t[2] + 1) + "\n";
  }
  return s;
}

inline std::string ply_header(const char* format, const TriangleMesh& m, const char* coordinate_type) {
  return std::string("ply\nformat ") + format + " 1.0\ncomment test\nelement vertex " +
         std::to_string(m.vertices.size()) + "\nproperty " + coordinate_type + " x\nproperty " + coordinate_type +
         " y\nproperty " + coordinate_type + " z\nelement face " + std::to_string(m.triangles.size()) +
         "\nproperty list uchar int vertex_indices\nend_header\n";
}

inline std::string to_ply_ascii(const TriangleMesh& m) {
  std::string s = ply_header("ascii", m, "double");
  for (const Vec3& v : m.vertices) s += g17(v.x) + " " + g17(v.y) + " " + g17(v.z) + "\n";
  for (const Triangle& t : m.triangles) {
    s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  }
  return s;
}

template <class T>
inline void put(std::string& out, T value, bool big_endian) {
  char raw[sizeof(T)];
  std::memcpy(raw, &value, sizeof(T));
  const bool host_big = std::endian::native == std::endian::big;
  if (big_endian != host_big) std::reverse(std::begin(raw), std::end(raw));
  out.append(raw, sizeof(T));
}

inline std::string to_ply_binary(const TriangleMesh& m, bool big_endian) {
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

inline std::string to_stl_ascii(const TriangleMesh& m) {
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

inline std::string to_stl_binary(const TriangleMesh& m, const std::string& header = "binary test") {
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

inline void expect_identical(const TriangleMesh& expected, const TriangleMesh& actual, const std::string& what) {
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
inline void expect_same_as_float(const TriangleMesh& expected, const TriangleMesh& actual, const std::string& what) {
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
inline void expect_error(const Result<TriangleMesh>& result, ErrorCode code, const std::string& substring,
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

inline Result<TriangleMesh> parse(const std::string& bytes, MeshFormat format, const MeshLimits& limits = {}) {
  return parse_mesh(bytes, format, "input", limits);
}

inline TriangleMesh unit_cube() { return must_read(data_file("unit-cube.off")); }

}  // namespace chihat::test::mesh_io
