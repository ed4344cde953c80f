#include "chihat/spectrum/spectrum_engine.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <numbers>
#include <numeric>
#include <optional>
#include <span>
#include <string>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/spectrum/triangle_quadrature.hpp"
#include "spectrum_run.hpp"

namespace chihat {
namespace {

using namespace spectrum_detail;

// Worst-case quadrature rule size (points) for a budget: a proxy used by the cost model.
int typical_rule_points(const DuffyRuleChooser& chooser, double span) {
  return chooser.line_points(span) * chooser.ramp_points(span);
}

}  // namespace

SpectrumEngine::SpectrumEngine(SpectrumOptions options)
    : options_(std::move(options)), model_(std::make_shared<QuadratureErrorModel>()) {}

double SpectrumEngine::estimated_exact_seconds(std::size_t triangles, std::size_t coefficients, int threads) {
  const int t = threads > 0 ? threads : std::max(1, tbb::this_task_arena::max_concurrency());
  return static_cast<double>(triangles) * static_cast<double>(coefficients) * kExactNsPerPair * 1e-9 / t;
}

double SpectrumEngine::estimated_seconds(const TriangleMesh& mesh, const ModelFrame& frame, int K, int threads) const {
  // The same parameter choices as coefficients(), from size statistics only: mean ℓ1 edge length
  // in cells gives the typical rule and split; spreading, FFT and per-point costs are added.
  const int t = threads > 0 ? threads : std::max(1, tbb::this_task_arena::max_concurrency());
  if (K <= 0 || mesh.triangles.empty()) return 1e-4;
  const int modes = 2 * K + 1;
  const int n = nufft::fine_grid_size(modes, options_.sigma, nufft::kMaxWidth);
  const double scale = n / frame.period();
  double edge = 0;
  const std::size_t stride = std::max<std::size_t>(1, mesh.triangles.size() / 4096);
  std::size_t count = 0;
  for (std::size_t i = 0; i < mesh.triangles.size(); i += stride, ++count) {
    const Triangle& tri = mesh.triangles[i];
    const Vec3 a = mesh.vertices[tri[0]], b = mesh.vertices[tri[1]], c = mesh.vertices[tri[2]];
    const Vec3 e = b - a, f = c - a;
    edge += std::abs(e.x) + std::abs(e.y) + std::abs(e.z) + std::abs(f.x) + std::abs(f.y) + std::abs(f.z);
  }
  edge = edge / (2.0 * static_cast<double>(std::max<std::size_t>(count, 1))) * scale;  // cells
  const double kappa = 2 * kPi * K / n;
  const double split = std::max(1.0, std::ceil(edge / (2 * kMaxPieceRadius)));
  // Assume the 1e-12 budget's typical per-direction eps of ~1e-13.
  const DuffyRuleChooser chooser(*model_, 1e-13 * options_.tolerance / 1e-12);
  const double points = static_cast<double>(mesh.triangles.size()) * split * split *
                        typical_rule_points(chooser, kappa * edge / split);
  const int w = nufft::choose_width(1e-13 * options_.tolerance / 1e-12, static_cast<double>(n) / modes);
  const double cells = std::pow(static_cast<double>(n), 3);
  const double spread = points * (kSpreadNsPerCell * w * w * w + kPointNs);
  const double fft = kFftNsPerCellLog * cells * std::log2(cells);
  return 1e-9 * (spread / t + fft / std::min(t, 2) + 4 * cells);
}

bool SpectrumEngine::prefer_spectrum(const TriangleMesh& mesh, const ModelFrame& frame, int K,
                                     std::size_t coefficients, int threads) const {
  return estimated_seconds(mesh, frame, K, threads) <
         estimated_exact_seconds(mesh.triangles.size(), (coefficients + 1) / 2, threads);
}

Result<CoefficientGrid> SpectrumEngine::coefficients(const TriangleMesh& mesh, const ModelFrame& frame, int K,
                                                     SpectrumStats* stats_out) const {
  return compute(mesh, frame, K, stats_out, 0);
}

Result<CoefficientGrid> SpectrumEngine::compute(const TriangleMesh& mesh, const ModelFrame& frame, int K,
                                                SpectrumStats* stats_out, int depth) const {
  const auto t_start = Clock::now();
  if (auto valid = check_spectrum_input(mesh, K, options_); !valid) return valid.error();
  SpectrumStats stats;
  stats.K = K;
  SpectrumRun run(mesh, frame, K, options_, *model_, depth,
                  [&](int inner_K, SpectrumStats* inner_stats) { return compute(mesh, frame, inner_K, inner_stats, depth + 1); },
                  stats);
  if (auto measured = run.measure_mesh(); !measured) return measured.error();
  const int N = 2 * K + 1;
  CoefficientGrid out;
  out.K = K;
  out.values.assign(static_cast<std::size_t>(N) * N * N, 0.0);
  const double L = frame.period();
  const double inv_l3 = 1.0 / (L * L * L);
  const double c0 = run.volume() * inv_l3;

  tbb::task_arena arena(options_.threads > 0 ? options_.threads : tbb::task_arena::automatic);
  Result<bool> status = true;
  arena.execute([&] { status = run.run(t_start, out); });
  if (!status) return status.error();
  if (K == 0) out.values[0] = c0;
  stats.seconds_total = since(t_start);
  if (stats_out) *stats_out = stats;
  return out;
}

}  // namespace chihat
