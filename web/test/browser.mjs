// The web viewer in a real browser: Debian's headless Chromium (no browser download), driven by
// playwright-core, against a real chihat-server started here on a free port with the
// repository's samples/. Registered by tests/web/CMakeLists.txt (web.browser), which sets:
//   CHIHAT_SERVER, CHIHAT_WEB_ROOT, CHIHAT_MODELS, CHIHAT_CHROMIUM, CHIHAT_WEB_FIGURES
// Writes into CHIHAT_WEB_FIGURES the screenshot docs/figures/web-viewer.png is copied from and
// figures.json (time to first level, reconstruction time per level) for docs/web-viewer.md.
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdirSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { after, before, test } from 'node:test';

import { chromium } from 'playwright-core';

const env = (name) => {
  const value = process.env[name];
  if (!value) throw new Error(`${name} is not set: run through ctest (web.browser)`);
  return value;
};
const figuresDir = env('CHIHAT_WEB_FIGURES');
mkdirSync(figuresDir, { recursive: true });
const figures = {};

let server, base, browser;

function startServer(webRoot = ['--web-root', env('CHIHAT_WEB_ROOT')], extra = []) {
  return new Promise((resolve, reject) => {
    const child = spawn(env('CHIHAT_SERVER'), ['--port', '0', '--models', env('CHIHAT_MODELS'), ...webRoot, ...extra,
                                               '--rate-limit', '0', '--log-level', 'warn',
                                               // Another origin only: the page's own must still be let in.
                                               '--cors-origin', 'https://elsewhere.example'], { stdio: ['ignore', 'pipe', 'inherit'] });
    let out = '';
    const timer = setTimeout(() => reject(new Error(`chihat-server printed no address in 30 s: ${out}`)), 30000);
    child.stdout.on('data', (chunk) => {
      out += chunk;
      const m = out.match(/listening on (http:\/\/\S+)/);
      if (m) { clearTimeout(timer); resolve({ child, url: m[1] }); }
    });
    child.on('exit', (code) => reject(new Error(`chihat-server exited with ${code} before listening: ${out}`)));
  });
}

before(async () => {
  ({ child: server, url: base } = await startServer());
  browser = await chromium.launch({
    executablePath: env('CHIHAT_CHROMIUM'),
    // Root in CI: no sandbox. WebGL without a GPU: SwiftShader through ANGLE.
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'],
  });
});

after(async () => {
  await browser?.close();
  if (server && server.exitCode === null) server.kill('SIGTERM');
  writeFileSync(join(figuresDir, 'figures.json'), JSON.stringify(figures, null, 2));
});

async function newPage() {
  const page = await browser.newPage({ viewport: { width: 960, height: 640 } });
  const problems = [];
  page.on('pageerror', (e) => problems.push(e.message));
  page.problems = problems;
  return page;
}

const status = (page) => page.evaluate(() => window.chihatViewer.status());

async function waitForBand(page, band, timeout = 60000) {
  await page.waitForFunction((b) => {
    const s = window.chihatViewer?.status();
    return s && (s.error || (s.complete && s.band === b));
  }, band, { timeout, polling: 100 });
  const s = await status(page);
  assert.equal(s.error, '', `no error while waiting for band ${band}`);
  assert.equal(s.band, band);
  return s;
}

test('without --web-root the server finds the files the build assembled, with ETags', async () => {
  const { child, url } = await startServer([]);
  try {
    const page = await fetch(`${url}/`);
    assert.equal(page.status, 200);
    assert.match(page.headers.get('content-type'), /^text\/html/);
    assert.match(await page.text(), /chihat/);
    const script = await fetch(`${url}/web/app.js`);
    assert.equal(script.status, 200);
    assert.match(script.headers.get('content-type'), /^text\/javascript/);
    const etag = script.headers.get('etag');
    assert.ok(etag);
    const again = await fetch(`${url}/web/app.js`, { headers: { 'If-None-Match': etag } });
    assert.equal(again.status, 304);
    assert.equal((await fetch(`${url}/web/..%2fCMakeCache.txt`)).status, 400);
  } finally {
    child.kill('SIGTERM');
  }
});

test('the model list shows every sample with its figures and links to the viewer', async () => {
  const page = await newPage();
  const response = await page.goto(`${base}/`);
  assert.equal(response.status(), 200);
  assert.match(response.headers()['content-type'], /^text\/html/);
  await page.waitForSelector('#models tbody tr a');
  const rows = await page.$$eval('#models tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
  const ids = rows.map((r) => r[0]);
  for (const id of ['bob-11k', 'plate-holes-1k', 'spot-6k']) assert.ok(ids.some((t) => t.startsWith(id)), `${id} listed: ${ids}`);
  const plate = rows.find((r) => r[0].startsWith('plate-holes-1k'));
  assert.ok(Number(plate[1].replace(/,/g, '')) > 500, `triangles column: ${plate}`);
  await page.click('text=plate-holes-1k');
  await page.waitForURL(/\/view\/plate-holes-1k/);
  await waitForBand(page, 12);
  assert.deepEqual(page.problems, []);
  await page.close();
});

test('levels of detail: band 4, then 10, drawn and different', async () => {
  const page = await newPage();
  await page.goto(`${base}/view/spot-6k?band=4`);
  const s4 = await waitForBand(page, 4);
  assert.equal(s4.model, 'spot-6k');
  assert.ok(s4.triangles > 100, `band 4 has ${s4.triangles} triangles`);
  const coverage4 = await page.evaluate(() => window.chihatViewer.coverage());
  assert.ok(coverage4 > 0.03, `band 4 covers ${coverage4} of the canvas`);
  const shot4 = await page.locator('canvas').screenshot();
  figures.firstLevelSeconds = (await page.evaluate(() => window.chihatViewer.figures())).firstLevelSeconds;
  // The first level with a surface (band 0 alone is a constant below 1/2: no triangles).
  figures.firstSurface = (await page.evaluate(() => window.chihatViewer.levels())).find((l) => l.triangles > 0);

  await page.evaluate(() => window.chihatViewer.setBand(10));
  const s10 = await waitForBand(page, 10);
  assert.ok(s10.triangles > s4.triangles, `band 10 (${s10.triangles}) finer than band 4 (${s4.triangles})`);
  const coverage10 = await page.evaluate(() => window.chihatViewer.coverage());
  assert.ok(coverage10 > 0.03, `band 10 covers ${coverage10}`);
  const shot10 = await page.locator('canvas').screenshot();
  assert.notDeepEqual(shot4, shot10, 'the screenshots at bands 4 and 10 differ');
  // Raising the band kept bands 0..4: the open stream was extended (UpdateStreamRange), or, once
  // it had ended, a continuation asked for bands 5..10 only.
  const requests = await page.evaluate(() => window.chihatViewer.requests());
  assert.equal(requests[0].encoding, 3, 'quantized16 unless ?enc= names another');
  assert.equal(requests[0].firstBand ?? 0, 0);
  assert.equal(requests[0].lastBand, 4);
  assert.ok(requests.length <= 2, JSON.stringify(requests));
  if (requests.length === 2) {
    assert.equal(requests[1].firstBand, 5);
    assert.equal(requests[1].lastBand, 10);
    assert.equal(requests[1].selection, undefined);
  }
  assert.ok(/band=10/.test(page.url()) && /cam=[-0-9.e]+((,|%2C)[-0-9.e]+){5}/.test(page.url()),
            `the URL carries the band and the camera: ${page.url()}`);
  assert.deepEqual(page.problems, []);
  await page.close();
});

test('final=1: the exact mesh arrives after the last band (Draco, three.js DRACOLoader) and is shown', async () => {
  const wasm = await fetch(`${base}/web/vendor/draco/draco_decoder.wasm`);
  assert.equal(wasm.status, 200);
  assert.equal(wasm.headers.get('content-type'), 'application/wasm');
  const page = await newPage();
  await page.goto(`${base}/view/spot-6k?band=6&final=1`);
  await page.waitForFunction(() => { const s = window.chihatViewer?.status(); return s && (s.error || s.final); },
                             null, { timeout: 60000, polling: 100 });
  const s = await status(page);
  assert.equal(s.error, '');
  assert.equal(s.final, true);
  assert.equal(s.triangles, 5856, 'the model\'s own triangles');
  const final = await page.evaluate(() => window.chihatViewer.finalMesh());
  assert.equal(final.band, 6);
  assert.equal(final.triangles, 5856);
  assert.ok(final.bytes > 1000, JSON.stringify(final));
  figures.finalMesh = final;
  const requests = await page.evaluate(() => window.chihatViewer.requests());
  assert.equal(requests[0].finalMesh, true);
  const coverage = await page.evaluate(() => window.chihatViewer.coverage());
  assert.ok(coverage > 0.03, `the final mesh covers ${coverage} of the canvas`);
  // The slider brings the levels back; the last band shows the final mesh again.
  await page.evaluate(() => window.chihatViewer.setBand(4));
  const s4 = await waitForBand(page, 4);
  assert.equal(s4.final, false);
  assert.notEqual(s4.triangles, 5856);
  await page.evaluate(() => window.chihatViewer.setBand(6));
  assert.equal((await status(page)).final, true);
  assert.match(page.url(), /final=1/);
  assert.deepEqual(page.problems, []);
  await page.close();
});

test('?tolerance= asks for looser full-spectrum bands; a value out of the server\'s bounds shows its error', async () => {
  const page = await newPage();
  await page.goto(`${base}/view/bob-11k?band=6&tolerance=1e-8`);
  const s = await waitForBand(page, 6);
  assert.equal(s.error, '');
  const requests = await page.evaluate(() => window.chihatViewer.requests());
  assert.equal(requests[0].tolerance, 1e-8, JSON.stringify(requests[0]));
  await page.close();
  const refused = await newPage();
  await refused.goto(`${base}/view/bob-11k?band=6&tolerance=1e-2`);
  await refused.waitForFunction(() => window.chihatViewer?.status()?.error, null, { timeout: 60000, polling: 100 });
  assert.match((await status(refused)).error, /tolerance/i);
  await refused.close();
});

test('raising the band while the stream is open extends it (UpdateStreamRange)', async () => {
  // 16 KiB/s per stream: bands 0..12 of spot-6k (36 KB of float32) take about 2 s, time enough
  // to raise the band before the stream ends, on a loaded machine too.
  const { child, url } = await startServer(undefined, ['--max-stream-rate', '16384']);
  try {
    const page = await newPage();
    await page.goto(`${url}/view/spot-6k?band=12&enc=float32`);
    await page.waitForFunction(() => window.chihatViewer.figures().bands >= 2);
    await page.evaluate(() => window.chihatViewer.setBand(16));
    await waitForBand(page, 16);
    const requests = await page.evaluate(() => window.chihatViewer.requests());
    assert.equal(requests.length, 1, `one stream, extended: ${JSON.stringify(requests)}`);
    assert.equal(requests[0].encoding, 2, '?enc=float32 asks for float32');
    assert.equal((await page.evaluate(() => window.chihatViewer.figures())).bands, 17);
    assert.deepEqual(page.problems, []);
    await page.close();
  } finally {
    child.kill('SIGTERM');
  }
});

test('frustum mode requests the view, and again once a moved view settles', async () => {
  const page = await newPage();
  await page.goto(`${base}/view/bob-11k?band=8`);
  await waitForBand(page, 8);
  const whole = await status(page);
  await page.evaluate(() => window.chihatViewer.setMode('frustum'));
  await page.waitForFunction(() => window.chihatViewer.requests().length === 2);
  let requests = await page.evaluate(() => window.chihatViewer.requests());
  assert.equal(requests[0].selection, undefined, 'whole model first');
  const first = requests[1].selection?.frustum;
  assert.ok(first, `the second request is a frustum: ${JSON.stringify(requests[1])}`);
  assert.ok(first.verticalFovDegrees > 0 && first.aspect > 1 && first.nearPlane > 0 && first.farPlane > first.nearPlane);
  await waitForBand(page, 8);
  // Turn the view a quarter round and move in: part of the model leaves the view.
  await page.evaluate(() => window.chihatViewer.orbit(Math.PI / 2, 0.4));
  await page.waitForFunction(() => window.chihatViewer.requests().length === 3, null, { timeout: 10000 });
  requests = await page.evaluate(() => window.chihatViewer.requests());
  const moved = requests[2].selection.frustum;
  assert.ok(Math.hypot(moved.eye.x - first.eye.x, moved.eye.y - first.eye.y, moved.eye.z - first.eye.z) > 0.1,
            `the eye moved: ${JSON.stringify(first.eye)} -> ${JSON.stringify(moved.eye)}`);
  const s = await waitForBand(page, 8);
  assert.ok(s.triangles > 0 && s.triangles !== whole.triangles, `frustum level ${s.triangles}, whole ${whole.triangles}`);
  assert.match(page.url(), /mode=frustum/);
  assert.deepEqual(page.problems, []);
  await page.close();
});

test('an unknown model shows its error', async () => {
  const page = await newPage();
  await page.goto(`${base}/view/no-such-model`);
  await page.waitForFunction(() => window.chihatViewer.status().error !== '');
  const s = await status(page);
  assert.match(s.error, /unknown model 'no-such-model'.*no model 'no-such-model'.*404/);
  assert.equal(await page.isVisible('#error'), true);
  assert.match(await page.textContent('#error'), /no-such-model/);
  await page.close();
});

test('an Error the server sends about the stream is shown: the model deleted, then more bands asked for', async () => {
  const token = 'web-test-token';
  const { child, url } = await startServer(undefined, ['--token', token]);
  try {
    const page = await newPage();
    await page.goto(`${url}/view/plate-holes-1k?band=3`);
    await waitForBand(page, 3);
    const deleted = await fetch(`${url}/v1/models/plate-holes-1k`, { method: 'DELETE', headers: { Authorization: `Bearer ${token}` } });
    assert.equal(deleted.status, 204);
    // Bands 0..3 are in and their stream has ended: band 5 opens a continuation stream, refused.
    await page.evaluate(() => window.chihatViewer.setBand(5));
    await page.waitForFunction(() => window.chihatViewer.status().error !== '', null, { timeout: 15000 });
    assert.match((await status(page)).error, /^server error \(not found\): .*plate-holes-1k/);
    assert.equal((await status(page)).band, 3, 'the level shown stays');
    await page.close();
  } finally {
    child.kill('SIGTERM');
  }
});

test('the figure for the docs, reconstruction times, and the server going away', async () => {
  const page = await newPage();
  await page.goto(`${base}/view/spot-6k?band=20&cam=-3.3,1.2,1.9,0,0,0`);
  await waitForBand(page, 20, 90000);
  assert.match(page.url(), /cam=-3\.30*(,|%2C)1\.20*(,|%2C)1\.90*(,|%2C)/, 'the camera of the URL is the one shown');
  await page.screenshot({ path: join(figuresDir, 'web-viewer.png') });
  figures.stream = await page.evaluate(() => window.chihatViewer.figures());
  // Levels 8, 12 and 16 from the bands already received: reconstruction alone, the figures the
  // docs set beside recon_bench's native ones.
  for (const band of [8, 12, 16]) {
    await page.evaluate((b) => window.chihatViewer.setBand(b), band);
    await waitForBand(page, band);
  }
  figures.timings = [];
  for (const band of [4, 8, 12, 16, 20]) {
    const t = await page.evaluate((b) => window.chihatViewer.timeLevel(b, 3), band);
    assert.ok(t.triangles > 0 && t.best.total > 0, JSON.stringify(t));
    figures.timings.push({ band, grid: t.grid, triangles: t.triangles, ...Object.fromEntries(Object.entries(t.best).map(([k, v]) => [k, +(v * 1000).toFixed(1)])) });
  }
  const levels = await page.evaluate(() => window.chihatViewer.levels());
  figures.levels = levels.map((l) => ({ band: l.band, grid: l.grid, triangles: l.triangles, ms: Math.round(l.totalSeconds * 1000),
                                        fftMs: Math.round(l.seconds.fft * 1000), isosurfaceMs: Math.round(l.seconds.isosurface * 1000) }));
  server.kill('SIGTERM');
  await page.waitForFunction(() => window.chihatViewer.status().error !== '', null, { timeout: 15000 });
  assert.match((await status(page)).error, /the server is gone/);
  await page.close();
});
