// The JS FFT and reconstruction (web/src/fft.js, recon.js) against FFTW and common/recon:
// 1D transforms of every radix mix, the sampled indicator of a real solid (knight-1k) for
// three windows and both grid choices, and its isosurface, vertex for vertex.
import assert from 'node:assert/strict';
import { test } from 'node:test';

import { fft } from '../src/fft.js';
import { extractIsosurface, fieldNormals, gridSizeForBand, reconstructLevel, sampleIndicator } from '../src/recon.js';
import { field, vectors } from './vectors.js';

const bands = vectors.bands.map((v) => Float64Array.from(v));
const frame = vectors.frame;

test('1D transforms match FFTW backward', () => {
  for (const v of vectors.fft) {
    const re = Float64Array.from(v.input.filter((_, i) => i % 2 === 0));
    const im = Float64Array.from(v.input.filter((_, i) => i % 2 === 1));
    fft(re, im, 1);
    let worst = 0;
    for (let k = 0; k < v.n; ++k) {
      worst = Math.max(worst, Math.abs(re[k] - v.output[2 * k]), Math.abs(im[k] - v.output[2 * k + 1]));
    }
    // Inputs in [-1, 1]: outputs of size ~√n, rounding ~n·ε.
    assert.ok(worst < 1e-12 * v.n, `n = ${v.n}: max difference ${worst}`);
  }
  assert.throws(() => fft(new Float64Array(7), new Float64Array(7)), /2\^a·3\^b·5\^c/);
});

test('grid rule matches sampled_field.hpp', () => {
  assert.equal(gridSizeForBand(0), 32);
  assert.equal(gridSizeForBand(16), 72);
  assert.equal(gridSizeForBand(32), 144);
  assert.equal(gridSizeForBand(64), 270);
  for (const r of vectors.recon.filter((c) => c.window !== 'none')) assert.equal(gridSizeForBand(r.band), r.grid);
});

test('sampled indicator and isosurface match common/recon', () => {
  for (const r of vectors.recon) {
    const options = { window: r.window, grid: r.window === 'none' ? r.grid : 0 };
    const js = sampleIndicator(bands, frame, r.band, options);
    assert.equal(js.n, r.grid);
    const cpp = field(r.field);
    assert.equal(js.data.length, cpp.length);
    let worst = 0, inside = 0;
    for (let i = 0; i < cpp.length; ++i) {
      worst = Math.max(worst, Math.abs(js.data[i] - cpp[i]));
      if (cpp[i] > 0.5) ++inside;
    }
    assert.ok(worst < 1e-12, `band ${r.band} ${r.window}: max field difference ${worst}`);
    assert.ok(inside > 100, `band ${r.band}: the solid is in the field (${inside} samples inside)`);
    const surface = extractIsosurface(js);
    assert.equal(surface.positions.length / 3, r.vertices, `band ${r.band} ${r.window}: vertices`);
    assert.equal(surface.indices.length / 3, r.triangles, `band ${r.band} ${r.window}: triangles`);
    r.first_vertices.forEach((p, i) => {
      for (let a = 0; a < 3; ++a) assert.ok(Math.abs(surface.positions[3 * i + a] - p[a]) < 1e-9, `vertex ${i}`);
    });
    r.first_triangles.forEach((t, i) => assert.deepEqual(Array.from(surface.indices.slice(3 * i, 3 * i + 3)), t));
    // The normals the viewer shades with: the field's gradient, as reconstruct.hpp's field_normals.
    const normals = fieldNormals(js, surface);
    assert.ok(r.first_normals.length > 16, `band ${r.band}: normals to compare`);
    r.first_normals.forEach((nrm, i) => {
      for (let a = 0; a < 3; ++a) {
        assert.ok(Math.abs(normals[3 * i + a] - nrm[a]) < 1e-9, `band ${r.band} ${r.window}: normal ${i} axis ${a}: ${normals[3 * i + a]} vs ${nrm[a]}`);
      }
    });
  }
});

test('a level has unit normals and positions about the frame centre', () => {
  const level = reconstructLevel(bands, frame, 6);
  assert.ok(level.triangles > 0);
  assert.equal(level.positions.length, level.normals.length);
  for (let i = 0; i < level.normals.length; i += 3) {
    const len = Math.hypot(level.normals[i], level.normals[i + 1], level.normals[i + 2]);
    assert.ok(Math.abs(len - 1) < 1e-5, `normal ${i / 3} has length ${len}`);
  }
  const half = frame.period / 2;
  for (const p of level.positions) assert.ok(Math.abs(p) <= half, `position ${p} inside the period cube`);
  // Closed and consistently oriented: every directed edge appears once, its reverse once.
  const edges = new Map();
  for (let t = 0; t < level.indices.length; t += 3) {
    for (let e = 0; e < 3; ++e) {
      const a = level.indices[t + e], b = level.indices[t + (e + 1) % 3];
      const key = `${a},${b}`;
      edges.set(key, (edges.get(key) ?? 0) + 1);
    }
  }
  for (const [key, count] of edges) {
    const [a, b] = key.split(',');
    assert.equal(count, 1, `edge ${key} used ${count} times`);
    assert.equal(edges.get(`${b},${a}`), 1, `edge ${key} has no reverse`);
  }
});
