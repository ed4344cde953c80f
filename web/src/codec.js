// Band payload decoding: the layouts of common/bands/include/chihat/bands/band_codec.hpp and
// proto/README.md, little-endian, packed:
//   float64      count × (re, im) binary64                    16 bytes per value
//   float32      count × (re, im) binary32                     8 bytes per value
//   quantized16  scale s (binary64), then count × (q_re, q_im) int16; v = q · s / 32767
// Payloads come from the network and are checked as the C++ decoder checks them: exact size,
// finite values, a finite non-negative scale, no q = -32768, no non-zero q under s = 0. Errors
// are Error objects whose message names the band, worded as the C++ messages.
// Pure functions. O(count).

// The wire enum chihat.v1.Encoding (UNSPECIFIED means float32).
export const Encoding = Object.freeze({ UNSPECIFIED: 0, FLOAT64: 1, FLOAT32: 2, QUANTIZED16: 3 });
export const QUANTIZED16_LEVELS = 32767;

const NAMES = { 1: 'float64', 2: 'float32', 3: 'quantized16' };

export function encodingName(encoding) {
  return NAMES[encoding === Encoding.UNSPECIFIED ? Encoding.FLOAT32 : encoding];
}

export function encodedSize(encoding, count) {
  switch (encoding === Encoding.UNSPECIFIED ? Encoding.FLOAT32 : encoding) {
    case Encoding.FLOAT64: return 16 * count;
    case Encoding.FLOAT32: return 8 * count;
    case Encoding.QUANTIZED16: return 8 + 4 * count;
    default: throw new Error(`unsupported band encoding ${encoding}`);
  }
}

// Decodes `payload` (Uint8Array) of `count` values into a Float64Array [re0, im0, re1, ...].
export function decodeBand(payload, encoding, count, band) {
  const prefix = `band ${band}: `;
  if (encoding === Encoding.UNSPECIFIED) encoding = Encoding.FLOAT32;
  if (!NAMES[encoding]) throw new Error(`${prefix}unsupported encoding ${encoding}`);
  const expected = encodedSize(encoding, count);
  if (payload.byteLength !== expected) {
    let message = `${prefix}payload of ${payload.byteLength} bytes, expected ${expected} for ${count} ` +
                  `${NAMES[encoding]} values`;
    if (encoding === Encoding.QUANTIZED16) message += ' (8-byte scale + 4 per value)';
    throw new Error(message);
  }
  const view = new DataView(payload.buffer, payload.byteOffset, payload.byteLength);
  const out = new Float64Array(2 * count);
  if (encoding === Encoding.FLOAT64) {
    for (let i = 0; i < 2 * count; ++i) out[i] = view.getFloat64(8 * i, true);
  } else if (encoding === Encoding.FLOAT32) {
    for (let i = 0; i < 2 * count; ++i) out[i] = view.getFloat32(4 * i, true);
  } else {
    const s = view.getFloat64(0, true);
    if (!Number.isFinite(s) || s < 0) throw new Error(`${prefix}quantized16 scale is not a finite non-negative number`);
    if (!Number.isFinite(s * QUANTIZED16_LEVELS)) {
      throw new Error(`${prefix}quantized16 scale ${s} is too large to decode (q * s would overflow)`);
    }
    for (let i = 0; i < count; ++i) {
      const qr = view.getInt16(8 + 4 * i, true), qi = view.getInt16(10 + 4 * i, true);
      if (qr === -32768 || qi === -32768) throw new Error(`${prefix}value ${i} holds the unused quantized level -32768`);
      if (s === 0 && (qr !== 0 || qi !== 0)) throw new Error(`${prefix}value ${i} is non-zero under a zero scale`);
      out[2 * i] = qr * s / QUANTIZED16_LEVELS;
      out[2 * i + 1] = qi * s / QUANTIZED16_LEVELS;
    }
    return out;
  }
  for (let i = 0; i < 2 * count; ++i) {
    if (!Number.isFinite(out[i])) throw new Error(`${prefix}value ${i >> 1} is not finite`);
  }
  return out;
}
