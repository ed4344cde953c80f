// Complex FFT of any length 2^a·3^b·5^c (the grid sizes of common/recon/sampled_field.hpp), and
// the 3D complex-to-real inverse transform that reconstruction needs. Our own code: the wasm
// route would need FFTW, which emscripten cannot fetch here (docs/web-viewer.md).
//
// Convention: FFTW's backward transform, unnormalized, x_j = Σ_k X_k exp(+2πi jk/n), the
// exponent sign of common/recon/reconstruct.cpp's fftw_plan_dft_c2r_3d.
// Algorithm: iterative mixed-radix Cooley-Tukey, decimation in time: the input is permuted by
// mixed-radix digit reversal, then each stage combines p blocks of length m in place.
// Plans are cached per (n, sign). Thread safety: plans are immutable; a plan's scratch buffers
// make one transform at a time per plan (JS workers do not share them).

const plans = new Map();

function factorize(n) {
  const factors = [];
  for (const p of [4, 2, 3, 5]) {
    while (n % p === 0) { factors.push(p); n /= p; }
  }
  if (n !== 1) throw new RangeError('fft: length must be 2^a·3^b·5^c');
  return factors;
}

// The plan of a length-n transform with exponent sign `sign` (+1: backward/inverse, -1: forward).
export function fftPlan(n, sign = 1) {
  const key = `${n}:${sign}`;
  let plan = plans.get(key);
  if (plan) return plan;
  const factors = n === 1 ? [] : factorize(n);
  // Digit reversal: index i goes to (i mod p1)·(n/p1) + pos'(⌊i/p1⌋), recursively.
  const perm = new Int32Array(n);
  for (let i = 0; i < n; ++i) {
    let pos = 0, rest = i, len = n;
    for (const p of factors) {
      len /= p;
      pos += (rest % p) * len;
      rest = Math.floor(rest / p);
    }
    perm[i] = pos;
  }
  const cos = new Float64Array(n), sin = new Float64Array(n);
  for (let j = 0; j < n; ++j) {
    const a = (2 * Math.PI * j) / n;
    cos[j] = Math.cos(a);
    sin[j] = sign * Math.sin(a);
  }
  // Per stage (bottom-up), the twiddles W_L^{r·k} of its butterflies, [k·p + r] (no modulo in the
  // inner loop).
  const stages = [];
  for (let f = factors.length - 1, m = 1; f >= 0; --f) {
    const p = factors[f], L = m * p, step = n / L;
    const twr = new Float64Array(m * p), twi = new Float64Array(m * p);
    for (let k = 0; k < m; ++k) {
      for (let r = 0; r < p; ++r) {
        const w = (r * k * step) % n;
        twr[k * p + r] = cos[w];
        twi[k * p + r] = sin[w];
      }
    }
    stages.push({ p, m, twr, twi });
    m = L;
  }
  plan = { n, sign, factors, perm, cos, sin, stages, re: new Float64Array(n), im: new Float64Array(n) };
  plans.set(key, plan);
  return plan;
}

// Transforms `count` lines in place: line t starts at offset + t·lineStride in (re, im), its
// elements `stride` apart.
export function fftLines(plan, re, im, offset, stride, count, lineStride) {
  const { n, factors, perm, cos, sin } = plan;
  const xr = plan.re, xi = plan.im;
  const tr = new Float64Array(5), ti = new Float64Array(5);
  for (let t = 0; t < count; ++t) {
    const base = offset + t * lineStride;
    for (let i = 0; i < n; ++i) {
      const src = base + i * stride;
      xr[perm[i]] = re[src];
      xi[perm[i]] = im[src];
    }
    // Stages bottom-up: the last factor first, with the blocks it combines of length m.
    for (const { p, m, twr, twi } of plan.stages) {
      const L = m * p;
      for (let block = 0; block < n; block += L) {
        for (let k = 0; k < m; ++k) {
          // Twiddle: input r of this butterfly times W_L^{r·k}.
          for (let r = 0; r < p; ++r) {
            const at = block + r * m + k;
            const c = twr[k * p + r], s = twi[k * p + r];
            tr[r] = xr[at] * c - xi[at] * s;
            ti[r] = xr[at] * s + xi[at] * c;
          }
          if (p === 2) {
            const a = block + k, b = a + m;
            xr[a] = tr[0] + tr[1]; xi[a] = ti[0] + ti[1];
            xr[b] = tr[0] - tr[1]; xi[b] = ti[0] - ti[1];
          } else if (p === 4) {
            // W_4 = ±i for the backward/forward sign.
            const s = plan.sign;
            const ar = tr[0] + tr[2], ai = ti[0] + ti[2], br = tr[0] - tr[2], bi = ti[0] - ti[2];
            const cr = tr[1] + tr[3], ci = ti[1] + ti[3], dr = tr[1] - tr[3], di = ti[1] - ti[3];
            const a = block + k;
            xr[a] = ar + cr; xi[a] = ai + ci;
            xr[a + m] = br - s * di; xi[a + m] = bi + s * dr;
            xr[a + 2 * m] = ar - cr; xi[a + 2 * m] = ai - ci;
            xr[a + 3 * m] = br + s * di; xi[a + 3 * m] = bi - s * dr;
          } else {
            const pstep = n / p;
            for (let q = 0; q < p; ++q) {
              let sr = 0, si = 0;
              for (let r = 0, w = 0; r < p; ++r, w += q) {
                const wi = (w % p) * pstep;
                sr += tr[r] * cos[wi] - ti[r] * sin[wi];
                si += tr[r] * sin[wi] + ti[r] * cos[wi];
              }
              xr[block + q * m + k] = sr;
              xi[block + q * m + k] = si;
            }
          }
        }
      }
    }
    for (let i = 0; i < n; ++i) {
      const dst = base + i * stride;
      re[dst] = xr[i];
      im[dst] = xi[i];
    }
  }
}

// One transform of a contiguous line.
export function fft(re, im, sign = 1) {
  fftLines(fftPlan(re.length, sign), re, im, 0, 1, 1, 0);
}

// The 3D complex-to-real backward transform of a half spectrum with |k_x|, |k_y|, |k_z| <= b:
//   field[(z·n + y)·n + x] = Σ_k X_k exp(+2πi (k·(x,y,z))/n)
// over the full Hermitian spectrum, given its half k_x in 0..b as (hr, hi) of shape
// [z: n][y: n][k_x: b + 1] (k_y, k_z stored modulo n). The k_x = 0 plane must be Hermitian, as
// FFTW's c2r expects. Needs b < n/2. Lines that only hold zeros are skipped (pruned transform).
// Destroys (hr, hi); returns a Float64Array of n³ samples.
export function inverseRealFft3d(hr, hi, n, b) {
  const h = b + 1;
  const plan = fftPlan(n, 1);
  // Along z, only the columns with |k_y| <= b hold anything.
  for (let ky = -b; ky <= b; ++ky) {
    const y = ky < 0 ? ky + n : ky;
    fftLines(plan, hr, hi, y * h, n * h, h, 1);
  }
  // Along y, every z now holds values, still only for k_x <= b.
  for (let z = 0; z < n; ++z) fftLines(plan, hr, hi, z * n * h, h, h, 1);
  // Along x: two real rows A, B per complex transform of A + iB (the inverse of a Hermitian
  // row is real, so the real part is A's row and the imaginary part B's).
  const field = new Float64Array(n * n * n);
  const rr = new Float64Array(n), ri = new Float64Array(n);
  const rows = n * n;
  for (let row = 0; row < rows; row += 2) {
    const a = row * h, c = (row + 1) * h, two = row + 1 < rows;
    rr.fill(0); ri.fill(0);
    for (let kx = 0; kx <= b; ++kx) {
      // A[kx] + i·B[kx] at +kx, conj(A[kx]) + i·conj(B[kx]) at -kx.
      const ar = hr[a + kx], ai = hi[a + kx];
      const br = two ? hr[c + kx] : 0, bi = two ? hi[c + kx] : 0;
      rr[kx] = ar - bi; ri[kx] = ai + br;
      if (kx > 0) { rr[n - kx] = ar + bi; ri[n - kx] = br - ai; }
    }
    fftLines(plan, rr, ri, 0, 1, 1, 0);
    field.set(rr, row * n);
    if (two) field.set(ri, (row + 1) * n);
  }
  return field;
}
