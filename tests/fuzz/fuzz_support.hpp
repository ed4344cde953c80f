#pragma once
// Shared by the libFuzzer harnesses: an abort that names the broken property (libFuzzer records
// the input), and the one in-process Service the server harnesses drive.
//
// Each harness process builds its Service once (models from tests/data/reference, an in-memory
// cache, writing enabled with kFuzzToken) and reuses it for every input, as the server does for
// every request. Not thread-safe: libFuzzer runs one input at a time.

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

#include "chihat/mesh/mesh_check.hpp"
#include "core/catalog.hpp"
#include "core/service.hpp"

namespace chihat::fuzz {

// A property the code under test promises was broken: print it and abort, so libFuzzer keeps the
// input as a crash.
[[noreturn]] inline void broken(const std::string& what) {
  std::fprintf(stderr, "fuzz property broken: %s\n", what.c_str());
  std::abort();
}
inline void require(bool condition, const std::string& what) {
  if (!condition) broken(what);
}

inline const char* const kFuzzToken = "fuzz-token";

// The models every input sees: ids "cube" and "tet"; band limits small enough that a computed
// band costs well under a millisecond.
inline server::ServerLimits fuzz_limits() {
  server::ServerLimits limits;
  limits.max_band = 6;
  limits.max_bands_per_http_request = 4;
  limits.max_values_per_http_request = 4096;
  limits.max_upload_bytes = 64 << 10;
  limits.max_selection_items = 4096;
  limits.requests_per_second = 0;  // every input comes from the same "address"
  return limits;
}

inline server::Service& fuzz_service() {
  static std::unique_ptr<server::Service> service = [] {
    server::ServiceOptions options;
    options.limits = fuzz_limits();
    options.workers = 1;
    options.write_tokens = {kFuzzToken};
    options.cors_origins = {"https://viewer.example"};
    options.cache.memory_budget_bytes = 8 << 20;
    auto s = std::make_unique<server::Service>(std::move(options), [](server::LogLevel, std::string_view) {});
    for (const auto& [id, file] : {std::pair{"cube", "unit-cube.off"}, std::pair{"tet", "tetrahedron.off"}}) {
      auto solid = load_solid(std::string(CHIHAT_FUZZ_DATA_DIR) + "/reference/" + file);
      require(solid.ok(), std::string("fuzz setup: ") + file);
      auto model = server::make_model(id, file, std::move(*solid), s->cache(), s->limits().max_band);
      require(model.ok(), std::string("fuzz setup: model ") + id);
      s->catalog().put(*model);
    }
    return s;
  }();
  return *service;
}

// Removes models an input uploaded, so the catalog (and memory) does not grow across inputs.
inline void reset_catalog(server::Service& service) {
  for (const auto& model : service.catalog().list()) {
    if (model->id != "cube" && model->id != "tet") service.catalog().erase(model->id);
  }
}

}  // namespace chihat::fuzz
