#pragma once
// Shared by the server tests: a temporary model directory of small reference meshes, a Service
// over it, and the library's own values to compare the server's answers with.

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/exact/model_frame.hpp"
#include "core/service.hpp"
#include "support/test_support.hpp"

namespace chihat::server::test {

using chihat::test::data_dir;

inline const char* const kTestToken = "test-token-5f2c";

// A fresh directory holding copies of a few small reference meshes (bands <= 6 of these cost
// milliseconds) and one invalid file, removed at destruction.
class ModelDirectory {
 public:
  ModelDirectory() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() / ("chihat-server-test-" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
    for (const char* name : {"knight-1k.ply", "unit-cube.off", "tetrahedron.off", "icosphere2.off"}) {
      std::filesystem::copy_file(data_dir() / "reference" / name, path_ / name);
    }
    std::ofstream(path_ / "broken.off") << "OFF\n3 1 0\n0 0 0\n1 0 0\n";
    std::ofstream(path_ / "bad name!.off") << "OFF\n";
  }
  ~ModelDirectory() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

inline ServerLimits test_limits() {
  ServerLimits limits;
  limits.max_band = 24;
  limits.requests_per_second = 0;  // tests open many connections from one address
  limits.shutdown_timeout = std::chrono::milliseconds(3000);
  return limits;
}

inline ServiceOptions test_options(ServerLimits limits = test_limits()) {
  ServiceOptions options;
  options.limits = limits;
  options.workers = 2;
  options.write_tokens = {kTestToken};
  options.cors_origins = {"https://viewer.example"};
  options.cache.memory_budget_bytes = 64 << 20;
  return options;
}

inline std::unique_ptr<Service> make_service(const ModelDirectory& dir, ServiceOptions options = test_options()) {
  auto service = std::make_unique<Service>(std::move(options));
  MeshLimits mesh_limits;
  auto load = load_model_directory(dir.path(), mesh_limits, service->cache(), service->limits().max_band);
  for (auto& model : load.models) service->catalog().put(model);
  return service;
}

// The library's values of band b: fourier_coefficients of band_wavenumbers(b) over the fan of
// `triangles` (all when empty) from the frame centre.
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

inline SolidMesh load_reference(const char* name) {
  auto solid = load_solid(data_dir() / "reference" / name);
  EXPECT_TRUE(solid.ok()) << (solid ? "" : solid.error().message);
  return std::move(*solid);
}

}  // namespace chihat::server::test
