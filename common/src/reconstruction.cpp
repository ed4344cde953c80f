#include "chihat/common/reconstruction.hpp"

#include <fftw3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <numbers>
#include <string>

#include "chihat/common/bands.hpp"
#include "chihat/common/exact_frame_engine.hpp"
#include "fftw_planner.hpp"

namespace chihat {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

struct FftwFree {
  void operator()(fftw_complex* p) const { fftw_free(p); }
};

bool is_smooth_235(int n) {
  for (const int p : {2, 3, 5}) {
    while (n % p == 0) n /= p;
  }
  return n == 1;
}

}  // namespace

std::size_t ModelBands::coefficient_count() const {
  std::size_t total = 0;
  for (const auto& band : bands) total += band.size();
  return total;
}

Result<bool> check_bands(const ModelBands& bands) {
  if (bands.bands.empty()) return make_error(ErrorCode::kInvalidArgument, "bands: no bands (band 0 at least)");
  if (bands.band_count() > kMaxSupportedBand + 1) {
    return make_error(ErrorCode::kInvalidArgument, "bands: " + std::to_string(bands.band_count()) +
                                                       " bands, at most " + std::to_string(kMaxSupportedBand + 1));
  }
  for (int b = 0; b < bands.band_count(); ++b) {
    const auto& values = bands.bands[static_cast<std::size_t>(b)];
    if (values.size() != band_size(b)) {
      return make_error(ErrorCode::kInvalidArgument, "band " + std::to_string(b) + ": " +
                                                         std::to_string(values.size()) + " values, expected " +
                                                         std::to_string(band_size(b)));
    }
    for (std::size_t i = 0; i < values.size(); ++i) {
      if (!std::isfinite(values[i].real()) || !std::isfinite(values[i].imag())) {
        return make_error(ErrorCode::kInvalidArgument,
                          "band " + std::to_string(b) + ": value " + std::to_string(i) + " is not finite");
      }
    }
  }
  return true;
}

Result<ModelBands> compute_bands(const TriangleMesh& solid, const ModelFrame& frame, int max_band,
                                 const EvalOptions& options, const ComputeProgress& progress) {
  if (max_band < 0 || max_band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "bands: band " + std::to_string(max_band) +
                                                       " outside 0.." + std::to_string(kMaxSupportedBand));
  }
  if (solid.triangles.empty()) return make_error(ErrorCode::kInvalidMesh, "bands: the mesh has no triangles");
  const ExactFrameEngine engine(solid, frame, max_band);
  ModelBands out{frame, {}};
  out.bands.reserve(static_cast<std::size_t>(max_band) + 1);
  for (int b = 0; b <= max_band; ++b) {
    const Clock::time_point start = Clock::now();
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    out.bands.push_back(engine.coefficients(ks, options));
    if (progress) progress(b, ks.size(), seconds_since(start));
  }
  return out;
}

double band_energy(const ModelBands& bands, int from_band, int to_band) {
  double energy = 0;
  const int lo = std::max(from_band, 0), hi = std::min(to_band, bands.max_band());
  for (int b = lo; b <= hi; ++b) {
    for (const auto& c : bands.bands[static_cast<std::size_t>(b)]) energy += std::norm(c);
  }
  return energy;
}

const char* to_string(Window window) noexcept {
  switch (window) {
    case Window::kNone: return "none";
    case Window::kLanczos: return "lanczos";
    case Window::kGaussian: return "gaussian";
  }
  return "?";
}

Result<Window> parse_window(std::string_view name) {
  for (const Window w : {Window::kNone, Window::kLanczos, Window::kGaussian}) {
    if (name == to_string(w)) return w;
  }
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown window '" + std::string(name) + "' (expected none, lanczos or gaussian)");
}

double default_window_parameter(Window window) noexcept {
  switch (window) {
    case Window::kNone: return 0;
    case Window::kLanczos: return 0.25;
    case Window::kGaussian: return 0.5;
  }
  return 0;
}

double window_weight(Window window, double r, double parameter) noexcept {
  if (parameter <= 0) parameter = default_window_parameter(window);
  switch (window) {
    case Window::kNone: return 1;
    case Window::kLanczos: {
      if (r == 0) return 1;
      const double x = std::numbers::pi * r;
      return std::pow(std::sin(x) / x, parameter);
    }
    case Window::kGaussian: return std::exp(std::log(std::min(parameter, 1.0)) * r * r);
  }
  return 1;
}

Result<int> grid_size_for_band(int band, double oversampling) {
  if (band < 0 || band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "grid: band " + std::to_string(band) + " out of range");
  }
  if (!(oversampling >= 1 && oversampling <= 8)) {
    return make_error(ErrorCode::kInvalidArgument, "grid: oversampling must be in [1, 8]");
  }
  const int wanted = std::max(static_cast<int>(std::ceil(2.0 * (band + 1) * oversampling)), kMinGridSize);
  for (int n = wanted + (wanted & 1); n <= kMaxGridSize; n += 2) {
    if (is_smooth_235(n)) return n;
  }
  return make_error(ErrorCode::kLimit, "grid: band " + std::to_string(band) + " at oversampling " +
                                           std::to_string(oversampling) + " needs more than " +
                                           std::to_string(kMaxGridSize) + " samples per axis");
}

void SampledField::Free::operator()(double* p) const { std::free(p); }

Result<SampledField> SampledField::create(int n, Vec3 origin, double spacing) {
  if (n < 2 || n > kMaxGridSize) {
    return make_error(ErrorCode::kInvalidArgument, "field: " + std::to_string(n) + " samples per axis, expected 2.." +
                                                       std::to_string(kMaxGridSize));
  }
  if (!(spacing > 0) || !std::isfinite(spacing)) {
    return make_error(ErrorCode::kInvalidArgument, "field: spacing must be positive and finite");
  }
  const std::size_t count = static_cast<std::size_t>(n) * n * n;
  const std::size_t bytes = (count * sizeof(double) + 63) / 64 * 64;
  auto* p = static_cast<double*>(std::aligned_alloc(64, bytes));
  if (!p) return make_error(ErrorCode::kLimit, "field: cannot allocate " + std::to_string(bytes) + " bytes");
  return SampledField(n, origin, spacing, std::unique_ptr<double[], Free>(p));
}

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
