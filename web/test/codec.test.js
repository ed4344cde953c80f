// The JS band decoder (web/src/codec.js) against the C++ codec (band_codec.hpp): every encoding
// decodes to the values C++ decodes, bit for bit, and corrupt payloads are refused with the
// C++ decoder's message.
import assert from 'node:assert/strict';
import { test } from 'node:test';

import { bandSize, bandWavenumbers, cumulativeSize } from '../src/bands.js';
import { decodeBand, encodedSize, Encoding } from '../src/codec.js';
import { bytes, vectors } from './vectors.js';

test('band sizes match the C++ bands the vectors hold', () => {
  vectors.bands.forEach((values, b) => assert.equal(bandSize(b), values.length / 2, `band ${b}`));
  assert.equal(bandSize(0), 1);
  assert.deepEqual(Array.from(bandWavenumbers(0)), [0, 0, 0]);
  // Band 1: |k|² from 1 to 3, representatives only, in canonical order.
  const first = Array.from(bandWavenumbers(1).slice(0, 9));
  assert.deepEqual(first, [0, 0, 1, 0, 1, 0, 1, 0, 0]);
  assert.equal(cumulativeSize(10), vectors.bands.reduce((n, v) => n + v.length / 2, 0));
});

test('every encoding decodes to the C++ values exactly', () => {
  const seen = new Set();
  for (const v of vectors.codec) {
    const payload = bytes(v.payload);
    assert.equal(payload.length, encodedSize(v.encoding, v.count), `${v.name} band ${v.band} size`);
    const decoded = decodeBand(payload, v.encoding, v.count, v.band);
    assert.equal(decoded.length, v.values.length);
    for (let i = 0; i < decoded.length; ++i) {
      assert.equal(decoded[i], v.values[i], `${v.name} band ${v.band} component ${i}`);
    }
    seen.add(v.name);
  }
  assert.deepEqual([...seen].sort(), ['float32', 'float64', 'quantized16']);
});

test('unspecified means float32', () => {
  const v = vectors.codec.find((c) => c.name === 'float32' && c.band === 5);
  assert.deepEqual(decodeBand(bytes(v.payload), Encoding.UNSPECIFIED, v.count, v.band), decodeBand(bytes(v.payload), Encoding.FLOAT32, v.count, v.band));
});

test('corrupt payloads are refused with the C++ message', () => {
  assert.ok(vectors.codec_errors.length >= 5);
  for (const v of vectors.codec_errors) {
    assert.throws(() => decodeBand(bytes(v.payload), v.encoding, v.count, v.band), (e) => {
      assert.equal(e.message, v.message);
      return true;
    });
  }
  assert.throws(() => decodeBand(new Uint8Array(8), 7, 1, 3), /band 3: unsupported encoding 7/);
});
