// spectrum_bench: all model-frame coefficients |k|∞ <= K of real meshes, four ways:
//  (a) the paper's method as written: per tetrahedron (fan from the frame centre) and frequency
//      the Lagrange closed form with the corrected constant −(3i/(4π³))·V_t·Σ_j e^{−2πi w·v_j} /
//      Π_{k≠j} w·(v_j − v_k), exponentials by sincos; timed on a sample and scaled to the grid;
//  (b) voxelisation at 2K cells per axis of the period (z-column parity) + FFTW r2c (MEASURE
//      plan, planning not timed), error of the voxel estimate against the exact engine;
//  (c) the exact batch engine (ExactFrameEngine, all threads), on the sample, scaled (the fan,
//      ExactTransform + fourier_coefficients, gives the reference values of the error columns);
//  (d) SpectrumEngine, the whole grid (first call including FFTW planning, then the best of two).
// Errors are max |c − c_exact|/(V/L³) = max |ΔF|/V on the sample (low |k| plus random k).
// Memory: peak RSS during each method above the RSS before it (VmHWM reset via clear_refs).
//
// Usage: spectrum_bench [--meshes DIR] [--K 16,32,64] [--sample N] [--million] [MESH ...]
//        spectrum_bench --accuracy [--tolerances 1e-12,1e-8] [--reps N] ... (error models, full-grid errors)
#include <fftw3.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <numeric>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"

namespace {

using Clock = std::chrono::steady_clock;
using chihat::Vec3;
using chihat::Wavenumber;
constexpr double kPi = std::numbers::pi;

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

long status_kb(const char* key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key, 0) == 0) return std::atol(line.c_str() + std::strlen(key));
  }
  return 0;
}
// Resets the peak RSS to the current RSS (Linux: "5" to clear_refs), returns the current RSS.
long reset_peak() {
  std::ofstream("/proc/self/clear_refs") << "5";
  return status_kb("VmRSS:");
}
double peak_mb_since(long base_kb) { return (status_kb("VmHWM:") - base_kb) / 1024.0; }

struct Method {
  double seconds = 0, error = 0, mb = 0;
  bool scaled = false;
};

// (a) The Lagrange closed form per tetrahedron (apex at the frame centre, so a_p = 0).
std::vector<std::complex<double>> paper_method(const chihat::TriangleMesh& mesh, const chihat::ModelFrame& frame,
                                               const std::vector<Wavenumber>& ks) {
  const Vec3 c = frame.centre();
  const double L = frame.period();
  std::vector<Vec3> v(mesh.vertices.size());
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = mesh.vertices[i] - c;
  std::vector<std::complex<double>> out(ks.size());
  tbb::parallel_for(std::size_t{0}, ks.size(), [&](std::size_t i) {
    const Vec3 w{ks[i][0] / L, ks[i][1] / L, ks[i][2] / L};
    std::complex<double> sum = 0;
    for (const auto& t : mesh.triangles) {
      const Vec3 p[4] = {Vec3{}, v[t[0]], v[t[1]], v[t[2]]};
      const double vt = chihat::det(p[1], p[2], p[3]) / 6;
      double a[4];
      for (int j = 0; j < 4; ++j) a[j] = chihat::dot(w, p[j]);
      std::complex<double> s = 0;
      for (int j = 0; j < 4; ++j) {
        double den = 1;
        for (int k = 0; k < 4; ++k)
          if (k != j) den *= a[j] - a[k];
        double sn, cs;
        sincos(2 * kPi * a[j], &sn, &cs);
        s += std::complex<double>(cs, -sn) / den;
      }
      sum += vt * s;
    }
    // F = −(3i/(4π³)) Σ; c_k = F/L³ (apex at the centre: the frame phase is 1).
    out[i] = std::complex<double>(0, -3 / (4 * kPi * kPi * kPi)) * sum / (L * L * L);
  });
  return out;
}

// (b) Voxel occupancy by z-column parity at N cells per axis over the period cube, then r2c.
struct Voxels {
  int N = 0;
  std::vector<double> grid;
  std::vector<std::complex<double>> spectrum;  // N × N × (N/2 + 1)
};
Voxels voxel_method(const chihat::TriangleMesh& mesh, const chihat::ModelFrame& frame, int N, double& fft_plan_s,
                    double& seconds) {
  Voxels vox;
  vox.N = N;
  const Vec3 c = frame.centre();
  const double L = frame.period(), h = L / N;
  const Vec3 origin = c - Vec3{L / 2, L / 2, L / 2};
  vox.grid.assign(static_cast<std::size_t>(N) * N * N, 0.0);
  vox.spectrum.resize(static_cast<std::size_t>(N) * N * (N / 2 + 1));
  auto* in = vox.grid.data();
  auto* out = reinterpret_cast<fftw_complex*>(vox.spectrum.data());
  auto tp = Clock::now();
  fftw_plan plan = fftw_plan_dft_r2c_3d(N, N, N, in, out, FFTW_MEASURE);
  fft_plan_s = since(tp);
  std::fill(vox.grid.begin(), vox.grid.end(), 0.0);
  const auto t0 = Clock::now();
  std::vector<std::vector<double>> columns(static_cast<std::size_t>(N) * N);
  // Column centres nudged off the lattice by an irrational fraction so that no column passes
  // exactly through a vertex or an edge of a CAD mesh.
  const double jx = 1e-7 * std::numbers::sqrt2, jy = 1e-7 * std::numbers::sqrt3;
  for (const auto& t : mesh.triangles) {
    const Vec3 a = mesh.vertices[t[0]] - origin, b = mesh.vertices[t[1]] - origin, d = mesh.vertices[t[2]] - origin;
    const double xmin = std::min({a.x, b.x, d.x}) / h, xmax = std::max({a.x, b.x, d.x}) / h;
    const double ymin = std::min({a.y, b.y, d.y}) / h, ymax = std::max({a.y, b.y, d.y}) / h;
    const double den = (b.y - d.y) * (a.x - d.x) + (d.x - b.x) * (a.y - d.y);
    if (den == 0) continue;
    for (int ix = std::max(0, static_cast<int>(std::ceil(xmin - 0.5))); ix <= std::min(N - 1, static_cast<int>(xmax - 0.5)); ++ix) {
      for (int iy = std::max(0, static_cast<int>(std::ceil(ymin - 0.5))); iy <= std::min(N - 1, static_cast<int>(ymax - 0.5)); ++iy) {
        const double px = (ix + 0.5 + jx) * h, py = (iy + 0.5 + jy) * h;
        const double l1 = ((b.y - d.y) * (px - d.x) + (d.x - b.x) * (py - d.y)) / den;
        const double l2 = ((d.y - a.y) * (px - d.x) + (a.x - d.x) * (py - d.y)) / den;
        const double l3 = 1 - l1 - l2;
        if (l1 < 0 || l2 < 0 || l3 < 0) continue;
        columns[static_cast<std::size_t>(ix) * N + static_cast<std::size_t>(iy)].push_back(l1 * a.z + l2 * b.z + l3 * d.z);
      }
    }
  }
  for (int ix = 0; ix < N; ++ix)
    for (int iy = 0; iy < N; ++iy) {
      auto& z = columns[static_cast<std::size_t>(ix) * N + static_cast<std::size_t>(iy)];
      std::sort(z.begin(), z.end());
      for (std::size_t p = 0; p + 1 < z.size(); p += 2) {
        for (int iz = std::max(0, static_cast<int>(std::ceil(z[p] / h - 0.5)));
             iz <= std::min(N - 1, static_cast<int>(std::floor(z[p + 1] / h - 0.5))); ++iz) {
          vox.grid[(static_cast<std::size_t>(ix) * N + static_cast<std::size_t>(iy)) * N + static_cast<std::size_t>(iz)] = 1;
        }
      }
    }
  fftw_execute(plan);
  seconds = since(t0);
  fftw_destroy_plan(plan);
  return vox;
}

std::complex<double> voxel_coefficient(const Voxels& vox, const Wavenumber& k) {
  // Σ_cells χ e^{−2πi k·(x_cell − c)/L} / N³, x_cell − c = (i + 1/2 − N/2)·h: the DFT times the
  // phase of the cell-centre offset.
  const int N = vox.N;
  int kx = k[0], ky = k[1], kz = k[2];
  bool flip = false;
  if (kz < 0) kx = -kx, ky = -ky, kz = -kz, flip = true;
  const auto mod = [N](int a) { return ((a % N) + N) % N; };
  if (kz > N / 2) return 0;  // beyond Nyquist
  std::complex<double> d = vox.spectrum[(static_cast<std::size_t>(mod(kx)) * N + static_cast<std::size_t>(mod(ky))) * (N / 2 + 1) +
                                        static_cast<std::size_t>(kz)];
  if (flip) d = std::conj(d);
  const double shift = (0.5 - N / 2.0) / N * (k[0] + k[1] + k[2]);
  return d * std::polar(1.0, -2 * kPi * shift) / (static_cast<double>(N) * N * N);
}

std::vector<Wavenumber> sample(int K, int count, std::mt19937_64& rng) {
  std::vector<Wavenumber> ks;
  const int low = std::min(K, 3);
  for (int a = -low; a <= low; ++a)
    for (int b = -low; b <= low; ++b)
      for (int c = -low; c <= low; ++c)
        if (a * a + b * b + c * c <= 9) ks.push_back({a, b, c});
  std::uniform_int_distribution<int> u(-K, K);
  while (static_cast<int>(ks.size()) < count) ks.push_back({u(rng), u(rng), u(rng)});
  ks.push_back({K, K, K});
  ks.push_back({K, 0, 0});
  return ks;
}

std::string fmt_time(double s) {
  char buf[32];
  if (s >= 3600) std::snprintf(buf, sizeof buf, "%.1f h", s / 3600);
  else if (s >= 60) std::snprintf(buf, sizeof buf, "%.1f min", s / 60);
  else if (s >= 1) std::snprintf(buf, sizeof buf, "%.2f s", s);
  else if (s >= 0.01) std::snprintf(buf, sizeof buf, "%.0f ms", s * 1e3);
  else std::snprintf(buf, sizeof buf, "%.2f ms", s * 1e3);
  return buf;
}

chihat::TriangleMesh split4(const chihat::TriangleMesh& in) {
  // Every triangle into four at its edge midpoints (shared midpoints): the same solid.
  chihat::TriangleMesh out;
  out.vertices = in.vertices;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keys;
  keys.reserve(in.triangles.size() * 3);
  for (const auto& t : in.triangles)
    for (int j = 0; j < 3; ++j) {
      const std::uint32_t a = t[static_cast<std::size_t>(j)], b = t[static_cast<std::size_t>((j + 1) % 3)];
      keys.push_back({(std::uint64_t{std::min(a, b)} << 32) | std::max(a, b), 0});
    }
  std::sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end(), [](auto& x, auto& y) { return x.first == y.first; }), keys.end());
  for (auto& k : keys) {
    k.second = static_cast<std::uint32_t>(out.vertices.size());
    const std::uint32_t a = static_cast<std::uint32_t>(k.first >> 32), b = static_cast<std::uint32_t>(k.first & 0xffffffffu);
    out.vertices.push_back(0.5 * (in.vertices[a] + in.vertices[b]));
  }
  auto mid = [&](std::uint32_t a, std::uint32_t b) {
    const std::uint64_t key = (std::uint64_t{std::min(a, b)} << 32) | std::max(a, b);
    return std::lower_bound(keys.begin(), keys.end(), std::pair<std::uint64_t, std::uint32_t>{key, 0})->second;
  };
  for (const auto& t : in.triangles) {
    const std::uint32_t ab = mid(t[0], t[1]), bc = mid(t[1], t[2]), ca = mid(t[2], t[0]);
    out.triangles.push_back({t[0], ab, ca});
    out.triangles.push_back({ab, t[1], bc});
    out.triangles.push_back({ca, bc, t[2]});
    out.triangles.push_back({ab, bc, ca});
  }
  return out;
}

// One mesh of the run: its name in the table, the mesh and its bounding box.
struct Job {
  std::string name;
  chihat::TriangleMesh mesh;
  chihat::BoundingBox box;
};

// The --sigma rows: the engine alone, once per upsampling factor, errors on the exact sample.
int sigma_rows(const std::vector<Job>& jobs, const std::vector<int>& bands, int sample_size,
               const std::vector<double>& sigmas, int reps, std::mt19937_64& rng) {
  // Lever comparison: the same meshes, K and exact sample; each engine variant timed best of
  // two after a first call (planning), in one run so the machine's load is shared alike.
  std::printf("| mesh | T | K | sigma | w / n / M | first | best | spread | fft | low | max err |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const Job& job : jobs) {
    auto frame = chihat::ModelFrame::around(job.box);
    if (!frame) return 1;
    const chihat::ExactFrameEngine exact(job.mesh, *frame, *std::max_element(bands.begin(), bands.end()));
    const double vf = exact.coefficients(std::vector<Wavenumber>{{0, 0, 0}})[0].real();
    for (int K : bands) {
      const auto ks = sample(K, sample_size, rng);
      const auto ref = exact.coefficients(ks);
      for (double sg : sigmas) {
        chihat::SpectrumOptions o;
        o.sigma = sg;
        // FFTW_MEASURE planning of a new grid size costs up to ~25 s here: keep wisdom across runs.
        if (const char* w = std::getenv("CHIHAT_FFTW_WISDOM")) o.fftw_wisdom_file = w;
        const chihat::SpectrumEngine variant(o);
        chihat::SpectrumStats stats;
        auto t0 = Clock::now();
        auto grid = variant.coefficients(job.mesh, *frame, K, &stats);
        const double first = since(t0);
        if (!grid) {
          std::fprintf(stderr, "spectrum_bench: %s\n", grid.error().message.c_str());
          return 1;
        }
        double best = first;
        chihat::SpectrumStats best_stats = stats;
        for (int rep = 0; rep < reps; ++rep) {
          grid = chihat::CoefficientGrid{};
          t0 = Clock::now();
          grid = variant.coefficients(job.mesh, *frame, K, &stats);
          if (since(t0) < best) best = since(t0), best_stats = stats;
        }
        double err = 0;
        for (std::size_t i = 0; i < ks.size(); ++i) err = std::max(err, std::abs(grid->at(ks[i]) - ref[i]) / vf);
        std::printf("| %s | %zu | %d | %.2f | %d / %d / %.2gM | %s | %s | %s | %s | %s | %.1e |\n", job.name.c_str(),
                    job.mesh.triangles.size(), K, sg, best_stats.width, best_stats.fine_grid,
                    static_cast<double>(best_stats.points) / 1e6, fmt_time(first).c_str(), fmt_time(best).c_str(),
                    fmt_time(best_stats.seconds_spread).c_str(), fmt_time(best_stats.seconds_fft).c_str(),
                    fmt_time(best_stats.seconds_low).c_str(), err);
        std::fprintf(stderr, "  %s K=%d best call: setup %.3f s, plan %.3f s, spread %.3f s, fft %.3f s, low %.3f s, assemble %.3f s\n",
                     job.name.c_str(), K, best_stats.seconds_setup, best_stats.seconds_plan, best_stats.seconds_spread,
                     best_stats.seconds_fft, best_stats.seconds_low, best_stats.seconds_assemble);
      }
    }
  }
  return 0;
}


// The --accuracy rows: per mesh and K, a reference (ErrorSum::kAligned at tolerance 1e−14, whose
// own error against the exact frame engine on the sample is printed), then the engine per
// tolerance and error model, with its choices (width, σ, points per triangle, the area its bounds
// scale with), the predicted bound and the measured error over ALL (2K+1)³ coefficients against
// the reference, timed best of `reps` after a first call. Same run, same load for every row.
int accuracy_rows(const std::vector<Job>& jobs, const std::vector<int>& bands, int sample_size,
                  const std::vector<double>& tolerances, int reps, std::mt19937_64& rng) {
  std::printf("| mesh | T | K | tolerance | error sum | w / sigma | points per triangle | S / S_err | low band | time | spread | bound | max error (all k) | error / tolerance | time / aligned |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const Job& job : jobs) {
    auto frame = chihat::ModelFrame::around(job.box);
    if (!frame) return 1;
    const double T = static_cast<double>(job.mesh.triangles.size());
    for (int K : bands) {
      chihat::SpectrumOptions ro;
      ro.tolerance = 1e-14;
      ro.error_sum = chihat::ErrorSum::kAligned;
      ro.fft_effort = chihat::nufft::FftEffort::kEstimate;
      auto ref = chihat::SpectrumEngine(ro).coefficients(job.mesh, *frame, K);
      if (!ref) {
        std::fprintf(stderr, "spectrum_bench: %s\n", ref.error().message.c_str());
        return 1;
      }
      const double vf = std::abs(ref->at({0, 0, 0}));
      {
        const auto ks = sample(K, sample_size, rng);
        const chihat::ExactFrameEngine exact(job.mesh, *frame, K);
        const auto values = exact.coefficients(ks);
        double worst = 0;
        for (std::size_t i = 0; i < ks.size(); ++i) worst = std::max(worst, std::abs(ref->at(ks[i]) - values[i]) / vf);
        std::fprintf(stderr, "%s K=%d: reference vs exact engine on %zu k: max |dF|/V = %.1e\n", job.name.c_str(), K,
                     ks.size(), worst);
      }
      for (double tol : tolerances) {
        double aligned_seconds = 0;
        for (const chihat::ErrorSum sum : {chihat::ErrorSum::kAligned, chihat::ErrorSum::kPlanes}) {
          chihat::SpectrumOptions o;
          o.tolerance = tol;
          o.error_sum = sum;
          if (const char* w = std::getenv("CHIHAT_FFTW_WISDOM")) o.fftw_wisdom_file = w;
          const chihat::SpectrumEngine engine(o);
          chihat::SpectrumStats stats, best_stats;
          auto grid = engine.coefficients(job.mesh, *frame, K, &stats);
          double best = stats.seconds_total;
          best_stats = stats;
          for (int rep = 0; rep < reps; ++rep) {
            grid = chihat::CoefficientGrid{};
            grid = engine.coefficients(job.mesh, *frame, K, &stats);
            if (stats.seconds_total < best) best = stats.seconds_total, best_stats = stats;
          }
          if (!grid) {
            std::fprintf(stderr, "spectrum_bench: %s\n", grid.error().message.c_str());
            return 1;
          }
          double err = 0;
          for (std::size_t i = 0; i < grid->values.size(); ++i) err = std::max(err, std::abs(grid->values[i] - ref->values[i]));
          err /= vf;
          const bool aligned = sum == chihat::ErrorSum::kAligned;
          if (aligned) aligned_seconds = best;
          std::printf("| %s | %.0f | %d | %.0e | %s | %d / %.2f | %.1f | %.1f | %.2f (%zu%s) | %s | %s | %.1e | %.1e | %.3f | %.2f |\n",
                      job.name.c_str(), T, K, tol, aligned ? "aligned" : "planes", best_stats.width, best_stats.sigma,
                      static_cast<double>(best_stats.points) / T, best_stats.area / best_stats.error_area,
                      best_stats.low_band_radius, best_stats.low_band_modes,
                      best_stats.low_band_exact ? " exact" : (best_stats.low_band_modes ? " sums" : ""),
                      fmt_time(best).c_str(), fmt_time(best_stats.seconds_spread).c_str(), best_stats.predicted_error,
                      err, err / tol, best / aligned_seconds);
        }
      }
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // rows appear as they are measured, also in a pipe
  std::filesystem::path dir = std::filesystem::path(CHIHAT_SOURCE_DIR) / ".." / "shared" / "meshes";
  std::vector<int> bands = {16, 32, 64};
  int sample_size = 200;
  bool million = false;
  std::vector<double> sigmas;  // --sigma: engine-only rows, one per upsampling factor, same run
  int reps = 2;                // --reps: timed calls after the first in --sigma rows (0: first only)
  bool accuracy = false;       // --accuracy: error models and tolerances against a full-grid reference
  std::vector<double> tolerances = {1e-12, 1e-8};
  std::vector<std::string> names;
  CLI::App app{"spectrum_bench: the full-spectrum engine against the paper's formula, voxels + FFT and the exact engine"};
  app.add_option("--meshes", dir, "Directory of the meshes named")->capture_default_str();
  app.add_option("--K", bands, "Comma-separated band limits K")->delimiter(',')->capture_default_str();
  app.add_option("--sample", sample_size, "Coefficients in the exact sample")->capture_default_str();
  app.add_flag("--million", million, "Add the million-triangle row");
  app.add_option("--sigma", sigmas, "Only the engine, once per upsampling factor (side by side), errors on the exact sample")
      ->delimiter(',');
  app.add_option("--reps", reps, "Timed calls after the first in --sigma rows (0 = the first call only)")
      ->capture_default_str();
  app.add_flag("--accuracy", accuracy,
               "Only the engine: per tolerance, aligned vs plane error sums, errors over all coefficients against a 1e-14 reference");
  app.add_option("--tolerances", tolerances, "Tolerances of the --accuracy rows")->delimiter(',')->capture_default_str();
  app.add_option("meshes", names, "MESH.ply files (default: knight-1k, bob-11k, armadillo-86k)");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  reps = std::max(0, reps);
  if (names.empty() && !million) names = {"knight-1k.ply", "bob-11k.ply", "armadillo-86k.ply"};
  const int threads = std::max(1, tbb::this_task_arena::max_concurrency());
  std::printf("spectrum_bench: %d threads; times are wall seconds for all (2K+1)^3 coefficients;\n"
              "(a),(c) timed on a sample of k and scaled to the (2K+1)^3/2 canonical coefficients; errors = max |dF|/V on the sample\n\n",
              threads);
  if (sigmas.empty() && !accuracy) {
    std::printf("| mesh | T | K | (a) paper, scaled | (a) err | (b) voxel+r2c | (b) err | (c) exact batch, scaled | (d) engine first | (d) engine | (d) err | (d) w / n / M | (d) MB | (b) MB | (a)/(d) | (c)/(d) | (b)/(d) |\n");
    std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  }
  std::mt19937_64 rng(2024);
  std::vector<Job> jobs;
  for (const std::string& name : names) {
    std::filesystem::path path = name;
    if (!std::filesystem::exists(path)) path = dir / name;
    auto solid = chihat::load_solid(path);
    if (!solid) {
      std::fprintf(stderr, "spectrum_bench: %s\n", solid.error().message.c_str());
      return 1;
    }
    jobs.push_back({name, std::move(solid->mesh), solid->report.bbox});
  }
  if (million) {
    auto solid = chihat::load_solid(dir / "igea-269k.ply");
    if (!solid) {
      std::fprintf(stderr, "spectrum_bench: %s\n", solid.error().message.c_str());
      return 1;
    }
    jobs.push_back({"igea-269k split4 (1.07M)", split4(solid->mesh), solid->report.bbox});
  }
  const chihat::SpectrumEngine engine;  // tolerance 1e-12, FFTW_MEASURE
  if (!sigmas.empty()) return sigma_rows(jobs, bands, sample_size, sigmas, reps, rng);
  if (accuracy) return accuracy_rows(jobs, bands, sample_size, tolerances, reps, rng);
  for (const Job& job : jobs) {
    auto frame = chihat::ModelFrame::around(job.box);
    if (!frame) return 1;
    const double T = static_cast<double>(job.mesh.triangles.size());
    std::vector<std::uint32_t> all(job.mesh.triangles.size());
    std::iota(all.begin(), all.end(), 0u);
    const chihat::ExactTransform exact(job.mesh, all, frame->centre());
    const double L = frame->period();
    const double scale = std::abs(exact.volume()) / (L * L * L);
    for (int K : bands) {
      const double full = std::pow(2.0 * K + 1, 3);
      // Sample size: about 20 s of exact-engine work at most.
      const int count = std::max(40, std::min(sample_size, static_cast<int>(2e8 / T)));
      const auto ks = sample(K, count, rng);
      // (c) the exact batch engine (ExactFrameEngine, all threads, its construction included),
      // timed on the sample and scaled; the fan (ExactTransform) gives the reference values of
      // every error column, and the frame engine's own difference to it goes to stderr.
      Method c;
      long base = reset_peak();
      auto t0 = Clock::now();
      const chihat::ExactFrameEngine frame_engine(job.mesh, *frame, K);
      const double build = since(t0);
      t0 = Clock::now();
      const auto via_frame = frame_engine.coefficients(ks);
      c.seconds = build + since(t0) * ((full + 1) / 2) / static_cast<double>(ks.size());
      c.mb = peak_mb_since(base);
      const auto ref = chihat::fourier_coefficients(exact, *frame, ks);
      {
        double worst = 0;
        for (std::size_t i = 0; i < ks.size(); ++i) worst = std::max(worst, std::abs(via_frame[i] - ref[i]) / scale);
        std::fprintf(stderr, "%s K = %d: (c) frame engine vs fan on %zu k: max |dF|/V = %.1e\n", job.name.c_str(), K,
                     ks.size(), worst);
      }
      // (a) paper
      Method a;
      const std::vector<Wavenumber> ks_a(ks.begin(), ks.begin() + std::min<std::size_t>(ks.size(), 60));
      t0 = Clock::now();
      const auto pa = paper_method(job.mesh, *frame, ks_a);
      // Scaled as the exact engine would run: canonical ±k once.
      a.seconds = since(t0) * ((full + 1) / 2) / static_cast<double>(ks_a.size());
      for (std::size_t i = 0; i < ks_a.size(); ++i) {
        const double e = std::abs(pa[i] - ref[i]) / scale;
        a.error = std::max(a.error, std::isfinite(e) ? e : INFINITY);
      }
      // (b) voxels
      Method b;
      double plan_s = 0;
      base = reset_peak();
      const Voxels vox = voxel_method(job.mesh, *frame, 2 * K, plan_s, b.seconds);
      b.mb = peak_mb_since(base);
      for (std::size_t i = 0; i < ks.size(); ++i) b.error = std::max(b.error, std::abs(voxel_coefficient(vox, ks[i]) - ref[i]) / scale);
      // (d) engine
      Method d;
      chihat::SpectrumStats stats;
      base = reset_peak();
      t0 = Clock::now();
      auto grid = engine.coefficients(job.mesh, *frame, K, &stats);
      const double first = since(t0);
      d.mb = peak_mb_since(base);
      if (!grid) {
        std::fprintf(stderr, "spectrum_bench: %s\n", grid.error().message.c_str());
        return 1;
      }
      grid = chihat::CoefficientGrid{};  // free the first result before the timed runs
      d.seconds = 1e300;
      for (int rep = 0; rep < 2; ++rep) {
        t0 = Clock::now();
        grid = engine.coefficients(job.mesh, *frame, K, &stats);
        d.seconds = std::min(d.seconds, since(t0));
      }
      for (std::size_t i = 0; i < ks.size(); ++i) d.error = std::max(d.error, std::abs(grid->at(ks[i]) - ref[i]) / scale);
      std::printf("| %s | %.0f | %d | %s | %.1e | %s | %.1e | %s | %s | %s | %.1e | %d / %d / %.2gM | %.0f | %.0f | %.0f | %.0f | %.3f |\n",
                  job.name.c_str(), T, K, fmt_time(a.seconds).c_str(), a.error, fmt_time(b.seconds).c_str(), b.error,
                  fmt_time(c.seconds).c_str(), fmt_time(first).c_str(), fmt_time(d.seconds).c_str(), d.error, stats.width,
                  stats.fine_grid, static_cast<double>(stats.points) / 1e6, d.mb, b.mb, a.seconds / d.seconds,
                  c.seconds / d.seconds, b.seconds / d.seconds);
      std::fprintf(stderr,
                   "  %s K=%d: engine setup %.3f plan %.3f spread %.3f fft %.3f low %.3f (%zu modes%s) assemble %.3f; "
                   "pieces %zu, sample %zu k, voxel plan %.2f s\n",
                   job.name.c_str(), K, stats.seconds_setup, stats.seconds_plan, stats.seconds_spread, stats.seconds_fft,
                   stats.seconds_low, stats.low_band_modes, stats.low_band_exact ? ", exact" : "", stats.seconds_assemble,
                   stats.pieces, ks.size(), plan_s);
      std::fflush(stdout);
    }
  }
  return 0;
}
