// Type1Plan: the life cycle make → set_points → execute around FineGrid, EsKernel and the FFTW
// plan cache (nufft.cpp), and the reference driver type1_real3 on top of it.
#include "chihat/spectrum/nufft_plan.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <chrono>
#include <cmath>
#include <numbers>
#include <string>
#include <utility>

namespace chihat::nufft {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Explicit points (cells) and the strengths of one execute: contiguous chunks of equal size,
// chunk g into grid g (in parallel when there are several), by the scalar reference spreader.
class ExplicitPoints final : public PointSource {
 public:
  ExplicitPoints(std::span<const double> u, std::span<const std::array<double, 3>> s) : u_(u), s_(s) {}
  void spread(const SpreadTarget& target) const override {
    const std::size_t count = target.grids.size(), m = s_.size();
    auto chunk = [&](std::size_t g) {
      PointWeights pw;
      for (std::size_t j = m * g / count; j < m * (g + 1) / count; ++j) {
        point_weights(*target.kernel, target.n, &u_[3 * j], pw);
        spread_point(target, target.grids[g], pw, s_[j].data());
      }
    };
    if (count == 1) {
      chunk(0);
    } else {
      tbb::parallel_for(std::size_t{0}, count, chunk);
    }
  }

 private:
  std::span<const double> u_;
  std::span<const std::array<double, 3>> s_;
};

}  // namespace

void spread_point(const SpreadTarget& target, double* grid, const PointWeights& pw, const double s[3]) {
  const int n = target.n, width = target.width;
  for (int iz = 0; iz < width; ++iz) {
    int z = pw.start[2] + iz;
    if (z >= n) z -= n;
    for (int iy = 0; iy < width; ++iy) {
      int y = pw.start[1] + iy;
      if (y >= n) y -= n;
      const double c = pw.w[2][iz] * pw.w[1][iy];
      for (int comp = 0; comp < 3; ++comp) {
        double* row = grid + static_cast<std::size_t>(comp) * target.component_stride +
                      static_cast<std::size_t>(z) * target.plane_stride + static_cast<std::size_t>(y) * target.row_stride +
                      static_cast<std::size_t>(pw.start[0]);
        const double cs = c * s[comp];
        for (int j = 0; j < width; ++j) row[j] += cs * pw.w[0][j];
      }
    }
  }
}

std::vector<std::array<std::complex<double>, 3>> Type1Modes::dense() const {
  const int K = K_, modes = 2 * K + 1;
  std::vector<std::array<std::complex<double>, 3>> out(static_cast<std::size_t>(modes) * modes * modes);
  for (int kx = -K; kx <= K; ++kx)
    for (int ky = -K; ky <= K; ++ky)
      for (int kz = -K; kz <= K; ++kz) {
        const double d = deconvolution(kx, ky, kz);
        auto& o = out[(static_cast<std::size_t>(kx + K) * modes + static_cast<std::size_t>(ky + K)) * modes +
                      static_cast<std::size_t>(kz + K)];
        for (int c = 0; c < 3; ++c) o[static_cast<std::size_t>(c)] = raw(c, kx, ky, kz) / d;
      }
  return out;
}

Type1Plan::Type1Plan(int K, double sigma, const EsKernel& kernel, FftOptions fft, GridOptions options)
    : K_(K), sigma_(sigma), kernel_(kernel), fft_(std::move(fft)), options_(options) {}

Result<Type1Plan> Type1Plan::make(const Type1Spec& spec) {
  if (spec.K < 0 || spec.K > 512) return make_error(ErrorCode::kInvalidArgument, "nufft: K must be in 0..512");
  if (!(spec.sigma >= 1.25) || (spec.width == 0 && !(spec.tolerance > 0))) {
    return make_error(ErrorCode::kInvalidArgument, "nufft: tolerance must be > 0 and sigma >= 1.25");
  }
  if (spec.width != 0 && (spec.width < 2 || spec.width > kMaxWidth)) {
    return make_error(ErrorCode::kInvalidArgument, "nufft: width must be in 2.." + std::to_string(kMaxWidth));
  }
  if (spec.grids.count < 1) return make_error(ErrorCode::kInvalidArgument, "nufft: at least one fine grid");
  const int modes = 2 * spec.K + 1;
  // From a tolerance, the width is chosen twice as type1_real3 always did: once for the grid's
  // floor of 2w cells, then again for the grid's actual σ = n/(2K + 1), which is >= the request.
  int n = spec.grid_size;
  if (n == 0) n = fine_grid_size(modes, spec.sigma, spec.width ? spec.width : choose_width(spec.tolerance, spec.sigma));
  const double sigma = static_cast<double>(n) / modes;
  const int w = spec.width ? spec.width : choose_width(spec.tolerance, sigma);
  if (n < 2 * w || n <= 2 * spec.K) {
    return make_error(ErrorCode::kInvalidArgument, "nufft: grid size " + std::to_string(n) + " below 2·width or 2K + 1");
  }
  FftOptions fft = spec.fft;
  fft.max_mode = spec.K;
  Type1Plan plan(spec.K, sigma, EsKernel(w, es_beta(w, sigma)), std::move(fft), spec.grids);
  for (int g = 0; g < spec.grids.count; ++g) {
    auto grid = FineGrid::create(n, spec.grids.reuse);
    if (!grid) return grid.error();
    plan.grids_.push_back(std::move(grid.value()));
  }
  // FFTW_MEASURE plans by running transforms on the grid: before any point is spread.
  if (auto prepared = plan.grids_[0].prepare(plan.fft_); !prepared) return prepared.error();
  plan.p_ = plan.kernel_.fourier_factors(n, spec.K);
  return plan;
}

Result<bool> Type1Plan::set_points(std::span<const Vec3> x) {
  const double scale = n() / (2 * std::numbers::pi);
  u_.resize(3 * x.size());
  for (std::size_t j = 0; j < x.size(); ++j) {
    u_[3 * j] = x[j].x * scale;
    u_[3 * j + 1] = x[j].y * scale;
    u_[3 * j + 2] = x[j].z * scale;
  }
  source_ = nullptr;
  explicit_points_ = true;
  return true;
}

Result<bool> Type1Plan::set_points(const PointSource& source) {
  u_ = {};
  source_ = &source;
  explicit_points_ = false;
  return true;
}

Result<Type1Modes> Type1Plan::execute(std::span<const std::array<double, 3>> s, Type1Timings* timings) {
  if (!explicit_points_) {
    return make_error(ErrorCode::kInvalidArgument,
                      source_ ? "nufft: execute(strengths) on a plan whose points are a PointSource"
                              : "nufft: execute() before set_points()");
  }
  if (3 * s.size() != u_.size()) {
    return make_error(ErrorCode::kInvalidArgument, "nufft: " + std::to_string(s.size()) + " strengths for " +
                                                       std::to_string(u_.size() / 3) + " points");
  }
  return run(ExplicitPoints(u_, s), timings);
}

Result<Type1Modes> Type1Plan::execute(Type1Timings* timings) {
  if (!source_) {
    return make_error(ErrorCode::kInvalidArgument, explicit_points_ ? "nufft: execute() without strengths on explicit points"
                                                                    : "nufft: execute() before set_points()");
  }
  return run(*source_, timings);
}

Result<Type1Modes> Type1Plan::run(const PointSource& source, Type1Timings* timings) {
  auto t0 = std::chrono::steady_clock::now();
  // The private grids were given back after the last sum (to the pool with `reuse`).
  while (grids_.size() < static_cast<std::size_t>(options_.count)) {
    auto grid = FineGrid::create(n(), options_.reuse);
    if (!grid) return grid.error();
    grids_.push_back(std::move(grid.value()));
  }
  std::vector<double*> data;
  for (FineGrid& g : grids_) {
    g.zero();
    data.push_back(g.data());
  }
  const FineGrid& g0 = grids_[0];
  source.spread({&kernel_, width(), n(), g0.component_stride(), g0.plane_stride(), g0.row_stride(), data});
  if (grids_.size() > 1) {
    // Sum into the first grid in a fixed order (deterministic), blocks in parallel.
    const std::size_t total = 3 * g0.component_stride();
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, total, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
      double* dst = data[0];
      for (std::size_t g = 1; g < data.size(); ++g) {
        const double* src = data[g];
        for (std::size_t i = r.begin(); i != r.end(); ++i) dst[i] += src[i];
      }
    });
    grids_.erase(grids_.begin() + 1, grids_.end());  // not needed by the FFT: memory back now
  }
  grids_[0].fold_x_overrun();
  if (timings) timings->spread = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  if (auto transformed = grids_[0].forward(fft_); !transformed) return transformed.error();
  if (timings) timings->fft = seconds_since(t0);
  return Type1Modes(&grids_[0], p_.data(), K_);
}

Result<std::vector<std::array<std::complex<double>, 3>>> type1_real3(std::span<const Vec3> x,
                                                                     std::span<const std::array<double, 3>> s,
                                                                     int K, const Type1Options& options) {
  if (K < 0 || K > 512) return make_error(ErrorCode::kInvalidArgument, "nufft: K must be in 0..512");
  if (x.size() != s.size()) return make_error(ErrorCode::kInvalidArgument, "nufft: points and strengths differ in size");
  auto plan = Type1Plan::make({.K = K, .tolerance = options.tolerance, .sigma = options.sigma, .fft = options.fft});
  if (!plan) return plan.error();
  if (auto set = plan->set_points(x); !set) return set.error();
  auto modes = plan->execute(s);
  if (!modes) return modes.error();
  return modes->dense();
}

}  // namespace chihat::nufft
