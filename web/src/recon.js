// Levels of detail in the browser: the band-limited indicator of a solid on a grid, and its
// isosurface at 1/2, mirroring common/recon (window.hpp, sampled_field.hpp, reconstruct.hpp,
// isosurface.hpp) so that the browser shows what the native viewer shows:
//
//   χ_b(x) = Σ_{|k| < b+1} W(|k|/(b+1)) · c_k · exp(2πi k·(x − c)/L),  c_{−k} = conj c_k,
//
// sampled at x = c − L/2 + (i, j, l)·L/n (sample (x, y, z) at [(z·n + y)·n + x]); the factor
// (−1)^{k_x+k_y+k_z} moves sample 0 from the centre to that corner. Positions in mesh units.
// Pure functions of their arguments (the FFT plans they use are cached per length).

import { bandWavenumbers, MAX_SUPPORTED_BAND } from './bands.js';
import { inverseRealFft3d } from './fft.js';

export const MIN_GRID_SIZE = 32;
export const MAX_GRID_SIZE = 512;
export const Window = Object.freeze({ NONE: 'none', LANCZOS: 'lanczos', GAUSSIAN: 'gaussian' });
export const DEFAULT_WINDOW = Window.LANCZOS;

export function defaultWindowParameter(window) {
  return window === Window.LANCZOS ? 0.25 : window === Window.GAUSSIAN ? 0.5 : 0;
}

// W(r), r = |k|/(b+1) in [0, 1): window.hpp's window_weight.
export function windowWeight(window, r, parameter = 0) {
  if (parameter <= 0) parameter = defaultWindowParameter(window);
  if (window === Window.LANCZOS) {
    if (r === 0) return 1;
    const x = Math.PI * r;
    return Math.pow(Math.sin(x) / x, parameter);
  }
  if (window === Window.GAUSSIAN) return Math.exp(Math.log(Math.min(parameter, 1)) * r * r);
  return 1;
}

function isSmooth235(n) {
  for (const p of [2, 3, 5]) while (n % p === 0) n /= p;
  return n === 1;
}

// sampled_field.hpp's grid rule: the smallest even 2^a·3^b·5^c >= max(⌈2·(b+1)·oversampling⌉, 32).
export function gridSizeForBand(band, oversampling = 2) {
  if (!Number.isInteger(band) || band < 0 || band > MAX_SUPPORTED_BAND) throw new RangeError(`grid: band ${band} out of range`);
  if (!(oversampling >= 1 && oversampling <= 8)) throw new RangeError('grid: oversampling must be in [1, 8]');
  const wanted = Math.max(Math.ceil(2 * (band + 1) * oversampling), MIN_GRID_SIZE);
  for (let n = wanted + (wanted & 1); n <= MAX_GRID_SIZE; n += 2) if (isSmooth235(n)) return n;
  throw new RangeError(`grid: band ${band} at oversampling ${oversampling} needs more than ${MAX_GRID_SIZE} samples per axis`);
}

// χ_band on the grid. `bands[b]` is band b's values as [re0, im0, ...] in canonical order;
// frame = {centre: [x, y, z], period: L}. options: window, windowParameter, oversampling, grid
// (0: the rule). Returns {n, origin, spacing, data: Float64Array(n³), windowSeconds, fftSeconds}.
export function sampleIndicator(bands, frame, band, options = {}) {
  const window = options.window ?? DEFAULT_WINDOW;
  const parameter = options.windowParameter ?? 0;
  let n = options.grid ?? 0;
  if (n === 0) {
    n = gridSizeForBand(band, options.oversampling ?? 2);
  } else if (n < 2 * (band + 1) || n % 2 !== 0 || n > MAX_GRID_SIZE) {
    throw new RangeError(`reconstruct: grid ${n} for band ${band}: must be even, >= ${2 * (band + 1)} and <= ${MAX_GRID_SIZE}`);
  }
  for (let b = 0; b <= band; ++b) {
    if (!bands[b]) throw new RangeError(`reconstruct: band ${b} is missing`);
  }
  const t0 = performance.now();
  const h = band + 1;
  const hr = new Float64Array(n * n * h), hi = new Float64Array(n * n * h);
  const put = (kx, ky, kz, re, im) => {
    const at = ((kz < 0 ? kz + n : kz) * n + (ky < 0 ? ky + n : ky)) * h + kx;
    hr[at] = re;
    hi[at] = im;
  };
  const cutoff = band + 1;
  for (let b = 0; b <= band; ++b) {
    const ks = bandWavenumbers(b), values = bands[b];
    if (values.length !== ks.length / 3 * 2) throw new RangeError(`reconstruct: band ${b} has ${values.length / 2} values, expected ${ks.length / 3}`);
    for (let i = 0, count = ks.length / 3; i < count; ++i) {
      const kx = ks[3 * i], ky = ks[3 * i + 1], kz = ks[3 * i + 2];
      const r = Math.sqrt(kx * kx + ky * ky + kz * kz) / cutoff;
      const sign = ((kx + ky + kz) & 1) ? -1 : 1;
      const w = sign * windowWeight(window, r, parameter);
      const re = values[2 * i] * w, im = values[2 * i + 1] * w;
      put(kx, ky, kz, re, im);
      // Representatives have k_x >= 0; the k_x = 0 plane needs both halves (Hermitian).
      if (kx === 0 && (ky !== 0 || kz !== 0)) put(0, -ky, -kz, re, -im);
    }
  }
  const t1 = performance.now();
  const data = inverseRealFft3d(hr, hi, n, band);
  const t2 = performance.now();
  const L = frame.period;
  return {
    n,
    origin: [frame.centre[0] - L / 2, frame.centre[1] - L / 2, frame.centre[2] - L / 2],
    spacing: L / n,
    data,
    windowSeconds: (t1 - t0) / 1000,
    fftSeconds: (t2 - t1) / 1000,
  };
}

// ---------------------------------------------------------------------------------------------
// Marching tetrahedra on the six-tetrahedron (Kuhn) split of each grid cube, as isosurface.cpp:
// closed, edge-manifold, outward-oriented; inside = value > iso; the outer layer of samples is
// clamped to <= iso so that the surface stays closed.

// Cube corners are numbered by bits: 1 = +x, 2 = +y, 4 = +z.
const offset = (c) => [c & 1, (c >> 1) & 1, (c >> 2) & 1];

function detSign(t) {
  const p0 = offset(t[0]), p1 = offset(t[1]), p2 = offset(t[2]), p3 = offset(t[3]);
  const a = [0, 1, 2].map((i) => p1[i] - p0[i]), b = [0, 1, 2].map((i) => p2[i] - p0[i]);
  const c = [0, 1, 2].map((i) => p3[i] - p0[i]);
  const d = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
  return Math.sign(d);
}

function isEven(p) {
  let inversions = 0;
  for (let i = 0; i < 4; ++i) for (let j = i + 1; j < 4; ++j) inversions += p[i] > p[j] ? 1 : 0;
  return inversions % 2 === 0;
}

function popcount(x) { let c = 0; while (x) { c += x & 1; x >>= 1; } return c; }

// tets[t]: four corners, positively oriented; polygons[t][mask]: crossing edges (pairs of cube
// corners) in outward cyclic order.
function buildCaseTable() {
  const perms = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
  const evenFrom = [[0, 1, 2, 3], [1, 0, 3, 2], [2, 0, 1, 3], [3, 0, 2, 1]];
  const tets = [], polygons = [];
  for (let t = 0; t < 6; ++t) {
    const a = 1 << perms[t][0], b = 1 << perms[t][1];
    const tet = [0, a, a | b, 7];
    if (detSign(tet) < 0) [tet[2], tet[3]] = [tet[3], tet[2]];
    tets.push(tet);
    const cases = [];
    for (let mask = 0; mask < 16; ++mask) {
      const inside = popcount(mask);
      const edge = (i, j) => [tet[i], tet[j]];
      let edges = [];
      if (inside === 1 || inside === 3) {
        let lone = 0;
        for (let i = 0; i < 4; ++i) if (((mask >> i) & 1) === (inside === 1 ? 1 : 0)) lone = i;
        const q = evenFrom[lone];
        edges = inside === 1 ? [edge(q[0], q[1]), edge(q[0], q[2]), edge(q[0], q[3])]
                             : [edge(q[0], q[1]), edge(q[0], q[3]), edge(q[0], q[2])];
      } else if (inside === 2) {
        const p = [0, 0, 0, 0];
        let inn = 0, out = 2;
        for (let i = 0; i < 4; ++i) p[((mask >> i) & 1) ? inn++ : out++] = i;
        if (!isEven(p)) [p[2], p[3]] = [p[3], p[2]];
        edges = [edge(p[0], p[2]), edge(p[0], p[3]), edge(p[1], p[3]), edge(p[1], p[2])];
      }
      cases.push(edges);
    }
    polygons.push(cases);
  }
  return { tets, polygons };
}

let caseTable = null;

const OFFSETS = Array.from({ length: 8 }, (_, c) => offset(c));

// The level set {value = iso} of field {n, origin, spacing, data}: {positions: Float64Array
// (xyz per vertex, mesh units), indices: Uint32Array, clamped, seconds}. Vertices and triangles
// come in the order isosurface.cpp makes them.
export function extractIsosurface(field, iso = 0.5) {
  const start = performance.now();
  caseTable ??= buildCaseTable();
  const { tets, polygons } = caseTable;
  const { n, origin, spacing } = field;
  const nn = n * n;
  // A copy with the outer layer clamped to <= iso: one pass instead of a test per corner.
  const data = Float64Array.from(field.data);
  let clamped = 0;
  for (let z = 0; z < n; ++z) {
    for (let y = 0; y < n; ++y) {
      const row = (z * n + y) * n;
      const whole = y === 0 || z === 0 || y === n - 1 || z === n - 1;
      for (let x = 0; x < n; x += whole || x === n - 1 ? 1 : n - 1) {
        if (data[row + x] > iso) { ++clamped; data[row + x] = iso; }
      }
    }
  }
  const NONE = 0xffffffff;
  // Vertex ids of the crossing edges leaving each lattice point (7 directions) for planes z, z+1.
  const slots = new Uint32Array(2 * nn * 7).fill(NONE);
  let positions = new Float64Array(3 * 4096), vertexCount = 0;
  let indices = new Uint32Array(3 * 8192), indexCount = 0;
  const pushTriangle = (a, b, c) => {
    if (indexCount + 3 > indices.length) { const p = new Uint32Array(indices.length * 2); p.set(indices); indices = p; }
    indices[indexCount++] = a; indices[indexCount++] = b; indices[indexCount++] = c;
  };
  const dist2 = (i, j) => {
    const dx = positions[3 * i] - positions[3 * j], dy = positions[3 * i + 1] - positions[3 * j + 1];
    const dz = positions[3 * i + 2] - positions[3 * j + 2];
    return dx * dx + dy * dy + dz * dz;
  };
  const v = new Float64Array(8);
  const cornerIndex = new Int32Array(8);
  const cornerVertex = new Uint32Array(64);
  const id = [0, 0, 0, 0];
  let x = 0, y = 0, z = 0;
  // The vertex on the cube edge between corners a and b (one a subset of the other), shared
  // with the neighbouring cubes through the slots of the lattice point it leaves.
  const vertex = (a, b) => {
    const lo = (a & b) === a ? a : b, hi = lo === a ? b : a;
    const cached = cornerVertex[lo * 8 + hi];
    if (cached !== NONE) return cached;
    const o = OFFSETS[lo];
    const s = ((((z + o[2]) & 1) * n + y + o[1]) * n + x + o[0]) * 7 + (lo ^ hi) - 1;
    if (slots[s] === NONE) {
      const t = (iso - v[lo]) / (v[hi] - v[lo]);
      const d = OFFSETS[lo ^ hi];
      if (3 * vertexCount + 3 > positions.length) { const p = new Float64Array(positions.length * 2); p.set(positions); positions = p; }
      positions[3 * vertexCount] = origin[0] + (x + o[0] + t * d[0]) * spacing;
      positions[3 * vertexCount + 1] = origin[1] + (y + o[1] + t * d[1]) * spacing;
      positions[3 * vertexCount + 2] = origin[2] + (z + o[2] + t * d[2]) * spacing;
      slots[s] = vertexCount++;
    }
    cornerVertex[lo * 8 + hi] = slots[s];
    return slots[s];
  };
  for (let c = 0; c < 8; ++c) cornerIndex[c] = (c & 1) + ((c >> 1) & 1) * n + ((c >> 2) & 1) * nn;
  for (z = 0; z + 1 < n; ++z) {
    slots.fill(NONE, ((z + 1) & 1) * nn * 7, (((z + 1) & 1) + 1) * nn * 7);
    for (y = 0; y + 1 < n; ++y) {
      const row = (z * n + y) * n;
      for (x = 0; x + 1 < n; ++x) {
        const base = row + x;
        let mask = 0;
        for (let c = 0; c < 8; ++c) {
          const value = data[base + cornerIndex[c]];
          v[c] = value;
          if (value > iso) mask |= 1 << c;
        }
        if (mask === 0 || mask === 255) continue;
        cornerVertex.fill(NONE);
        for (let t = 0; t < 6; ++t) {
          const tet = tets[t];
          const local = ((mask >> tet[0]) & 1) | (((mask >> tet[1]) & 1) << 1) | (((mask >> tet[2]) & 1) << 2) |
                        (((mask >> tet[3]) & 1) << 3);
          const poly = polygons[t][local];
          if (poly.length === 0) continue;
          for (let e = 0; e < poly.length; ++e) id[e] = vertex(poly[e][0], poly[e][1]);
          if (poly.length === 3) {
            pushTriangle(id[0], id[1], id[2]);
          } else if (dist2(id[2], id[0]) <= dist2(id[3], id[1])) {
            // Either diagonal keeps the surface closed; the shorter gives better triangles.
            pushTriangle(id[0], id[1], id[2]);
            pushTriangle(id[0], id[2], id[3]);
          } else {
            pushTriangle(id[1], id[2], id[3]);
            pushTriangle(id[1], id[3], id[0]);
          }
        }
      }
    }
  }
  return {
    positions: positions.slice(0, 3 * vertexCount),
    indices: indices.slice(0, indexCount),
    clamped,
    seconds: (performance.now() - start) / 1000,
  };
}

// The field's gradient at p (mesh units⁻¹), as SampledField::gradient: central differences at
// the samples (the grid wraps around: the field is periodic), trilinearly interpolated.
export function fieldGradient(field, px, py, pz) {
  const { n, data, origin, spacing } = field;
  const ux = (px - origin[0]) / spacing, uy = (py - origin[1]) / spacing, uz = (pz - origin[2]) / spacing;
  const fx = Math.floor(ux), fy = Math.floor(uy), fz = Math.floor(uz);
  const tx = ux - fx, ty = uy - fy, tz = uz - fz;
  const wrap = (i) => { const k = Math.trunc(i % n); return k < 0 ? k + n : k; };
  const next = (i, d) => (i + d + n) % n;
  const at = (x, y, z) => data[(z * n + y) * n + x];
  const x0 = wrap(fx), y0 = wrap(fy), z0 = wrap(fz);
  let gx = 0, gy = 0, gz = 0;
  for (let c = 0; c < 8; ++c) {
    const x = next(x0, c & 1), y = next(y0, (c >> 1) & 1), z = next(z0, (c >> 2) & 1);
    const w = ((c & 1) ? tx : 1 - tx) * ((c & 2) ? ty : 1 - ty) * ((c & 4) ? tz : 1 - tz);
    gx += w * (at(next(x, 1), y, z) - at(next(x, -1), y, z));
    gy += w * (at(x, next(y, 1), z) - at(x, next(y, -1), z));
    gz += w * (at(x, y, next(z, 1)) - at(x, y, next(z, -1)));
  }
  const s = 0.5 / spacing;
  return [s * gx, s * gy, s * gz];
}

// Outward unit normals −∇χ/|∇χ| of the level set at each vertex, as reconstruct.hpp's
// field_normals: smooth across triangles (the marching tetrahedra's own facets shade faceted);
// where the gradient vanishes, the vertex's area-weighted triangle normal.
export function fieldNormals(field, surface) {
  const { positions, indices } = surface;
  const count = positions.length / 3;
  const normals = new Float64Array(positions.length);
  let degenerate = false;
  for (let i = 0; i < count; ++i) {
    const [gx, gy, gz] = fieldGradient(field, positions[3 * i], positions[3 * i + 1], positions[3 * i + 2]);
    const len = Math.hypot(gx, gy, gz);
    if (len > 0 && Number.isFinite(len)) {
      normals[3 * i] = -gx / len; normals[3 * i + 1] = -gy / len; normals[3 * i + 2] = -gz / len;
    } else {
      degenerate = true;
    }
  }
  if (!degenerate) return normals;
  const faces = new Float64Array(positions.length);
  for (let t = 0; t < indices.length; t += 3) {
    const a = 3 * indices[t], b = 3 * indices[t + 1], c = 3 * indices[t + 2];
    const ux = positions[b] - positions[a], uy = positions[b + 1] - positions[a + 1], uz = positions[b + 2] - positions[a + 2];
    const vx = positions[c] - positions[a], vy = positions[c + 1] - positions[a + 1], vz = positions[c + 2] - positions[a + 2];
    // The unnormalized cross product weighs each face by twice its area.
    const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    for (const p of [a, b, c]) { faces[p] += nx; faces[p + 1] += ny; faces[p + 2] += nz; }
  }
  for (let i = 0; i < count; ++i) {
    if (normals[3 * i] !== 0 || normals[3 * i + 1] !== 0 || normals[3 * i + 2] !== 0) continue;
    const x = faces[3 * i], y = faces[3 * i + 1], z = faces[3 * i + 2];
    const len = Math.hypot(x, y, z);
    if (len > 0) { normals[3 * i] = x / len; normals[3 * i + 1] = y / len; normals[3 * i + 2] = z / len; }
    else normals[3 * i + 2] = 1;
  }
  return normals;
}

// A level ready to draw: float32 positions relative to `origin` (the frame centre, so that the
// GPU keeps its precision) and the field's unit normals, as the native viewer draws it.
export function renderableMesh(surface, field, origin) {
  const { positions } = surface;
  const count = positions.length / 3;
  const out = new Float32Array(positions.length);
  for (let i = 0; i < count; ++i) {
    out[3 * i] = positions[3 * i] - origin[0];
    out[3 * i + 1] = positions[3 * i + 1] - origin[1];
    out[3 * i + 2] = positions[3 * i + 2] - origin[2];
  }
  return { positions: out, normals: Float32Array.from(fieldNormals(field, surface)), indices: surface.indices };
}

// Bands 0..band to a renderable level: field, isosurface, normals, with timings in seconds.
export function reconstructLevel(bands, frame, band, options = {}) {
  const field = sampleIndicator(bands, frame, band, options);
  const surface = extractIsosurface(field, options.iso ?? 0.5);
  const t0 = performance.now();
  const mesh = renderableMesh(surface, field, frame.centre);
  return {
    band,
    grid: field.n,
    ...mesh,
    triangles: surface.indices.length / 3,
    seconds: { window: field.windowSeconds, fft: field.fftSeconds, isosurface: surface.seconds,
               normals: (performance.now() - t0) / 1000 },
  };
}
