// The NUFFT spreader of SpectrumEngine: every Duffy node of every piece adds its strength times
// the ES kernel to the w³ cells around it, in batches of neighbouring pieces (below).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "spread_pieces.hpp"

namespace chihat::spectrum_detail {
namespace {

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
    for_each_duffy_node(piece, rule, *job.rules, [&](const double (&x)[3], double wgt) {
      for (int d = 0; d < 3; ++d) batch.u.push_back(x[d]);
      batch.s.push_back(piece.normal.x * wgt);
      batch.s.push_back(piece.normal.y * wgt);
      batch.s.push_back(piece.normal.z * wgt);
    });
    batch.count += rule.ns * rule.nt;
  }
  flush_batch<W, VB>(job, grid, batch);
}

}  // namespace

#define CHIHAT_SPREAD_CASES(CALL)                                                                  \
  switch (job.width) {                                                                             \
    case 4: CALL(4); break;   case 6: CALL(6); break;   case 8: CALL(8); break;                   \
    case 9: CALL(9); break;   case 10: CALL(10); break; case 11: CALL(11); break;                 \
    case 12: CALL(12); break; case 13: CALL(13); break;                                           \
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

}  // namespace chihat::spectrum_detail
