// The exact frame engine's kernels (included by exact_frame_engine.cpp once per instruction set,
// inside a `#pragma GCC target` region and a namespace of its own; see there). Relies on vd,
// kLanes, the switch points and coefficient tables, detail::TriangleBlock and FrequencyGroup
// declared by the includer, and on CHIHAT_KERNEL_LANES: the doubles in one native vector (8 for
// AVX-512, 4 for AVX2, 2 for SSE2). Vectors wider than the ISA's get their comparisons
// scalarised by GCC, so the arithmetic is written on native vectors, kSub per 8-triangle block.

constexpr int kNative = CHIHAT_KERNEL_LANES;
constexpr int kSub = kLanes / kNative;
using nvd = double __attribute__((vector_size(kNative * sizeof(double))));
using nvl = long __attribute__((vector_size(kNative * sizeof(long))));

// A broadcast (from memory where v is a load; `nvd{} + v` is an addition, since 0 + -0 = +0).
__attribute__((always_inline)) inline nvd splat(double v) { return nvd{} + v; }
__attribute__((always_inline)) inline nvd vabs(nvd a) { return (nvd)((nvl)a & 0x7fffffffffffffff); }
// min/max as single instructions: written as `a < b ? a : b`, GCC 12 turns max(0, x) into a
// compare and a masked move.
__attribute__((always_inline)) inline nvd vmin(nvd a, nvd b) {
#if defined(CHIHAT_KERNEL_AVX512)
  return (nvd)_mm512_maskz_min_pd(0xff, (__m512d)a, (__m512d)b);  // maskz: the plain form trips -Wmaybe-uninitialized
#elif CHIHAT_KERNEL_LANES == 4
  return (nvd)_mm256_min_pd((__m256d)a, (__m256d)b);
#else
  return a < b ? a : b;
#endif
}
__attribute__((always_inline)) inline nvd vmax(nvd a, nvd b) {
#if defined(CHIHAT_KERNEL_AVX512)
  return (nvd)_mm512_maskz_max_pd(0xff, (__m512d)a, (__m512d)b);
#elif CHIHAT_KERNEL_LANES == 4
  return (nvd)_mm256_max_pd((__m256d)a, (__m256d)b);
#else
  return a > b ? a : b;
#endif
}
// x, or ±t (x's sign) where |x| < t: one vrangepd (AVX-512DQ), else max, and, or.
__attribute__((always_inline)) inline nvd magnitude_at_least(nvd x, double t) {
#if defined(CHIHAT_KERNEL_AVX512)
  return (nvd)_mm512_maskz_range_pd(0xff, (__m512d)x, (__m512d)splat(t), 0x3);  // |max|, sign of x
#else
  return (nvd)((nvl)vmax(vabs(x), splat(t)) | ((nvl)x & static_cast<long>(0x8000000000000000UL)));
#endif
}
// Whether every lane is <= t, or > t: one compare into a mask register where the ISA has them
// (GCC 12 turns a vector comparison into a vector of all-ones, then back into a mask; the plain
// loop, into a chain of scalar compares).
template <int kPredicate>
__attribute__((always_inline)) inline bool all_compare(nvd a, double t) {
#if defined(CHIHAT_KERNEL_AVX512)
  return _mm512_cmp_pd_mask((__m512d)a, (__m512d)splat(t), kPredicate) == 0xff;
#elif CHIHAT_KERNEL_LANES == 4
  return _mm256_movemask_pd(_mm256_cmp_pd((__m256d)a, (__m256d)splat(t), kPredicate)) == 0xf;
#elif CHIHAT_KERNEL_LANES == 2 && defined(__SSE2__)
  const __m128d m = kPredicate == _CMP_LE_OQ ? _mm_cmple_pd((__m128d)a, (__m128d)splat(t))
                                             : _mm_cmpgt_pd((__m128d)a, (__m128d)splat(t));
  return _mm_movemask_pd(m) == 0x3;
#else
  bool all = true;
  for (int l = 0; l < kNative; ++l) all &= kPredicate == _CMP_LE_OQ ? a[l] <= t : a[l] > t;
  return all;
#endif
}
__attribute__((always_inline)) inline bool all_at_most(nvd a, double t) { return all_compare<_CMP_LE_OQ>(a, t); }
__attribute__((always_inline)) inline bool all_above(nvd a, double t) { return all_compare<_CMP_GT_OQ>(a, t); }

// 1/x. A division (vdivpd: 1-3 uops on the vector ports; the divider's 16-cycle throughput is
// far below one per block) measured the same as a 14-bit estimate with two Newton steps, and is
// correctly rounded.
__attribute__((always_inline)) inline nvd reciprocal(nvd x) { return 1.0 / x; }

// exp(-ix) = cos x - i sin x for |x| < 2^20, within ~1 ulp, in ~22 vector instructions (AVX-512)
// or ~30: written here rather than called per lane from libm because it is 8 lanes at once.
// x = n·h + r with h = π/8 (AVX-512) or π/2, split into 33 exact bits and a tail (n·hi is exact, so
// r carries no cancellation error), |r| <= h/2; sin r = r + r³ S(r²) and cos r = 1 - r²/2 + r⁴ C(r²)
// with Chebyshev fits on [0, (h/2)²] made for this code (mpmath.chebyfit, 40 digits;
// scripts/exact_kernel_fits.py), whose error is below 1e-17 absolute: S and C of degree 3 for
// h = π/8, 5 for π/2. Then exp(-ix) = exp(-inh)·exp(-ir): for h = π/8 from a 16-entry table
// (two vpermi2pd, where the quadrant form takes two blends, two shifts, two sign flips and a test),
// for π/2 by swapping and negating cos r and sin r.
struct Phase {
  nvd re, im;
};
constexpr double kRound = 0x1.8p52;  // adding it rounds to an integer held in the low bits
#if defined(CHIHAT_KERNEL_AVX512)
// cos(nπ/8), -sin(nπ/8) and cos(nπ/8) - 1 for n = 0..15 (correctly rounded; mpmath).
struct alignas(64) EighthTurns {
  double cos[16], minus_sin[16], cos_minus_1[16];
};
constexpr EighthTurns kEighthTurns = {
    {0x1p+0, 0x1.d906bcf328d46p-1, 0x1.6a09e667f3bcdp-1, 0x1.87de2a6aea963p-2, 0.0, -0x1.87de2a6aea963p-2,
     -0x1.6a09e667f3bcdp-1, -0x1.d906bcf328d46p-1, -0x1p+0, -0x1.d906bcf328d46p-1, -0x1.6a09e667f3bcdp-1,
     -0x1.87de2a6aea963p-2, 0.0, 0x1.87de2a6aea963p-2, 0x1.6a09e667f3bcdp-1, 0x1.d906bcf328d46p-1},
    {0.0, -0x1.87de2a6aea963p-2, -0x1.6a09e667f3bcdp-1, -0x1.d906bcf328d46p-1, -0x1p+0, -0x1.d906bcf328d46p-1,
     -0x1.6a09e667f3bcdp-1, -0x1.87de2a6aea963p-2, 0.0, 0x1.87de2a6aea963p-2, 0x1.6a09e667f3bcdp-1,
     0x1.d906bcf328d46p-1, 0x1p+0, 0x1.d906bcf328d46p-1, 0x1.6a09e667f3bcdp-1, 0x1.87de2a6aea963p-2},
    {0.0, -0x1.37ca1866b95cfp-4, -0x1.2bec333018867p-2, -0x1.3c10eaca8ab4fp-1, -0x1p+0, -0x1.61f78a9abaa59p+0,
     -0x1.b504f333f9de6p+0, -0x1.ec835e79946a3p+0, -0x1p+1, -0x1.ec835e79946a3p+0, -0x1.b504f333f9de6p+0,
     -0x1.61f78a9abaa59p+0, -0x1p+0, -0x1.3c10eaca8ab4fp-1, -0x1.2bec333018867p-2, -0x1.37ca1866b95cfp-4}};
// table[n mod 16] per lane: vpermi2pd reads the index's low 4 bits, so n needs no masking.
__attribute__((always_inline)) inline nvd eighth_turn(const double (&table)[16], nvl n) {
  return (nvd)_mm512_permutex2var_pd(_mm512_load_pd(table), (__m512i)n, _mm512_load_pd(table + 8));
}
#endif
// kMinusOne: the real part less one, exact to rounding also where it is tiny (n = 0, where
// cos r - 1 = -r²/2 + r⁴ C(r²) is summed without the 1), so that (exp(-ix) - 1)/x keeps its digits
// for small x.
template <bool kMinusOne>
__attribute__((always_inline)) inline Phase exp_minus_i(nvd x) {
#if defined(CHIHAT_KERNEL_AVX512)
  constexpr double kEightOverPi = 0x1.45f306dc9c883p+1;
  constexpr double kEighthPiHi = 0x1.921fb544p-2;  // first 33 bits of π/8
  constexpr double kEighthPiLo = 0x1.0b4611a626331p-36;
  const nvd t = x * kEightOverPi + kRound;
  const nvd n = t - kRound;
  const nvl eighth = (nvl)t;  // n mod 2^51 in the low mantissa bits
  const nvd r = (x - n * kEighthPiHi) - n * kEighthPiLo;
  const nvd z = r * r;
  constexpr double s0 = -0x1.5555555555546p-3, s1 = 0x1.11111110de911p-7, s2 = -0x1.a019fb3ad7c7dp-13,
                   s3 = 0x1.719bdf37204f0p-19;
  constexpr double c0 = 0x1.5555555555550p-5, c1 = -0x1.6c16c16bf5162p-10, c2 = 0x1.a019fd5c86c35p-16,
                   c3 = -0x1.27b8be2bedb29p-22;
  const nvd sin_r = r + (r * z) * (s0 + z * (s1 + z * (s2 + z * s3)));
  const nvd cos_r_minus_1 = (z * z) * (c0 + z * (c1 + z * (c2 + z * c3))) - 0.5 * z;
  // (c + i·ms)(cos r - i sin r) with c = cos nh, ms = -sin nh, cos r = 1 + (cos r - 1).
  const nvd c = eighth_turn(kEighthTurns.cos, eighth), ms = eighth_turn(kEighthTurns.minus_sin, eighth);
  const nvd im = (ms + ms * cos_r_minus_1) - c * sin_r;
  if constexpr (kMinusOne) {
    const nvd c_minus_1 = eighth_turn(kEighthTurns.cos_minus_1, eighth);
    return {(c_minus_1 + c * cos_r_minus_1) + ms * sin_r, im};
  } else {
    return {(c + c * cos_r_minus_1) + ms * sin_r, im};
  }
#else
  constexpr double kTwoOverPi = 0.63661977236758134308;
  constexpr double kHalfPiHi = 0x1.921fb544p0;  // first 33 bits of π/2
  constexpr double kHalfPiLo = 0x1.0b4611a626331p-34;
  const nvd t = x * kTwoOverPi + kRound;
  const nvd n = t - kRound;
  const nvl quadrant = (nvl)t;  // n mod 2^51 in the low mantissa bits
  const nvd r = (x - n * kHalfPiHi) - n * kHalfPiLo;
  const nvd z = r * r;
  constexpr double s0 = -0x1.5555555555555p-3, s1 = 0x1.1111111110bb2p-7, s2 = -0x1.a01a019e83816p-13,
                   s3 = 0x1.71de379654304p-19, s4 = -0x1.ae600aca92c64p-26, s5 = 0x1.5e0b05bff20f2p-33;
  constexpr double c0 = 0x1.5555555555555p-5, c1 = -0x1.6c16c16c16967p-10, c2 = 0x1.a01a019f4e9b4p-16,
                   c3 = -0x1.27e4fa17bf139p-22, c4 = 0x1.1eeb68cd22f56p-29, c5 = -0x1.907d8f29fe831p-37;
  const nvd sin_r = r + (r * z) * (s0 + z * (s1 + z * (s2 + z * (s3 + z * (s4 + z * s5)))));
  const nvd cos_r_minus_1 = (z * z) * (c0 + z * (c1 + z * (c2 + z * (c3 + z * (c4 + z * c5))))) - 0.5 * z;
  const nvd cos_r = 1.0 + cos_r_minus_1;
  const auto odd = (quadrant & 1) != 0;
  const nvd c = odd ? sin_r : cos_r;
  const nvd s = odd ? cos_r : sin_r;
  // cos(r + nπ/2) is negative in quadrants 1 and 2 (bit 0 xor bit 1 of n), -sin(r + nπ/2) in 0 and
  // 1 (bit 1 clear): flip sign bits, shifted into place (GCC fuses these into vpternlogq).
  const nvl sign = nvl{} + static_cast<long>(0x8000000000000000UL);
  const nvl bit1 = quadrant << 62, bit0 = quadrant << 63;
  const nvd re = (nvd)((nvl)c ^ ((bit1 ^ bit0) & sign));
  const nvd im = (nvd)((nvl)s ^ (~bit1 & sign));
  if constexpr (kMinusOne) {
    return {(quadrant & 3) == 0 ? cos_r_minus_1 : re - 1.0, im};
  } else {
    return {re, im};
  }
#endif
}

// Pack<N>: N native vectors handled as one value, every operation N independent instructions
// (a block is kSub of them; two series blocks at a time gave the out-of-order core two Clenshaw
// chains to interleave: armadillo-86k band 32 4.8 -> 4.4 ns/pair).
template <int N>
struct Pack {
  nvd v[N];
};
template <int N>
struct Mask {
  nvl v[N];
};
#define CHIHAT_PACK_BINARY(OP)                                                          \
  template <int N>                                                                      \
  __attribute__((always_inline)) inline Pack<N> operator OP(Pack<N> a, Pack<N> b) {     \
    for (int j = 0; j < N; ++j) a.v[j] = a.v[j] OP b.v[j];                              \
    return a;                                                                           \
  }                                                                                     \
  template <int N>                                                                      \
  __attribute__((always_inline)) inline Pack<N> operator OP(Pack<N> a, double b) {      \
    for (int j = 0; j < N; ++j) a.v[j] = a.v[j] OP b;                                   \
    return a;                                                                           \
  }                                                                                     \
  template <int N>                                                                      \
  __attribute__((always_inline)) inline Pack<N> operator OP(double a, Pack<N> b) {      \
    for (int j = 0; j < N; ++j) b.v[j] = a OP b.v[j];                                   \
    return b;                                                                           \
  }
CHIHAT_PACK_BINARY(+)
CHIHAT_PACK_BINARY(-)
CHIHAT_PACK_BINARY(*)
#undef CHIHAT_PACK_BINARY
#define CHIHAT_PACK_COMPARE(OP)                                                         \
  template <int N>                                                                      \
  __attribute__((always_inline)) inline Mask<N> operator OP(Pack<N> a, Pack<N> b) {     \
    Mask<N> m;                                                                          \
    for (int j = 0; j < N; ++j) m.v[j] = a.v[j] OP b.v[j];                              \
    return m;                                                                           \
  }                                                                                     \
  template <int N>                                                                      \
  __attribute__((always_inline)) inline Mask<N> operator OP(Pack<N> a, double b) {      \
    Mask<N> m;                                                                          \
    for (int j = 0; j < N; ++j) m.v[j] = a.v[j] OP b;                                   \
    return m;                                                                           \
  }
CHIHAT_PACK_COMPARE(<=)
CHIHAT_PACK_COMPARE(<)
#undef CHIHAT_PACK_COMPARE
template <int N>
__attribute__((always_inline)) inline Pack<N> operator-(Pack<N> a) {
  for (int j = 0; j < N; ++j) a.v[j] = -a.v[j];
  return a;
}
template <int N>
__attribute__((always_inline)) inline Mask<N> operator&(Mask<N> a, Mask<N> b) {
  for (int j = 0; j < N; ++j) a.v[j] = a.v[j] & b.v[j];
  return a;
}
template <int N>
__attribute__((always_inline)) inline Pack<N> select(Mask<N> m, Pack<N> a, Pack<N> b) {
  for (int j = 0; j < N; ++j) a.v[j] = m.v[j] ? a.v[j] : b.v[j];
  return a;
}
template <int N>
__attribute__((always_inline)) inline Pack<N> splat_pack(double x) {
  Pack<N> p;
  for (int j = 0; j < N; ++j) p.v[j] = splat(x);
  return p;
}
template <int N>
__attribute__((always_inline)) inline Pack<N> pmin(Pack<N> a, Pack<N> b) {
  for (int j = 0; j < N; ++j) a.v[j] = vmin(a.v[j], b.v[j]);
  return a;
}
template <int N>
__attribute__((always_inline)) inline Pack<N> pmax(Pack<N> a, Pack<N> b) {
  for (int j = 0; j < N; ++j) a.v[j] = vmax(a.v[j], b.v[j]);
  return a;
}
template <int N>
__attribute__((always_inline)) inline Pack<N> pabs(Pack<N> a) {
  for (int j = 0; j < N; ++j) a.v[j] = vabs(a.v[j]);
  return a;
}
template <int N>
__attribute__((always_inline)) inline Pack<N> pmagnitude_at_least(Pack<N> a, double t) {
  for (int j = 0; j < N; ++j) a.v[j] = magnitude_at_least(a.v[j], t);
  return a;
}
template <int N>
__attribute__((always_inline)) inline Pack<N> preciprocal(Pack<N> a) {
  for (int j = 0; j < N; ++j) a.v[j] = reciprocal(a.v[j]);
  return a;
}
template <int N>
struct PackPhase {
  Pack<N> re, im;
};
// exp(-ix), or with kMinusOne exp(-ix) - 1, of every vector of a pack.
template <bool kMinusOne, int N>
__attribute__((always_inline)) inline PackPhase<N> pexp_minus_i(Pack<N> x) {
  PackPhase<N> r;
  for (int j = 0; j < N; ++j) {
    const Phase p = exp_minus_i<kMinusOne>(x.v[j]);
    r.re.v[j] = p.re;
    r.im.v[j] = p.im;
  }
  return r;
}

// Which formula a block's lanes take for one wavenumber (see the switch points).
enum class Path { kSeries, kRecurrence, kMixed };

// What add_terms needs of N blocks for one wavenumber: the nodes d1, d2 of g[0, d1, d2], node 0's
// angle from the block reference, k·N, and the reference's phase.
template <int N>
struct Nodes {
  Pack<N> d1, d2, offset, wn, ref_re, ref_im;
};

// (k·N)·exp(-i x_0)·g[0, d1, d2] of N blocks on path P, added to acc (lanes and blocks summed
// into one vector). `order` is the Taylor order of the series lanes.
template <Path P, int N>
__attribute__((always_inline)) inline void add_terms(const Nodes<N>& n, int order, nvd& acc_re, nvd& acc_im) {
  const Pack<N> zero = splat_pack<N>(0.0);
  const Pack<N>& d1 = n.d1;
  const Pack<N>& d2 = n.d2;
  Pack<N> g_re = zero, g_im = zero;  // g[0, d1, d2] without the anchor node's phase
  // The series is taken about the middle one of the nodes {0, d1, d2}: the other two lie on
  // either side of it, which keeps the cancellation in the series small up to spreads of 3 rad.
  // The recurrence is anchored at node 0. `anchor` is the anchor's angle from node 0.
  const Pack<N> lo = pmin(zero, pmin(d1, d2)), hi = pmax(zero, pmax(d1, d2));
  const Pack<N> mid = (d1 + d2) - (lo + hi);
  Pack<N> anchor = zero;
  if constexpr (P != Path::kRecurrence) {
    // Σ_m (-i)^{m+2} h_m(a, b)/(m+2)!, a and b the other two nodes relative to the anchor, h_m the
    // complete homogeneous polynomials: even m real, odd m imaginary. With s = a + b and p = a·b,
    // h_m = s·h_{m-1} - p·h_{m-2}, so the even ones H_j = h_{2j} and the odd ones
    // K_j = h_{2j+1}/s both follow y_j = α y_{j-1} - β y_{j-2} with α = s² - 2p = a² + b², β = p²,
    // and each sum is taken by Clenshaw's backward recurrence: two FMAs per term and no powers
    // (three instructions per term before).
    // The order covers every block of the chunk (a bound from the chunk's longest edge, not this
    // block's reach), so the loop has the same trip count block after block and its exit is
    // predicted: a mispredict per block cost more than the few extra terms.
    const Pack<N> a = lo - mid, b = hi - mid;
    anchor = mid;
    const Pack<N> sum = a + b, product = a * b;
    const Pack<N> alpha = a * a + b * b, beta = product * product;
    Pack<N> even1 = zero, even2 = zero, odd1 = zero, odd2 = zero;
    for (int j = order / 2; j >= 0; --j) {  // every m <= order
      const Pack<N> even0 = alpha * even1 + (kTaylor.even[j] - beta * even2);
      const Pack<N> odd0 = alpha * odd1 + (kTaylor.odd[j] - beta * odd2);
      even2 = even1, even1 = even0;
      odd2 = odd1, odd1 = odd0;
    }
    // Σ a_j y_j = b_0 y_0 + b_1 (y_1 - α y_0): y_0 = 1 for both, y_1 - α = p for H and 0 for K.
    g_re = even1 + product * even2;
    g_im = sum * odd1;
  }
  if constexpr (P != Path::kSeries) {
    // g = (φ(b) - φ(a))/(b - a), φ(x) = (exp(-ix) - 1)/x, with a and b the other two nodes
    // relative to an anchor in the closest pair: node 0, or node 1 where the closest pair is
    // (1, 2). Then b - a is a gap other than the smallest, >= half the spread, and φ has full
    // relative precision for any x (expm1 form), so rounding is amplified at most ~2/(b - a).
    const Pack<N> d12 = d2 - d1;
    const Mask<N> anchor_1 = (pabs(d12) < pabs(d1)) & (pabs(d12) < pabs(d2));
    // A node that (nearly) coincides with the anchor, e.g. k orthogonal to an edge, is moved to
    // ±kNodeFloor: g changes by ~1e-60 relative, where a node at 0 would make 0/0 below, and
    // nothing underflows (r², r³, r⁴ stay normal). Two vrangepd where the guards were ten
    // blends, compares and abs.
    const Pack<N> a = pmagnitude_at_least(select(anchor_1, -d1, d1), kNodeFloor);
    const Pack<N> b = pmagnitude_at_least(select(anchor_1, d12, d2), kNodeFloor);
    const PackPhase<N> A = pexp_minus_i<true>(a), B = pexp_minus_i<true>(b);
    // g = (b·A - a·B)/(a·b·(a - b))... written as (a·B - b·A)/(a·b·(b - a)) with A = exp(-ia) - 1 and
    // B = exp(-ib) - 1: one reciprocal and no 1/a, 1/b (the cancellation in the numerator is
    // that of φ(b) - φ(a), no worse).
    const Pack<N> inverse = preciprocal((a * b) * (b - a));
    const Pack<N> rr = (a * B.re - b * A.re) * inverse, ri = (a * B.im - b * A.im) * inverse;
    const Pack<N> rec_anchor = select(anchor_1, d1, zero);
    if constexpr (P == Path::kMixed) {
      const Mask<N> series_lane = hi - lo <= kMixedSplit;
      g_re = select(series_lane, g_re, rr);
      g_im = select(series_lane, g_im, ri);
      anchor = select(series_lane, mid, rec_anchor);
    } else {
      g_re = rr;
      g_im = ri;
      anchor = rec_anchor;
    }
  }
  // The anchor's phase: the reference's times exp(-i (offset + anchor)).
  const PackPhase<N> o = pexp_minus_i<false>(n.offset + anchor);
  const Pack<N> p0r = n.ref_re * o.re - n.ref_im * o.im, p0i = n.ref_im * o.re + n.ref_re * o.im;
  const Pack<N> t_re = n.wn * (p0r * g_re - p0i * g_im), t_im = n.wn * (p0r * g_im + p0i * g_re);
  for (int j = 0; j < N; ++j) {
    acc_re += t_re.v[j];
    acc_im += t_im.v[j];
  }
}

// Lanes s·kNative.. of a block's 8.
__attribute__((always_inline)) inline nvd part(const vd& v, int s) {
  nvd p;
  __builtin_memcpy(&p, reinterpret_cast<const double*>(&v) + s * kNative, sizeof p);
  return p;
}

// The nodes of blocks blk[0..B-1] for wavenumber f of the group (angles group.a·x),
// block j in the native vectors j·kSub..
template <int B>
__attribute__((always_inline)) inline Nodes<B * kSub> block_nodes(const detail::TriangleBlock* blk,
                                                                  const double* roots_re, const double* roots_im,
                                                                  const FrequencyGroup& group, int f) {
  const double kx = group.kx[f], ky = group.ky[f], kz = group.kz[f];
  const double ax = group.ax[f], ay = group.ay[f], az = group.az[f];
  Nodes<B * kSub> n;
  for (int j = 0; j < B; ++j) {
    const detail::TriangleBlock& b = blk[j];
    // (k·grid) mod G in two's complement (G is a power of two), so negative k need no care.
    const unsigned root = static_cast<unsigned>(group.ikx[f] * b.grid[0] + group.iky[f] * b.grid[1] +
                                                group.ikz[f] * b.grid[2]) &
                          (kReferenceGrid - 1);
    for (int s = 0; s < kSub; ++s) {
      const int i = j * kSub + s;
      n.d1.v[i] = ax * part(b.e1x, s) + ay * part(b.e1y, s) + az * part(b.e1z, s);
      n.d2.v[i] = ax * part(b.e2x, s) + ay * part(b.e2y, s) + az * part(b.e2z, s);
      n.offset.v[i] = ax * part(b.ox, s) + ay * part(b.oy, s) + az * part(b.oz, s);
      n.wn.v[i] = kx * part(b.nx, s) + ky * part(b.ny, s) + kz * part(b.nz, s);
      n.ref_re.v[i] = splat(roots_re[root]);
      n.ref_im.v[i] = splat(roots_im[root]);
    }
  }
  return n;
}

// The path of block j's lanes: the spread of {0, d1, d2} against the switch points (see there;
// recurrence_first: the divided difference wins over the series where both may be taken).
template <int M>
__attribute__((always_inline)) inline Path block_path(const Nodes<M>& n, int j, bool recurrence_first) {
  bool series = true, recurrence = true;
  for (int s = 0; s < kSub; ++s) {
    const nvd d1 = n.d1.v[j * kSub + s], d2 = n.d2.v[j * kSub + s];
    const nvd zero = nvd{};
    const nvd spread = vmax(zero, vmax(d1, d2)) - vmin(zero, vmin(d1, d2));
    series &= all_at_most(spread, kTaylorAllBelow);
    recurrence &= all_above(spread, kRecurrenceAllAbove);
  }
  series &= !(recurrence_first & recurrence);  // bitwise: an early return here cost 10-18 % on every row
  return series ? Path::kSeries : (recurrence ? Path::kRecurrence : Path::kMixed);
}

template <int M>
__attribute__((always_inline)) inline Nodes<kSub> one_block(const Nodes<M>& n, int j) {
  Nodes<kSub> m;
  for (int s = 0; s < kSub; ++s) {
    const int i = j * kSub + s;
    m.d1.v[s] = n.d1.v[i], m.d2.v[s] = n.d2.v[i], m.offset.v[s] = n.offset.v[i], m.wn.v[s] = n.wn.v[i];
    m.ref_re.v[s] = n.ref_re.v[i], m.ref_im.v[s] = n.ref_im.v[i];
  }
  return m;
}

__attribute__((always_inline)) inline void add_one(const Nodes<kSub>& n, Path path, int order_all, int order_mixed,
                                                   nvd& acc_re, nvd& acc_im) {
  switch (path) {
    case Path::kSeries: add_terms<Path::kSeries, kSub>(n, order_all, acc_re, acc_im); break;
    case Path::kRecurrence: add_terms<Path::kRecurrence, kSub>(n, 0, acc_re, acc_im); break;
    case Path::kMixed: add_terms<Path::kMixed, kSub>(n, order_mixed, acc_re, acc_im); break;
  }
}

// Adds the group's terms over `block_count` blocks to acc_re/acc_im[f].
void accumulate(const detail::TriangleBlock* blocks, std::size_t block_count, const double* roots_re,
                const double* roots_im, const FrequencyGroup& group, double* acc_re,
                double* acc_im) {
  nvd sum_re[kGroup] = {}, sum_im[kGroup] = {};
  std::size_t b = 0;
  // Two blocks at a time where both take the series (with 16 SSE registers a pair spills: one
  // block at a time there). The divided difference is always done one block at a time: a pair
  // of them spills (bob-11k band 64: 5.4 ns per pair as pairs, 4.8 ns one block at a time, with
  // the kernel of the time), and its ~110 instructions per block keep both AVX-512 ports busy.
  constexpr bool kPairs = kNative >= 4;
  for (; kPairs && b + 2 <= block_count; b += 2) {
    for (int f = 0; f < group.count; ++f) {
      const detail::TriangleBlock* pair = blocks + b;
      asm("" : "+r"(pair));
      const auto n = block_nodes<2>(pair, roots_re, roots_im, group, f);
      const bool recurrence_first = group.recurrence_first[f];
      const Path first = block_path(n, 0, recurrence_first), second = block_path(n, 1, recurrence_first);
      if (first == second && first == Path::kSeries) {
        add_terms<Path::kSeries, 2 * kSub>(n, group.order_all[f], sum_re[f], sum_im[f]);
      } else {
        add_one(one_block(n, 0), first, group.order_all[f], group.order_mixed[f], sum_re[f], sum_im[f]);
        add_one(one_block(n, 1), second, group.order_all[f], group.order_mixed[f], sum_re[f], sum_im[f]);
      }
    }
  }
  for (; b < block_count; ++b) {
    for (int f = 0; f < group.count; ++f) {
      const detail::TriangleBlock* one = blocks + b;
      asm("" : "+r"(one));
      const auto n = block_nodes<1>(one, roots_re, roots_im, group, f);
      add_one(n, block_path(n, 0, group.recurrence_first[f]), group.order_all[f], group.order_mixed[f], sum_re[f],
              sum_im[f]);
    }
  }
  for (int f = 0; f < group.count; ++f) {
    for (int l = 0; l < kNative; ++l) acc_re[f] += sum_re[f][l], acc_im[f] += sum_im[f][l];
  }
}
