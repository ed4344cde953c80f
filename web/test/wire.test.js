// The page's protobuf path (protobufjs parsing chihat.proto at run time, as app.js does) against
// proto/wire's C++ messages: a ServerMessage{Band} in each encoding decodes to the values the C++
// codec decodes, and the frustum StreamRequest the page builds serializes to the C++ bytes.
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { test } from 'node:test';

import { decodeBand } from '../src/codec.js';
import { bytes, vectors } from './vectors.js';

const require = createRequire(import.meta.url);
let protobuf = null;
try {
  protobuf = require('protobufjs');
} catch {
  // web/node_modules missing: scripts/setup --with-web installs it.
}
const skip = protobuf ? false : 'protobufjs is not installed (scripts/setup --with-web)';

function types() {
  const text = readFileSync(new URL('../../proto/chihat/v1/chihat.proto', import.meta.url), 'utf8');
  const root = protobuf.parse(text).root;
  return { ClientMessage: root.lookupType('chihat.v1.ClientMessage'), ServerMessage: root.lookupType('chihat.v1.ServerMessage') };
}

test('a Band of every encoding decodes to the C++ values', { skip }, () => {
  const { ServerMessage } = types();
  assert.equal(vectors.wire_bands.length, 3);
  for (const v of vectors.wire_bands) {
    const message = ServerMessage.decode(bytes(v.message));
    assert.equal(message.kind, 'band');
    const band = message.band;
    assert.equal(band.streamId, 3);
    assert.equal(band.modelId, 'knight-1k');
    assert.equal(band.band, 5);
    assert.equal(band.encoding, v.encoding);
    assert.equal(band.scale, v.scale);
    const values = decodeBand(band.payload, band.encoding, band.count, band.band);
    assert.deepEqual(Array.from(values), v.values);
  }
});

test('the frustum StreamRequest serializes to the C++ bytes', { skip }, () => {
  const { ClientMessage } = types();
  const v = vectors.wire_request;
  const encoded = ClientMessage.encode(ClientMessage.create({ streamRequest: v.fields })).finish();
  assert.equal(Buffer.from(encoded).toString('hex'), v.message);
  const back = ClientMessage.decode(bytes(v.message));
  assert.equal(back.kind, 'streamRequest');
  assert.equal(back.streamRequest.selection.frustum.verticalFovDegrees, 45);
});
