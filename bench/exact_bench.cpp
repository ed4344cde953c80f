// exact_bench: throughput of the exact evaluators (triangle·frequency pairs per second) on real
// meshes at model-frame wavenumbers of bands 16, 32, 64, one thread and all threads:
//   fan     ExactTransform (signed-tetrahedron fan, scalar; the reference, works for subsets)
//   frame   ExactFrameEngine (surface form, explicit SIMD kernels; closed meshes)
// for the whole mesh and for the half of it whose centroids lie left of the box's middle (a box
// selection: the fan of those triangles; the frame engine on them closed by cone triangles from
// the frame centre, close_selection; ns per *selected* triangle, cones included in the cost),
// plus the largest difference between the two (relative to V/L³). One-thread columns are the
// calling thread's CPU time (CLOCK_THREAD_CPUTIME_ID: per core, and without the time other
// tenants of the VM take, which made wall times vary by 10-30 % from run to run), all-thread
// columns wall time; the frame engine's are the best of five calls. CHIHAT_EXACT_ISA=baseline
// or x86-64-v3 measures its narrower kernels.
//
// Usage: exact_bench [--meshes DIR] [--seconds S] [MESH ...]
// Default meshes: knight-1k, bob-11k, armadillo-86k from ../shared/meshes.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/exact/model_frame.hpp"

namespace {

using Clock = std::chrono::steady_clock;

// Random wavenumbers of the shell b <= |k| < b+1: the frequencies a band of the stream asks for.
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

template <class F>
double seconds_of(F&& f) {
  const auto t0 = Clock::now();
  f();
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

double thread_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// CPU seconds of the calling thread; EvalOptions{.threads = 1} runs the work on it.
template <class F>
double cpu_seconds_of(F&& f) {
  const double t0 = thread_cpu_seconds();
  f();
  return thread_cpu_seconds() - t0;
}

// One row per band for the fan of `fan` and the frame engine on `surface` (the same solid or
// selection): ns per pair of the fan's triangles.
void row(const std::string& label, const chihat::ExactTransform& fan, const chihat::TriangleMesh& surface,
         const chihat::ModelFrame& frame, double volume, double seconds, std::mt19937_64& rng) {
  const double tris = static_cast<double>(fan.triangle_count());
  const double l3 = frame.period() * frame.period() * frame.period();
  for (int band : {16, 32, 64}) {
    double build_seconds = 0;
    std::optional<chihat::ExactFrameEngine> engine;
    build_seconds = seconds_of([&] { engine.emplace(surface, frame, band); });
    // The fan gets enough frequencies for ~`seconds` at ~150 ns/pair; the frame engine 20x more.
    const std::size_t fan_count = std::max<std::size_t>(8, static_cast<std::size_t>(seconds * 7e6 / tris));
    const auto ks = shell(band, fan_count * 20, rng);
    const std::vector<chihat::Wavenumber> fan_ks(ks.begin(), ks.begin() + static_cast<long>(fan_count));
    double ns[4];
    std::vector<std::complex<double>> a, b;
    ns[0] = cpu_seconds_of([&] { a = chihat::fourier_coefficients(fan, frame, fan_ks, {.threads = 1}); });
    ns[1] = seconds_of([&] { a = chihat::fourier_coefficients(fan, frame, fan_ks, {.threads = 0}); });
    ns[2] = ns[3] = 1e30;
    for (int rep = 0; rep < 5; ++rep) {
      ns[2] = std::min(ns[2], cpu_seconds_of([&] { b = engine->coefficients(ks, {.threads = 1}); }));
      ns[3] = std::min(ns[3], seconds_of([&] { b = engine->coefficients(ks, {.threads = 0}); }));
    }
    for (int i = 0; i < 2; ++i) ns[i] *= 1e9 / (tris * static_cast<double>(fan_ks.size()));
    for (int i = 2; i < 4; ++i) ns[i] *= 1e9 / (tris * static_cast<double>(ks.size()));
    double diff = 0;
    for (std::size_t i = 0; i < fan_ks.size(); ++i) diff = std::max(diff, std::abs(a[i] - b[i]) * l3);
    std::printf("%-24s %7.0f %4d %6zu | %9.2f %9.2f | %9.2f %9.2f | %8.1f %8.2f | %9.1e\n", label.c_str(), tris,
                band, ks.size(), ns[0], ns[1], ns[2], ns[3], ns[0] / ns[2], build_seconds, diff / volume);
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path dir = std::filesystem::path(CHIHAT_SOURCE_DIR) / ".." / "shared" / "meshes";
  double seconds = 1.0;
  std::vector<std::string> names;
  CLI::App app{"exact_bench: ns per triangle-frequency pair of the exact evaluators, 1 thread and all threads"};
  app.add_option("--meshes", dir, "Directory of the meshes named")->capture_default_str();
  app.add_option("--seconds", seconds, "Seconds per measurement")->capture_default_str();
  app.add_option("meshes", names, "MESH.ply files (default: knight-1k, bob-11k, armadillo-86k)");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  if (names.empty()) names = {"knight-1k.ply", "bob-11k.ply", "armadillo-86k.ply"};
  const unsigned hw = std::max(1u, std::thread::hardware_concurrency());
  std::printf("exact evaluators, ns per triangle-frequency pair; %u hardware threads; frame kernels: %s\n", hw,
              chihat::ExactFrameEngine::kernel_isa());
  std::printf("%-24s %7s %4s %6s | %9s %9s | %9s %9s | %8s %8s | %9s\n", "mesh", "tris", "band", "freqs",
              "fan 1t", "fan all", "frame 1t", "frame all", "fan/frm", "build s", "max diff");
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
    const chihat::BoundingBox& box = solid->report.bbox;
    auto half = chihat::select_triangles(
        solid->mesh, chihat::Selection::box(box.min, {0.5 * (box.min.x + box.max.x), box.max.y, box.max.z}));
    if (!half) {
      std::fprintf(stderr, "exact_bench: %s\n", half.error().message.c_str());
      return 1;
    }
    std::vector<std::uint32_t> all(solid->mesh.triangles.size());
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::uint32_t>(i);
    for (const bool whole : {true, false}) {
      const std::vector<std::uint32_t>& picked = whole ? all : *half;
      const chihat::ExactTransform fan(solid->mesh, picked, frame->centre());
      const chihat::TriangleMesh surface =
          whole ? solid->mesh : chihat::close_selection(solid->mesh, picked, frame->centre());
      const std::string label = whole ? name : "  half, +" + std::to_string(surface.triangles.size() - picked.size()) + " cones";
      row(label, fan, surface, *frame, solid->report.volume, seconds, rng);
    }
  }
  std::printf("1t: thread CPU time, all: wall time; max diff = max |c_frame - c_fan|·L³/V over the fan's frequencies; "
              "build s = ExactFrameEngine construction\n");
  return 0;
}
