#pragma once
// Shared by the server tests: a temporary model directory of small reference meshes, the test
// limits and options, and a Service over that directory (the library's own values and the
// reference meshes come from support/test_support.hpp). One test thread each.

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <utility>

#include "chihat/mesh/mesh_check.hpp"
#include "core/service.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat::server::test {

using chihat::test::data_dir;
using chihat::test::library_band;
using chihat::test::load_reference;

inline const char* const kTestToken = "test-token-5f2c";

// A fresh directory holding copies of a few small reference meshes (bands <= 6 of these cost
// milliseconds) and one invalid file, removed at destruction.
class ModelDirectory {
 public:
  ModelDirectory() : dir_("chihat-server-test-") {
    for (const char* name : {"knight-1k.ply", "unit-cube.off", "tetrahedron.off", "icosphere2.off"}) {
      std::filesystem::copy_file(data_dir() / "reference" / name, dir_ / name);
    }
    std::ofstream(dir_ / "broken.off") << "OFF\n3 1 0\n0 0 0\n1 0 0\n";
    std::ofstream(dir_ / "bad name!.off") << "OFF\n";
  }
  const std::filesystem::path& path() const { return dir_.path(); }

 private:
  chihat::test::TempDir dir_;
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

}  // namespace chihat::server::test
