#include "chihat/recon/reconstruct.hpp"

#include <fftw3.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <numbers>
#include <string>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "band_limited_fft.hpp"
#include "large_buffer.hpp"
#include "chihat/spectrum/fftw_planner.hpp"

namespace chihat {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

struct BufferFree {
  void operator()(fftw_complex* p) const { std::free(p); }
};

}  // namespace

namespace {

// Canonical wavenumbers of each band, generated (a sort) once per process for the bands a
// level of detail can reach; past kCachedWavenumberBand they are generated per call (a grid of
// kMaxGridSize holds bands up to 255, whose lists would hold 0.4 GB).
constexpr int kCachedWavenumberBand = 96;

const std::vector<Wavenumber>& cached_wavenumbers(int b) {
  static auto* flags = new std::array<std::once_flag, kCachedWavenumberBand + 1>;
  static auto* lists = new std::array<std::vector<Wavenumber>, kCachedWavenumberBand + 1>;
  const auto i = static_cast<std::size_t>(b);
  std::call_once((*flags)[i], [&] { (*lists)[i] = band_wavenumbers(b); });
  return (*lists)[i];
}

// Window weights by |k|² (an integer below (b+1)²): one pow per distinct radius, not per
// coefficient.
std::vector<double> weights_by_norm2(int band, Window window, double parameter) {
  const double cutoff = band + 1.0;
  std::vector<double> w(static_cast<std::size_t>((band + 1) * (band + 1)));
  for (std::size_t q = 0; q < w.size(); ++q) {
    w[q] = window_weight(window, std::sqrt(static_cast<double>(q)) / cutoff, parameter);
  }
  return w;
}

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
  std::unique_ptr<fftw_complex[], BufferFree> spectrum(
      static_cast<fftw_complex*>(detail::allocate_large(spectrum_count * sizeof(fftw_complex))));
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
  const std::vector<double> weight = weights_by_norm2(band, options.window, options.window_parameter);
  std::vector<Wavenumber> uncached;
  for (int b = 0; b <= band; ++b) {
    const auto& values = bands.bands[static_cast<std::size_t>(b)];
    if (b > kCachedWavenumberBand) uncached = band_wavenumbers(b);
    const std::vector<Wavenumber>& ks = b > kCachedWavenumberBand ? uncached : cached_wavenumbers(b);
    for (std::size_t i = 0; i < ks.size(); ++i) {
      const Wavenumber& k = ks[i];
      const auto q = static_cast<std::size_t>(k[0] * k[0] + k[1] * k[1] + k[2] * k[2]);
      // (−1)^{k_x+k_y+k_z} moves sample 0 from the centre to the corner c − L/2 of the cube.
      const double sign = ((k[0] + k[1] + k[2]) & 1) ? -1.0 : 1.0;
      const std::complex<double> v = values[i] * (sign * weight[q]);
      put(k[0], k[1], k[2], v);
      // Representatives have k_x >= 0; those with k_x = 0 have their partner in the stored half
      // too, and FFTW expects that plane Hermitian.
      if (k[0] == 0 && (k[1] != 0 || k[2] != 0)) put(0, -k[1], -k[2], std::conj(v));
    }
  }
  const double window_seconds = seconds_since(window_start);

  const Clock::time_point fft_start = Clock::now();
  if (options.transform == FieldTransform::kPruned) {
    auto plans = detail::BandLimitedC2r::get(n, band);
    if (!plans) return plans.error();
    (*plans)->execute(spectrum.get(), field->data());
  } else {
    fftw_plan plan = nullptr;
    {
      // FFTW's planner is process-global: one lock for it across the library (fftw_planner.hpp).
      const detail::FftwPlannerLock planner(1);
      plan = fftw_plan_dft_c2r_3d(n, n, n, spectrum.get(), field->data(), FFTW_ESTIMATE | FFTW_DESTROY_INPUT);
    }
    if (!plan) {
      return make_error(ErrorCode::kInternal, "reconstruct: FFTW could not plan a " + std::to_string(n) + "^3 c2r");
    }
    fftw_execute(plan);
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

std::vector<Vec3> field_normals(const SampledField& field, const TriangleMesh& mesh) {
  std::vector<Vec3> normals(mesh.vertices.size());
  bool degenerate = false;
  for (std::size_t v = 0; v < normals.size(); ++v) {
    const Vec3 g = field.gradient(mesh.vertices[v]);
    const double length = norm(g);
    if (length > 0 && std::isfinite(length)) {
      normals[v] = (-1.0 / length) * g;
    } else {
      degenerate = true;
    }
  }
  if (!degenerate) return normals;
  // A flat spot of the field (a level at a critical value): fall back on the triangles there.
  std::vector<Vec3> faces(mesh.vertices.size());
  for (const Triangle& t : mesh.triangles) {
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const Vec3 n = cross(b - a, c - a);
    for (const std::uint32_t i : t) faces[i] = faces[i] + n;
  }
  for (std::size_t v = 0; v < normals.size(); ++v) {
    if (normals[v] == Vec3{}) {
      const double length = norm(faces[v]);
      normals[v] = length > 0 ? (1.0 / length) * faces[v] : Vec3{0, 0, 1};
    }
  }
  return normals;
}

Result<Reconstruction> reconstruct(const ModelBands& bands, const ReconstructOptions& options) {
  Reconstruction out;
  auto field = sample_indicator(bands, options, &out.timings);
  if (!field) return field.error();
  out.mesh = extract_isosurface(*field, options.iso, &out.isosurface);
  out.isosurface_triangles = out.mesh.triangles.size();
  if (options.simplify) {
    out.simplify.emplace();
    auto simplified = simplify_level(out.mesh, field->spacing(), *options.simplify, &*out.simplify);
    if (!simplified) return simplified.error();
    out.mesh = std::move(*simplified);
  }
  if (options.normals) {
    const Clock::time_point start = Clock::now();
    out.normals = field_normals(*field, out.mesh);
    out.normal_seconds = seconds_since(start);
  }
  return out;
}

}  // namespace chihat
