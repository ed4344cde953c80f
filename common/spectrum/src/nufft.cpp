#include "chihat/spectrum/nufft.hpp"

#include <fftw3.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <numbers>
#include <string>
#include <tuple>

#include "chihat/spectrum/triangle_quadrature.hpp"
#include "chihat/spectrum/fftw_planner.hpp"

namespace chihat::nufft {

double predicted_error(int width, double sigma) {
  // FINUFFT's ES estimate exp(−πw√(1 − 1/σ)) times a constant measured by the calibration in
  // docs/spectrum-engine.md §3 (max error per unit ℓ1 strength, uniform and surface points,
  // positive strengths, w = 4..16): measured/estimate = 0.014–0.16 for σ >= 2 and up to 0.4 at
  // σ = 1.5, w = 16. C = 4 for σ >= 1.9 and 8 below keeps >= 3x margin there; the axis-aligned
  // cube (nodes on grid planes, coherent errors) came closest. The floor is the rounding level of
  // spreading and FFT measured at w = 16 (2.6e-15).
  const double c = sigma >= 1.9 ? 4.0 : 8.0;
  return c * std::exp(-std::numbers::pi * width * std::sqrt(1 - 1 / sigma)) + 5e-15;
}

double es_beta(int width, double sigma) {
  // FINUFFT's choice: the kernel's Fourier transform has its cutoff just past the last kept mode.
  return 0.97 * std::numbers::pi * width * (1 - 1 / (2 * sigma));
}

int choose_width(double eps, double sigma) {
  for (int w = 2; w <= kMaxWidth; ++w) {
    if (predicted_error(w, sigma) <= eps) return w;
  }
  return kMaxWidth;
}

int fine_grid_size(int modes, double sigma, int width) {
  int m = std::max(static_cast<int>(std::ceil(sigma * modes)), 2 * width);
  for (;; ++m) {
    if (m % 2) continue;
    int r = m;
    for (int p : {2, 3, 5}) {
      while (r % p == 0) r /= p;
    }
    if (r == 1) return m;
  }
}

EsKernel::EsKernel(int width, double beta) : width_(std::clamp(width, 2, kMaxWidth)), beta_(beta) {
  // Per cell j, f_j(τ) = φ((2j + τ + 1 − w)/w) on τ ∈ [−1, 1]: Chebyshev interpolation at
  // degree d, converted to monomials in long double. The degree is the smallest whose error on
  // a fine check grid reaches rounding level (or the best one up to kMaxDegree).
  const int w = width_;
  auto f = [&](int j, long double tau) {
    const long double z = (2.0L * j + tau + 1 - w) / w;
    const long double r = 1 - z * z;
    return r < 0 ? 0.0L : std::exp(static_cast<long double>(beta_) * (std::sqrt(r) - 1));
  };
  double best = 1e300;
  int best_degree = kMaxDegree;
  std::vector<std::vector<double>> best_coef;
  for (int d = std::min(w + 2, kMaxDegree); d <= kMaxDegree; ++d) {
    std::vector<std::vector<double>> coef(static_cast<std::size_t>(d + 1), std::vector<double>(kPad, 0.0));
    for (int j = 0; j < w; ++j) {
      const int q = d + 1;
      std::vector<long double> values(static_cast<std::size_t>(q)), cheb(static_cast<std::size_t>(q), 0);
      for (int k = 0; k < q; ++k) {
        values[static_cast<std::size_t>(k)] = f(j, std::cos(std::numbers::pi_v<long double> * (k + 0.5L) / q));
      }
      for (int m = 0; m < q; ++m) {
        long double sum = 0;
        for (int k = 0; k < q; ++k) {
          sum += values[static_cast<std::size_t>(k)] *
                 std::cos(std::numbers::pi_v<long double> * m * (k + 0.5L) / q);
        }
        cheb[static_cast<std::size_t>(m)] = (m == 0 ? 1.0L : 2.0L) * sum / q;
      }
      // Σ a_m T_m(τ) in monomials: T_{m+1} = 2τT_m − T_{m−1}.
      std::vector<long double> mono(static_cast<std::size_t>(q), 0), t0(static_cast<std::size_t>(q), 0),
          t1(static_cast<std::size_t>(q), 0), t2(static_cast<std::size_t>(q), 0);
      t0[0] = 1;
      if (q > 1) t1[1] = 1;
      for (int m = 0; m < q; ++m) {
        const std::vector<long double>& tm = m == 0 ? t0 : t1;
        for (int i = 0; i < q; ++i) mono[static_cast<std::size_t>(i)] += cheb[static_cast<std::size_t>(m)] * tm[static_cast<std::size_t>(i)];
        if (m >= 1) {
          std::fill(t2.begin(), t2.end(), 0.0L);
          for (int i = 0; i + 1 < q; ++i) t2[static_cast<std::size_t>(i + 1)] += 2 * t1[static_cast<std::size_t>(i)];
          for (int i = 0; i < q; ++i) t2[static_cast<std::size_t>(i)] -= t0[static_cast<std::size_t>(i)];
          t0 = t1;
          t1 = t2;
        } else {
          // after T_0 the next "current" is T_1, already in t1; keep t0 = T_0.
        }
      }
      for (int m = 0; m <= d; ++m) coef[static_cast<std::size_t>(m)][static_cast<std::size_t>(j)] = static_cast<double>(mono[static_cast<std::size_t>(m)]);
    }
    double err = 0;
    for (int j = 0; j < w; ++j) {
      for (int s = 0; s <= 128; ++s) {
        const double tau = -1 + s / 64.0;
        double v = coef[static_cast<std::size_t>(d)][static_cast<std::size_t>(j)];
        for (int m = d - 1; m >= 0; --m) v = v * tau + coef[static_cast<std::size_t>(m)][static_cast<std::size_t>(j)];
        err = std::max(err, std::abs(v - static_cast<double>(f(j, tau))));
      }
    }
    if (err < best) {
      best = err;
      best_degree = d;
      best_coef = coef;
    }
    if (err <= 3e-16) break;
  }
  degree_ = best_degree;
  fit_error_ = best;
  for (int m = 0; m <= degree_; ++m) {
    for (int j = 0; j < kPad; ++j) coef_[m][j] = best_coef[static_cast<std::size_t>(m)][static_cast<std::size_t>(j)];
  }
}

double EsKernel::value(double z) const {
  const double r = 1 - z * z;
  return r < 0 ? 0.0 : std::exp(beta_ * (std::sqrt(r) - 1));
}

std::vector<double> EsKernel::fourier_factors(int n, int kmax) const {
  // φ is smooth on [0, 1) and e^{−β} ≈ 1e-14..1e-16 at the end, where its √ kink sits: a
  // 200-point rule integrates it to rounding (checked against 400 points in the tests).
  static constexpr int kNodes = 200;
  const GaussRule rule = gauss_legendre01(kNodes);
  std::vector<double> phi(kNodes);
  for (int i = 0; i < kNodes; ++i) phi[static_cast<std::size_t>(i)] = value(rule.nodes[static_cast<std::size_t>(i)]);
  std::vector<double> p(static_cast<std::size_t>(kmax) + 1);
  for (int k = 0; k <= kmax; ++k) {
    const double a = std::numbers::pi * k * width_ / n;
    double sum = 0;
    for (int i = 0; i < kNodes; ++i) {
      sum += rule.weights[static_cast<std::size_t>(i)] * phi[static_cast<std::size_t>(i)] *
             std::cos(a * rule.nodes[static_cast<std::size_t>(i)]);
    }
    p[static_cast<std::size_t>(k)] = width_ * sum;
  }
  return p;
}

// ---------------------------------------------------------------------------------------------
// FFTW plan cache: the documented global.

namespace {

struct PlanKey {
  int n;
  std::size_t row;
  int threads;
  unsigned flags;
  int max_mode;  // −1: one 3D r2c plan; else the pruned passes
  auto operator<=>(const PlanKey&) const = default;
};

// Either one 3D r2c (full) or the pruned passes: x (r2c of every row), y (c2c of the columns
// k_x <= m), z (c2c of the columns k_x <= m, k_y <= m and k_y >= n − m, two plans).
struct GridPlan {
  fftw_plan full = nullptr;
  fftw_plan x = nullptr, y = nullptr, z_low = nullptr, z_high = nullptr;
  std::size_t z_high_offset = 0;  // complex values from the grid start to the z_high plan's data
};

// The pruned passes are worth it only when they skip a good part of the columns.
int effective_max_mode(int max_mode, int n) { return max_mode >= 0 && 2 * max_mode + 1 <= (3 * n) / 4 ? max_mode : -1; }

// Planning itself is serialised by FftwPlannerLock (fftw_planner.hpp, shared with
// reconstruction.cpp); this mutex only guards the map, so looking up a ready plan never waits
// for another thread's FFTW_MEASURE run.
struct PlanCache {
  std::mutex mutex;
  std::map<PlanKey, GridPlan> plans;
  std::string wisdom_loaded;  // guarded by the planner lock
};

PlanCache& plan_cache() {
  // Deliberately never destroyed: plans may still be executing on other threads while statics
  // are torn down at exit. Reachable from this pointer, so leak checkers do not report it.
  static PlanCache* const cache = new PlanCache;
  return *cache;
}

unsigned flags_of(FftEffort effort) {
  switch (effort) {
    case FftEffort::kEstimate: return FFTW_ESTIMATE;
    case FftEffort::kMeasure: return FFTW_MEASURE;
    case FftEffort::kPatient: return FFTW_PATIENT;
  }
  return FFTW_MEASURE;
}

int resolve_threads(int threads) {
  return threads > 0 ? threads : std::max(1, tbb::this_task_arena::max_concurrency());
}

}  // namespace

namespace {
struct GridPool {
  std::mutex mutex;
  std::vector<std::pair<std::size_t, double*>> grids;  // bytes, buffer
};
GridPool& grid_pool() {
  static GridPool* const pool = new GridPool;  // never destroyed, like the plan cache
  return *pool;
}
}  // namespace

void FineGrid::Free::operator()(double* p) const {
  if (pool && bytes <= kPooledBytes) {
    GridPool& gp = grid_pool();
    std::lock_guard<std::mutex> lock(gp.mutex);
    if (gp.grids.size() < kPooledGrids) {
      gp.grids.emplace_back(bytes, p);
      return;
    }
  }
  std::free(p);
}

void FineGrid::release_pooled_grids() {
  GridPool& gp = grid_pool();
  std::vector<std::pair<std::size_t, double*>> grids;
  {
    std::lock_guard<std::mutex> lock(gp.mutex);
    grids.swap(gp.grids);
  }
  for (auto& g : grids) std::free(g.second);
}

Result<FineGrid> FineGrid::create(int n, bool reuse) {
  if (n < 4 || n % 2 != 0 || n > 1024) {
    return make_error(ErrorCode::kInvalidArgument, "nufft: fine grid size must be even, 4..1024");
  }
  // Row: n reals plus 16 overrun columns; this is also >= 2(n/2 + 1), FFTW's in-place r2c row.
  const std::size_t row = static_cast<std::size_t>(n) + kPad;
  const std::size_t count = 3 * row * static_cast<std::size_t>(n) * static_cast<std::size_t>(n);
  std::size_t bytes = count * sizeof(double);
  bytes = (bytes + 63) / 64 * 64;
  double* p = nullptr;
  if (reuse) {
    GridPool& gp = grid_pool();
    std::lock_guard<std::mutex> lock(gp.mutex);
    for (auto it = gp.grids.begin(); it != gp.grids.end(); ++it) {
      if (it->first == bytes) {
        p = it->second;
        gp.grids.erase(it);
        break;
      }
    }
  }
  if (!p) p = static_cast<double*>(std::aligned_alloc(64, bytes));
  if (!p) return make_error(ErrorCode::kLimit, "nufft: cannot allocate the fine grid (" + std::to_string(bytes) + " bytes)");
  return FineGrid(n, row, std::unique_ptr<double[], Free>(p, Free{bytes, reuse}));
}

void FineGrid::zero() {
  const std::size_t planes = 3 * static_cast<std::size_t>(n_);
  const std::size_t stride = plane_stride();
  double* base = data_.get();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, planes, 4), [&](const tbb::blocked_range<std::size_t>& r) {
    std::memset(base + r.begin() * stride, 0, (r.end() - r.begin()) * stride * sizeof(double));
  });
}

void FineGrid::fold_x_overrun() {
  const std::size_t planes = 3 * static_cast<std::size_t>(n_);
  const std::size_t stride = plane_stride();
  double* base = data_.get();
  const std::size_t n = static_cast<std::size_t>(n_);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, planes, 8), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t p = r.begin(); p != r.end(); ++p) {
      for (std::size_t y = 0; y < n; ++y) {
        double* row = base + p * stride + y * row_;
        for (std::size_t x = 0; x < kPad; ++x) {
          row[x % n] += row[n + x];
          row[n + x] = 0;
        }
      }
    }
  });
}

Result<bool> FineGrid::prepare(const FftOptions& options) {
  PlanCache& cache = plan_cache();
  const int threads = resolve_threads(options.threads);
  const PlanKey key{n_, row_, threads, flags_of(options.effort), effective_max_mode(options.max_mode, n_)};
  // FFT threads run as oneTBB tasks in the caller's arena (set up by the planner lock), so
  // `threads` limits and arenas apply to the FFT as to everything else.
  const detail::FftwPlannerLock planner(threads);
  if (!planner.threads_available()) return make_error(ErrorCode::kInternal, "nufft: fftw_init_threads failed");
  {
    std::lock_guard<std::mutex> lock(cache.mutex);
    if (cache.plans.count(key)) return true;
  }
  if (!options.wisdom_file.empty() && cache.wisdom_loaded != options.wisdom_file) {
    // A missing or unreadable wisdom file only costs planning time.
    (void)fftw_import_wisdom_from_filename(options.wisdom_file.c_str());
    cache.wisdom_loaded = options.wisdom_file;
  }
  double* in = data_.get();
  auto* cin = reinterpret_cast<fftw_complex*>(in);
  GridPlan plan;
  const int cs = static_cast<int>(component_stride()), ps = static_cast<int>(plane_stride()), rs = static_cast<int>(row_);
  if (key.max_mode < 0) {
    const int dims[3] = {n_, n_, n_};
    const int inembed[3] = {n_, n_, rs};
    const int onembed[3] = {n_, n_, rs / 2};
    plan.full = fftw_plan_many_dft_r2c(3, dims, 3, in, inembed, 1, cs, cin, onembed, 1, cs / 2, key.flags);
    if (!plan.full) return make_error(ErrorCode::kInternal, "nufft: FFTW could not plan a " + std::to_string(n_) + "^3 r2c");
  } else {
    // Strides of the real input in doubles, of the complex data in complex values.
    const int m = key.max_mode + 1;
    const fftw_iodim x_dim{n_, 1, 1};
    const fftw_iodim x_many[3] = {{3, cs, cs / 2}, {n_, ps, ps / 2}, {n_, rs, rs / 2}};
    plan.x = fftw_plan_guru_dft_r2c(1, &x_dim, 3, x_many, in, cin, key.flags);
    const fftw_iodim y_dim{n_, rs / 2, rs / 2};
    const fftw_iodim y_many[3] = {{3, cs / 2, cs / 2}, {n_, ps / 2, ps / 2}, {m, 1, 1}};
    plan.y = fftw_plan_guru_dft(1, &y_dim, 3, y_many, cin, cin, FFTW_FORWARD, key.flags);
    const fftw_iodim z_dim{n_, ps / 2, ps / 2};
    const fftw_iodim z_many[3] = {{3, cs / 2, cs / 2}, {m, rs / 2, rs / 2}, {m, 1, 1}};
    const fftw_iodim z_many_high[3] = {{3, cs / 2, cs / 2}, {m - 1, rs / 2, rs / 2}, {m, 1, 1}};
    plan.z_low = fftw_plan_guru_dft(1, &z_dim, 3, z_many, cin, cin, FFTW_FORWARD, key.flags);
    plan.z_high_offset = static_cast<std::size_t>(n_ - (m - 1)) * static_cast<std::size_t>(rs / 2);
    plan.z_high = m > 1 ? fftw_plan_guru_dft(1, &z_dim, 3, z_many_high, cin + plan.z_high_offset,
                                             cin + plan.z_high_offset, FFTW_FORWARD, key.flags)
                        : nullptr;
    if (!plan.x || !plan.y || !plan.z_low || (m > 1 && !plan.z_high)) {
      for (fftw_plan made : {plan.x, plan.y, plan.z_low, plan.z_high})
        if (made) fftw_destroy_plan(made);  // the passes that did plan: not cached, not leaked
      return make_error(ErrorCode::kInternal, "nufft: FFTW could not plan the pruned passes of a " + std::to_string(n_) + "^3 r2c");
    }
  }
  {
    std::lock_guard<std::mutex> lock(cache.mutex);
    cache.plans.emplace(key, plan);
  }
  if (!options.wisdom_file.empty()) (void)fftw_export_wisdom_to_filename(options.wisdom_file.c_str());
  return true;
}

Result<bool> FineGrid::forward(const FftOptions& options) {
  PlanCache& cache = plan_cache();
  const PlanKey key{n_, row_, resolve_threads(options.threads), flags_of(options.effort),
                    effective_max_mode(options.max_mode, n_)};
  GridPlan plan;
  bool found = false;
  {
    std::lock_guard<std::mutex> lock(cache.mutex);
    auto it = cache.plans.find(key);
    if (it != cache.plans.end()) plan = it->second, found = true;
  }
  if (!found) {
    if (options.effort != FftEffort::kEstimate) {
      return make_error(ErrorCode::kInternal, "nufft: forward() before prepare() for this grid");
    }
    auto prepared = prepare(options);  // FFTW_ESTIMATE leaves the data alone
    if (!prepared) return prepared.error();
    return forward(options);
  }
  double* in = data_.get();
  // New-array execution is thread-safe in FFTW; our buffers share the plan's 64-byte alignment
  // (and the z_high offset is the same in every grid of this shape).
  auto* cin = reinterpret_cast<fftw_complex*>(in);
  if (plan.full) {
    fftw_execute_dft_r2c(plan.full, in, cin);
  } else {
    fftw_execute_dft_r2c(plan.x, in, cin);
    fftw_execute_dft(plan.y, cin, cin);
    fftw_execute_dft(plan.z_low, cin, cin);
    if (plan.z_high) fftw_execute_dft(plan.z_high, cin + plan.z_high_offset, cin + plan.z_high_offset);
  }
  return true;
}

}  // namespace chihat::nufft
