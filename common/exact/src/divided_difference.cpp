#include "chihat/exact/divided_difference.hpp"

#include <algorithm>
#include <array>
#include <cassert>

namespace chihat {
namespace {

// The spread up to which a range is summed as a Taylor series. Above it the recurrence divides
// by a spread > 1, which cannot amplify the sub-results' rounding errors.
constexpr double kTaylorSpread = 1.0;
// Truncation bound relative to the leading term 1/n!: below half an ulp of 1.
constexpr double kTruncation = 0x1p-58;
constexpr int kMaxOrder = 24;

double gap(const PhaseNode& a, const PhaseNode& b) { return (a.hi - b.hi) + (a.lo - b.lo); }

// g over nodes[lo..hi] (sorted, spread <= 1) as e^{-i x_lo} Σ_m (-i)^{n+m} h_m(d)/(n+m)!, with
// d_j = x_j - x_lo >= 0 and h_m the complete homogeneous symmetric polynomial of degree m.
// Every term is non-negative up to the power of -i, so nothing cancels; the order M is the
// smallest with s^{M+1}/(M+1)! below the truncation bound (never an early exit on a small term:
// for symmetric nodes the odd h_m vanish).
std::complex<double> taylor(const PhaseNode* nodes, int lo, int hi) {
  const int n = hi - lo;
  const double spread = gap(nodes[hi], nodes[lo]);
  // bound = s^{order+1}/(order+1)!, the remainder after `order` terms relative to 1/n!
  // (times at most e for s <= 1, which kTruncation allows for).
  int order = 0;
  double bound = spread;
  while (bound >= kTruncation && order < kMaxOrder) {
    ++order;
    bound *= spread / (order + 1);
  }
  std::array<double, kMaxOrder + 1> h{};
  h[0] = 1.0;
  for (int j = lo + 1; j <= hi; ++j) {
    const double d = gap(nodes[j], nodes[lo]);
    for (int m = 1; m <= order; ++m) h[m] += d * h[m - 1];
  }
  // Σ from the smallest term up; 1/(n+m)! built alongside.
  std::array<double, kMaxOrder + 1> inv_factorial{};
  double f = 1.0;
  for (int k = 1; k <= n; ++k) f /= k;
  for (int m = 0; m <= order; ++m) {
    inv_factorial[m] = f;
    f /= (n + m + 1);
  }
  double re = 0, im = 0;
  for (int m = order; m >= 0; --m) {
    const double term = h[m] * inv_factorial[m];
    switch ((n + m) & 3) {  // (-i)^k = 1, -i, -1, i
      case 0: re += term; break;
      case 1: im -= term; break;
      case 2: re -= term; break;
      default: im += term; break;
    }
  }
  return nodes[lo].phase * std::complex<double>(re, im);
}

struct Memo {
  std::array<std::complex<double>, 16> value{};
  std::array<bool, 16> known{};
};

std::complex<double> range(const PhaseNode* nodes, int lo, int hi, Memo& memo) {
  if (lo == hi) return nodes[lo].phase;
  const int key = lo * 4 + hi;
  if (memo.known[key]) return memo.value[key];
  const double spread = gap(nodes[hi], nodes[lo]);
  std::complex<double> g;
  if (spread <= kTaylorSpread) {
    g = taylor(nodes, lo, hi);
  } else {
    g = (range(nodes, lo + 1, hi, memo) - range(nodes, lo, hi - 1, memo)) / spread;
  }
  memo.known[key] = true;
  memo.value[key] = g;
  return g;
}

}  // namespace

std::complex<double> exp_divided_difference(PhaseNode* nodes, std::size_t n) {
  assert(n >= 1 && n <= 4);
  std::sort(nodes, nodes + n, [](const PhaseNode& a, const PhaseNode& b) {
    return a.hi < b.hi || (a.hi == b.hi && a.lo < b.lo);
  });
  Memo memo;
  return range(nodes, 0, static_cast<int>(n) - 1, memo);
}

}  // namespace chihat
