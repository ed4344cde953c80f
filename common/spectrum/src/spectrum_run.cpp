// SpectrumRun's computing stages: the fine grids, spreading, the FFT, the low band and the
// assembly of the coefficients, and run() that calls every stage in order. docs/spectrum-engine.md §2–4.
#include "spectrum_run.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <limits>
#include <numeric>
#include <span>
#include <string>

#include "chihat/exact/exact_transform.hpp"

namespace chihat::spectrum_detail {

Result<std::vector<nufft::FineGrid>> SpectrumRun::allocate_grids() {
  const std::size_t grid_bytes = 3 * static_cast<std::size_t>(n_) * n_ * (static_cast<std::size_t>(n_) + nufft::kPad) *
                                 sizeof(double);
  private_grids_ =
      threads_ > 1 && (nb_ < 4 || (static_cast<std::size_t>(threads_) - 1) * grid_bytes <= kPrivateGridBudget);
  grid_count_ = private_grids_ ? threads_ : 1;
  if (static_cast<std::size_t>(grid_count_) * grid_bytes > options_.max_memory_bytes) {
    private_grids_ = false;
    grid_count_ = 1;
  }
  if (grid_bytes > options_.max_memory_bytes) {
    return make_error(ErrorCode::kLimit, "spectrum: the fine grid needs " + std::to_string(grid_bytes >> 20) +
                                             " MiB, over max_memory_bytes");
  }
  stats_.private_grids = private_grids_;
  stats_.grid_bytes = static_cast<std::size_t>(grid_count_) * grid_bytes;
  std::vector<nufft::FineGrid> grids;
  for (int g = 0; g < grid_count_; ++g) {
    auto grid = nufft::FineGrid::create(n_, options_.keep_fine_grids);
    if (!grid) return grid.error();
    grids.push_back(std::move(grid.value()));
  }
  job_.component_stride = grids[0].component_stride();
  job_.plane_stride = grids[0].plane_stride();
  job_.row_stride = grids[0].row_stride();
  return grids;
}

// Every piece into the grid(s): with private grids, contiguous chunks of the bin-sorted pieces
// with equal point counts, chunk i into grid i, then summed into the first; else the bins in 8
// parity classes, the bins of one class in parallel into the one grid.
void SpectrumRun::spread(std::vector<nufft::FineGrid>& grids) {
  for (auto& g : grids) g.zero();
  const SpreadFn spread_fn = spread_function();
  if (private_grids_) {
    std::vector<std::size_t> cut(static_cast<std::size_t>(grid_count_) + 1, pieces_);
    cut[0] = 0;
    {
      std::size_t acc = 0, next = 1;
      for (std::size_t i = 0; i < pieces_ && next < static_cast<std::size_t>(grid_count_); ++i) {
        acc += piece_points_[i];
        if (acc * static_cast<std::size_t>(grid_count_) >= M_ * next) cut[next++] = i + 1;
      }
    }
    tbb::parallel_for(0, grid_count_, [&](int g) {
      const std::size_t a = cut[static_cast<std::size_t>(g)], b = cut[static_cast<std::size_t>(g) + 1];
      spread_fn(job_, std::span<const PieceRef>(refs_.data() + a, b - a), grids[static_cast<std::size_t>(g)].data());
    });
    // Sum the grids into the first, plane by plane in parallel.
    const std::size_t total = 3 * grids[0].component_stride();
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, total, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
      double* dst = grids[0].data();
      for (std::size_t g = 1; g < grids.size(); ++g) {
        const double* src = grids[g].data();
        for (std::size_t i = r.begin(); i != r.end(); ++i) dst[i] += src[i];
      }
    });
    grids.erase(grids.begin() + 1, grids.end());
  } else {
    const std::size_t nb = static_cast<std::size_t>(nb_);
    for (int color = 0; color < 8; ++color) {
      std::vector<std::size_t> mine;
      for (std::size_t b = 0; b < bins_; ++b) {
        const std::size_t bx = b % nb, by = (b / nb) % nb, bz = b / (nb * nb);
        const int c = static_cast<int>((bx & 1) | ((by & 1) << 1) | ((bz & 1) << 2));
        if (nb == 1 ? color == 0 : c == color) {
          if (bin_start_[b + 1] > bin_start_[b]) mine.push_back(b);
        }
      }
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mine.size(), 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          const std::size_t b = mine[i];
          spread_fn(job_, std::span<const PieceRef>(refs_.data() + bin_start_[b], bin_start_[b + 1] - bin_start_[b]),
                    grids[0].data());
        }
      });
    }
  }
  grids[0].fold_x_overrun();
}

// The canonical modes with |k| < k_req and their c_k by the chosen method.
Result<LowBand> SpectrumRun::low_band(const WidthChoice& choice) {
  LowBand low;
  const double k_req = choice.low_radius;
  const int low_box = std::min(K_, static_cast<int>(std::ceil(k_req)));
  low.radius_box = low_box;
  const double k_req2 = k_req * k_req;
  for (int kx = 0; kx <= low_box; ++kx)
    for (int ky = -low_box; ky <= low_box; ++ky)
      for (int kz = -low_box; kz <= low_box; ++kz) {
        if (!canonical(kx, ky, kz)) continue;
        if (static_cast<double>(norm2(kx, ky, kz)) < k_req2) low.modes.push_back({kx, ky, kz});
      }
  stats_.low_band_modes = low.modes.size();
  if (low.modes.empty()) return low;
  // Quadrature for the low band: spans and allowance at the band's corner, where the error,
  // growing like |k|^{2n} against an allowance growing like |k|, is largest.
  const double eps_low = kLowShare * tol_ * V_ * 2 * kPi * low_box / (L_ * area_);
  const DuffyRuleChooser low_chooser(model_, 0.5 * eps_low);
  if (choice.low_method == LowMethod::kNufft) {
    // The band |k|∞ <= ⌈k_req⌉ by this engine on a small grid (its own low band, if any, by
    // direct sums): every value meets the tolerance, and it uses a rule for ⌈k_req⌉, not K.
    SpectrumStats inner;
    auto band = inner_(low_box, &inner);
    if (!band) return band.error();
    low.c.resize(low.modes.size());
    for (std::size_t mi = 0; mi < low.modes.size(); ++mi) low.c[mi] = band->at(low.modes[mi]);
    stats_.low_band_nufft = true;
    stats_.low_band_points = inner.points;
  } else if (choice.low_method == LowMethod::kExact) {
    stats_.low_band_exact = true;
    std::vector<std::uint32_t> all(T_);
    std::iota(all.begin(), all.end(), 0u);
    const ExactTransform transform(mesh_, all, centre_);
    low.c = fourier_coefficients(transform, frame_, low.modes, {.threads = threads_});
  } else {
    const std::size_t chunks = static_cast<std::size_t>(threads_) * 4;
    std::vector<std::vector<std::complex<double>>> acc(chunks);
    std::vector<std::size_t> points(chunks, 0);
    tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t c) {
      acc[c].assign(3 * low.modes.size(), 0.0);
      low_band_chunk(mesh_, centre_, L_, low_chooser, model_.rules(), low_box, low.modes, T_ * c / chunks,
                     T_ * (c + 1) / chunks, acc[c], points[c]);
    });
    low.c.assign(low.modes.size(), 0.0);
    for (std::size_t mi = 0; mi < low.modes.size(); ++mi) {
      std::complex<double> g[3] = {0, 0, 0};
      for (std::size_t c = 0; c < chunks; ++c)
        for (int d = 0; d < 3; ++d) g[d] += acc[c][3 * mi + static_cast<std::size_t>(d)];
      const Wavenumber& k = low.modes[mi];
      const double k2 = static_cast<double>(norm2(k[0], k[1], k[2]));
      // c_k = i (k·G) / (2π|k|² L²).
      const std::complex<double> dotkg = static_cast<double>(k[0]) * g[0] + static_cast<double>(k[1]) * g[1] +
                                         static_cast<double>(k[2]) * g[2];
      low.c[mi] = std::complex<double>(0, 1) * dotkg / (2 * kPi * k2 * L_ * L_);
    }
    for (std::size_t p : points) stats_.low_band_points += p;
  }
  return low;
}

// c_k for every |k|∞ <= K: the volume at k = 0, the low band below k_req, else the deconvolved
// NUFFT modes, c_k = i (k·G) / (2π|k|² L²).
void SpectrumRun::assemble(const nufft::EsKernel& kernel, const nufft::FineGrid& grid, const LowBand& low, double k_req,
                           CoefficientGrid& out) const {
  const int K = K_;
  const double L = L_;
  const double inv_l3 = 1.0 / (L * L * L);
  const double c0 = volume_ * inv_l3;
  const std::vector<double> p = kernel.fourier_factors(n_, K);
  const int lb = low.radius_box;
  const std::size_t lside = static_cast<std::size_t>(2 * lb + 1);
  std::vector<std::complex<double>> low_dense(lside * lside * lside, 0.0);
  for (std::size_t mi = 0; mi < low.modes.size(); ++mi) {
    const Wavenumber& k = low.modes[mi];
    auto at = [&](int a, int b, int c) {
      return (static_cast<std::size_t>(a + lb) * lside + static_cast<std::size_t>(b + lb)) * lside +
             static_cast<std::size_t>(c + lb);
    };
    low_dense[at(k[0], k[1], k[2])] = low.c[mi];
    low_dense[at(-k[0], -k[1], -k[2])] = std::conj(low.c[mi]);
  }
  const double k_req2 = k_req * k_req;
  tbb::parallel_for(-K, K + 1, [&](int kx) {
    for (int ky = -K; ky <= K; ++ky) {
      for (int kz = -K; kz <= K; ++kz) {
        const std::size_t k2 = norm2(kx, ky, kz);
        std::complex<double> value;
        if (k2 == 0) {
          value = c0;
        } else if (static_cast<double>(k2) < k_req2) {
          value = low_dense[(static_cast<std::size_t>(kx + lb) * lside + static_cast<std::size_t>(ky + lb)) * lside +
                            static_cast<std::size_t>(kz + lb)];
        } else {
          const double d = 1.0 / (p[static_cast<std::size_t>(std::abs(kx))] * p[static_cast<std::size_t>(std::abs(ky))] *
                                  p[static_cast<std::size_t>(std::abs(kz))]);
          const std::complex<double> dotkg = static_cast<double>(kx) * grid.mode(0, kx, ky, kz) +
                                             static_cast<double>(ky) * grid.mode(1, kx, ky, kz) +
                                             static_cast<double>(kz) * grid.mode(2, kx, ky, kz);
          value = std::complex<double>(0, 1) * dotkg * (d / (2 * kPi * static_cast<double>(k2) * L * L));
        }
        out.values[out.index({kx, ky, kz})] = value;
      }
    }
  });
}

Result<bool> SpectrumRun::run(Clock::time_point t_start, CoefficientGrid& out) {
  threads_ = std::max(1, tbb::this_task_arena::max_concurrency());
  stats_.threads = threads_;
  if (K_ == 0) return true;
  set_grid_parameters();
  if (auto planned = plan_quadrature(quad_share_); !planned) return planned.error();
  const WidthChoice choice = choose_width();
  // The modes the NUFFT serves carry its error (largest at the smallest |k| it serves,
  // max(1, k_req)) plus the main rule's; the low band's modes have their own rule and method.
  // Whatever the chosen width leaves unused goes to the quadrature (5 % kept back): replan.
  const double nufft_share = nufft::predicted_error(choice.width, sigma_) * nufft_mass_ * L_ /
                             (2 * kPi * std::max(1.0, choice.low_radius) * V_ * tol_);
  const double spare = 1.0 - nufft_share - 0.05;
  if (spare > 1.5 * quad_share_) {
    quad_share_ = spare;
    if (auto planned = plan_quadrature(quad_share_); !planned) return planned.error();
  }
  stats_.quadrature_share = quad_share_;
  stats_.width = choice.width;
  stats_.sigma = sigma_;
  stats_.fine_grid = n_;
  stats_.low_band_radius = choice.low_radius;
  const nufft::EsKernel kernel(choice.width, nufft::es_beta(choice.width, sigma_));
  job_.kernel = &kernel;
  job_.width = choice.width;

  auto grids = allocate_grids();
  if (!grids) return grids.error();
  const nufft::FftOptions fft{options_.fft_effort, threads_, options_.fftw_wisdom_file, K_};
  stats_.seconds_setup = since(t_start);
  auto t0 = Clock::now();
  if (auto prepared = (*grids)[0].prepare(fft); !prepared) return prepared.error();
  stats_.seconds_plan = since(t0);

  t0 = Clock::now();
  spread(*grids);
  stats_.seconds_spread = since(t0);
  refs_ = {};
  piece_points_ = {};

  t0 = Clock::now();
  if (auto transformed = (*grids)[0].forward(fft); !transformed) return transformed.error();
  stats_.seconds_fft = since(t0);

  t0 = Clock::now();
  auto low = low_band(choice);
  if (!low) return low.error();
  stats_.seconds_low = since(t0);

  t0 = Clock::now();
  assemble(kernel, (*grids)[0], *low, choice.low_radius, out);
  stats_.seconds_assemble = since(t0);
  // Model bound on max |ΔF|/V: the quadrature and low-band shares are met by construction;
  // the NUFFT's is at the smallest |k| it serves.
  const double nufft_bound = nufft::predicted_error(choice.width, sigma_) * nufft_mass_ * L_ /
                             (2 * kPi * std::max(1.0, choice.low_radius) * V_);
  stats_.predicted_error = std::max(quad_share_ * tol_ + nufft_bound, low->modes.empty() ? 0.0 : kLowShare * tol_);
  return true;
}

}  // namespace chihat::spectrum_detail
