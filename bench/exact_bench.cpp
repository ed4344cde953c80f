// exact_bench: throughput of the exact batch evaluation (triangle·frequency pairs per second)
// on real meshes, one thread and all threads, at model-frame frequencies of bands 16..64.
//
// Usage: exact_bench [--meshes DIR] [--seconds S] [MESH ...]
// Default meshes: knight-1k, bob-11k, armadillo-86k from ../shared/meshes.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "chihat/common/exact_transform.hpp"
#include "chihat/common/mesh_check.hpp"
#include "chihat/common/model_frame.hpp"

namespace {

using Clock = std::chrono::steady_clock;

// Random wavenumbers of the shell K-1 <= |k| < K: the frequencies a band of the stream asks for.
std::vector<chihat::Wavenumber> shell(int band, std::size_t count, std::mt19937_64& rng) {
  std::uniform_int_distribution<int> u(-band, band);
  std::vector<chihat::Wavenumber> ks;
  while (ks.size() < count) {
    const chihat::Wavenumber k{u(rng), u(rng), u(rng)};
    const long n2 = long(k[0]) * k[0] + long(k[1]) * k[1] + long(k[2]) * k[2];
    if (n2 >= long(band) * band && n2 < long(band + 1) * (band + 1)) ks.push_back(k);
  }
  return ks;
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path dir = std::filesystem::path(CHIHAT_SOURCE_DIR) / ".." / "shared" / "meshes";
  double seconds = 1.0;
  std::vector<std::string> names;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::puts("usage: exact_bench [--meshes DIR] [--seconds S] [MESH.ply ...]\n"
                "Prints ns per triangle-frequency pair of the exact batch evaluation, 1 thread and all threads.");
      return 0;
    } else if (a == "--meshes" && i + 1 < argc) {
      dir = argv[++i];
    } else if (a == "--seconds" && i + 1 < argc) {
      seconds = std::atof(argv[++i]);
    } else {
      names.push_back(a);
    }
  }
  if (names.empty()) names = {"knight-1k.ply", "bob-11k.ply", "armadillo-86k.ply"};
  const unsigned hw = std::max(1u, std::thread::hardware_concurrency());
  std::printf("exact batch evaluation (fan + stable divided differences), %u hardware threads\n", hw);
  std::printf("%-20s %8s %5s %8s %7s | %12s %12s | %12s %12s | %7s\n", "mesh", "tris", "band", "freqs", "threads",
              "ns/pair", "Mpairs/s", "ns/pair(all)", "Mpairs/s", "speedup");
  std::mt19937_64 rng(1);
  for (const std::string& name : names) {
    std::filesystem::path path = name;
    if (!std::filesystem::exists(path)) path = dir / name;
    auto solid = chihat::load_solid(path);
    if (!solid) {
      std::fprintf(stderr, "exact_bench: %s\n", solid.error().message.c_str());
      return 1;
    }
    auto frame = chihat::ModelFrame::around(solid->report.bbox);
    const chihat::ExactTransform transform(solid->mesh);
    const double tris = static_cast<double>(transform.triangle_count());
    for (int band : {16, 32, 64}) {
      // Enough frequencies for about `seconds` of single-thread work at ~100 ns/pair.
      const std::size_t count = std::max<std::size_t>(8, static_cast<std::size_t>(seconds * 1e7 / tris));
      const auto ks = shell(band, count, rng);
      double ns[2] = {0, 0};
      for (int pass = 0; pass < 2; ++pass) {
        const int threads = pass == 0 ? 1 : 0;
        const auto t0 = Clock::now();
        const auto c = chihat::fourier_coefficients(transform, *frame, ks, {.threads = threads});
        const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
        if (c.empty()) return 1;
        ns[pass] = elapsed * 1e9 / (tris * static_cast<double>(ks.size()));
      }
      std::printf("%-20s %8.0f %5d %8zu %7s | %12.1f %12.2f | %12.1f %12.2f | %7.2f\n", name.c_str(), tris, band,
                  ks.size(), "1/all", ns[0], 1e3 / ns[0], ns[1], 1e3 / ns[1], ns[0] / ns[1]);
    }
  }
  return 0;
}
