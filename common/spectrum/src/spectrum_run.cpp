// SpectrumRun's computing stages: the fine grids and the NUFFT plan, the pieces as its point
// source (spreading), the low band and the assembly of the coefficients, and run() that calls
// every stage in order. docs/spectrum-engine.md §2–4.
#include "spectrum_run.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <limits>
#include <span>
#include <string>

#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/exact/exact_transform.hpp"

namespace chihat::spectrum_detail {

// Private grids (one per thread) when the extra grids fit kPrivateGridBudget or there are too
// few bins for the colored schedule to keep the threads busy, and all of them max_memory_bytes.
Result<nufft::GridOptions> SpectrumRun::choose_grids() {
  const std::size_t grid_bytes = nufft::FineGrid::bytes_for(n_);
  bool private_grids =
      threads_ > 1 && (nb_ < 4 || (static_cast<std::size_t>(threads_) - 1) * grid_bytes <= kPrivateGridBudget);
  int grid_count = private_grids ? threads_ : 1;
  if (static_cast<std::size_t>(grid_count) * grid_bytes > options_.max_memory_bytes) {
    private_grids = false;
    grid_count = 1;
  }
  if (grid_bytes > options_.max_memory_bytes) {
    return make_error(ErrorCode::kLimit, "spectrum: the fine grid needs " + std::to_string(grid_bytes >> 20) +
                                             " MiB, over max_memory_bytes");
  }
  stats_.private_grids = private_grids;
  stats_.grid_bytes = static_cast<std::size_t>(grid_count) * grid_bytes;
  return nufft::GridOptions{.count = grid_count, .reuse = options_.keep_fine_grids};
}

void PieceSource::spread(const nufft::SpreadTarget& target) const {
  SpreadJob job = job_;
  job.kernel = target.kernel;
  job.width = target.width;
  job.component_stride = target.component_stride;
  job.plane_stride = target.plane_stride;
  job.row_stride = target.row_stride;
  if (target.grids.size() > 1) {
    spread_chunks(job, target.grids);
  } else {
    spread_colored(job, target.grids[0]);
  }
}

// Chunk g of the bin-sorted pieces (equal point counts) into grid g, in parallel.
void PieceSource::spread_chunks(const SpreadJob& job, std::span<double* const> grids) const {
  const SpreadFn spread_fn = spread_function();
  const std::size_t count = grids.size(), pieces = refs_.size();
  std::vector<std::size_t> cut(count + 1, pieces);
  cut[0] = 0;
  std::size_t acc = 0, next = 1;
  for (std::size_t i = 0; i < pieces && next < count; ++i) {
    acc += piece_points_[i];
    if (acc * count >= points_ * next) cut[next++] = i + 1;
  }
  tbb::parallel_for(std::size_t{0}, count, [&](std::size_t g) {
    spread_fn(job, refs_.subspan(cut[g], cut[g + 1] - cut[g]), grids[g]);
  });
}

// The bins in 8 parity classes: bins two apart never share a cell, so the bins of one class
// run in parallel into the one grid without locks.
void PieceSource::spread_colored(const SpreadJob& job, double* grid) const {
  const SpreadFn spread_fn = spread_function();
  const std::size_t nb = static_cast<std::size_t>(nb_), bins = nb * nb * nb;
  for (int color = 0; color < 8; ++color) {
    std::vector<std::size_t> mine;
    for (std::size_t b = 0; b < bins; ++b) {
      const std::size_t bx = b % nb, by = (b / nb) % nb, bz = b / (nb * nb);
      const int c = static_cast<int>((bx & 1) | ((by & 1) << 1) | ((bz & 1) << 2));
      if (nb == 1 ? color == 0 : c == color) {
        if (bin_start_[b + 1] > bin_start_[b]) mine.push_back(b);
      }
    }
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mine.size(), 1), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const std::size_t b = mine[i];
        spread_fn(job, refs_.subspan(bin_start_[b], bin_start_[b + 1] - bin_start_[b]), grid);
      }
    });
  }
}

// c_k of `modes` (canonical, k ≠ 0, |k_i| <= box) by direct sums over a rule for the corner
// `box`, with the low band's share of the tolerance.
std::vector<std::complex<double>> SpectrumRun::direct_sums(std::span<const Wavenumber> modes, int box,
                                                           std::size_t& points) const {
  // Quadrature for the low band: spans and allowance at the band's corner, where the error,
  // growing like |k|^{2n} against an allowance growing like |k|, is largest.
  const double eps_low = kLowShare * tol_ * V_ * 2 * kPi * box / (L_ * error_area_);
  const DuffyRuleChooser low_chooser(model_, 0.5 * eps_low);
  const std::size_t chunks = static_cast<std::size_t>(threads_) * 4;
  std::vector<std::vector<std::complex<double>>> acc(chunks);
  std::vector<std::size_t> counted(chunks, 0);
  tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t c) {
    acc[c].assign(3 * modes.size(), 0.0);
    low_band_chunk(mesh_, centre_, L_, low_chooser, model_.rules(), box, modes, T_ * c / chunks, T_ * (c + 1) / chunks,
                   acc[c], counted[c]);
  });
  std::vector<std::complex<double>> out(modes.size());
  for (std::size_t mi = 0; mi < modes.size(); ++mi) {
    std::complex<double> g[3] = {0, 0, 0};
    for (std::size_t c = 0; c < chunks; ++c)
      for (int d = 0; d < 3; ++d) g[d] += acc[c][3 * mi + static_cast<std::size_t>(d)];
    const Wavenumber& k = modes[mi];
    const double k2 = static_cast<double>(norm2(k[0], k[1], k[2]));
    // c_k = i (k·G) / (2π|k|² L²).
    const std::complex<double> dotkg = static_cast<double>(k[0]) * g[0] + static_cast<double>(k[1]) * g[1] +
                                       static_cast<double>(k[2]) * g[2];
    out[mi] = std::complex<double>(0, 1) * dotkg / (2 * kPi * k2 * L_ * L_);
  }
  for (std::size_t p : counted) points += p;
  return out;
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
    // A closed mesh here (parts never take this method). The surface form for every mode: the
    // fan for |k|² < 4 would cost ~100× per mode (0.9 s for igea-269k's 13), and the surface
    // form's few lost digits there (~1e−15·V) are far inside the tolerance.
    stats_.low_band_exact = true;
    const ExactFrameEngine engine(mesh_, frame_, low_box);
    low.c = engine.surface_form_coefficients(low.modes, {.threads = threads_});
  } else {
    low.c = direct_sums(low.modes, low_box, stats_.low_band_points);
  }
  return low;
}

// c_k for every |k|∞ <= K: the volume at k = 0, the low band below k_req, else the deconvolved
// NUFFT modes, c_k = i (k·G) / (2π|k|² L²).
void SpectrumRun::assemble(const nufft::Type1Modes& modes, const LowBand& low, double k_req,
                           CoefficientGrid& out) const {
  const int K = K_;
  const double L = L_;
  const double inv_l3 = 1.0 / (L * L * L);
  const double c0 = volume_ * inv_l3;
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
          // The raw modes and 1/p(k) folded into one factor (as before the plan existed).
          const double d = 1.0 / modes.deconvolution(kx, ky, kz);
          const std::complex<double> dotkg = static_cast<double>(kx) * modes.raw(0, kx, ky, kz) +
                                             static_cast<double>(ky) * modes.raw(1, kx, ky, kz) +
                                             static_cast<double>(kz) * modes.raw(2, kx, ky, kz);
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
  auto grids = choose_grids();
  if (!grids) return grids.error();
  stats_.seconds_setup = since(t_start);
  // The plan's make builds the kernel, allocates the grids and plans the FFT.
  auto t0 = Clock::now();
  auto plan = nufft::Type1Plan::make({.K = K_,
                                      .width = choice.width,
                                      .sigma = options_.sigma,
                                      .grid_size = n_,
                                      .fft = {options_.fft_effort, threads_, options_.fftw_wisdom_file, K_},
                                      .grids = *grids});
  if (!plan) return plan.error();
  stats_.seconds_plan = since(t0);

  const PieceSource pieces(job_, refs_, piece_points_, bin_start_, nb_, M_);
  if (auto set = plan->set_points(pieces); !set) return set.error();
  nufft::Type1Timings timings;
  auto modes = plan->execute(&timings);
  if (!modes) return modes.error();
  stats_.seconds_spread = timings.spread;
  stats_.seconds_fft = timings.fft;
  refs_ = {};
  piece_points_ = {};

  t0 = Clock::now();
  auto low = low_band(choice);
  if (!low) return low.error();
  stats_.seconds_low = since(t0);

  t0 = Clock::now();
  assemble(*modes, *low, choice.low_radius, out);
  stats_.seconds_assemble = since(t0);
  // Model bound on max |ΔF|/V: the quadrature and low-band shares are met by construction;
  // the NUFFT's is at the smallest |k| it serves.
  const double nufft_bound = nufft::predicted_error(choice.width, sigma_) * nufft_mass_ * L_ /
                             (2 * kPi * std::max(1.0, choice.low_radius) * V_);
  stats_.predicted_error = std::max(quad_share_ * tol_ + nufft_bound, low->modes.empty() ? 0.0 : kLowShare * tol_);
  return true;
}

}  // namespace chihat::spectrum_detail
