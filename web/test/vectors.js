// The reference vectors tests/web/web_vectors.cpp writes (ctest's web.vectors fixture), from
// $CHIHAT_WEB_VECTORS.
import { readFileSync } from 'node:fs';
import { join } from 'node:path';

export const dir = process.env.CHIHAT_WEB_VECTORS;
if (!dir) throw new Error('CHIHAT_WEB_VECTORS is not set: run through ctest (web.units), which writes the vectors first');

export const vectors = JSON.parse(readFileSync(join(dir, 'vectors.json'), 'utf8'));

export function bytes(hex) {
  const out = new Uint8Array(hex.length / 2);
  for (let i = 0; i < out.length; ++i) out[i] = Number.parseInt(hex.substr(2 * i, 2), 16);
  return out;
}

export function field(name) {
  const buffer = readFileSync(join(dir, name));
  return new Float64Array(buffer.buffer.slice(buffer.byteOffset, buffer.byteOffset + buffer.byteLength));
}
