#include "chihat/bands/bands.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <tuple>

namespace chihat {

namespace {

// floor(sqrt(n)), exact: the double estimate is corrected in integers, since a rounded sqrt can
// land one off near perfect squares once n exceeds 2^52. Callers pass n <= 3·2^62, so r < 2^32
// and (r + 1)² cannot wrap.
std::uint64_t isqrt(std::uint64_t n) {
  auto r = static_cast<std::uint64_t>(std::sqrt(static_cast<double>(n)));
  while (r > 0 && r * r > n) --r;
  while ((r + 1) * (r + 1) <= n) ++r;
  return r;
}
std::int64_t isqrt(std::int64_t n) {
  return n <= 0 ? 0 : static_cast<std::int64_t>(isqrt(static_cast<std::uint64_t>(n)));
}

std::int64_t norm2(const Wavenumber& k) {
  const std::int64_t x = k[0], y = k[1], z = k[2];
  return x * x + y * y + z * z;
}

// #{k in Z³ : |k|² <= m}, one integer sqrt per (k_x, k_y) column. The octant symmetry of
// the ball lets us walk k_x, k_y >= 0 only and weight the columns off the axes.
std::int64_t ball_count(std::int64_t m) {
  if (m < 0) return 0;
  const std::int64_t r = isqrt(m);
  std::int64_t total = 0;
  for (std::int64_t x = 0; x <= r; ++x) {
    const std::int64_t mx = m - x * x;
    const std::int64_t ry = isqrt(mx);
    const std::int64_t wx = x == 0 ? 1 : 2;
    for (std::int64_t y = 0; y <= ry; ++y) {
      const std::int64_t wy = y == 0 ? 1 : 2;
      total += wx * wy * (2 * isqrt(mx - y * y) + 1);
    }
  }
  return total;
}

}  // namespace

std::size_t cumulative_size(int b) {
  if (b < 0) return 0;
  const std::int64_t outer = std::int64_t{b} + 1;
  // The ball |k| < b + 1 is symmetric under k -> -k with k = 0 its only fixed point, so the
  // non-zero points pair up exactly and k = 0 stands alone.
  const std::int64_t points = ball_count(outer * outer - 1);
  return static_cast<std::size_t>((points - 1) / 2 + 1);
}

std::size_t band_size(int b) {
  if (b < 0) return 0;
  return cumulative_size(b) - cumulative_size(b - 1);
}

bool is_representative(const Wavenumber& k) {
  if (k[0] != 0) return k[0] > 0;
  if (k[1] != 0) return k[1] > 0;
  return k[2] >= 0;  // k = 0 is its own partner and is stored
}

int band_of(const Wavenumber& k) {
  // Unsigned: three squares of components up to 2^31 reach 3·2^62, past the int64 range, and
  // a wavenumber may come from untrusted input. |k| itself can pass INT_MAX there: saturate.
  std::uint64_t n = 0;
  for (const int c : k) {
    const auto u = static_cast<std::uint64_t>(c);
    const std::uint64_t a = c < 0 ? 0 - u : u;
    n += a * a;
  }
  const std::uint64_t r = isqrt(n);
  return r > std::uint64_t{std::numeric_limits<int>::max()} ? std::numeric_limits<int>::max()
                                                            : static_cast<int>(r);
}

std::vector<Wavenumber> band_wavenumbers(int b) {
  std::vector<Wavenumber> out;
  if (b < 0 || b > kMaxSupportedBand) return out;
  out.reserve(band_size(b));
  const std::int64_t lo = std::int64_t{b} * b;
  const std::int64_t hi = (std::int64_t{b} + 1) * (b + 1) - 1;  // |k|² <= hi
  // Representatives have k_x >= 0; within k_x = 0 they have k_y >= 0, within k_x = k_y = 0
  // k_z >= 0. Each column is the two k_z runs of the shell, kept to the representative half.
  for (int x = 0; x <= b; ++x) {
    const std::int64_t mx = hi - std::int64_t{x} * x;
    const int ry = static_cast<int>(isqrt(mx));
    for (int y = (x == 0 ? 0 : -ry); y <= ry; ++y) {
      const std::int64_t rest = mx - std::int64_t{y} * y;  // k_z² <= rest
      if (rest < 0) continue;
      const auto z_outer = static_cast<int>(isqrt(rest));
      const std::int64_t need = lo - (hi - rest);  // k_z² >= need
      const int z_inner = need <= 0 ? 0 : static_cast<int>(isqrt(need - 1) + 1);
      if (x == 0 && y == 0) {
        // The k_z axis: only k_z >= 0 is stored (k = 0 itself in band 0).
        for (int z = z_inner; z <= z_outer; ++z) out.push_back({0, 0, z});
        continue;
      }
      for (int z = -z_outer; z <= -z_inner; ++z) out.push_back({x, y, z});
      for (int z = std::max(z_inner, 1); z <= z_outer; ++z) out.push_back({x, y, z});
    }
  }
  std::sort(out.begin(), out.end(), [](const Wavenumber& a, const Wavenumber& c) {
    const std::int64_t na = norm2(a), nc = norm2(c);
    return std::tie(na, a[0], a[1], a[2]) < std::tie(nc, c[0], c[1], c[2]);
  });
  return out;
}

}  // namespace chihat
