// The page: / lists the models (GET /v1/models); /view/ID streams model ID over the WebSocket
// /v1/stream (subprotocol chihat.v1, proto/README.md), hands every band to the LOD worker
// (lod_worker.js) and draws the levels it returns with three.js. Query of /view/ID:
//   band=B          the band to stream up to and show (default 12)
//   mode=frustum    view-dependent: stream only the triangles in the view, re-requested when
//                   the view has been still for SETTLE_SECONDS (as client/viewer/app.cpp)
//   cam=ex,ey,ez,tx,ty,tz   camera eye and target, model-frame coordinates relative to its centre
//   enc=float64|float32|quantized16
//   final=1         ask for the exact mesh after the last band (StreamRequest.final_mesh, Draco,
//                   decoded by three.js's DRACOLoader) and show it as the last level until the band
//                   slider moves; finalbits=N quantizes its positions to N bits (default 0: lossless)
// window.chihatViewer.status() -> {model, band, complete, triangles, error, final} for tests and
// scripts (final: the final mesh is the level shown; triangles are then its own).

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';

const SETTLE_SECONDS = 0.6;
const DEFAULT_BAND = 12;
// Above this the grid (≈ 4·(b+1) samples per axis, 8 bytes each) outgrows a browser tab.
const MAX_BROWSER_BAND = 48;
const ENCODINGS = { float64: 1, float32: 2, quantized16: 3 };

const state = {
  model: null,        // the model's JSON from /v1/models/ID
  error: '',
  target: DEFAULT_BAND,
  shownBand: -1,
  triangles: 0,
  generation: 0,      // one per selection: a new one forgets the bands of the previous
  streamId: 0,        // the open stream (0: none); continuation streams keep the generation
  streamOpen: false,
  requestedLast: -1,  // the last band asked for in this generation
  tolerance: 0,       // StreamRequest.tolerance (?tolerance=); 0: the server's own
  received: [],       // bands of this generation received
  bytes: 0,
  requestedAt: 0,     // performance.now() of the generation's first request
  lastBandAt: 0,
  firstLevelSeconds: null,
  levels: [],         // {band, grid, triangles, seconds} per level shown
  requests: [],       // every StreamRequest sent, as plain objects
  selection: null,    // the selection of this generation (null: whole model)
  racing: new Set(),  // streams sent a cancel or an update, which may cross their end
  finalMesh: null,    // {bits} when the URL asks for the final mesh, else null
  finalReceived: null, // the generation's final mesh: {band, triangles, vertices, bytes, decodeSeconds}
  finalShown: false,
};
let finalGeometry = null;  // the generation's final mesh, decoded (THREE.BufferGeometry)
let dracoLoader = null;

function showError(message) {
  state.error = message;
  const box = document.getElementById('error');
  box.textContent = message;
  box.hidden = false;
}

async function fetchJson(url) {
  let response;
  try {
    response = await fetch(url, { headers: { Accept: 'application/json' } });
  } catch (e) {
    throw new Error(`the server is gone: ${url} could not be fetched (${e.message})`);
  }
  const body = await response.json().catch(() => null);
  if (!response.ok) throw new Error(body?.message ? `${body.message} (HTTP ${response.status})` : `HTTP ${response.status} for ${url}`);
  return body;
}

// ---------------------------------------------------------------------------------------------
// The model list

async function showList() {
  document.getElementById('list').hidden = false;
  const { models } = await fetchJson('/v1/models');
  const body = document.querySelector('#models tbody');
  for (const m of models) {
    const row = document.createElement('tr');
    const link = document.createElement('a');
    link.href = `/view/${encodeURIComponent(m.id)}`;
    link.textContent = m.name && m.name !== m.id ? `${m.id} (${m.name})` : m.id;
    const cells = [link, m.triangles.toLocaleString('en'), m.volume.toPrecision(6), String(m.bands_available), String(m.max_band)];
    for (const c of cells) {
      const td = document.createElement('td');
      if (typeof c === 'string') td.textContent = c; else td.append(c);
      row.append(td);
    }
    body.append(row);
  }
  if (models.length === 0) body.innerHTML = '<tr><td colspan="5">no models (start chihat-server with --models DIR)</td></tr>';
}

// ---------------------------------------------------------------------------------------------
// The viewer

let proto = null;     // {ClientMessage, ServerMessage}
let socket = null;
let worker = null;
let renderer, scene, camera, controls, mesh = null;
let mode = 'whole';
let timingWaiters = [];  // resolvers of timeLevel(), in the order asked (the worker answers in order)
let lastChange = 0, requestedPose = null, urlPose = null;

async function loadProto() {
  const text = await (await fetch('/web/chihat.proto')).text();
  const root = globalThis.protobuf.parse(text).root;
  return { ClientMessage: root.lookupType('chihat.v1.ClientMessage'), ServerMessage: root.lookupType('chihat.v1.ServerMessage') };
}

function send(message) {
  const ClientMessage = proto.ClientMessage;
  socket.send(ClientMessage.encode(ClientMessage.create(message)).finish());
}

function currentPose() {
  return [...camera.position.toArray(), ...controls.target.toArray()];
}

function samePose(a, b) {
  if (!a || !b) return false;
  const r = state.radius;
  return a.every((v, i) => Math.abs(v - b[i]) <= 1e-4 * r);
}

// The view as a Frustum selection in mesh units (client/viewer/camera.cpp's OrbitCamera::frustum).
function frustumSelection() {
  const c = state.model.frame_centre;
  const direction = new THREE.Vector3();
  camera.getWorldDirection(direction);
  const up = new THREE.Vector3(0, 1, 0).applyQuaternion(camera.quaternion);
  const v = (x, y, z) => ({ x, y, z });
  return {
    frustum: {
      eye: v(camera.position.x + c[0], camera.position.y + c[1], camera.position.z + c[2]),
      direction: v(direction.x, direction.y, direction.z),
      up: v(up.x, up.y, up.z),
      verticalFovDegrees: camera.fov,
      aspect: camera.aspect,
      nearPlane: camera.near,
      farPlane: camera.far,
    },
  };
}

// A new generation: the bands of the old selection are dropped, 0..target requested.
function startGeneration() {
  if (state.streamOpen) {
    send({ cancelStream: { streamId: state.streamId } });
    state.racing.add(state.streamId);
  }
  state.generation += 1;
  state.received = [];
  state.bytes = 0;
  state.shownBand = -1;
  state.firstLevelSeconds = null;
  state.requestedLast = -1;
  state.requestedAt = performance.now();
  state.finalReceived = null;
  state.finalShown = false;
  finalGeometry?.dispose();
  finalGeometry = null;
  state.selection = mode === 'frustum' ? frustumSelection() : null;
  requestedPose = currentPose();
  const m = state.model;
  worker.postMessage({ type: 'reset', generation: state.generation, frame: { centre: m.frame_centre, period: m.frame_period } });
  requestBands(0, state.target);
}

function requestBands(first, last) {
  state.streamId += 1;
  const request = {
    streamId: state.streamId,
    modelId: state.model.id,
    firstBand: first,
    lastBand: last,
    encoding: state.encoding,
  };
  if (state.selection) request.selection = state.selection;
  if (state.tolerance > 0) request.tolerance = state.tolerance;
  // Once per generation: a continuation stream after the mesh arrived does not ask again.
  if (state.finalMesh && !state.finalReceived) {
    request.finalMesh = true;
    request.finalMeshPositionBits = state.finalMesh.bits;
  }
  state.requests.push(JSON.parse(JSON.stringify(request)));
  send({ streamRequest: request });
  state.streamOpen = true;
  state.requestedLast = last;
}

// The band slider: more bands are asked for from the open stream or a continuation stream.
function setTarget(band) {
  state.target = band;
  if (state.finalShown && band !== state.finalReceived.band) {
    state.finalShown = false;  // the slider's level again, once the worker has it
  } else if (!state.finalShown && state.finalReceived && band === state.finalReceived.band) {
    state.finalShown = true;
    showFinal();
  }
  document.getElementById('band-value').textContent = String(band);
  worker.postMessage({ type: 'want', band });
  if (band > state.requestedLast) {
    if (state.streamOpen) {
      send({ updateStreamRange: { streamId: state.streamId, lastBand: band } });
      state.racing.add(state.streamId);
      state.requestedLast = band;
    } else {
      requestBands(state.requestedLast + 1, band);
    }
  }
  updateUrl();
  updatePanel();
}

function contiguousReceived() {
  let b = -1;
  while (state.received[b + 1]) ++b;
  return b;
}

function onServerMessage(data) {
  let message;
  try {
    message = proto.ServerMessage.decode(new Uint8Array(data));
  } catch (e) {
    showError(`protocol error: a frame from the server is not a chihat.v1 ServerMessage (${e.message})`);
    socket.close(1002, 'protocol error');
    return;
  }
  if (message.kind === 'band') {
    const band = message.band;
    if (band.streamId !== state.streamId) return;  // a cancelled stream's bands still in flight
    state.received[band.band] = true;
    state.bytes += band.payload.length;
    state.lastBandAt = performance.now();
    const payload = band.payload.slice().buffer;  // its own buffer, transferred to the worker
    worker.postMessage({ type: 'band', generation: state.generation, band: band.band, encoding: band.encoding,
                         count: band.count, payload }, [payload]);
  } else if (message.kind === 'finalMesh') {
    if (message.finalMesh.streamId === state.streamId) onFinalMesh(message.finalMesh, state.generation);
  } else if (message.kind === 'endOfStream') {
    if (message.endOfStream.streamId === state.streamId) {
      state.streamOpen = false;
      // An UpdateStreamRange that crossed the stream's end was not applied: ask for the rest.
      const next = contiguousReceived() + 1;
      if (!message.endOfStream.cancelled && next <= state.requestedLast) requestBands(next, state.requestedLast);
    }
  } else if (message.kind === 'error') {
    const e = message.error;
    const codes = ['unspecified', 'invalid argument', 'I/O', 'parse', 'limit', 'invalid mesh', 'not found', 'internal',
                   'protocol', 'overloaded'];
    const noStream = e.streamId === undefined || e.streamId === null;
    // A cancel or an update that crossed the end of its stream: the server answers that the
    // stream is not open (without its id); the EndOfStream already covers it.
    const racing = noStream && e.code === 6 && /stream (\d+) is not open/.exec(e.message);
    if (racing && state.racing.has(Number(racing[1]))) return;
    if (noStream || e.streamId === state.streamId) {
      if (e.streamId === state.streamId) state.streamOpen = false;
      showError(`server error (${codes[e.code] ?? e.code}): ${e.message}`);
    }
  }
  updatePanel();
}

// Shows `geometry` (the level's, or the final mesh's, which is kept and not disposed here).
function showGeometry(geometry) {
  if (mesh) {
    if (mesh.geometry !== finalGeometry) mesh.geometry.dispose();
    mesh.geometry = geometry;
  } else {
    mesh = new THREE.Mesh(geometry, new THREE.MeshStandardMaterial({ color: 0xd8b47a, roughness: 0.55, metalness: 0.05 }));
    scene.add(mesh);
  }
}

// The final mesh (Draco): decoded by three.js's DRACOLoader (its WebAssembly decoder in a worker
// of its own), moved to the model-frame coordinates the levels use, shown as the last level.
function onFinalMesh(final, generation) {
  const started = performance.now();
  const band = state.requestedLast;
  const bytes = final.draco.slice().buffer;
  dracoLoader.parse(bytes, (geometry) => {
    if (generation !== state.generation) { geometry.dispose(); return; }
    const triangles = geometry.index ? geometry.index.count / 3 : geometry.attributes.position.count / 3;
    const count = (v) => (typeof v === 'number' ? v : Number(String(v)));  // uint64: a number, or a Long
    if (triangles !== count(final.triangleCount) || geometry.attributes.position.count !== count(final.vertexCount)) {
      geometry.dispose();
      showError(`protocol error: the final mesh decodes to ${triangles} triangles and ${geometry.attributes.position.count} ` +
                `vertices, the message says ${final.triangleCount} and ${final.vertexCount}`);
      return;
    }
    const c = state.model.frame_centre;
    geometry.translate(-c[0], -c[1], -c[2]);
    geometry.computeVertexNormals();
    geometry.computeBoundingSphere();
    finalGeometry = geometry;
    state.finalReceived = { band, triangles, vertices: geometry.attributes.position.count, bytes: final.draco.length,
                            decodeSeconds: (performance.now() - started) / 1000 };
    state.finalShown = state.target === band;
    if (state.finalShown) showFinal();
    updatePanel();
  }, (e) => showError(`the final mesh does not decode: ${e?.message ?? e}`));
}

function showFinal() {
  showGeometry(finalGeometry);
  const f = state.finalReceived;
  state.triangles = f.triangles;
  document.getElementById('level').textContent =
    `final mesh (exact${state.finalMesh.bits ? `, ${state.finalMesh.bits}-bit positions` : ''}): ` +
    `${f.triangles.toLocaleString('en')} triangles\n${(f.bytes / 1024).toFixed(1)} KiB Draco, decoded in ` +
    `${(f.decodeSeconds * 1000).toFixed(0)} ms`;
}

function onLevel(level) {
  if (level.generation !== state.generation) return;
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(level.positions, 3));
  geometry.setAttribute('normal', new THREE.BufferAttribute(level.normals, 3));
  geometry.setIndex(new THREE.BufferAttribute(level.indices, 1));
  geometry.computeBoundingSphere();
  state.shownBand = level.band;
  state.levels.push({ band: level.band, grid: level.grid, triangles: level.triangles, seconds: level.seconds,
                      totalSeconds: level.totalSeconds, generation: level.generation,
                      sinceRequestSeconds: (performance.now() - state.requestedAt) / 1000 });
  if (state.finalShown) {  // a level finished after the final mesh arrived: the mesh stays
    geometry.dispose();
    updatePanel();
    return;
  }
  showGeometry(geometry);
  state.triangles = level.triangles;
  if (state.firstLevelSeconds === null) state.firstLevelSeconds = (performance.now() - state.requestedAt) / 1000;
  const s = level.seconds;
  document.getElementById('level').textContent =
    `level: band ${level.band}, grid ${level.grid}³, ${level.triangles.toLocaleString('en')} triangles\n` +
    `reconstructed in ${(level.totalSeconds * 1000).toFixed(0)} ms (FFT ${(s.fft * 1000).toFixed(0)}, ` +
    `isosurface ${(s.isosurface * 1000).toFixed(0)} ms)`;
  updatePanel();
}

function updatePanel() {
  const got = state.received.filter(Boolean).length;
  const seconds = state.lastBandAt > state.requestedAt ? (state.lastBandAt - state.requestedAt) / 1000 : 0;
  const what = state.selection ? 'view frustum' : 'whole model';
  document.getElementById('progress').textContent =
    `${what}: ${got} of ${state.target + 1} bands, ${(state.bytes / 1024).toFixed(1)} KiB in ${seconds.toFixed(2)} s` +
    (state.firstLevelSeconds !== null ? `\nfirst level after ${(state.firstLevelSeconds * 1000).toFixed(0)} ms` : '');
}

function updateUrl() {
  const q = new URLSearchParams(location.search);
  q.set('band', String(state.target));
  if (mode === 'frustum') q.set('mode', 'frustum'); else q.delete('mode');
  if (state.finalMesh) q.set('final', '1'); else q.delete('final');
  if (camera) {
    urlPose = currentPose();
    q.set('cam', urlPose.map((v) => v.toPrecision(5)).join(','));
  }
  history.replaceState(null, '', `${location.pathname}?${q}`);
}

function frameCamera() {
  const m = state.model;
  const c = m.frame_centre;
  const size = [0, 1, 2].map((i) => m.bbox_max[i] - m.bbox_min[i]);
  const mid = [0, 1, 2].map((i) => 0.5 * (m.bbox_max[i] + m.bbox_min[i]) - c[i]);
  state.radius = 0.5 * Math.hypot(...size) || 1;
  const q = new URLSearchParams(location.search).get('cam');
  const cam = q ? q.split(',').map(Number) : null;
  if (cam && cam.length === 6 && cam.every(Number.isFinite)) {
    camera.position.set(cam[0], cam[1], cam[2]);
    controls.target.set(cam[3], cam[4], cam[5]);
  } else {
    // As the native viewer: yaw 0.6, pitch 0.35, the bounding sphere filling ~80 % of the height.
    const distance = state.radius / Math.sin(THREE.MathUtils.degToRad(camera.fov) / 2) * 1.2;
    const yaw = 0.6, pitch = 0.35;
    controls.target.set(...mid);
    camera.position.set(mid[0] + distance * Math.cos(pitch) * Math.sin(yaw), mid[1] + distance * Math.sin(pitch),
                        mid[2] + distance * Math.cos(pitch) * Math.cos(yaw));
  }
  controls.update();
}

// Near and far bracket the framed sphere seen from the eye (camera.cpp), so that the frustum
// selection holds the whole model when it is all in view.
function updateClipping() {
  const d = camera.position.length();
  camera.near = Math.max(d - 2 * state.radius, state.radius * 0.005);
  camera.far = d + 2 * state.radius;
  camera.updateProjectionMatrix();
}

function resize() {
  const host = document.getElementById('canvas-host');
  const w = host.clientWidth || 1, h = host.clientHeight || 1;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}

function animate() {
  requestAnimationFrame(animate);
  controls.update();
  updateClipping();
  const settled = (performance.now() - lastChange) / 1000 >= SETTLE_SECONDS;
  if (settled && mode === 'frustum' && !samePose(currentPose(), requestedPose)) startGeneration();
  // The shareable URL follows the settled view (replaceState, not on every frame of a drag).
  if (settled && !samePose(currentPose(), urlPose)) updateUrl();
  renderer.render(scene, camera);
}

function openSocket() {
  return new Promise((resolve, reject) => {
    const url = `${location.protocol === 'https:' ? 'wss:' : 'ws:'}//${location.host}/v1/stream`;
    socket = new WebSocket(url, 'chihat.v1');
    socket.binaryType = 'arraybuffer';
    let opened = false;
    socket.onopen = () => { opened = true; resolve(); };
    socket.onmessage = (event) => {
      if (typeof event.data === 'string') {
        showError('protocol error: the server sent a text frame');
        return;
      }
      onServerMessage(event.data);
    };
    socket.onclose = (event) => {
      state.streamOpen = false;
      if (event.code === 1002 && state.error) return;
      const why = event.reason ? `: ${event.reason}` : '';
      const message = opened ? `the server is gone: the stream connection closed (code ${event.code}${why})`
                             : `the server is gone: cannot open ${url} (code ${event.code}${why})`;
      if (!opened) reject(new Error(message)); else showError(message);
    };
  });
}

async function showViewer(id) {
  document.getElementById('viewer').hidden = false;
  state.modelId = id;
  const q = new URLSearchParams(location.search);
  mode = q.get('mode') === 'frustum' ? 'frustum' : 'whole';
  // quantized16 unless asked: float32's levels at half the bytes (docs/PERFORMANCE.md).
  state.encoding = ENCODINGS[q.get('enc')] ?? ENCODINGS.quantized16;
  // tolerance=T: the server's full-spectrum bands within T·V/L³ (its own when absent); the
  // server refuses values outside its bounds with an error the page shows.
  state.tolerance = q.has('tolerance') ? Number(q.get('tolerance')) : 0;
  if (!Number.isFinite(state.tolerance)) throw new Error(`tolerance must be a number, got '${q.get('tolerance')}'`);
  if (q.get('final') === '1') {
    const bits = Number.parseInt(q.get('finalbits') ?? '0', 10);
    state.finalMesh = { bits: Number.isInteger(bits) && bits >= 0 && bits <= 30 ? bits : 0 };
    dracoLoader = new DRACOLoader();
    dracoLoader.setDecoderPath('/web/vendor/draco/');
    dracoLoader.setDecoderConfig({ type: 'wasm' });
  }
  try {
    state.model = await fetchJson(`/v1/models/${encodeURIComponent(id)}`);
  } catch (e) {
    throw new Error(`unknown model '${id}': ${e.message}`);
  }
  const m = state.model;
  const top = Math.min(m.max_band, MAX_BROWSER_BAND);
  const asked = Number.parseInt(q.get('band') ?? '', 10);
  state.target = Number.isInteger(asked) ? Math.max(0, Math.min(asked, top)) : Math.min(DEFAULT_BAND, top);
  document.getElementById('model-name').textContent = m.name && m.name !== m.id ? `${m.id} (${m.name})` : m.id;
  document.title = `${m.id} · chihat`;
  const slider = document.getElementById('band');
  slider.max = String(top);
  slider.value = String(state.target);
  document.getElementById('band-value').textContent = String(state.target);
  slider.addEventListener('input', () => setTarget(Number(slider.value)));
  const select = document.getElementById('mode');
  select.value = mode;
  select.addEventListener('change', () => { mode = select.value; startGeneration(); updateUrl(); });

  renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
  renderer.setClearColor(0x212328);
  document.getElementById('canvas-host').append(renderer.domElement);
  scene = new THREE.Scene();
  camera = new THREE.PerspectiveCamera(45, 1, 0.01, 100);
  scene.add(new THREE.HemisphereLight(0xeef2ff, 0x30281e, 1.4));
  const light = new THREE.DirectionalLight(0xffffff, 1.6);
  light.position.set(0.5, 1, 0.8);
  camera.add(light);  // a headlight: the lit side is the one in view
  scene.add(camera);
  controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  controls.addEventListener('change', () => { lastChange = performance.now(); });
  frameCamera();
  resize();
  updateClipping();
  window.addEventListener('resize', resize);

  proto = await loadProto();
  worker = new Worker('/web/lod_worker.js', { type: 'module' });
  worker.onmessage = (event) => {
    if (event.data.type === 'level') onLevel(event.data);
    else if (event.data.type === 'timing') timingWaiters.shift()?.(event.data);
    else if (event.data.type === 'error') showError(event.data.message);
  };
  worker.onerror = (event) => showError(`the reconstruction worker failed: ${event.message}`);
  await openSocket();
  worker.postMessage({ type: 'want', band: state.target });
  startGeneration();
  updateUrl();
  animate();
}

// Fraction of canvas pixels that differ from the background, for tests: 0 when nothing is drawn.
function coverage() {
  if (!renderer) return 0;
  renderer.render(scene, camera);
  const gl = renderer.getContext();
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
  const pixels = new Uint8Array(4 * w * h);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
  let drawn = 0;
  for (let i = 0; i < pixels.length; i += 4) {
    if (Math.abs(pixels[i] - 0x21) + Math.abs(pixels[i + 1] - 0x23) + Math.abs(pixels[i + 2] - 0x28) > 6) ++drawn;
  }
  return drawn / (w * h);
}

window.chihatViewer = {
  status: () => ({
    model: state.model?.id ?? state.modelId ?? null,
    band: state.shownBand,
    complete: state.model !== null && state.shownBand === state.target && contiguousReceived() >= state.target,
    triangles: state.triangles,
    error: state.error,
    final: state.finalShown,
  }),
  // The final mesh received in this generation (null before): {band, triangles, vertices, bytes, decodeSeconds}.
  finalMesh: () => state.finalReceived,
  // For tests and figures: what was asked of the server and how long the levels took.
  requests: () => state.requests,
  levels: () => state.levels,
  figures: () => ({ firstLevelSeconds: state.firstLevelSeconds, bytes: state.bytes, bands: state.received.filter(Boolean).length }),
  coverage,
  // Reconstructs `band` (its bands received) `repeat` times in the worker, resolving to the best
  // time of each stage in seconds: the figure docs/web-viewer.md sets beside recon_bench.
  timeLevel: (band, repeat = 3) => new Promise((resolve) => {
    timingWaiters.push(resolve);
    worker.postMessage({ type: 'time', band, repeat });
  }),
  setBand: (band) => { document.getElementById('band').value = String(band); setTarget(band); },
  setMode: (m) => { const s = document.getElementById('mode'); s.value = m; s.dispatchEvent(new Event('change')); },
  // Orbits the camera about its target by `radians` of azimuth and scales its distance by
  // `scale`, as a drag and a wheel turn would.
  orbit: (radians, scale = 1) => {
    const offset = camera.position.clone().sub(controls.target).multiplyScalar(scale);
    offset.applyAxisAngle(new THREE.Vector3(0, 1, 0), radians);
    camera.position.copy(controls.target).add(offset);
    controls.update();
    lastChange = performance.now();
  },
};

const match = location.pathname.match(/^\/view\/([^/]+)\/?$/);
(match ? showViewer(decodeURIComponent(match[1])) : showList()).catch((e) => showError(e.message));
