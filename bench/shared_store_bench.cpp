// shared_store_bench: the latency of a band read from the replicas' shared store (Redis, through
// RedisStore and the coefficient cache's checks) against the same band read from the local disk
// tier — the baseline, measured in the same run. A real redis-server on a unix socket in a
// temporary directory (as the tests start it); docs/scaling.md, "Replicas".
//
//   shared_store_bench [--mesh FILE] [--bands B] [--repeats N] [--tcp]
// Prints per band: coefficients, bytes of its values, median µs of a disk hit (a fresh cache on
// the directory: open, read, SHA-1, decode) and of a shared hit (GET over the socket, the same
// checks), and their ratio.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/store/whole_model.hpp"
#include "store/redis_store.hpp"
#include "support/redis_server.hpp"
#include "support/temp_dir.hpp"

using namespace chihat;
using Clock = std::chrono::steady_clock;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"shared_store_bench: a shared-store (Redis) band hit against a local disk hit"};
  std::string mesh_path = std::string(CHIHAT_SOURCE_DIR) + "/tests/data/reference/knight-1k.ply";
  int bands = 32, repeats = 21;
  app.add_option("--mesh", mesh_path, "Mesh whose bands are read")->capture_default_str();
  app.add_option("--bands", bands, "Bands 0..B")->check(CLI::Range(1, 128))->capture_default_str();
  app.add_option("--repeats", repeats, "Reads per band and tier (median)")->check(CLI::Range(1, 1000))->capture_default_str();
  if (auto exit = bench::parse_command_line(app, argc, argv)) return *exit;
  if (!test::RedisServer::available()) {
    std::fprintf(stderr, "shared_store_bench: redis-server not installed\n");
    return 1;
  }
  auto solid = load_solid(mesh_path);
  if (!solid) {
    std::fprintf(stderr, "shared_store_bench: %s\n", solid.error().message.c_str());
    return 1;
  }
  auto source = whole_model_source(std::move(*solid));
  if (!source) return 1;
  const ModelKey key = model_key(*source);

  test::TempDir dir("chihat-shared-bench-");
  test::RedisServer redis(dir.path());
  if (!redis.start()) return 1;
  auto endpoint = server::parse_redis_url(redis.url());
  auto store = std::make_shared<server::RedisStore>(*endpoint, server::RedisStoreOptions{});

  // Compute once into a disk directory and the shared store.
  {
    CacheOptions options;
    options.disk_directory = dir / "disk";
    options.shared_store = store;
    CoefficientCache cache(options);
    if (!cache.bands(*source, 0, bands)) return 1;
  }
  std::printf("# %s, bands 0..%d, %d reads each (median); redis-server on a unix socket; load: ", mesh_path.c_str(),
              bands, repeats);
  {
    std::ifstream load("/proc/loadavg");
    std::string line;
    std::getline(load, line);
    std::printf("%s\n", line.c_str());
  }
  std::printf("| band | coefficients | values (bytes) | disk hit (µs) | shared hit (µs) | shared / disk |\n");
  std::printf("|---:|---:|---:|---:|---:|---:|\n");
  for (int b = 0; b <= bands; b += (b < 8 ? 1 : 8)) {
    std::vector<double> disk, shared;
    for (int r = 0; r < repeats; ++r) {
      {
        CacheOptions options;
        options.disk_directory = dir / "disk";
        CoefficientCache cache(options);
        const auto t0 = Clock::now();
        if (!cache.find(key, b)) return 1;
        disk.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
      }
      {
        CacheOptions options;
        options.shared_store = store;
        CoefficientCache cache(options);
        const auto t0 = Clock::now();
        if (!cache.find(key, b)) return 1;
        shared.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
      }
    }
    const double d = median(disk), s = median(shared);
    std::printf("| %d | %zu | %zu | %.1f | %.1f | %.2f |\n", b, band_size(b), 16 * band_size(b),
                d, s, s / d);
  }
  return 0;
}
