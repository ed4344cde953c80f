#include "chihat/recon/sampled_field.hpp"

#include <cmath>
#include <cstdlib>
#include <string>

#include "chihat/bands/bands.hpp"

namespace chihat {

namespace {

bool is_smooth_235(int n) {
  for (const int p : {2, 3, 5}) {
    while (n % p == 0) n /= p;
  }
  return n == 1;
}

}  // namespace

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

}  // namespace chihat
