#pragma once
// Shared by every test executable: where the test data lives (CHIHAT_TEST_DATA_DIR and, where a
// target defines it, CHIHAT_SHARED_DIR), the reference meshes loaded from it, mesh builders, the
// library's own band values to compare a server's answers with, and the chihat tool as a
// process. Header-only; every function returns fresh values (no shared state), so any thread may
// call them. Failures to load are GoogleTest failures (EXPECT), not exceptions.

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <sys/wait.h>
#include <filesystem>
#include <fstream>
#include <map>
#include <numeric>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/recon/reconstruct.hpp"

namespace chihat::test {

inline std::filesystem::path data_dir() { return CHIHAT_TEST_DATA_DIR; }
#ifdef CHIHAT_SHARED_DIR
inline std::filesystem::path shared_dir() { return CHIHAT_SHARED_DIR; }
#endif

// Axis-aligned box [lo, hi], 8 vertices, 12 outward triangles.
inline TriangleMesh make_box(Vec3 lo, Vec3 hi) {
  TriangleMesh m;
  for (int i = 0; i < 8; ++i) {
    m.vertices.push_back({(i & 1) ? hi.x : lo.x, (i & 2) ? hi.y : lo.y, (i & 4) ? hi.z : lo.z});
  }
  // Faces as quads (outward), split into two triangles each.
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) {
    m.triangles.push_back({std::uint32_t(q[0]), std::uint32_t(q[1]), std::uint32_t(q[2])});
    m.triangles.push_back({std::uint32_t(q[0]), std::uint32_t(q[2]), std::uint32_t(q[3])});
  }
  return m;
}

inline TriangleMesh make_tetrahedron(Vec3 a, Vec3 b, Vec3 c, Vec3 d) {
  TriangleMesh m;
  m.vertices = {a, b, c, d};
  m.triangles = {{0, 2, 1}, {0, 1, 3}, {1, 2, 3}, {0, 3, 2}};
  if (det(b - a, c - a, d - a) < 0) {
    for (auto& t : m.triangles) std::swap(t[1], t[2]);
  }
  return m;
}

// Every triangle split into four at its edge midpoints (midpoints shared between neighbours).
inline TriangleMesh subdivide4(const TriangleMesh& in) {
  TriangleMesh out;
  out.vertices = in.vertices;
  std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
  auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
    auto key = std::minmax(a, b);
    auto it = mid.find(key);
    if (it != mid.end()) return it->second;
    const std::uint32_t index = static_cast<std::uint32_t>(out.vertices.size());
    out.vertices.push_back(0.5 * (in.vertices[a] + in.vertices[b]));
    mid.emplace(key, index);
    return index;
  };
  for (const auto& t : in.triangles) {
    const std::uint32_t ab = midpoint(t[0], t[1]), bc = midpoint(t[1], t[2]), ca = midpoint(t[2], t[0]);
    out.triangles.push_back({t[0], ab, ca});
    out.triangles.push_back({ab, t[1], bc});
    out.triangles.push_back({ca, bc, t[2]});
    out.triangles.push_back({ab, bc, ca});
  }
  return out;
}

template <class F>
TriangleMesh map_vertices(TriangleMesh m, F f) {
  for (auto& v : m.vertices) v = f(v);
  return m;
}

// The chihat tool (CHIHAT_TOOL_PATH, defined for test targets that use it) run as a separate
// process: exit status and combined stdout + stderr.
struct ToolRun {
  int status = -1;
  std::string out;
};

#ifdef CHIHAT_TOOL_PATH
inline ToolRun run_tool(const std::string& args) {
  const std::string command = std::string(CHIHAT_TOOL_PATH) + " " + args + " 2>&1";
  ToolRun r;
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) return r;
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, pipe)) > 0) r.out.append(buf, n);
  const int status = pclose(pipe);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}
#endif

struct ReferenceVector {
  std::string mesh;
  double volume = 0;
  std::vector<Vec3> w;
  std::vector<std::complex<double>> f;
};

// "# mesh NAME volume V" then "wx wy wz re im" lines.
inline ReferenceVector read_reference(const std::filesystem::path& path) {
  ReferenceVector r;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    if (line[0] == '#') {
      std::istringstream h(line.substr(1));
      std::string word;
      while (h >> word) {
        if (word == "mesh") h >> r.mesh;
        if (word == "volume") h >> r.volume;
      }
      continue;
    }
    double v[5];
    if (std::sscanf(line.c_str(), "%lf %lf %lf %lf %lf", &v[0], &v[1], &v[2], &v[3], &v[4]) == 5) {
      r.w.push_back({v[0], v[1], v[2]});
      r.f.emplace_back(v[3], v[4]);
    }
  }
  return r;
}

// A solid from tests/data/reference (a test failure when it does not load).
inline SolidMesh load_reference(const char* name) {
  auto solid = load_solid(data_dir() / "reference" / name);
  EXPECT_TRUE(solid.ok()) << name << ": " << (solid ? "" : solid.error().message);
  return solid ? std::move(*solid) : SolidMesh{};
}

// The mesh of a solid from tests/data/reference, or an empty mesh (and a test failure) when it
// does not load.
inline TriangleMesh reference_mesh(const char* name) { return load_reference(name).mesh; }

#ifdef CHIHAT_SHARED_DIR
// knight-1k (a 1k-triangle scan): from ../shared/meshes, else the copy in tests/data/reference.
inline TriangleMesh load_knight() {
  std::filesystem::path path = shared_dir() / "meshes" / "knight-1k.ply";
  if (!std::filesystem::exists(path)) path = data_dir() / "reference" / "knight-1k.ply";
  auto solid = load_solid(path);
  if (!solid) ADD_FAILURE() << solid.error().message;
  return solid ? std::move(solid->mesh) : TriangleMesh{};
}
#endif

// The library's values of band b: fourier_coefficients of band_wavenumbers(b) over the fan of
// `triangles` (all when empty) from the frame centre, as a server's values are defined
// (proto/README.md). O(triangles × coefficients of the band).
inline std::vector<std::complex<double>> library_band(const TriangleMesh& mesh, const ModelFrame& frame, int b,
                                                      std::vector<std::uint32_t> triangles = {}) {
  if (triangles.empty()) {
    triangles.resize(mesh.triangles.size());
    std::iota(triangles.begin(), triangles.end(), 0u);
  }
  const ExactTransform transform(mesh, triangles, frame.centre());
  const auto ks = band_wavenumbers(b);
  return fourier_coefficients(transform, frame, ks);
}

// Bands 0..max_band of a mesh in its own model frame (ModelFrame::around its bounding box).
inline ModelBands bands_of(const TriangleMesh& mesh, int max_band) {
  auto frame = ModelFrame::around(bounding_box(mesh));
  auto bands = compute_bands(mesh, *frame, max_band);
  EXPECT_TRUE(bands.ok());
  return std::move(*bands);
}

}  // namespace chihat::test
