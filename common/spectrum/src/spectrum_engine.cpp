#include "chihat/spectrum/spectrum_engine.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <numeric>
#include <optional>
#include <span>
#include <string>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/spectrum/triangle_quadrature.hpp"

#if defined(__GNUC__)
#define CHIHAT_ALWAYS_INLINE [[gnu::always_inline]] inline
#else
#define CHIHAT_ALWAYS_INLINE inline
#endif

namespace chihat {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

constexpr double kPi = std::numbers::pi;
// Pieces are at most this far (cells, max-norm) from their centroid: it bounds the footprint a
// bin must leave to its neighbours, and keeps the rules small (spans <= ~20 rad at σ = 2).
constexpr double kMaxPieceRadius = 3.0;
// Budget shares of the tolerance.
constexpr double kQuadratureShare = 0.25, kNufftShare = 0.5, kLowShare = 0.25;
// Per-thread fine grids are used (instead of colored bins) when the extra grids need at most this.
constexpr std::size_t kPrivateGridBudget = std::size_t{96} << 20;

struct PieceRef {
  std::uint32_t triangle;
  std::uint32_t sub;
};

// Everything the spreader needs, read-only.
struct SpreadJob {
  const TriangleMesh* mesh = nullptr;
  const std::uint16_t* split = nullptr;  // m per triangle
  Vec3 centre{};
  double scale = 1;   // cells per mesh unit, n/L
  int n = 0;
  double kappa = 0;   // rad per cell of ℓ1 displacement at the largest frequency, 2πK/n
  const DuffyRuleChooser* chooser = nullptr;
  const GaussLegendreTable* rules = nullptr;
  const nufft::EsKernel* kernel = nullptr;
  int width = 0;
  std::size_t component_stride = 0, plane_stride = 0, row_stride = 0;
};

struct Piece {
  double p[3][3];  // vertices, cells (shifted by a multiple of n so the centroid is in [0, n))
  Vec3 normal;     // (B − A) × (C − A) in mesh units²: the strength per unit rule weight
  double centroid[3];
};

// Vertex j of triangle t in cells relative to the centre.
CHIHAT_ALWAYS_INLINE void triangle_cells(const SpreadJob& job, std::uint32_t t, double q[3][3], Vec3& normal) {
  const Triangle& tri = job.mesh->triangles[t];
  Vec3 v[3];
  for (int j = 0; j < 3; ++j) v[j] = job.mesh->vertices[tri[static_cast<std::size_t>(j)]] - job.centre;
  normal = cross(v[1] - v[0], v[2] - v[0]);
  for (int j = 0; j < 3; ++j) {
    q[j][0] = v[j].x * job.scale;
    q[j][1] = v[j].y * job.scale;
    q[j][2] = v[j].z * job.scale;
  }
}

// Piece `sub` of the uniform m×m split of (q0, q1, q2): lattice P(i, j) = q0 + (i e1 + j e2)/m;
// "up" pieces (P(i,j), P(i+1,j), P(i,j+1)), i + j <= m − 1, and "down" pieces
// (P(i+1,j), P(i+1,j+1), P(i,j+1)), i + j <= m − 2, all with the parent's orientation.
CHIHAT_ALWAYS_INLINE void make_piece(const double q[3][3], const Vec3& parent_normal, int m, std::uint32_t sub,
                                     int n, Piece& out) {
  int i = 0, j = 0;
  bool up = true;
  std::uint32_t s = sub;
  for (i = 0; i < m; ++i) {
    const std::uint32_t ups = static_cast<std::uint32_t>(m - i), downs = static_cast<std::uint32_t>(m - 1 - i);
    if (s < ups) {
      j = static_cast<int>(s);
      up = true;
      break;
    }
    s -= ups;
    if (s < downs) {
      j = static_cast<int>(s);
      up = false;
      break;
    }
    s -= downs;
  }
  const double inv = 1.0 / m;
  auto lattice = [&](int a, int b, double* out3) {
    for (int d = 0; d < 3; ++d) out3[d] = q[0][d] + (a * (q[1][d] - q[0][d]) + b * (q[2][d] - q[0][d])) * inv;
  };
  if (m == 1) {
    for (int v = 0; v < 3; ++v)
      for (int d = 0; d < 3; ++d) out.p[v][d] = q[v][d];
  } else if (up) {
    lattice(i, j, out.p[0]);
    lattice(i + 1, j, out.p[1]);
    lattice(i, j + 1, out.p[2]);
  } else {
    lattice(i + 1, j, out.p[0]);
    lattice(i + 1, j + 1, out.p[1]);
    lattice(i, j + 1, out.p[2]);
  }
  out.normal = (inv * inv) * parent_normal;
  for (int d = 0; d < 3; ++d) {
    const double g = (out.p[0][d] + out.p[1][d] + out.p[2][d]) / 3;
    if (n <= 0) {  // no periodic wrap wanted (physical coordinates)
      out.centroid[d] = g;
      continue;
    }
    // A whole number of periods: the phases exp(−2πi k·x/L) do not change.
    const double shift = n * std::floor(g / n);
    for (int v = 0; v < 3; ++v) out.p[v][d] -= shift;
    out.centroid[d] = std::clamp(g - shift, 0.0, std::nextafter(static_cast<double>(n), 0.0));
  }
}

struct RuleChoice {
  int apex, ns, nt;
};

inline double l1(const double* a, const double* b) {
  return std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2]);
}

// The Duffy rule for a triangle given in units where kappa·ℓ1 is the worst phase span: the apex
// that minimises n_s·n_t (t runs along the edge opposite the apex, s from the apex).
CHIHAT_ALWAYS_INLINE RuleChoice choose_rule(const double p[3][3], double kappa, const DuffyRuleChooser& chooser) {
  const double opposite[3] = {kappa * l1(p[1], p[2]), kappa * l1(p[2], p[0]), kappa * l1(p[0], p[1])};
  RuleChoice best{0, 0, 0};
  int best_points = std::numeric_limits<int>::max();
  for (int a = 0; a < 3; ++a) {
    const int b = (a + 1) % 3, c = (a + 2) % 3;
    const int nt = chooser.line_points(opposite[a]);
    const int ns = chooser.ramp_points(std::max(opposite[b], opposite[c]));
    if (ns * nt < best_points) {
      best_points = ns * nt;
      best = {a, ns, nt};
    }
  }
  return best;
}

// Adds one point: weights by Horner from the kernel's per-cell polynomials, then w² rows of
// V >= w cells per component (V a multiple of the vector length; weights past w are zero), with
// explicit GNU vectors of VB bytes so that each row is a few full-width load-FMA-store triples.
// GNU vector types by byte width (an alias template with a dependent vector_size would silently
// drop the attribute, so each width is spelled out).
template <int VB> struct VecOf;
template <> struct VecOf<16> { typedef double type __attribute__((vector_size(16))); };
template <> struct VecOf<32> { typedef double type __attribute__((vector_size(32))); };
template <> struct VecOf<64> { typedef double type __attribute__((vector_size(64))); };

// Kernel weights of one point by Horner from the kernel's per-cell polynomials (kPad lanes,
// zero past the width) in VB-byte vectors, and its first cell per axis (unwrapped: ceil(u − w/2)).
template <int W, int VB>
CHIHAT_ALWAYS_INLINE void point_weights(const nufft::EsKernel& kernel, const double u[3], double (&w)[3][nufft::kPad],
                                        long long start[3]) {
  using vec = typename VecOf<VB>::type;
  constexpr int L = VB / 8;
  constexpr int NV = nufft::kPad / L;
  const int degree = kernel.degree();
  vec acc[3][NV];
  double tau[3];
  for (int d = 0; d < 3; ++d) {
    const double left = u[d] - 0.5 * W;
    const double i0 = std::ceil(left);
    tau[d] = 2 * (i0 - left) - 1;
    start[d] = static_cast<long long>(i0);
  }
  const double* top = kernel.coefficients(degree);
  for (int q = 0; q < NV; ++q) {
    vec c;
    __builtin_memcpy(&c, top + q * L, sizeof(vec));
    for (int d = 0; d < 3; ++d) acc[d][q] = c;
  }
  for (int m = degree - 1; m >= 0; --m) {
    const double* row = kernel.coefficients(m);
    for (int q = 0; q < NV; ++q) {
      vec c;
      __builtin_memcpy(&c, row + q * L, sizeof(vec));
      for (int d = 0; d < 3; ++d) acc[d][q] = acc[d][q] * tau[d] + c;
    }
  }
  for (int d = 0; d < 3; ++d)
    for (int q = 0; q < NV; ++q) __builtin_memcpy(&w[d][q * L], &acc[d][q], sizeof(vec));
}

// Points are spread in batches: consecutive pieces (inside a bin sorted by 3-cell cube, so
// neighbours) whose union spans at most kBatchSpan cells per axis and kBatchPoints points. A
// batch is spread into its own small box (components interleaved, [z][y][x][3]) that is then
// added to the grid once. Inside the box the points are grouped by their first (x, y) cell: the
// points of a group have the same support in x and y, so for each plane z their sum is a small
// dense matrix product over the group's points p whose z support covers the plane,
//   box[z][y0 + j][3·x0 + i] += Σ_p A[p][i] · B_z[p][j],
//   A[p][3m + c] = s_{p,c}·φ_x(p)[m],  B_z[p][j] = φ_y(p)[j]·φ_z(p)[z − z0(p)],
// computed in register tiles (GEMM style): each tile of the box stays in registers while all the
// group's points are added. Measured on armadillo-86k at K = 64 (docs/spectrum-engine.md §4):
// one load-FMA-store per vector and point row, the earlier scheme, ran at ~2.3 cycles per
// vector (3.9 s of spreading); aligned rows 2.55 s; tiles over the whole box (with the zeros
// around each point's support) 1.85 s; tiles per group 1.68 s; with pieces sorted by 3-cell
// cube, a vectorised B_z and the fold-back in runs, 1.37 s.
constexpr double kBatchSpan = 3.0;
constexpr int kBatchPoints = 512;

struct Batch {
  std::vector<double> u, s;  // 3 per point: position (cells, unwrapped), strength
  double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
  int count = 0;
  // Scratch of the flush.
  std::vector<double> a, wy, wz, bz, box;
  std::vector<int> lz, order, key;
  std::vector<long long> start, cursor;
  long long origin[3] = {0, 0, 0};
  int extent[3] = {0, 0, 0};
};

// One register tile of the plane product: MV vectors of a row × NC rows, over `points` points.
template <int VB, int MV, int NC>
CHIHAT_ALWAYS_INLINE void plane_tile(double* plane, std::size_t row_stride, const double* a, std::size_t a_stride,
                                     const double* bz, std::size_t b_stride, std::size_t points) {
  using vec = typename VecOf<VB>::type;
  constexpr int L = VB / 8;
  vec acc[NC][MV];
  for (int c = 0; c < NC; ++c)
    for (int m = 0; m < MV; ++m) __builtin_memcpy(&acc[c][m], plane + c * row_stride + m * L, sizeof(vec));
  for (std::size_t p = 0; p < points; ++p) {
    vec av[MV];
    for (int m = 0; m < MV; ++m) __builtin_memcpy(&av[m], a + p * a_stride + m * L, sizeof(vec));
    const double* bp = bz + p * b_stride;
    for (int c = 0; c < NC; ++c) {
      const double f = bp[c];
      for (int m = 0; m < MV; ++m) acc[c][m] += f * av[m];
    }
  }
  for (int c = 0; c < NC; ++c)
    for (int m = 0; m < MV; ++m) __builtin_memcpy(plane + c * row_stride + m * L, &acc[c][m], sizeof(vec));
}

template <int VB, int MV>
CHIHAT_ALWAYS_INLINE void plane_columns(double* plane, std::size_t row_stride, int rows, const double* a,
                                        std::size_t a_stride, const double* bz, std::size_t b_stride,
                                        std::size_t points) {
  constexpr int NC = 6;
  int y = 0;
  for (; y + NC <= rows; y += NC)
    plane_tile<VB, MV, NC>(plane + y * row_stride, row_stride, a, a_stride, bz + y, b_stride, points);
  double* p = plane + y * row_stride;
  switch (rows - y) {
    case 5: plane_tile<VB, MV, 5>(p, row_stride, a, a_stride, bz + y, b_stride, points); break;
    case 4: plane_tile<VB, MV, 4>(p, row_stride, a, a_stride, bz + y, b_stride, points); break;
    case 3: plane_tile<VB, MV, 3>(p, row_stride, a, a_stride, bz + y, b_stride, points); break;
    case 2: plane_tile<VB, MV, 2>(p, row_stride, a, a_stride, bz + y, b_stride, points); break;
    case 1: plane_tile<VB, MV, 1>(p, row_stride, a, a_stride, bz + y, b_stride, points); break;
    default: break;
  }
}

// plane[y][0 .. vectors·L) += Σ_p a[p][·]·bz[p][y] for y < rows. Tiles of up to 4 vectors × 6
// rows with 32 vector registers (AVX-512), 2 × 6 with 16.
template <int VB>
CHIHAT_ALWAYS_INLINE void plane_product(double* plane, std::size_t row_stride, int vectors, int rows,
                                        const double* a, std::size_t a_stride, const double* bz, std::size_t b_stride,
                                        std::size_t points) {
  constexpr int L = VB / 8;
  constexpr int MV = VB == 64 ? 4 : 2;
  int v = 0;
  for (; v + MV <= vectors; v += MV)
    plane_columns<VB, MV>(plane + v * L, row_stride, rows, a + v * L, a_stride, bz, b_stride, points);
  if constexpr (MV == 4) {
    if (v + 2 <= vectors) {
      plane_columns<VB, 2>(plane + v * L, row_stride, rows, a + v * L, a_stride, bz, b_stride, points);
      v += 2;
    }
  }
  for (; v < vectors; ++v)
    plane_columns<VB, 1>(plane + v * L, row_stride, rows, a + v * L, a_stride, bz, b_stride, points);
}

void plane_product_generic(double* plane, std::size_t row_stride, int vectors, int rows, const double* a,
                           std::size_t a_stride, const double* bz, std::size_t b_stride, std::size_t points) {
  plane_product<16>(plane, row_stride, vectors, rows, a, a_stride, bz, b_stride, points);
}
#if defined(__GNUC__) && defined(__x86_64__)
[[gnu::target("avx2,fma")]] void plane_product_avx2(double* plane, std::size_t row_stride, int vectors, int rows,
                                                     const double* a, std::size_t a_stride, const double* bz,
                                                     std::size_t b_stride, std::size_t points) {
  plane_product<32>(plane, row_stride, vectors, rows, a, a_stride, bz, b_stride, points);
}
[[gnu::target("avx512f,avx512dq,avx512vl,avx2,fma")]] void plane_product_avx512(
    double* plane, std::size_t row_stride, int vectors, int rows, const double* a, std::size_t a_stride,
    const double* bz, std::size_t b_stride, std::size_t points) {
  plane_product<64>(plane, row_stride, vectors, rows, a, a_stride, bz, b_stride, points);
}
#endif

template <int VB>
void plane_product_for(double* plane, std::size_t row_stride, int vectors, int rows, const double* a,
                       std::size_t a_stride, const double* bz, std::size_t b_stride, std::size_t points) {
#if defined(__GNUC__) && defined(__x86_64__)
  if constexpr (VB == 64) {
    plane_product_avx512(plane, row_stride, vectors, rows, a, a_stride, bz, b_stride, points);
    return;
  } else if constexpr (VB == 32) {
    plane_product_avx2(plane, row_stride, vectors, rows, a, a_stride, bz, b_stride, points);
    return;
  }
#endif
  plane_product_generic(plane, row_stride, vectors, rows, a, a_stride, bz, b_stride, points);
}

// A pointer rounded up to the next multiple of `align` bytes inside a buffer with room for it.
inline double* aligned_in(std::vector<double>& buffer, std::size_t doubles, std::size_t align) {
  buffer.resize(doubles + align / sizeof(double));
  double* p = buffer.data();
  while (reinterpret_cast<std::uintptr_t>(p) % align != 0) ++p;
  return p;
}

template <int W, int VB>
CHIHAT_ALWAYS_INLINE void flush_batch(const SpreadJob& job, double* grid, Batch& b) {
  if (b.count == 0) return;
  constexpr int L = VB / 8;
  constexpr int NV = (3 * W + L - 1) / L;  // vectors per point row (3W doubles, zero-padded)
  constexpr std::size_t AS = static_cast<std::size_t>(NV) * L;
  constexpr int WS = (W + L - 1) / L * L;  // y and z weights per point, whole vectors (zeros past W)
  using vec = typename VecOf<VB>::type;
  int span[3];
  for (int d = 0; d < 3; ++d) {
    b.origin[d] = static_cast<long long>(std::ceil(b.lo[d] - 0.5 * W));
    const long long last = static_cast<long long>(std::ceil(b.hi[d] - 0.5 * W));
    span[d] = static_cast<int>(last - b.origin[d]) + 1;  // distinct first cells per axis
    b.extent[d] = span[d] - 1 + W;
  }
  const int ey = b.extent[1], ez = b.extent[2];
  // Box rows with room for a whole vector tile starting at any point's first cell.
  const std::size_t rx = (3 * static_cast<std::size_t>(b.extent[0]) + 2 * L - 1) / L * L;
  const std::size_t plane_size = rx * static_cast<std::size_t>(ey);
  double* box = aligned_in(b.box, plane_size * static_cast<std::size_t>(ez), VB);
  std::fill(box, box + plane_size * static_cast<std::size_t>(ez), 0.0);
  const std::size_t count = static_cast<std::size_t>(b.count);
  // Counting sort of the points by first cell (x, y, z): the points sharing a first (x, y) cell
  // form one group whose supports coincide in x and y, so a group's plane product has no zero
  // columns or rows, and inside a group the points covering a plane z are contiguous.
  const std::size_t keys = static_cast<std::size_t>(span[0]) * span[1] * span[2];
  b.key.resize(count);
  b.start.assign(keys + 1, 0);
  for (std::size_t p = 0; p < count; ++p) {
    int cell[3];
    for (int d = 0; d < 3; ++d)
      cell[d] = static_cast<int>(static_cast<long long>(std::ceil(b.u[3 * p + d] - 0.5 * W)) - b.origin[d]);
    const int key = (cell[0] * span[1] + cell[1]) * span[2] + cell[2];
    b.key[p] = key;
    ++b.start[static_cast<std::size_t>(key) + 1];
  }
  for (std::size_t k = 0; k < keys; ++k) b.start[k + 1] += b.start[k];
  b.order.resize(count);
  b.cursor.assign(b.start.begin(), b.start.end() - 1);
  for (std::size_t p = 0; p < count; ++p)
    b.order[static_cast<std::size_t>(b.cursor[static_cast<std::size_t>(b.key[p])]++)] = static_cast<int>(p);
  double* a = aligned_in(b.a, count * AS, VB);
  b.wy.resize(count * WS);
  b.wz.resize(count * WS);
  b.lz.resize(count);
  for (std::size_t i = 0; i < count; ++i) {
    const std::size_t p = static_cast<std::size_t>(b.order[i]);
    alignas(64) double w[3][nufft::kPad];
    long long first[3];
    point_weights<W, VB>(*job.kernel, &b.u[3 * p], w, first);
    const double* s = &b.s[3 * p];
    double* row = a + i * AS;
    for (int j = 0; j < W; ++j)
      for (int c = 0; c < 3; ++c) row[3 * j + c] = s[c] * w[0][j];
    for (std::size_t j = 3 * W; j < AS; ++j) row[j] = 0;
    for (int j = 0; j < WS; ++j) {
      b.wy[i * WS + static_cast<std::size_t>(j)] = w[1][j];
      b.wz[i * WS + static_cast<std::size_t>(j)] = w[2][j];
    }
    b.lz[i] = b.key[p] % span[2];
  }
  for (int gx = 0; gx < span[0]; ++gx) {
    for (int gy = 0; gy < span[1]; ++gy) {
      const std::size_t key0 = (static_cast<std::size_t>(gx) * span[1] + gy) * span[2];
      if (b.start[key0] == b.start[key0 + span[2]]) continue;
      double* corner = box + static_cast<std::size_t>(gy) * rx + 3 * static_cast<std::size_t>(gx);
      for (int z = 0; z < span[2] - 1 + W; ++z) {
        const std::size_t from = static_cast<std::size_t>(b.start[key0 + static_cast<std::size_t>(std::max(0, z - W + 1))]);
        const std::size_t to = static_cast<std::size_t>(b.start[key0 + static_cast<std::size_t>(std::min(z, span[2] - 1)) + 1]);
        if (from == to) continue;
        double* bz = aligned_in(b.bz, (to - from) * WS, VB);
        for (std::size_t i = from; i < to; ++i) {
          const double fz = b.wz[i * WS + static_cast<std::size_t>(z - b.lz[i])];
          const double* wy = &b.wy[i * WS];
          double* col = bz + (i - from) * WS;
          for (int q = 0; q < WS / L; ++q) {
            vec v;
            __builtin_memcpy(&v, wy + q * L, sizeof(vec));
            v *= fz;
            __builtin_memcpy(col + q * L, &v, sizeof(vec));
          }
        }
        plane_product_for<VB>(corner + static_cast<std::size_t>(z) * plane_size, rx, NV, W, a + from * AS, AS, bz, WS,
                              to - from);
      }
    }
  }
  // Add the box into the grid with periodic wrap on every axis.
  const int n = job.n;
  auto wrap = [n](long long v) {
    const long long r = v % n;
    return static_cast<int>(r < 0 ? r + n : r);
  };
  const std::size_t cs = job.component_stride;
  for (int bz = 0; bz < b.extent[2]; ++bz) {
    const std::size_t z = static_cast<std::size_t>(wrap(b.origin[2] + bz));
    for (int by = 0; by < b.extent[1]; ++by) {
      const std::size_t y = static_cast<std::size_t>(wrap(b.origin[1] + by));
      const double* src = box + static_cast<std::size_t>(bz) * plane_size + static_cast<std::size_t>(by) * rx;
      double* row = grid + z * job.plane_stride + y * job.row_stride;
      // Contiguous runs without a wrap test per cell: the grid rows have kPad overrun columns
      // (folded back after spreading), so a run only splits when it passes them.
      const int x0 = wrap(b.origin[0]);
      const int limit = n + nufft::kPad;
      int done = 0;
      while (done < b.extent[0]) {
        const int x = done == 0 ? x0 : x0 + done - n;  // past the overrun: wrapped for real
        const int run = std::min(b.extent[0] - done, limit - x);
        double* __restrict c0 = row + x;
        double* __restrict c1 = row + cs + x;
        double* __restrict c2 = row + 2 * cs + x;
        const double* __restrict from = src + 3 * done;
        for (int i = 0; i < run; ++i) {
          c0[i] += from[3 * i];
          c1[i] += from[3 * i + 1];
          c2[i] += from[3 * i + 2];
        }
        done += run;
      }
    }
  }
  b.count = 0;
  b.u.clear();
  b.s.clear();
}

template <int W, int VB>
CHIHAT_ALWAYS_INLINE void spread_refs_w(const SpreadJob& job, std::span<const PieceRef> refs, double* grid) {
  Piece piece;
  Batch batch;
  batch.u.reserve(3 * (kBatchPoints + 64));
  batch.s.reserve(3 * (kBatchPoints + 64));
  double q[3][3];
  Vec3 parent_normal;
  std::uint32_t cached = std::numeric_limits<std::uint32_t>::max();
  for (const PieceRef& ref : refs) {
    if (ref.triangle != cached) {
      triangle_cells(job, ref.triangle, q, parent_normal);
      cached = ref.triangle;
    }
    make_piece(q, parent_normal, job.split[ref.triangle], ref.sub, job.n, piece);
    if (piece.normal == Vec3{}) continue;
    const RuleChoice rule = choose_rule(piece.p, job.kappa, *job.chooser);
    double lo[3], hi[3];
    bool fits = batch.count + rule.ns * rule.nt <= kBatchPoints;
    for (int d = 0; d < 3; ++d) {
      lo[d] = std::min({piece.p[0][d], piece.p[1][d], piece.p[2][d]});
      hi[d] = std::max({piece.p[0][d], piece.p[1][d], piece.p[2][d]});
      if (batch.count > 0) {
        lo[d] = std::min(lo[d], batch.lo[d]);
        hi[d] = std::max(hi[d], batch.hi[d]);
      }
      fits = fits && hi[d] - lo[d] <= kBatchSpan;
    }
    if (batch.count > 0 && !fits) {
      flush_batch<W, VB>(job, grid, batch);
      for (int d = 0; d < 3; ++d) {
        lo[d] = std::min({piece.p[0][d], piece.p[1][d], piece.p[2][d]});
        hi[d] = std::max({piece.p[0][d], piece.p[1][d], piece.p[2][d]});
      }
    }
    for (int d = 0; d < 3; ++d) batch.lo[d] = lo[d], batch.hi[d] = hi[d];
    const double* A = piece.p[rule.apex];
    const double* B = piece.p[(rule.apex + 1) % 3];
    const double* C = piece.p[(rule.apex + 2) % 3];
    const GaussRule& rs = job.rules->rule(rule.ns);
    const GaussRule& rt = job.rules->rule(rule.nt);
    for (int i = 0; i < rule.ns; ++i) {
      const double si = rs.nodes[static_cast<std::size_t>(i)];
      const double wi = rs.weights[static_cast<std::size_t>(i)] * si;
      for (int j = 0; j < rule.nt; ++j) {
        const double tj = rt.nodes[static_cast<std::size_t>(j)];
        const double wgt = wi * rt.weights[static_cast<std::size_t>(j)];
        for (int d = 0; d < 3; ++d) batch.u.push_back(A[d] + si * (B[d] - A[d]) + si * tj * (C[d] - B[d]));
        batch.s.push_back(piece.normal.x * wgt);
        batch.s.push_back(piece.normal.y * wgt);
        batch.s.push_back(piece.normal.z * wgt);
      }
    }
    batch.count += rule.ns * rule.nt;
  }
  flush_batch<W, VB>(job, grid, batch);
}

// The widths with a compiled spreader, the only ones the cost model chooses from: fewer
// instantiations keep the compile time of the three SIMD variants reasonable (27 instead of 45).
constexpr int kSpreadWidths[] = {4, 6, 8, 10, 12, 13, 14, 15, 16};

#define CHIHAT_SPREAD_CASES(CALL)                                                                  \
  switch (job.width) {                                                                             \
    case 4: CALL(4); break;   case 6: CALL(6); break;   case 8: CALL(8); break;                   \
    case 10: CALL(10); break; case 12: CALL(12); break; case 13: CALL(13); break;                 \
    case 14: CALL(14); break; case 15: CALL(15); break; default: CALL(16); break;                 \
  }

// The spreader compiled three times: the project builds for baseline x86-64, and AVX2 / AVX-512
// do the row updates 2–4x faster. Chosen once per call by CPU feature tests.
#define CHIHAT_SPREAD_CALL(W) spread_refs_w<W, 16>(job, refs, grid)
void spread_refs_generic(const SpreadJob& job, std::span<const PieceRef> refs, double* grid) {
  CHIHAT_SPREAD_CASES(CHIHAT_SPREAD_CALL)
}
#undef CHIHAT_SPREAD_CALL
#if defined(__GNUC__) && defined(__x86_64__)
#define CHIHAT_SPREAD_CALL(W) spread_refs_w<W, 32>(job, refs, grid)
[[gnu::target("avx2,fma")]] void spread_refs_avx2(const SpreadJob& job, std::span<const PieceRef> refs,
                                                   double* grid) {
  CHIHAT_SPREAD_CASES(CHIHAT_SPREAD_CALL)
}
#undef CHIHAT_SPREAD_CALL
#define CHIHAT_SPREAD_CALL(W) spread_refs_w<W, 64>(job, refs, grid)
[[gnu::target("avx512f,avx512dq,avx512vl,avx2,fma")]] void spread_refs_avx512(const SpreadJob& job,
                                                                                 std::span<const PieceRef> refs,
                                                                                 double* grid) {
  CHIHAT_SPREAD_CASES(CHIHAT_SPREAD_CALL)
}
#undef CHIHAT_SPREAD_CALL
#endif

using SpreadFn = void (*)(const SpreadJob&, std::span<const PieceRef>, double*);
SpreadFn spread_function() {
#if defined(__GNUC__) && defined(__x86_64__)
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl")) {
    return &spread_refs_avx512;
  }
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return &spread_refs_avx2;
#endif
  return &spread_refs_generic;
}

// Canonical representative of ±k: the first non-zero component positive.
bool canonical(int kx, int ky, int kz) {
  if (kx != 0) return kx > 0;
  if (ky != 0) return ky > 0;
  return kz > 0;
}

std::size_t norm2(int kx, int ky, int kz) {
  return static_cast<std::size_t>(kx * kx + ky * ky + kz * kz);
}

// Low band: G(k) for a few modes by direct summation over a rule tuned to their largest |k|∞.
struct LowBand {
  int radius_box = 0;               // max |k_i| of the band
  std::vector<Wavenumber> modes;    // canonical, k ≠ 0
  std::vector<std::complex<double>> c;  // c_k per mode
};

// Σ over the triangles of one chunk, accumulating 3 components per mode.
void low_band_chunk(const TriangleMesh& mesh, Vec3 centre, double period, const DuffyRuleChooser& chooser,
                    const GaussLegendreTable& rules, int radius_box, std::span<const Wavenumber> modes,
                    std::size_t t0, std::size_t t1, std::vector<std::complex<double>>& acc, std::size_t& points) {
  const int R = radius_box;
  const double kappa = 2 * kPi * R / period;  // rad per mesh unit of ℓ1 at the band's corner
  const double cap = 0.9 * std::min(chooser.max_line_span(), chooser.max_ramp_span());
  std::vector<std::complex<double>> px(static_cast<std::size_t>(2 * R + 1)), py(px.size()), pz(px.size());
  for (std::size_t t = t0; t < t1; ++t) {
    const Triangle& tri = mesh.triangles[t];
    double q[3][3];
    Vec3 v[3];
    for (int j = 0; j < 3; ++j) v[j] = mesh.vertices[tri[static_cast<std::size_t>(j)]] - centre;
    const Vec3 normal = cross(v[1] - v[0], v[2] - v[0]);
    if (normal == Vec3{}) continue;
    for (int j = 0; j < 3; ++j) q[j][0] = v[j].x, q[j][1] = v[j].y, q[j][2] = v[j].z;
    const double longest = kappa * std::max({l1(q[0], q[1]), l1(q[1], q[2]), l1(q[2], q[0])});
    const int m = std::max(1, static_cast<int>(std::ceil(longest / cap)));
    for (std::uint32_t sub = 0; sub < static_cast<std::uint32_t>(m * m); ++sub) {
      Piece piece;
      make_piece(q, normal, m, sub, 0, piece);  // physical coordinates, no wrap
      const RuleChoice rule = choose_rule(piece.p, kappa, chooser);
      const double* A = piece.p[rule.apex];
      const double* B = piece.p[(rule.apex + 1) % 3];
      const double* C = piece.p[(rule.apex + 2) % 3];
      const GaussRule& rs = rules.rule(rule.ns);
      const GaussRule& rt = rules.rule(rule.nt);
      for (int i = 0; i < rule.ns; ++i) {
        const double si = rs.nodes[static_cast<std::size_t>(i)];
        const double wi = rs.weights[static_cast<std::size_t>(i)] * si;
        for (int j = 0; j < rule.nt; ++j) {
          const double tj = rt.nodes[static_cast<std::size_t>(j)];
          const double wgt = wi * rt.weights[static_cast<std::size_t>(j)];
          double x[3];
          for (int d = 0; d < 3; ++d) x[d] = A[d] + si * (B[d] - A[d]) + si * tj * (C[d] - B[d]);
          std::vector<std::complex<double>>* tables[3] = {&px, &py, &pz};
          for (int d = 0; d < 3; ++d) {
            const double cycles = x[d] / period;
            const double angle = 2 * kPi * (cycles - std::nearbyint(cycles));
            const std::complex<double> e(std::cos(angle), -std::sin(angle));
            auto& table = *tables[d];
            table[static_cast<std::size_t>(R)] = 1;
            for (int k = 1; k <= R; ++k) {
              table[static_cast<std::size_t>(R + k)] = table[static_cast<std::size_t>(R + k - 1)] * e;
              table[static_cast<std::size_t>(R - k)] = std::conj(table[static_cast<std::size_t>(R + k)]);
            }
          }
          const double s[3] = {piece.normal.x * wgt, piece.normal.y * wgt, piece.normal.z * wgt};
          for (std::size_t mi = 0; mi < modes.size(); ++mi) {
            const Wavenumber& k = modes[mi];
            const std::complex<double> phase = px[static_cast<std::size_t>(R + k[0])] *
                                               py[static_cast<std::size_t>(R + k[1])] *
                                               pz[static_cast<std::size_t>(R + k[2])];
            acc[3 * mi] += s[0] * phase;
            acc[3 * mi + 1] += s[1] * phase;
            acc[3 * mi + 2] += s[2] * phase;
          }
          ++points;
        }
      }
    }
  }
}

// Worst-case quadrature rule size (points) for a budget: a proxy used by the cost model.
int typical_rule_points(const DuffyRuleChooser& chooser, double span) {
  return chooser.line_points(span) * chooser.ramp_points(span);
}

}  // namespace

SpectrumEngine::SpectrumEngine(SpectrumOptions options)
    : options_(std::move(options)), model_(std::make_shared<QuadratureErrorModel>()) {}

double SpectrumEngine::estimated_exact_seconds(std::size_t triangles, std::size_t coefficients, int threads) {
  const int t = threads > 0 ? threads : std::max(1, tbb::this_task_arena::max_concurrency());
  return static_cast<double>(triangles) * static_cast<double>(coefficients) * kExactNsPerPair * 1e-9 / t;
}

double SpectrumEngine::estimated_frame_seconds(std::size_t triangles, std::size_t pairs_per_triangle, int threads) {
  const int t = threads > 0 ? threads : std::max(1, tbb::this_task_arena::max_concurrency());
  const double n = static_cast<double>(triangles);
  // The construction (blocks, sorted) runs on one thread.
  return 1e-9 * (n * static_cast<double>(pairs_per_triangle) * kFrameNsPerPair / t + n * kFrameBuildNsPerTriangle);
}

double SpectrumEngine::estimated_seconds(const TriangleMesh& mesh, const ModelFrame& frame, int K, int threads) const {
  // The same parameter choices as coefficients(), from size statistics only: mean ℓ1 edge length
  // in cells gives the typical rule and split; spreading, FFT and per-point costs are added.
  const int t = threads > 0 ? threads : std::max(1, tbb::this_task_arena::max_concurrency());
  if (K <= 0 || mesh.triangles.empty()) return 1e-4;
  const int modes = 2 * K + 1;
  const int n = nufft::fine_grid_size(modes, options_.sigma, nufft::kMaxWidth);
  const double scale = n / frame.period();
  double edge = 0;
  const std::size_t stride = std::max<std::size_t>(1, mesh.triangles.size() / 4096);
  std::size_t count = 0;
  for (std::size_t i = 0; i < mesh.triangles.size(); i += stride, ++count) {
    const Triangle& tri = mesh.triangles[i];
    const Vec3 a = mesh.vertices[tri[0]], b = mesh.vertices[tri[1]], c = mesh.vertices[tri[2]];
    const Vec3 e = b - a, f = c - a;
    edge += std::abs(e.x) + std::abs(e.y) + std::abs(e.z) + std::abs(f.x) + std::abs(f.y) + std::abs(f.z);
  }
  edge = edge / (2.0 * static_cast<double>(std::max<std::size_t>(count, 1))) * scale;  // cells
  const double kappa = 2 * kPi * K / n;
  const double split = std::max(1.0, std::ceil(edge / (2 * kMaxPieceRadius)));
  // Assume the 1e-12 budget's typical per-direction eps of ~1e-13.
  const DuffyRuleChooser chooser(*model_, 1e-13 * options_.tolerance / 1e-12);
  const double points = static_cast<double>(mesh.triangles.size()) * split * split *
                        typical_rule_points(chooser, kappa * edge / split);
  const int w = nufft::choose_width(1e-13 * options_.tolerance / 1e-12, static_cast<double>(n) / modes);
  const double cells = std::pow(static_cast<double>(n), 3);
  const double spread = points * (kSpreadNsPerCell * w * w * w + kPointNs);
  const double fft = kFftNsPerCellLog * cells * std::log2(cells);
  return 1e-9 * (spread / t + fft / std::min(t, 2) + 4 * cells);
}

bool SpectrumEngine::prefer_spectrum(const TriangleMesh& mesh, const ModelFrame& frame, int K,
                                     std::size_t coefficients, int threads) const {
  return estimated_seconds(mesh, frame, K, threads) <
         estimated_exact_seconds(mesh.triangles.size(), (coefficients + 1) / 2, threads);
}

Result<CoefficientGrid> SpectrumEngine::coefficients(const TriangleMesh& mesh, const ModelFrame& frame, int K,
                                                     SpectrumStats* stats_out) const {
  return compute(mesh, frame, K, stats_out, 0);
}

Result<CoefficientGrid> SpectrumEngine::compute(const TriangleMesh& mesh, const ModelFrame& frame, int K,
                                                SpectrumStats* stats_out, int depth) const {
  const auto t_start = Clock::now();
  if (K < 0 || K > kMaxBand) {
    return make_error(ErrorCode::kInvalidArgument, "spectrum: K must be in 0.." + std::to_string(kMaxBand));
  }
  if (!(options_.tolerance > 0) || !std::isfinite(options_.tolerance) || !(options_.sigma >= 1.25) ||
      !(options_.sigma <= 4)) {
    return make_error(ErrorCode::kInvalidArgument, "spectrum: tolerance must be > 0, sigma in [1.25, 4]");
  }
  if (mesh.triangles.empty()) return make_error(ErrorCode::kInvalidMesh, "spectrum: mesh has no triangles");
  if (mesh.triangles.size() > std::numeric_limits<std::uint32_t>::max() / 2) {
    return make_error(ErrorCode::kLimit, "spectrum: too many triangles");
  }
  for (const Triangle& t : mesh.triangles) {
    for (std::uint32_t v : t) {
      if (v >= mesh.vertices.size()) return make_error(ErrorCode::kInvalidArgument, "spectrum: vertex index out of range");
    }
  }
  for (const Vec3& v : mesh.vertices) {
    if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z)) {
      return make_error(ErrorCode::kInvalidArgument, "spectrum: non-finite vertex");
    }
  }

  SpectrumStats stats;
  stats.K = K;
  const Vec3 centre = frame.centre();
  const double L = frame.period();
  const std::size_t T = mesh.triangles.size();
  // Volume (the k = 0 coefficient, about the centre: no cancellation from a far origin) and area.
  double volume = 0, vcomp = 0, area = 0;
  for (const Triangle& tri : mesh.triangles) {
    const Vec3 a = mesh.vertices[tri[0]] - centre, b = mesh.vertices[tri[1]] - centre,
               c = mesh.vertices[tri[2]] - centre;
    const double y = det(a, b, c) / 6 - vcomp;
    const double s = volume + y;
    vcomp = (s - volume) - y;
    volume = s;
    area += 0.5 * norm(cross(b - a, c - a));
  }
  // The NUFFT's error bound, ε_w times this: √3·S, each component's strengths summing to <= S.
  // (The sharper ‖(S_x, S_y, S_z)‖, Σ_q|s_{q,c}| per component, was tried: on the axis-aligned
  // unit cube it chose w = 12 instead of 13 and the error rose from 4e−14 to 4.9e−13, half the
  // tolerance, so the error model's constant C, calibrated against √3·S, is not loose enough
  // for it.)
  const double nufft_mass = std::sqrt(3.0) * area;
  stats.volume = volume;
  stats.area = area;
  if (!(std::abs(volume) > 0)) return make_error(ErrorCode::kInvalidMesh, "spectrum: the mesh bounds no volume");
  const double V = std::abs(volume);
  const double tol = options_.tolerance;

  const int N = 2 * K + 1;
  CoefficientGrid out;
  out.K = K;
  out.values.assign(static_cast<std::size_t>(N) * N * N, 0.0);
  const double inv_l3 = 1.0 / (L * L * L);
  const double c0 = volume * inv_l3;

  tbb::task_arena arena(options_.threads > 0 ? options_.threads : tbb::task_arena::automatic);
  Result<bool> status = true;
  arena.execute([&] {
    const int threads = std::max(1, tbb::this_task_arena::max_concurrency());
    stats.threads = threads;
    if (K == 0) return;
    // ---- Parameters. n is fixed by σ (and a floor of 2·kMaxWidth cells), so the quadrature,
    // which depends on n only through the cell size, can be planned before the width is chosen.
    const int n = nufft::fine_grid_size(N, options_.sigma, nufft::kMaxWidth);
    const double sigma = static_cast<double>(n) / N;
    const double scale = n / L;
    const double kappa = 2 * kPi * K / n;
    // Quadrature: |ΔG| <= ε_q·S must give |ΔF| <= share·tol·V at the largest |k| (>= K) where
    // the error concentrates (it grows like |k|^{2n}, the allowance only like |k|).
    // Bins of >= 2R + 16 + 1 cells: a piece's footprint reaches R + 16 cells at most past its bin
    // (its points within R, kernel rows of <= 16 cells), so bins two apart never share a cell
    // and the 8 parity classes can be spread in parallel without locks.
    int nb = n / static_cast<int>(2 * kMaxPieceRadius + nufft::kPad + 1);
    nb -= nb % 2;
    if (nb < 2) nb = 1;
    const std::size_t bins = static_cast<std::size_t>(nb) * nb * nb;
    // The quadrature plan (passes 0 and 1), for a share of the tolerance; redone once below
    // when the NUFFT and the low band leave part of their shares unused.
    double quad_share = kQuadratureShare;
    std::optional<DuffyRuleChooser> chooser_store;
    std::vector<std::uint16_t> split;
    std::vector<std::uint64_t> offset;
    std::size_t pieces = 0, M = 0;
    std::vector<std::size_t> bin_start;
    std::vector<PieceRef> refs;
    std::vector<std::uint32_t> piece_points;
    SpreadJob job;
    auto plan = [&](double share) {
    const double eps_quad = share * tol * V * 2 * kPi * K / (L * area);
    chooser_store.emplace(*model_, 0.5 * eps_quad);
    const DuffyRuleChooser& chooser = *chooser_store;
    const double cap = 0.9 * std::min(chooser.max_line_span(), chooser.max_ramp_span());

    // ---- Pass 0: split per triangle.
    split.assign(T, 0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, T, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      SpreadJob geometry;
      geometry.mesh = &mesh;
      geometry.centre = centre;
      geometry.scale = scale;
      for (std::size_t t = r.begin(); t != r.end(); ++t) {
        double q[3][3];
        Vec3 normal;
        triangle_cells(geometry, static_cast<std::uint32_t>(t), q, normal);
        double radius = 0, longest = 0;
        for (int d = 0; d < 3; ++d) {
          const double g = (q[0][d] + q[1][d] + q[2][d]) / 3;
          for (int v = 0; v < 3; ++v) radius = std::max(radius, std::abs(q[v][d] - g));
        }
        longest = kappa * std::max({l1(q[0], q[1]), l1(q[1], q[2]), l1(q[2], q[0])});
        const double m = std::max({1.0, std::ceil(radius / kMaxPieceRadius), std::ceil(longest / cap)});
        split[t] = static_cast<std::uint16_t>(std::min(m, 255.0));
      }
    });
    offset.assign(T + 1, 0);
    for (std::size_t t = 0; t < T; ++t) offset[t + 1] = offset[t] + std::uint64_t{split[t]} * split[t];
    pieces = static_cast<std::size_t>(offset[T]);
    stats.pieces = pieces;
    if (pieces > std::numeric_limits<std::uint32_t>::max()) {
      status = make_error(ErrorCode::kLimit, "spectrum: too many triangle pieces");
      return false;
    }

    // ---- Pass 1: bin (by centroid cell) and point count of every piece.
    // Bins of >= 2R + 16 + 1 cells: a piece's footprint reaches R + 16 cells at most past its bin
    // (its points within R, kernel rows of <= 16 cells), so bins two apart never share a cell
    // and the 8 parity classes can be spread in parallel without locks.
    std::vector<std::uint32_t> bin_of(pieces), cell_of(pieces);
    std::vector<std::uint16_t> points_of(pieces);
    const int cells_per_axis = static_cast<int>(std::ceil(n / kBatchSpan));
    job = SpreadJob{};
    job.mesh = &mesh;
    job.split = split.data();
    job.centre = centre;
    job.scale = scale;
    job.n = n;
    job.kappa = kappa;
    job.chooser = &chooser;
    job.rules = &model_->rules();
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, T, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      Piece piece;
      for (std::size_t t = r.begin(); t != r.end(); ++t) {
        double q[3][3];
        Vec3 normal;
        triangle_cells(job, static_cast<std::uint32_t>(t), q, normal);
        const int m = split[t];
        for (std::uint32_t sub = 0; sub < static_cast<std::uint32_t>(m * m); ++sub) {
          make_piece(q, normal, m, sub, n, piece);
          const std::size_t idx = static_cast<std::size_t>(offset[t]) + sub;
          std::size_t b = 0;
          for (int d = 2; d >= 0; --d) {
            const int bd = std::min(nb - 1, static_cast<int>(piece.centroid[d] * nb / n));
            b = b * static_cast<std::size_t>(nb) + static_cast<std::size_t>(bd);
          }
          bin_of[idx] = static_cast<std::uint32_t>(b);
          std::uint32_t c = 0;
          for (int d = 2; d >= 0; --d) {
            const int cd = std::min(cells_per_axis - 1, static_cast<int>(piece.centroid[d] / kBatchSpan));
            c = c * static_cast<std::uint32_t>(cells_per_axis) + static_cast<std::uint32_t>(cd);
          }
          cell_of[idx] = c;
          if (piece.normal == Vec3{}) {
            points_of[idx] = 0;
          } else {
            const RuleChoice rule = choose_rule(piece.p, kappa, chooser);
            points_of[idx] = static_cast<std::uint16_t>(rule.ns * rule.nt);
          }
        }
      }
    });
    M = 0;
    for (std::uint16_t p : points_of) M += p;
    stats.points = M;
    // Counting sort of the pieces by bin (stable: mesh order inside a bin).
    bin_start.assign(bins + 1, 0);
    for (std::uint32_t b : bin_of) ++bin_start[b + 1];
    for (std::size_t b = 0; b < bins; ++b) bin_start[b + 1] += bin_start[b];
    refs.assign(pieces, PieceRef{});
    piece_points.assign(pieces, 0);
    {
      std::vector<std::uint32_t> slot_cell(pieces);
      std::vector<std::size_t> cursor(bin_start.begin(), bin_start.end() - 1);
      for (std::size_t t = 0; t < T; ++t) {
        for (std::uint64_t i = offset[t]; i < offset[t + 1]; ++i) {
          const std::size_t slot = cursor[bin_of[i]]++;
          refs[slot] = {static_cast<std::uint32_t>(t), static_cast<std::uint32_t>(i - offset[t])};
          piece_points[slot] = points_of[i];
          slot_cell[slot] = cell_of[i];
        }
      }
      // Inside a bin, pieces in order of their batch-sized cell (stable, so deterministic): the
      // spreader batches consecutive pieces within kBatchSpan cells, and in mesh order those
      // batches averaged 70 points; sorted, they fill up (docs/spectrum-engine.md §4).
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, bins, 8), [&](const tbb::blocked_range<std::size_t>& r) {
        std::vector<std::size_t> order;
        std::vector<PieceRef> refs_tmp;
        std::vector<std::uint32_t> points_tmp;
        for (std::size_t b = r.begin(); b != r.end(); ++b) {
          const std::size_t lo = bin_start[b], hi = bin_start[b + 1];
          if (hi - lo < 2) continue;
          order.resize(hi - lo);
          for (std::size_t i = 0; i < order.size(); ++i) order[i] = lo + i;
          std::stable_sort(order.begin(), order.end(),
                           [&](std::size_t x, std::size_t y) { return slot_cell[x] < slot_cell[y]; });
          refs_tmp.resize(order.size());
          points_tmp.resize(order.size());
          for (std::size_t i = 0; i < order.size(); ++i) {
            refs_tmp[i] = refs[order[i]];
            points_tmp[i] = piece_points[order[i]];
          }
          std::copy(refs_tmp.begin(), refs_tmp.end(), refs.begin() + static_cast<std::ptrdiff_t>(lo));
          std::copy(points_tmp.begin(), points_tmp.end(), piece_points.begin() + static_cast<std::ptrdiff_t>(lo));
        }
      });
    }
    return true;
    };
    if (!plan(quad_share)) return;

    // ---- Width and low band: minimise modelled cost. The NUFFT error |ΔG| <= √3·ε_w·S becomes
    // |ΔF| <= √3·ε_w·S·L/(2π|k|): modes with |k| < k_req = √3·ε_w·S·L/(2π·share·tol·V) go to
    // the low band (share = kNufftShare).
    auto low_radius = [&](int w) {
      return nufft::predicted_error(w, sigma) * nufft_mass * L / (2 * kPi * kNufftShare * tol * V);
    };
    auto low_modes = [&](double radius) {
      return radius <= 1 ? 0.0 : 2.0 / 3.0 * kPi * radius * radius * radius;
    };
    // The low band's cost, three ways: direct sums over a coarse rule (~3 points per triangle),
    // the exact engine, or (top level only) a second, small NUFFT of a rule for K' = ⌈r⌉ with
    // w = 16, i.e. this function on K'. Its points are estimated from a sample of triangles.
    auto band_points = [&](int band) {
      const double eps_band = kQuadratureShare * tol * V * 2 * kPi * band / (L * area);
      const DuffyRuleChooser band_chooser(*model_, 0.5 * eps_band);
      const double kappa_band = 2 * kPi * band / L;
      const double band_cap = 0.9 * std::min(band_chooser.max_line_span(), band_chooser.max_ramp_span());
      const std::size_t step = std::max<std::size_t>(1, T / 2000);
      double points = 0, samples = 0;
      for (std::size_t t = 0; t < T; t += step, samples += 1) {
        const Triangle& tri = mesh.triangles[t];
        double q[3][3];
        for (int j = 0; j < 3; ++j) {
          const Vec3 v = mesh.vertices[tri[static_cast<std::size_t>(j)]] - centre;
          q[j][0] = v.x, q[j][1] = v.y, q[j][2] = v.z;
        }
        const double longest = kappa_band * std::max({l1(q[0], q[1]), l1(q[1], q[2]), l1(q[2], q[0])});
        const double m = std::max(1.0, std::ceil(longest / band_cap));
        const RuleChoice rule = choose_rule(q, kappa_band / m, band_chooser);
        points += m * m * rule.ns * rule.nt;
      }
      return points / std::max(samples, 1.0) * static_cast<double>(T);
    };
    enum class LowMethod { kNone, kDirect, kExact, kNufft };
    auto low_cost = [&](double r, LowMethod* method) {
      const double modes = low_modes(r);
      if (modes == 0) {
        if (method) *method = LowMethod::kNone;
        return 0.0;
      }
      const int band = static_cast<int>(std::ceil(r));
      const double points = band_points(band);
      double best = points * (modes * kLowNsPerPointMode + kPointNs);
      LowMethod m = LowMethod::kDirect;
      const double exact = static_cast<double>(T) * modes * kExactNsPerPair;
      if (exact < best) best = exact, m = LowMethod::kExact;
      if (depth == 0 && band >= 3 && band < K) {
        const int nb_cells = nufft::fine_grid_size(2 * band + 1, options_.sigma, nufft::kMaxWidth);
        const double cells = std::pow(static_cast<double>(nb_cells), 3);
        const double nufft_cost = points * (kSpreadNsPerCell * 4096 + kPointNs) +
                                  kFftNsPerCellLog * cells * std::log2(cells) + 4 * cells;
        if (nufft_cost < best) best = nufft_cost, m = LowMethod::kNufft;
      }
      if (method) *method = m;
      return best;
    };
    int width = nufft::kMaxWidth;
    double best_cost = std::numeric_limits<double>::infinity();
    for (int w : kSpreadWidths) {
      const double r = low_radius(w);
      if (r > 0.5 * K + 1) continue;  // the low band would be a large part of the spectrum
      const double cost = static_cast<double>(M) * kSpreadNsPerCell * w * w * w + low_cost(r, nullptr);
      if (cost < best_cost) {
        best_cost = cost;
        width = w;
      }
    }
    const double k_req = low_radius(width);
    LowMethod low_method = LowMethod::kNone;
    (void)low_cost(k_req, &low_method);
    // The modes the NUFFT serves carry its error (largest at the smallest |k| it serves,
    // max(1, k_req)) plus the main rule's; the low band's modes have their own rule and method.
    // Whatever the chosen width leaves unused goes to the quadrature (5 % kept back): replan.
    const double nufft_share = nufft::predicted_error(width, sigma) * nufft_mass * L /
                               (2 * kPi * std::max(1.0, k_req) * V * tol);
    const double spare = 1.0 - nufft_share - 0.05;
    if (spare > 1.5 * quad_share) {
      quad_share = spare;
      if (!plan(quad_share)) return;
    }
    stats.quadrature_share = quad_share;
    stats.width = width;
    stats.sigma = sigma;
    stats.fine_grid = n;
    stats.low_band_radius = k_req;
    const nufft::EsKernel kernel(width, nufft::es_beta(width, sigma));
    job.kernel = &kernel;
    job.width = width;

    // ---- Grids.
    const std::size_t grid_bytes = 3 * static_cast<std::size_t>(n) * n * (static_cast<std::size_t>(n) + nufft::kPad) *
                                   sizeof(double);
    bool private_grids = threads > 1 && (nb < 4 || (static_cast<std::size_t>(threads) - 1) * grid_bytes <= kPrivateGridBudget);
    int grid_count = private_grids ? threads : 1;
    if (static_cast<std::size_t>(grid_count) * grid_bytes > options_.max_memory_bytes) {
      private_grids = false;
      grid_count = 1;
    }
    if (grid_bytes > options_.max_memory_bytes) {
      status = make_error(ErrorCode::kLimit, "spectrum: the fine grid needs " + std::to_string(grid_bytes >> 20) +
                                                 " MiB, over max_memory_bytes");
      return;
    }
    stats.private_grids = private_grids;
    stats.grid_bytes = static_cast<std::size_t>(grid_count) * grid_bytes;
    std::vector<nufft::FineGrid> grids;
    for (int g = 0; g < grid_count; ++g) {
      auto grid = nufft::FineGrid::create(n, options_.keep_fine_grids);
      if (!grid) {
        status = grid.error();
        return;
      }
      grids.push_back(std::move(grid.value()));
    }
    job.component_stride = grids[0].component_stride();
    job.plane_stride = grids[0].plane_stride();
    job.row_stride = grids[0].row_stride();
    const nufft::FftOptions fft{options_.fft_effort, threads, options_.fftw_wisdom_file, K};
    stats.seconds_setup = since(t_start);
    auto t0 = Clock::now();
    if (auto p = grids[0].prepare(fft); !p) {
      status = p.error();
      return;
    }
    stats.seconds_plan = since(t0);

    // ---- Spread.
    t0 = Clock::now();
    for (auto& g : grids) g.zero();
    const SpreadFn spread = spread_function();
    if (private_grids) {
      // Contiguous chunks of the bin-sorted pieces with equal point counts, chunk i into grid i.
      std::vector<std::size_t> cut(static_cast<std::size_t>(grid_count) + 1, pieces);
      cut[0] = 0;
      {
        std::size_t acc = 0, next = 1;
        for (std::size_t i = 0; i < pieces && next < static_cast<std::size_t>(grid_count); ++i) {
          acc += piece_points[i];
          if (acc * static_cast<std::size_t>(grid_count) >= M * next) cut[next++] = i + 1;
        }
      }
      tbb::parallel_for(0, grid_count, [&](int g) {
        const std::size_t a = cut[static_cast<std::size_t>(g)], b = cut[static_cast<std::size_t>(g) + 1];
        spread(job, std::span<const PieceRef>(refs.data() + a, b - a), grids[static_cast<std::size_t>(g)].data());
      });
      // Sum the grids into the first, plane by plane in parallel.
      const std::size_t total = 3 * grids[0].component_stride();
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, total, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
        double* dst = grids[0].data();
        for (std::size_t g = 1; g < grids.size(); ++g) {
          const double* src = grids[g].data();
          for (std::size_t i = r.begin(); i != r.end(); ++i) dst[i] += src[i];
        }
      });
      grids.erase(grids.begin() + 1, grids.end());
    } else {
      for (int color = 0; color < 8; ++color) {
        std::vector<std::size_t> mine;
        for (std::size_t b = 0; b < bins; ++b) {
          const std::size_t bx = b % nb, by = (b / nb) % nb, bz = b / (static_cast<std::size_t>(nb) * nb);
          const int c = static_cast<int>((bx & 1) | ((by & 1) << 1) | ((bz & 1) << 2));
          if (nb == 1 ? color == 0 : c == color) {
            if (bin_start[b + 1] > bin_start[b]) mine.push_back(b);
          }
        }
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mine.size(), 1), [&](const tbb::blocked_range<std::size_t>& r) {
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            const std::size_t b = mine[i];
            spread(job, std::span<const PieceRef>(refs.data() + bin_start[b], bin_start[b + 1] - bin_start[b]),
                   grids[0].data());
          }
        });
      }
    }
    grids[0].fold_x_overrun();
    stats.seconds_spread = since(t0);
    refs = {};
    piece_points = {};

    t0 = Clock::now();
    if (auto f = grids[0].forward(fft); !f) {
      status = f.error();
      return;
    }
    stats.seconds_fft = since(t0);

    // ---- Low band.
    t0 = Clock::now();
    LowBand low;
    const int low_box = std::min(K, static_cast<int>(std::ceil(k_req)));
    low.radius_box = low_box;
    const double k_req2 = k_req * k_req;
    for (int kx = 0; kx <= low_box; ++kx)
      for (int ky = -low_box; ky <= low_box; ++ky)
        for (int kz = -low_box; kz <= low_box; ++kz) {
          if (!canonical(kx, ky, kz)) continue;
          if (static_cast<double>(norm2(kx, ky, kz)) < k_req2) low.modes.push_back({kx, ky, kz});
        }
    stats.low_band_modes = low.modes.size();
    if (!low.modes.empty()) {
      // Quadrature for the low band: spans and allowance at the band's corner, where the error,
      // growing like |k|^{2n} against an allowance growing like |k|, is largest.
      const double eps_low = kLowShare * tol * V * 2 * kPi * low_box / (L * area);
      const DuffyRuleChooser low_chooser(*model_, 0.5 * eps_low);
      if (low_method == LowMethod::kNufft) {
        // The band |k|∞ <= ⌈k_req⌉ by this engine on a small grid (its own low band, if any, by
        // direct sums): every value meets the tolerance, and it uses a rule for ⌈k_req⌉, not K.
        SpectrumStats inner;
        auto band = compute(mesh, frame, low_box, &inner, depth + 1);
        if (!band) {
          status = band.error();
          return;
        }
        low.c.resize(low.modes.size());
        for (std::size_t mi = 0; mi < low.modes.size(); ++mi) low.c[mi] = band->at(low.modes[mi]);
        stats.low_band_nufft = true;
        stats.low_band_points = inner.points;
      } else if (low_method == LowMethod::kExact) {
        stats.low_band_exact = true;
        std::vector<std::uint32_t> all(T);
        std::iota(all.begin(), all.end(), 0u);
        const ExactTransform transform(mesh, all, centre);
        low.c = fourier_coefficients(transform, frame, low.modes, {.threads = threads});
      } else {
        const std::size_t chunks = static_cast<std::size_t>(threads) * 4;
        std::vector<std::vector<std::complex<double>>> acc(chunks);
        std::vector<std::size_t> points(chunks, 0);
        tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t c) {
          acc[c].assign(3 * low.modes.size(), 0.0);
          low_band_chunk(mesh, centre, L, low_chooser, model_->rules(), low_box, low.modes, T * c / chunks,
                         T * (c + 1) / chunks, acc[c], points[c]);
        });
        low.c.assign(low.modes.size(), 0.0);
        for (std::size_t mi = 0; mi < low.modes.size(); ++mi) {
          std::complex<double> g[3] = {0, 0, 0};
          for (std::size_t c = 0; c < chunks; ++c)
            for (int d = 0; d < 3; ++d) g[d] += acc[c][3 * mi + static_cast<std::size_t>(d)];
          const Wavenumber& k = low.modes[mi];
          const double k2 = static_cast<double>(norm2(k[0], k[1], k[2]));
          // c_k = i (k·G) / (2π|k|² L²).
          const std::complex<double> dotkg = static_cast<double>(k[0]) * g[0] + static_cast<double>(k[1]) * g[1] +
                                             static_cast<double>(k[2]) * g[2];
          low.c[mi] = std::complex<double>(0, 1) * dotkg / (2 * kPi * k2 * L * L);
        }
        for (std::size_t p : points) stats.low_band_points += p;
      }
    }
    stats.seconds_low = since(t0);

    // ---- Assemble.
    t0 = Clock::now();
    const std::vector<double> p = kernel.fourier_factors(n, K);
    const nufft::FineGrid& grid = grids[0];
    const int lb = low_box;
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
            const double d = 1.0 / (p[static_cast<std::size_t>(std::abs(kx))] * p[static_cast<std::size_t>(std::abs(ky))] *
                                    p[static_cast<std::size_t>(std::abs(kz))]);
            const std::complex<double> dotkg = static_cast<double>(kx) * grid.mode(0, kx, ky, kz) +
                                               static_cast<double>(ky) * grid.mode(1, kx, ky, kz) +
                                               static_cast<double>(kz) * grid.mode(2, kx, ky, kz);
            value = std::complex<double>(0, 1) * dotkg * (d / (2 * kPi * static_cast<double>(k2) * L * L));
          }
          out.values[out.index({kx, ky, kz})] = value;
        }
      }
    });
    stats.seconds_assemble = since(t0);
    // Model bound on max |ΔF|/V: the quadrature and low-band shares are met by construction;
    // the NUFFT's is at the smallest |k| it serves.
    const double nufft_bound = nufft::predicted_error(width, sigma) * nufft_mass * L /
                               (2 * kPi * std::max(1.0, k_req) * V);
    stats.predicted_error = std::max(quad_share * tol + nufft_bound, low.modes.empty() ? 0.0 : kLowShare * tol);
  });
  if (!status) return status.error();
  if (K == 0) out.values[0] = c0;
  stats.seconds_total = since(t_start);
  if (stats_out) *stats_out = stats;
  return out;
}

}  // namespace chihat
