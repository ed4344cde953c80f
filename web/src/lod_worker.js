// The levels-of-detail worker: decodes band payloads as they arrive and reconstructs the level
// the page wants (recon.js) off the main thread, the browser's LodWorker (client/viewer/lod.hpp).
//
// Messages in (from app.js):
//   {type: 'reset', generation, frame: {centre, period}}   a new stream: forget older bands
//   {type: 'band', generation, band, encoding, count, payload: ArrayBuffer}
//   {type: 'want', band}                                  -1 follows the newest contiguous band
//   {type: 'time', band, repeat}                          time a level (answered by 'timing')
// Messages out:
//   {type: 'level', generation, band, grid, positions, normals, indices, triangles, seconds}
//   {type: 'error', generation, message}                  a payload that does not decode, or a
//                                                         level that cannot be built (one line)
// A level is built only for the newest generation; while bands arrive faster than levels are
// built, intermediate levels are skipped (the queue is drained before each build).

import { bandSize } from './bands.js';
import { decodeBand } from './codec.js';
import { reconstructLevel } from './recon.js';

// Levels kept per generation for the band slider: at most 12, and at most 128 MiB of vertex and
// index data (a band-48 level is ~20 MB), the oldest dropped first.
const MAX_CACHED_LEVELS = 12;
const MAX_CACHED_BYTES = 128 * 1024 * 1024;

let generation = -1;
let frame = null;
let bands = [];
let wanted = -1;
let levels = new Map();  // band -> level message of this generation
let shown = -1;          // the band of the last level posted
let scheduled = false;

function contiguous() {
  let b = -1;
  while (bands[b + 1]) ++b;
  return b;
}

function post(level) {
  shown = level.band;
  // Copies for the cache, the originals are transferred.
  self.postMessage(level, [level.positions.buffer, level.normals.buffer, level.indices.buffer]);
}

function copy(level) {
  return { ...level, positions: level.positions.slice(), normals: level.normals.slice(), indices: level.indices.slice() };
}

function build() {
  scheduled = false;
  const top = contiguous();
  if (top < 0 || !frame) return;
  const band = wanted < 0 ? top : Math.min(wanted, top);
  if (band === shown) return;
  const cached = levels.get(band);
  if (cached) { post(copy(cached)); return; }
  const start = performance.now();
  const level = reconstructLevel(bands, frame, band);
  const message = { type: 'level', generation, ...level, totalSeconds: (performance.now() - start) / 1000 };
  levels.set(band, copy(message));
  const bytes = (l) => l.positions.byteLength + l.normals.byteLength + l.indices.byteLength;
  let total = 0;
  for (const l of levels.values()) total += bytes(l);
  while (levels.size > 1 && (levels.size > MAX_CACHED_LEVELS || total > MAX_CACHED_BYTES)) {
    const oldest = levels.keys().next().value;
    total -= bytes(levels.get(oldest));
    levels.delete(oldest);
  }
  post(message);
}

function schedule() {
  if (scheduled) return;
  scheduled = true;
  // A macrotask: band messages already queued are handled first, so a burst builds one level.
  setTimeout(() => {
    try {
      build();
    } catch (e) {
      self.postMessage({ type: 'error', generation, message: `reconstruction failed: ${e.message}` });
    }
  }, 0);
}

self.onmessage = (event) => {
  const m = event.data;
  try {
    if (m.type === 'reset') {
      generation = m.generation;
      frame = m.frame;
      bands = [];
      levels = new Map();
      shown = -1;
    } else if (m.type === 'band') {
      if (m.generation !== generation) return;
      if (m.count !== bandSize(m.band)) throw new Error(`band ${m.band}: ${m.count} values, expected ${bandSize(m.band)}`);
      bands[m.band] = decodeBand(new Uint8Array(m.payload), m.encoding, m.count, m.band);
      schedule();
    } else if (m.type === 'time') {
      // Measurement (tests, docs): band m.band rebuilt m.repeat times from the bands held, not
      // cached or shown; the best of each stage, seconds, as bench/recon_bench reports them.
      const best = { window: Infinity, fft: Infinity, isosurface: Infinity, normals: Infinity, total: Infinity };
      let level = null;
      for (let r = 0; r < m.repeat; ++r) {
        const start = performance.now();
        level = reconstructLevel(bands, frame, m.band);
        best.total = Math.min(best.total, (performance.now() - start) / 1000);
        for (const k of ['window', 'fft', 'isosurface', 'normals']) best[k] = Math.min(best[k], level.seconds[k]);
      }
      self.postMessage({ type: 'timing', band: m.band, grid: level.grid, triangles: level.triangles, best });
    } else if (m.type === 'want') {
      wanted = m.band;
      schedule();
    }
  } catch (e) {
    self.postMessage({ type: 'error', generation, message: `protocol error: a band of the stream does not decode (${e.message})` });
  }
};
