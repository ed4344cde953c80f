#include "chihat/recon/sampled_field.hpp"

#include <sys/mman.h>

#include <cmath>
#include <cstdlib>
#include <string>

#include "chihat/bands/bands.hpp"
#include "large_buffer.hpp"

namespace chihat {

namespace {

bool is_smooth_235(int n) {
  for (const int p : {2, 3, 5}) {
    while (n % p == 0) n /= p;
  }
  return n == 1;
}

}  // namespace

namespace detail {

void* allocate_large(std::size_t bytes) {
  constexpr std::size_t kHugePage = std::size_t{2} << 20;
  if (bytes < 2 * kHugePage) return std::aligned_alloc(64, (bytes + 63) / 64 * 64);
  const std::size_t rounded = (bytes + kHugePage - 1) / kHugePage * kHugePage;
  void* p = std::aligned_alloc(kHugePage, rounded);
  // Advice only: an error (no THP in this kernel) leaves ordinary pages.
  if (p) static_cast<void>(madvise(p, rounded, MADV_HUGEPAGE));
  return p;
}

}  // namespace detail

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

Vec3 SampledField::gradient(Vec3 p) const {
  const Vec3 u = (1.0 / spacing_) * (p - origin_);
  const double fx = std::floor(u.x), fy = std::floor(u.y), fz = std::floor(u.z);
  const double tx = u.x - fx, ty = u.y - fy, tz = u.z - fz;
  auto wrap = [n = n_](double i) {
    const int k = static_cast<int>(std::fmod(i, n));
    return k < 0 ? k + n : k;
  };
  const int x0 = wrap(fx), y0 = wrap(fy), z0 = wrap(fz);
  auto next = [n = n_](int i, int d) { return (i + d + n) % n; };
  Vec3 g{};
  for (int c = 0; c < 8; ++c) {
    const int x = next(x0, c & 1), y = next(y0, (c >> 1) & 1), z = next(z0, (c >> 2) & 1);
    const double w = ((c & 1) ? tx : 1 - tx) * ((c & 2) ? ty : 1 - ty) * ((c & 4) ? tz : 1 - tz);
    g = g + w * Vec3{at(next(x, 1), y, z) - at(next(x, -1), y, z), at(x, next(y, 1), z) - at(x, next(y, -1), z),
                     at(x, y, next(z, 1)) - at(x, y, next(z, -1))};
  }
  return (0.5 / spacing_) * g;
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
  const std::size_t bytes = count * sizeof(double);
  auto* p = static_cast<double*>(detail::allocate_large(bytes));
  if (!p) return make_error(ErrorCode::kLimit, "field: cannot allocate " + std::to_string(bytes) + " bytes");
  return SampledField(n, origin, spacing, std::unique_ptr<double[], Free>(p));
}

}  // namespace chihat
