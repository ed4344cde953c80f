// Coefficient bands of the model frame, as common/bands/include/chihat/bands/bands.hpp defines
// them: band b holds the integer k with b <= |k| < b + 1, one representative of each ±k (first
// non-zero component positive; k = 0 first in band 0), in the canonical order increasing |k|²,
// then k_x, k_y, k_z. A band on the wire carries values only, in this order.
// Pure functions; results are cached per band (Int32Array of x,y,z triples, never modified).

export const MAX_SUPPORTED_BAND = 512;

const cache = new Map();

// The representatives of band b in canonical order, as [kx0, ky0, kz0, kx1, ...]. O(b² log b).
export function bandWavenumbers(b) {
  if (!Number.isInteger(b) || b < 0 || b > MAX_SUPPORTED_BAND) throw new RangeError(`band ${b} out of range`);
  const hit = cache.get(b);
  if (hit) return hit;
  const lo = b * b, hi = (b + 1) * (b + 1) - 1;
  const ks = [];
  for (let x = 0; x <= b; ++x) {
    for (let y = x === 0 ? 0 : -b; y <= b; ++y) {
      const m = x * x + y * y;
      if (m > hi) continue;
      const zmax = Math.floor(Math.sqrt(hi - m));
      for (let z = -zmax; z <= zmax; ++z) {
        const n = m + z * z;
        if (n < lo || n > hi) continue;
        if (x === 0 && y === 0 && z < 0) continue;  // the k_z axis keeps k_z >= 0
        ks.push([n, x, y, z]);
      }
    }
  }
  ks.sort((a, c) => a[0] - c[0] || a[1] - c[1] || a[2] - c[2] || a[3] - c[3]);
  const out = new Int32Array(3 * ks.length);
  ks.forEach((k, i) => { out[3 * i] = k[1]; out[3 * i + 1] = k[2]; out[3 * i + 2] = k[3]; });
  cache.set(b, out);
  return out;
}

export function bandSize(b) { return bandWavenumbers(b).length / 3; }

// Representatives in bands 0..b (0 for b < 0).
export function cumulativeSize(b) {
  let total = 0;
  for (let i = 0; i <= b; ++i) total += bandSize(i);
  return total;
}
