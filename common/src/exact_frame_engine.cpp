#include "chihat/common/exact_frame_engine.hpp"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <array>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "chihat/common/phase.hpp"

// The vector helpers below never cross an ABI boundary (internal linkage, inlined).
#pragma GCC diagnostic ignored "-Wpsabi"

// The kernel is written with GCC/Clang vector extensions (8 doubles per vector), which compile
// to AVX-512, AVX2 or SSE2 as available; target_clones builds one copy per ISA and picks the
// best at load time, so one binary runs everywhere at the speed the CPU allows.
#if defined(__x86_64__) && defined(__GNUC__) && defined(__linux__) && !defined(CHIHAT_NO_TARGET_CLONES)
#define CHIHAT_KERNEL_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define CHIHAT_KERNEL_CLONES
#endif

namespace chihat {
namespace {

constexpr int kLanes = 8;
using vd = double __attribute__((vector_size(kLanes * sizeof(double))));
using vl = long __attribute__((vector_size(kLanes * sizeof(long))));

// The same switch points as divided_difference.cpp: a Taylor series about node 0 for spreads
// <= 1 rad, the recurrence on the widest pair above; the closest pair of a wide triple uses the
// series of φ(δ) = (e^{-iδ} - 1)/δ below 1/4 rad (12 terms), the plain quotient above.
constexpr double kTaylorSpread = 1.0;
constexpr double kPairSeriesGap = 0.25;
constexpr int kMaxOrder = 20;
constexpr int kPairOrder = 12;

// Smallest Taylor order M with r^{M+1}/(M+1)! < 2^-58 for r = max|d| <= the returned bound.
struct OrderTable {
  std::array<double, kMaxOrder + 1> reach{};
  OrderTable() {
    double factorial = 1;
    for (int m = 0; m <= kMaxOrder; ++m) {
      factorial *= (m + 1);
      reach[m] = std::pow(factorial * 0x1p-58, 1.0 / (m + 1));
    }
  }
  int order_for(double r) const {
    for (int m = 0; m <= kMaxOrder; ++m) {
      if (r <= reach[m]) return m;
    }
    return kMaxOrder;
  }
};

// (-i)^{m+2}/(m+2)!: the Taylor coefficients of g[0, d1, d2] in h_m(d1, d2).
struct TaylorCoefficients {
  std::array<double, kMaxOrder + 1> re{}, im{};
  std::array<double, kPairOrder + 1> pair_re{}, pair_im{};  // (-i)^{m+1}/(m+1)! for φ
  TaylorCoefficients() {
    double f = 0.5;
    for (int m = 0; m <= kMaxOrder; ++m) {
      switch ((m + 2) & 3) {
        case 0: re[m] = f; break;
        case 1: im[m] = -f; break;
        case 2: re[m] = -f; break;
        default: im[m] = f; break;
      }
      f /= (m + 3);
    }
    f = 1;
    for (int m = 0; m <= kPairOrder; ++m) {
      switch ((m + 1) & 3) {
        case 0: pair_re[m] = f; break;
        case 1: pair_im[m] = -f; break;
        case 2: pair_re[m] = -f; break;
        default: pair_im[m] = f; break;
      }
      f /= (m + 2);
    }
  }
};

const OrderTable& order_table() {
  static const OrderTable table;
  return table;
}
const TaylorCoefficients& taylor_coefficients() {
  static const TaylorCoefficients table;
  return table;
}

inline vd splat(double v) { return vd{} + v; }
inline vd vabs(vd a) { return a < 0 ? -a : a; }
inline vd vmin(vd a, vd b) { return a < b ? a : b; }
inline vd vmax(vd a, vd b) { return a > b ? a : b; }
inline double hmax(vd a) {
  double m = a[0];
  for (int l = 1; l < kLanes; ++l) m = std::max(m, a[l]);
  return m;
}

}  // namespace

namespace detail {
struct TriangleBlock {
  vd e1x, e1y, e1z, e2x, e2y, e2z;  // edges v1 - v0, v2 - v0
  vd nx, ny, nz;                    // (v1 - v0) × (v2 - v0)
  std::array<std::uint32_t, kLanes> v0, v1, v2;
};
}  // namespace detail

namespace {

// Wavenumbers evaluated together in one pass over the triangles, so each block's data is loaded
// once for all of them. Measured on bob-11k and armadillo-86k it is neutral (the kernel is
// compute-bound there), so the group stays small.
constexpr int kGroup = 4;

struct FrequencyGroup {
  int count = 0;
  double kx[kGroup], ky[kGroup], kz[kGroup];
  const double* phase_re[kGroup];
  const double* phase_im[kGroup];
  double result_re[kGroup], result_im[kGroup];
};

// (w·N)·g of one block for one wavenumber (k in integers as doubles, scale = 2π/L), added to acc.
__attribute__((always_inline)) inline void add_block_term(const detail::TriangleBlock& blk, const double* phase_re,
                                                          const double* phase_im, double kx, double ky, double kz,
                                                          double scale, vd& acc_re, vd& acc_im) {
  const TaylorCoefficients& tc = taylor_coefficients();
  const OrderTable& orders = order_table();
  {
    const vd d1 = scale * (kx * blk.e1x + ky * blk.e1y + kz * blk.e1z);
    const vd d2 = scale * (kx * blk.e2x + ky * blk.e2y + kz * blk.e2z);
    const vd wn = kx * blk.nx + ky * blk.ny + kz * blk.nz;
    vd p0r, p0i, p1r, p1i, p2r, p2i;
    for (int l = 0; l < kLanes; ++l) {
      p0r[l] = phase_re[blk.v0[l]];
      p0i[l] = phase_im[blk.v0[l]];
      p1r[l] = phase_re[blk.v1[l]];
      p1i[l] = phase_im[blk.v1[l]];
      p2r[l] = phase_re[blk.v2[l]];
      p2i[l] = phase_im[blk.v2[l]];
    }
    const vd zero = vd{};
    const vd lo = vmin(zero, vmin(d1, d2));
    const vd hi = vmax(zero, vmax(d1, d2));
    const vd spread = hi - lo;
    const vl taylor_lane = spread <= kTaylorSpread;
    bool any_taylor = false, all_taylor = true;
    for (int l = 0; l < kLanes; ++l) {
      any_taylor |= taylor_lane[l] != 0;
      all_taylor &= taylor_lane[l] != 0;
    }
    vd g_re = vd{}, g_im = vd{};
    if (any_taylor) {
      // g[0, d1, d2] = Σ_m (-i)^{m+2} h_m(d1, d2)/(m+2)!, h_m = d1^m + d2 h_{m-1}; about node 0 the
      // |d| are bounded by the spread, so the order follows from max|d| over the Taylor lanes.
      const vd reach = vmax(vabs(d1), vabs(d2));
      const int order = orders.order_for(hmax(taylor_lane ? reach : zero));
      vd h = splat(1.0), power = splat(1.0);
      vd sr = splat(tc.re[0]), si = splat(tc.im[0]);
      for (int m = 1; m <= order; ++m) {
        power *= d1;
        h = power + d2 * h;
        sr += tc.re[m] * h;
        si += tc.im[m] * h;
      }
      g_re = p0r * sr - p0i * si;
      g_im = p0r * si + p0i * sr;
    }
    if (!all_taylor) {
      // Label the closest pair (P, Q) and the third node R; then |x_R - x_Q| and |x_R - x_P|
      // are at least half the spread (> 1/2), and g = (g[Q,R] - g[P,Q]) / (x_R - x_P).
      const vd gap01 = vabs(d1), gap02 = vabs(d2), gap12 = vabs(d1 - d2);
      const vl case01 = (gap01 <= gap02) & (gap01 <= gap12);
      const vl case02 = ~case01 & (gap02 <= gap12);
      // case01: P=0,Q=1,R=2   case02: P=0,Q=2,R=1   else: P=1,Q=2,R=0
      const vd xp = case01 ? zero : (case02 ? zero : d1);
      const vd xq = case01 ? d1 : d2;
      const vd xr = case01 ? d2 : (case02 ? d1 : zero);
      const vd epr = case01 ? p0r : (case02 ? p0r : p1r), epi = case01 ? p0i : (case02 ? p0i : p1i);
      const vd eqr = case01 ? p1r : p2r, eqi = case01 ? p1i : p2i;
      const vd err = case01 ? p2r : (case02 ? p1r : p0r), eri = case01 ? p2i : (case02 ? p1i : p0i);
      const vd inv_qr = 1.0 / (xr - xq);
      const vd gqr_re = (err - eqr) * inv_qr, gqr_im = (eri - eqi) * inv_qr;
      const vd delta = xq - xp;
      const vd inv_delta = 1.0 / delta;
      vd gpq_re = (eqr - epr) * inv_delta, gpq_im = (eqi - epi) * inv_delta;
      const vl pair_series = vabs(delta) < kPairSeriesGap;
      bool any_series = false;
      for (int l = 0; l < kLanes; ++l) any_series |= pair_series[l] != 0;
      if (any_series) {
        vd pr = splat(tc.pair_re[kPairOrder]), pi = splat(tc.pair_im[kPairOrder]);
        for (int m = kPairOrder - 1; m >= 0; --m) {
          pr = pr * delta + tc.pair_re[m];
          pi = pi * delta + tc.pair_im[m];
        }
        const vd sr = epr * pr - epi * pi, si = epr * pi + epi * pr;
        gpq_re = pair_series ? sr : gpq_re;
        gpq_im = pair_series ? si : gpq_im;
      }
      const vd inv_pr = 1.0 / (xr - xp);
      const vd rr = (gqr_re - gpq_re) * inv_pr, ri = (gqr_im - gpq_im) * inv_pr;
      g_re = taylor_lane ? g_re : rr;
      g_im = taylor_lane ? g_im : ri;
    }
    acc_re += wn * g_re;
    acc_im += wn * g_im;
  }
}

CHIHAT_KERNEL_CLONES
void accumulate(const detail::TriangleBlock* blocks, std::size_t block_count, double scale, FrequencyGroup& group) {
  vd acc_re[kGroup] = {}, acc_im[kGroup] = {};
  for (std::size_t b = 0; b < block_count; ++b) {
    for (int f = 0; f < group.count; ++f) {
      add_block_term(blocks[b], group.phase_re[f], group.phase_im[f], group.kx[f], group.ky[f], group.kz[f], scale,
                     acc_re[f], acc_im[f]);
    }
  }
  for (int f = 0; f < group.count; ++f) {
    double re = 0, im = 0;
    for (int l = 0; l < kLanes; ++l) re += acc_re[f][l], im += acc_im[f][l];
    group.result_re[f] = re;
    group.result_im[f] = im;
  }
}

}  // namespace

ExactFrameEngine::ExactFrameEngine(const TriangleMesh& mesh, const ModelFrame& frame, int max_band)
    : frame_(frame), max_band_(max_band), fan_([&] {
        std::vector<std::uint32_t> all(mesh.triangles.size());
        for (std::uint32_t t = 0; t < all.size(); ++t) all[t] = t;
        return ExactTransform(mesh, all, frame.centre());
      }()) {
  if (max_band < 0) throw std::invalid_argument("ExactFrameEngine: max_band < 0");
  table_size_ = max_band + 2;
  triangle_count_ = mesh.triangles.size();
  vertex_count_ = mesh.vertices.size();
  const std::size_t nv = vertex_count_;
  table_re_.assign(3 * static_cast<std::size_t>(table_size_) * nv, 0.0);
  table_im_.assign(table_re_.size(), 0.0);
  const long double inv_period = 1.0L / frame.period();
  for (int axis = 0; axis < 3; ++axis) {
    for (std::size_t v = 0; v < nv; ++v) {
      // Exact phases for every entry (no recurrence drift): u/L in long double, times k.
      const long double t = (static_cast<long double>(mesh.vertices[v][axis]) - frame.centre()[axis]) * inv_period;
      for (int k = 0; k < table_size_; ++k) {
        const std::complex<double> p = cycles_phase(t * k);
        const std::size_t at = (static_cast<std::size_t>(axis) * table_size_ + k) * nv + v;
        table_re_[at] = p.real();
        table_im_[at] = p.imag();
      }
    }
  }
  const std::size_t block_count = (triangle_count_ + kLanes - 1) / kLanes;
  blocks_.resize(block_count);
  for (std::size_t b = 0; b < block_count; ++b) {
    detail::TriangleBlock& blk = blocks_[b];
    for (int l = 0; l < kLanes; ++l) {
      const std::size_t t = b * kLanes + static_cast<std::size_t>(l);
      if (t >= triangle_count_) {  // padding: a zero triangle at vertex 0 contributes w·N = 0
        blk.e1x[l] = blk.e1y[l] = blk.e1z[l] = blk.e2x[l] = blk.e2y[l] = blk.e2z[l] = 0;
        blk.nx[l] = blk.ny[l] = blk.nz[l] = 0;
        blk.v0[l] = blk.v1[l] = blk.v2[l] = 0;
        continue;
      }
      const Triangle& tri = mesh.triangles[t];
      const Vec3 a = mesh.vertices[tri[0]], e1 = mesh.vertices[tri[1]] - a, e2 = mesh.vertices[tri[2]] - a;
      const Vec3 n = cross(e1, e2);
      blk.e1x[l] = e1.x, blk.e1y[l] = e1.y, blk.e1z[l] = e1.z;
      blk.e2x[l] = e2.x, blk.e2y[l] = e2.y, blk.e2z[l] = e2.z;
      blk.nx[l] = n.x, blk.ny[l] = n.y, blk.nz[l] = n.z;
      blk.v0[l] = tri[0], blk.v1[l] = tri[1], blk.v2[l] = tri[2];
    }
  }
}

ExactFrameEngine::~ExactFrameEngine() = default;
ExactFrameEngine::ExactFrameEngine(ExactFrameEngine&&) noexcept = default;
ExactFrameEngine& ExactFrameEngine::operator=(ExactFrameEngine&&) noexcept = default;

void ExactFrameEngine::fill_vertex_phases(const Wavenumber& k, double* phase_re, double* phase_im) const {
  const std::size_t nv = vertex_count_;
  const int ts = table_size_;
  auto row = [&](int axis, int kk) {
    return (static_cast<std::size_t>(axis) * ts + static_cast<std::size_t>(std::abs(kk))) * nv;
  };
  const double* xr = table_re_.data() + row(0, k[0]);
  const double* xi = table_im_.data() + row(0, k[0]);
  const double* yr = table_re_.data() + row(1, k[1]);
  const double* yi = table_im_.data() + row(1, k[1]);
  const double* zr = table_re_.data() + row(2, k[2]);
  const double* zi = table_im_.data() + row(2, k[2]);
  // exp(-2πi k_a u_a/L) for k_a < 0 is the conjugate of the |k_a| entry.
  const double sx = k[0] < 0 ? -1.0 : 1.0, sy = k[1] < 0 ? -1.0 : 1.0, sz = k[2] < 0 ? -1.0 : 1.0;
  for (std::size_t v = 0; v < nv; ++v) {
    const double ar = xr[v], ai = sx * xi[v], br = yr[v], bi = sy * yi[v];
    const double cr = zr[v], ci = sz * zi[v];
    const double abr = ar * br - ai * bi, abi = ar * bi + ai * br;
    phase_re[v] = abr * cr - abi * ci;
    phase_im[v] = abr * ci + abi * cr;
  }
}

std::vector<std::complex<double>> ExactFrameEngine::coefficients(std::span<const Wavenumber> ks,
                                                                 const EvalOptions& options) const {
  std::vector<std::complex<double>> out(ks.size());
  std::vector<Wavenumber> fan_ks;
  std::vector<std::size_t> fan_slots, surface_slots;
  for (std::size_t i = 0; i < ks.size(); ++i) {
    const Wavenumber& k = ks[i];
    for (int a = 0; a < 3; ++a) {
      if (std::abs(k[a]) >= table_size_) {
        throw std::out_of_range("ExactFrameEngine: wavenumber beyond max_band + 1");
      }
    }
    const long k2 = long(k[0]) * k[0] + long(k[1]) * k[1] + long(k[2]) * k[2];
    if (k2 < kFanBelowSquaredK) {
      fan_ks.push_back(k);
      fan_slots.push_back(i);
    } else {
      surface_slots.push_back(i);
    }
  }
  if (!fan_ks.empty()) {
    const auto fan_values = fourier_coefficients(fan_, frame_, fan_ks, options);
    for (std::size_t j = 0; j < fan_slots.size(); ++j) out[fan_slots[j]] = fan_values[j];
  }
  struct Scratch {
    std::vector<double> re, im;
  };
  tbb::enumerable_thread_specific<Scratch> scratch;
  const double period = frame_.period();
  const double scale = 2 * std::numbers::pi / period;
  const std::size_t groups = (surface_slots.size() + kGroup - 1) / kGroup;
  auto body = [&](const tbb::blocked_range<std::size_t>& r) {
    Scratch& s = scratch.local();
    s.re.resize(kGroup * vertex_count_);
    s.im.resize(kGroup * vertex_count_);
    for (std::size_t g = r.begin(); g != r.end(); ++g) {
      FrequencyGroup group;
      const std::size_t first = g * kGroup;
      group.count = static_cast<int>(std::min<std::size_t>(kGroup, surface_slots.size() - first));
      for (int f = 0; f < group.count; ++f) {
        const Wavenumber& k = ks[surface_slots[first + static_cast<std::size_t>(f)]];
        group.kx[f] = k[0], group.ky[f] = k[1], group.kz[f] = k[2];
        group.phase_re[f] = s.re.data() + static_cast<std::size_t>(f) * vertex_count_;
        group.phase_im[f] = s.im.data() + static_cast<std::size_t>(f) * vertex_count_;
        fill_vertex_phases(k, s.re.data() + static_cast<std::size_t>(f) * vertex_count_,
                           s.im.data() + static_cast<std::size_t>(f) * vertex_count_);
      }
      accumulate(blocks_.data(), blocks_.size(), scale, group);
      for (int f = 0; f < group.count; ++f) {
        const Wavenumber& k = ks[surface_slots[first + static_cast<std::size_t>(f)]];
        // c_k = F(k/L)/L³ = -i·acc / (2π |k|² L²)   (w·N = (k·N)/L folded in).
        const double k2 = double(k[0]) * k[0] + double(k[1]) * k[1] + double(k[2]) * k[2];
        const double factor = 1.0 / (2 * std::numbers::pi * k2 * period * period);
        out[surface_slots[first + static_cast<std::size_t>(f)]] = {group.result_im[f] * factor,
                                                                   -group.result_re[f] * factor};
      }
    }
  };
  const tbb::blocked_range<std::size_t> range(0, groups, 1);
  if (options.threads == 1) {
    body(range);
  } else if (options.threads > 1) {
    tbb::task_arena arena(options.threads);
    arena.execute([&] { tbb::parallel_for(range, body); });
  } else {
    tbb::parallel_for(range, body);
  }
  return out;
}

}  // namespace chihat
