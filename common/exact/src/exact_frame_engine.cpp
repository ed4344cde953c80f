#include "chihat/exact/exact_frame_engine.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numbers>
#include <stdexcept>
#include <string_view>

#include "chihat/exact/phase.hpp"

#if defined(__x86_64__)
#include <immintrin.h>
#endif

// The vector helpers below never cross an ABI boundary (internal linkage, inlined).
#pragma GCC diagnostic ignored "-Wpsabi"

namespace chihat {
namespace {

constexpr int kLanes = 8;
using vd = double __attribute__((vector_size(kLanes * sizeof(double))));  // a block's 8 lanes

// g[0, d1, d2] of exp(-ix) is summed as a Taylor series about the middle node where the spread
// of the nodes is small and as a divided difference of φ(x) = (exp(-ix) - 1)/x where it is not
// (docs/exact-engine.md has the error analysis). A block of 8 triangles takes one path for all
// its lanes whenever it can, since lanes that disagree make it pay for both:
//   - every spread <= kTaylorAllBelow: the series for all (|d| <= 3, order <= 26);
//   - every spread > kRecurrenceAllAbove: the divided difference for all (its divisor is then
//     >= 1/8, so rounding is amplified at most ~16x: ~4e-15 relative per term);
//   - otherwise the series where spread <= kMixedSplit and the divided difference above;
//   - except that where the chunk's reach is >= kTaylorAllBelow, so that its series takes the
//     full order (26 terms), a block whose every spread is > kRecurrenceAllAbove takes the
//     divided difference even if all are <= 3: ~110 vector instructions per block against ~128
//     (bob-11k band 32 3.01 -> 2.49 ns/pair, armadillo-86k band 64 3.15 -> 2.80).
// Measured on bob-11k, armadillo-86k and igea-269k at bands 16-64 (random shell wavenumbers):
// with one split at 1 rad 26-92 % of the blocks needed both paths; with 0.5/1.0 for the two
// lower points 0-25 %, with 0.25/0.25 0-5 % (rocker-arm-20k band 32 3.43 -> 3.19 ns/pair,
// armadillo-86k band 64 3.38 -> 3.23; the difference to the fan unchanged).
constexpr double kTaylorAllBelow = 3.0;
constexpr double kRecurrenceAllAbove = 0.25;
constexpr double kMixedSplit = 0.25;
// The least |angle| a divided-difference node takes relative to its anchor (see add_terms): small
// enough to change nothing (g moves by ~kNodeFloor relative), large enough that its square's
// square is a normal double.
constexpr double kNodeFloor = 1e-60;
constexpr int kMaxOrder = 34;

constexpr double factorial(int n) {
  double f = 1;
  for (int i = 2; i <= n; ++i) f *= i;
  return f;
}

// Taylor order by reach, in steps of 1/16 rad: the smallest M with r^{M+1}/(M+3)! < 2^-56 for
// every r <= (i+1)/16, i = 0..48 (so r <= 3 + 1/16). That bounds the first term left out: about
// the middle node |h_m(a, b)| <= s^m <= r^m, and its coefficient is 1/(m+2)!. (The bound was
// r^{M+1}/(M+1)!, ~1000x tighter than needed at 3 rad: order 29 instead of 26.)
struct OrderTable {
  int order[49] = {};
  constexpr OrderTable() {
    for (int i = 0; i < 49; ++i) {
      const double r = (i + 1) / 16.0;
      int m = 0;
      double term = r / 6;  // r^{m+1}/(m+3)!
      while (term >= 0x1p-56 && m < kMaxOrder) {
        ++m;
        term *= r / (m + 3);
      }
      order[i] = m;
    }
  }
};
constexpr OrderTable kOrders;

// (-i)^{m+2}/(m+2)!, the coefficients of h_m in g: real for even m, imaginary for odd m, so each
// term adds to one part only. even[j] belongs to m = 2j, odd[j] (its imaginary part) to m = 2j + 1.
struct TaylorCoefficients {
  double even[kMaxOrder / 2 + 1] = {}, odd[kMaxOrder / 2 + 1] = {};
  constexpr TaylorCoefficients() {
    for (int j = 0; j <= kMaxOrder / 2; ++j) {
      even[j] = (j % 2 == 0 ? -1.0 : 1.0) / factorial(2 * j + 2);  // (-i)^{2j+2} = (-1)^{j+1}
      odd[j] = (j % 2 == 0 ? 1.0 : -1.0) / factorial(2 * j + 3);   // (-i)^{2j+3} = i(-1)^j
    }
  }
};
constexpr TaylorCoefficients kTaylor;

}  // namespace

namespace detail {
// Eight triangles, structure of arrays: edges from v0, the unnormalised normal, and v0 - b, where
// the block's reference point b = c + grid·L/kReferenceGrid is the lattice point nearest to its
// first triangle's v0 (c the frame centre, L the period).
// alignas(64): without AVX the compiler aligns vd to 16 bytes only, but the AVX2 and AVX-512
// kernels load the block with aligned instructions.
struct alignas(64) TriangleBlock {
  vd e1x, e1y, e1z, e2x, e2y, e2z;
  vd nx, ny, nz;
  vd ox, oy, oz;
  std::int32_t grid[3];
};
}  // namespace detail

namespace {

// Reference points lie on a lattice of G = kReferenceGrid steps per period, so their phases are
// G-th roots of unity picked by an integer (k·grid mod G): one table of 16 KB instead of per-axis
// tables per block (which cost ~10 % of the time in memory traffic on igea-269k).
constexpr int kReferenceGrid = 1024;

// Wavenumbers evaluated in one pass over the blocks, so a block is loaded once for all of them.
constexpr int kGroup = 8;
// Blocks per pass, sharing one Taylor-order bound.
constexpr std::size_t kChunkBlocks = 256;
// Frequency groups done on a chunk while it is in cache (see coefficients()).
constexpr std::size_t kGroupsPerTask = 4;

struct FrequencyGroup {
  int count = 0;
  double kx[kGroup], ky[kGroup], kz[kGroup];  // integers as doubles
  double ax[kGroup], ay[kGroup], az[kGroup];  // scale·k: angle per unit length (2π/L per step)
  int ikx[kGroup], iky[kGroup], ikz[kGroup];   // and as integers
  double reach_per_length[kGroup];             // scale·|k|: |d| <= it times an edge length
  int order_all[kGroup], order_mixed[kGroup];  // Taylor orders for the current chunk
  bool recurrence_first[kGroup];               // the chunk's reach >= kTaylorAllBelow
};

// The kernels are compiled once per instruction set and the widest the CPU has is picked at run
// time, so one binary runs everywhere. Each copy is compiled inside its own `#pragma GCC target`
// region: with target_clones (or a target attribute on a caller of inlined code) GCC 12 lowers
// the vector comparisons for the baseline ISA first, and the AVX-512 copy kept ~70 scalar
// compares per block (bob-11k band 64: 16.4 ns/pair that way, 6.4 ns in a pragma region, same
// code otherwise).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && !defined(CHIHAT_NO_ISA_DISPATCH)
#define CHIHAT_ISA_DISPATCH 1
#pragma GCC push_options
#pragma GCC target("arch=x86-64-v4")
#define CHIHAT_KERNEL_AVX512 1
#define CHIHAT_KERNEL_LANES 8
namespace isa_v4 {
#include "exact_frame_kernel.inc"
}  // namespace isa_v4
#undef CHIHAT_KERNEL_AVX512
#undef CHIHAT_KERNEL_LANES
#pragma GCC pop_options
#pragma GCC push_options
#pragma GCC target("arch=x86-64-v3")
#define CHIHAT_KERNEL_LANES 4
namespace isa_v3 {
#include "exact_frame_kernel.inc"
}  // namespace isa_v3
#undef CHIHAT_KERNEL_LANES
#pragma GCC pop_options
#endif
#define CHIHAT_KERNEL_LANES 2
namespace isa_baseline {
#include "exact_frame_kernel.inc"
}  // namespace isa_baseline
#undef CHIHAT_KERNEL_LANES

struct Kernels {
  decltype(&isa_baseline::accumulate) accumulate = &isa_baseline::accumulate;
  const char* isa = "baseline";
};

// The widest instruction set the CPU has, or a narrower one named by CHIHAT_EXACT_ISA (baseline,
// x86-64-v3; for tests and benches of the fallbacks on an AVX-512 machine). A wider name than the
// CPU supports gets what it supports.
Kernels pick_kernels() {
  Kernels k;
#ifdef CHIHAT_ISA_DISPATCH
  const char* wanted = std::getenv("CHIHAT_EXACT_ISA");
  const std::string_view want = wanted ? wanted : "";
  __builtin_cpu_init();
  if (want != "baseline" && want != "x86-64-v3" && __builtin_cpu_supports("x86-64-v4")) {
    k = {&isa_v4::accumulate, "x86-64-v4 (AVX-512)"};
  } else if (want != "baseline" && __builtin_cpu_supports("x86-64-v3")) {
    k = {&isa_v3::accumulate, "x86-64-v3 (AVX2, FMA)"};
  }
#endif
  return k;
}

const Kernels& kernels() {
  static const Kernels picked = pick_kernels();
  return picked;
}

}  // namespace

ExactFrameEngine::ExactFrameEngine(const TriangleMesh& mesh, const ModelFrame& frame, int max_band)
    : frame_(frame), max_band_(max_band), fan_(mesh, frame.centre()) {
  if (max_band < 0) throw std::invalid_argument("ExactFrameEngine: max_band < 0");
  component_limit_ = max_band + 2;
  triangle_count_ = mesh.triangles.size();
  const std::size_t block_count = (triangle_count_ + kLanes - 1) / kLanes;
  // Blocks are runs of 8 consecutive triangles (so a block is spatially compact and its offsets
  // from the reference are small), ordered by their longest edge, so that a chunk's Taylor-order
  // bound is close to every one of its blocks' own.
  auto longest_edge = [&](std::size_t b) {
    double longest = 0;
    for (std::size_t t = b * kLanes; t < std::min(triangle_count_, (b + 1) * kLanes); ++t) {
      const Triangle& tri = mesh.triangles[t];
      const Vec3 a = mesh.vertices[tri[0]];
      const Vec3 v1 = mesh.vertices[tri[1]], v2 = mesh.vertices[tri[2]];
      longest = std::max({longest, norm(v1 - a), norm(v2 - a), norm(v2 - v1)});
    }
    return longest;
  };
  std::vector<double> edge(block_count);
  std::vector<std::size_t> order(block_count);
  for (std::size_t b = 0; b < block_count; ++b) edge[b] = longest_edge(b), order[b] = b;
  std::stable_sort(order.begin(), order.end(), [&](std::size_t x, std::size_t y) { return edge[x] < edge[y]; });
  chunk_edge_.assign((block_count + kChunkBlocks - 1) / kChunkBlocks, 0.0);
  for (std::size_t i = 0; i < block_count; ++i) {
    chunk_edge_[i / kChunkBlocks] = std::max(chunk_edge_[i / kChunkBlocks], edge[order[i]]);
  }
  // Offsets from the reference in long double: v - c loses ~1e-16·L in double, which at |k| ~ 100
  // would be a phase error of ~1e-13; the small offset itself is then exact to rounding.
  const long double period = frame.period();
  const long double spacing = period / kReferenceGrid;
  blocks_.resize(block_count);
  for (std::size_t i = 0; i < block_count; ++i) {
    const std::size_t b = order[i];
    detail::TriangleBlock& blk = blocks_[i];
    const Vec3 first = mesh.vertices[mesh.triangles[b * kLanes][0]];
    long double reference[3];
    for (int axis = 0; axis < 3; ++axis) {
      const long double u = static_cast<long double>(first[axis]) - frame.centre()[axis];
      blk.grid[axis] = static_cast<std::int32_t>(std::llround(u / spacing));
      reference[axis] = static_cast<long double>(frame.centre()[axis]) + blk.grid[axis] * spacing;
    }
    for (int l = 0; l < kLanes; ++l) {
      const std::size_t t = b * kLanes + static_cast<std::size_t>(l);
      if (t >= triangle_count_) {  // padding: a zero triangle at the reference contributes k·N = 0
        blk.e1x[l] = blk.e1y[l] = blk.e1z[l] = blk.e2x[l] = blk.e2y[l] = blk.e2z[l] = 0;
        blk.nx[l] = blk.ny[l] = blk.nz[l] = 0;
        blk.ox[l] = blk.oy[l] = blk.oz[l] = 0;
        continue;
      }
      const Triangle& tri = mesh.triangles[t];
      const Vec3 a = mesh.vertices[tri[0]], e1 = mesh.vertices[tri[1]] - a, e2 = mesh.vertices[tri[2]] - a;
      const Vec3 n = cross(e1, e2);
      blk.e1x[l] = e1.x, blk.e1y[l] = e1.y, blk.e1z[l] = e1.z;
      blk.e2x[l] = e2.x, blk.e2y[l] = e2.y, blk.e2z[l] = e2.z;
      blk.nx[l] = n.x, blk.ny[l] = n.y, blk.nz[l] = n.z;
      blk.ox[l] = static_cast<double>(static_cast<long double>(a.x) - reference[0]);
      blk.oy[l] = static_cast<double>(static_cast<long double>(a.y) - reference[1]);
      blk.oz[l] = static_cast<double>(static_cast<long double>(a.z) - reference[2]);
    }
  }
  // exp(-2πi m/G): the phase of a reference is roots_[(k·grid) mod G], exact for every k.
  roots_re_.resize(kReferenceGrid);
  roots_im_.resize(kReferenceGrid);
  for (int m = 0; m < kReferenceGrid; ++m) {
    const std::complex<double> p = cycles_phase(static_cast<long double>(m) / kReferenceGrid);
    roots_re_[m] = p.real();
    roots_im_[m] = p.imag();
  }
}

const char* ExactFrameEngine::kernel_isa() { return kernels().isa; }

ExactFrameEngine::~ExactFrameEngine() = default;
ExactFrameEngine::ExactFrameEngine(ExactFrameEngine&&) noexcept = default;
ExactFrameEngine& ExactFrameEngine::operator=(ExactFrameEngine&&) noexcept = default;

std::vector<std::complex<double>> ExactFrameEngine::coefficients(std::span<const Wavenumber> ks,
                                                                 const EvalOptions& options) const {
  return evaluate(ks, options, kFanBelowSquaredK);
}

std::vector<std::complex<double>> ExactFrameEngine::surface_form_coefficients(std::span<const Wavenumber> ks,
                                                                              const EvalOptions& options) const {
  for (const Wavenumber& k : ks) {
    if (k[0] == 0 && k[1] == 0 && k[2] == 0) throw std::invalid_argument("ExactFrameEngine: k = 0 has no surface form");
  }
  return evaluate(ks, options, 0);
}

std::vector<std::complex<double>> ExactFrameEngine::evaluate(std::span<const Wavenumber> ks, const EvalOptions& options,
                                                             long fan_below_squared_k) const {
  std::vector<std::complex<double>> out(ks.size());
  std::vector<Wavenumber> fan_ks;
  std::vector<std::size_t> fan_slots, surface_slots;
  for (std::size_t i = 0; i < ks.size(); ++i) {
    const Wavenumber& k = ks[i];
    for (int a = 0; a < 3; ++a) {
      if (std::abs(k[a]) >= component_limit_) {
        throw std::out_of_range("ExactFrameEngine: wavenumber beyond max_band + 1");
      }
    }
    const long k2 = long(k[0]) * k[0] + long(k[1]) * k[1] + long(k[2]) * k[2];
    if (k2 < fan_below_squared_k) {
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
  const double period = frame_.period();
  const double scale = 2 * std::numbers::pi / period;
  const std::size_t groups = (surface_slots.size() + kGroup - 1) / kGroup;
  const std::size_t block_count = blocks_.size();
  // A task takes up to kGroupsPerTask groups and walks the blocks once, chunk by chunk, doing every
  // one of its groups on a chunk while the chunk is in L2: one pass over the blocks per group
  // streamed the whole block array (28 MB for igea-269k) from L3 for every 8 frequencies, and
  // other tenants' traffic there made its time vary by +-20 %. Fewer groups per task where that
  // would leave a thread without work.
  const unsigned workers = options.threads > 0 ? static_cast<unsigned>(options.threads)
                                               : static_cast<unsigned>(tbb::this_task_arena::max_concurrency());
  const std::size_t per_task =
      std::clamp<std::size_t>(groups / (2 * std::max(1u, workers)), 1, kGroupsPerTask);
  const std::size_t tasks = (groups + per_task - 1) / per_task;
  auto body = [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t task = r.begin(); task != r.end(); ++task) {
      const std::size_t first_group = task * per_task;
      const std::size_t group_count = std::min(per_task, groups - first_group);
      FrequencyGroup group[kGroupsPerTask];
      double acc_re[kGroupsPerTask][kGroup] = {}, acc_im[kGroupsPerTask][kGroup] = {};
      for (std::size_t g = 0; g < group_count; ++g) {
        const std::size_t first = (first_group + g) * kGroup;
        group[g].count = static_cast<int>(std::min<std::size_t>(kGroup, surface_slots.size() - first));
        for (int f = 0; f < group[g].count; ++f) {
          const Wavenumber& k = ks[surface_slots[first + static_cast<std::size_t>(f)]];
          group[g].kx[f] = k[0], group[g].ky[f] = k[1], group[g].kz[f] = k[2];
          group[g].ax[f] = scale * k[0], group[g].ay[f] = scale * k[1], group[g].az[f] = scale * k[2];
          group[g].ikx[f] = k[0], group[g].iky[f] = k[1], group[g].ikz[f] = k[2];
          group[g].reach_per_length[f] =
              scale * std::sqrt(double(k[0]) * k[0] + double(k[1]) * k[1] + double(k[2]) * k[2]);
        }
      }
      for (std::size_t chunk = 0; chunk < block_count; chunk += kChunkBlocks) {
        const std::size_t count = std::min(kChunkBlocks, block_count - chunk);
        for (std::size_t g = 0; g < group_count; ++g) {
          for (int f = 0; f < group[g].count; ++f) {
            // |d_j| <= scale·|k|·(longest edge), and <= the spread bound of the block's path.
            const double reach = group[g].reach_per_length[f] * chunk_edge_[chunk / kChunkBlocks];
            group[g].order_all[f] = kOrders.order[static_cast<int>(std::min(reach, kTaylorAllBelow) * 16.0)];
            group[g].order_mixed[f] = kOrders.order[static_cast<int>(std::min(reach, kMixedSplit) * 16.0)];
            group[g].recurrence_first[f] = reach >= kTaylorAllBelow;
          }
          kernels().accumulate(blocks_.data() + chunk, count, roots_re_.data(), roots_im_.data(), group[g],
                               acc_re[g], acc_im[g]);
        }
      }
      for (std::size_t g = 0; g < group_count; ++g) {
        const std::size_t first = (first_group + g) * kGroup;
        for (int f = 0; f < group[g].count; ++f) {
          const double re = acc_re[g][f], im = acc_im[g][f];
          const Wavenumber& k = ks[surface_slots[first + static_cast<std::size_t>(f)]];
          // c_k = F(k/L)/L³ = -i·acc / (2π |k|² L²)   (w·N = (k·N)/L folded in).
          const double k2 = double(k[0]) * k[0] + double(k[1]) * k[1] + double(k[2]) * k[2];
          const double factor = 1.0 / (2 * std::numbers::pi * k2 * period * period);
          out[surface_slots[first + static_cast<std::size_t>(f)]] = {im * factor, -re * factor};
        }
      }
    }
  };
  const tbb::blocked_range<std::size_t> range(0, tasks, 1);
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
