#include "chihat/recon/reconstruct.hpp"

#include <fftw3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <numbers>
#include <string>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/spectrum/fftw_planner.hpp"

namespace chihat {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

struct FftwFree {
  void operator()(fftw_complex* p) const { fftw_free(p); }
};

}  // namespace

Result<SampledField> sample_indicator(const ModelBands& bands, const ReconstructOptions& options,
                                      FieldTimings* timings) {
  if (auto ok = check_bands(bands); !ok) return ok.error();
  const int band = options.band < 0 ? bands.max_band() : options.band;
  if (band > bands.max_band()) {
    return make_error(ErrorCode::kInvalidArgument, "reconstruct: band " + std::to_string(band) +
                                                       " asked for, the coefficients stop at band " +
                                                       std::to_string(bands.max_band()));
  }
  int n = options.grid;
  if (n == 0) {
    auto rule = grid_size_for_band(band, options.oversampling);
    if (!rule) return rule.error();
    n = *rule;
  } else if (n < 2 * (band + 1) || n % 2 != 0 || n > kMaxGridSize) {
    return make_error(ErrorCode::kInvalidArgument,
                      "reconstruct: grid " + std::to_string(n) + " for band " + std::to_string(band) +
                          ": must be even, >= " + std::to_string(2 * (band + 1)) + " and <= " +
                          std::to_string(kMaxGridSize));
  }

  const ModelFrame& frame = bands.frame;
  const double L = frame.period();
  const Vec3 origin = frame.centre() - Vec3{0.5 * L, 0.5 * L, 0.5 * L};
  auto field = SampledField::create(n, origin, L / n);
  if (!field) return field.error();

  // Half-spectrum layout of FFTW's c2r with dimensions (z, y, x): x is the halved axis.
  const std::size_t nu = static_cast<std::size_t>(n);
  const std::size_t half = nu / 2 + 1;
  const std::size_t spectrum_count = nu * nu * half;
  std::unique_ptr<fftw_complex[], FftwFree> spectrum(
      static_cast<fftw_complex*>(fftw_malloc(spectrum_count * sizeof(fftw_complex))));
  if (!spectrum) return make_error(ErrorCode::kLimit, "reconstruct: cannot allocate the spectrum");

  const Clock::time_point window_start = Clock::now();
  std::memset(spectrum.get(), 0, spectrum_count * sizeof(fftw_complex));
  auto put = [&](int kx, int ky, int kz, std::complex<double> v) {
    const std::size_t y = static_cast<std::size_t>(ky < 0 ? ky + n : ky);
    const std::size_t z = static_cast<std::size_t>(kz < 0 ? kz + n : kz);
    fftw_complex& slot = spectrum[(z * nu + y) * half + static_cast<std::size_t>(kx)];
    slot[0] = v.real();
    slot[1] = v.imag();
  };
  const double cutoff = band + 1.0;
  for (int b = 0; b <= band; ++b) {
    const auto& values = bands.bands[static_cast<std::size_t>(b)];
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    for (std::size_t i = 0; i < ks.size(); ++i) {
      const Wavenumber& k = ks[i];
      const double r = std::sqrt(static_cast<double>(k[0] * k[0] + k[1] * k[1] + k[2] * k[2])) / cutoff;
      // (−1)^{k_x+k_y+k_z} moves sample 0 from the centre to the corner c − L/2 of the cube.
      const double sign = ((k[0] + k[1] + k[2]) & 1) ? -1.0 : 1.0;
      const std::complex<double> v = values[i] * (sign * window_weight(options.window, r, options.window_parameter));
      put(k[0], k[1], k[2], v);
      // Representatives have k_x >= 0; those with k_x = 0 have their partner in the stored half
      // too, and FFTW expects that plane Hermitian.
      if (k[0] == 0 && (k[1] != 0 || k[2] != 0)) put(0, -k[1], -k[2], std::conj(v));
    }
  }
  const double window_seconds = seconds_since(window_start);

  const Clock::time_point fft_start = Clock::now();
  fftw_plan plan = nullptr;
  {
    // FFTW's planner is process-global: one lock for it across the library (fftw_planner.hpp).
    const detail::FftwPlannerLock planner(1);
    plan = fftw_plan_dft_c2r_3d(n, n, n, spectrum.get(), field->data(), FFTW_ESTIMATE | FFTW_DESTROY_INPUT);
  }
  if (!plan) return make_error(ErrorCode::kInternal, "reconstruct: FFTW could not plan a " + std::to_string(n) + "^3 c2r");
  fftw_execute(plan);
  {
    const detail::FftwPlannerLock planner(1);
    fftw_destroy_plan(plan);
  }
  if (timings) {
    timings->band = band;
    timings->grid = n;
    timings->window_seconds = window_seconds;
    timings->fft_seconds = seconds_since(fft_start);
  }
  return field;
}

Result<Reconstruction> reconstruct(const ModelBands& bands, const ReconstructOptions& options) {
  Reconstruction out;
  auto field = sample_indicator(bands, options, &out.timings);
  if (!field) return field.error();
  out.mesh = extract_isosurface(*field, options.iso, &out.isosurface);
  return out;
}

}  // namespace chihat
