// A fly-through of the whole demo cave in walk mode, in headless Chromium against a real tessera-serve:
// a scripted path along the walls, stopping in front of every niche, then up into the dome. While it
// flies, the JS heap (CDP Performance.getMetrics) and the bytes the tiles hold for the GPU (geometry +
// textures) are sampled with the frame count: together they must stay under the viewer's memory limit
// (default 512 MiB; a second flight at 64 MiB shows the limit is enforced by evicting tiles), and frames
// must keep coming. V8's heap figure leaves out ArrayBuffer contents, so the tiles' vertex and index
// arrays, kept on the CPU for picking, are added once more to be sure. Also measures how long a pick (ray cast) takes with and without the tiles' BVHs.
import assert from 'node:assert/strict';
import { readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { after, before, describe, test } from 'node:test';
import {
  colourStatistics, decodePng, startCaveSite, waitForIdle, waitForReady,
} from './lib/browser.mjs';

const TRIANGLES = Number(process.env.TESSERA_FLYTHROUGH_TRIANGLES || 1000000);   // the demo's size
const SPEED = 2.5;          // m/s along the path
// A stall: a gap between frames of more than 1 s, or of more than five typical frames where the machine
// draws slower than 5 frames per second (software WebGL on a shared CPU). At 64 MiB tiles are evicted
// and fetched again all along the path, and every reload uploads its atlas again (on the CPU, here):
// twice that.
const MAX_STALL_MS = 1000;
const STALL_FRAMES = 5;
function stallBound(final, factor = 1) {
  const gaps = [...final.gaps].sort((a, b) => a - b);
  const typical = gaps[Math.floor(gaps.length / 2)] ?? 0;
  return factor * Math.max(MAX_STALL_MS, STALL_FRAMES * typical);
}
const MIB = 1024 ** 2;

// Waypoints in the cave's own frame (cave.json): the centre at eye height, a stop 1.5 m in front of
// every niche (taken in order around the room), looking at it, then the centre again, rising and
// turning under the dome. Each waypoint: { position: [x,y,z], look: [x,y,z] }.
function cavePath(cave) {
  const [min, max] = cave.extent;
  const centre = [(min[0] + max[0]) / 2, (min[1] + max[1]) / 2, min[2] + 1.6];
  const niches = [...cave.niches].sort((a, b) => Math.atan2(a.center[1] - centre[1], a.center[0] - centre[0])
    - Math.atan2(b.center[1] - centre[1], b.center[0] - centre[0]));
  const path = [{ position: centre, look: [centre[0] + 1, centre[1], centre[2]] }];
  for (const niche of niches) {
    const stand = [niche.center[0] + niche.normal[0] * 1.5, niche.center[1] + niche.normal[1] * 1.5, Math.max(niche.center[2], centre[2])];
    path.push({ position: stand, look: niche.center });
  }
  const top = max[2] - 3.5;
  path.push({ position: centre, look: [centre[0], centre[1] + 1, centre[2]] });
  for (let i = 0; i <= 4; i++) {
    const a = (i / 4) * 2 * Math.PI;
    path.push({ position: [centre[0], centre[1], centre[2] + ((top - centre[2]) * i) / 4], look: [centre[0] + Math.cos(a), centre[1] + Math.sin(a), centre[2] + 3 + (top - centre[2]) * i / 4] });
  }
  return path;
}

describe('flying through the demo cave', () => {
  let site, work, base, browser, path;

  before(async () => {
    site = await startCaveSite({
      name: 'flythrough', triangles: TRIANGLES, buildArgs: ['-q'], viewport: { width: 480, height: 360 },
      prepare: ({ cave }) => {
        path = cavePath(JSON.parse(readFileSync(join(cave, 'cave.json'), 'utf8')));
        return ['--quiet'];
      },
    });
    ({ work, base, browser } = site);
  });

  after(async () => { await site?.close(); });

  // Opens the viewer, sets the memory limit (MiB) in the overlay, walks the path; returns the samples.
  async function fly(t, limitMiB) {
    const { page, errors } = await browser.openPage();
    const cdp = await page.context().newCDPSession(page);
    await cdp.send('Performance.enable');
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    const ready = await waitForReady(page);
    t.diagnostic(`first frame ${ready.sinceNavigationMs.toFixed(0)} ms after navigation (script started at ${ready.scriptStartMs.toFixed(0)} ms)`);
    if (limitMiB !== 512) await page.selectOption('#cache-limit', String(limitMiB));
    await page.keyboard.press('KeyF');
    assert.equal(await page.evaluate(() => window.tessera.stats().mode), 'walk');

    // The page flies the camera along the path (in the viewer's frame) at SPEED and counts frames.
    const flight = await page.evaluate(({ path: waypoints, speed }) => {
      const { navigation, tiles, camera } = window.tessera;
      const toView = (p) => camera.position.clone().set(...p).applyMatrix4(tiles.group.matrixWorld);
      const legs = waypoints.map((w) => ({ position: toView(w.position), look: toView(w.look) }));
      const times = [0];
      for (let i = 1; i < legs.length; i++) times.push(times[i - 1] + Math.max(legs[i].position.distanceTo(legs[i - 1].position) / speed, 1.5));
      const state = { frames: 0, maxGapMs: 0, gaps: [], done: false, seconds: times[times.length - 1] };
      window.tesseraFlight = state;
      const start = performance.now();
      let last = start;
      const step = (now) => {
        state.frames++;
        state.maxGapMs = Math.max(state.maxGapMs, now - last);
        if (state.frames > 1) state.gaps.push(now - last);
        last = now;
        const t = Math.max(now - start, 0) / 1000;   // a frame's timestamp may precede the start
        let i = times.findIndex((time) => time > t);
        if (i < 0) { state.done = true; return; }
        const a = legs[i - 1], b = legs[i], f = (t - times[i - 1]) / (times[i] - times[i - 1]);
        camera.position.lerpVectors(a.position, b.position, f);
        const look = a.look.clone().lerp(b.look, f).sub(camera.position).normalize();
        navigation.yaw = Math.atan2(look.y, look.x);
        navigation.pitch = Math.asin(Math.max(-1, Math.min(1, look.z)));
        requestAnimationFrame(step);
      };
      requestAnimationFrame(step);
      return { seconds: state.seconds };
    }, { path, speed: SPEED });

    const samples = [];
    const sample = async () => {
      const { metrics } = await cdp.send('Performance.getMetrics');
      const heap = metrics.find((m) => m.name === 'JSHeapUsedSize').value;
      const s = await page.evaluate(() => ({ ...window.tessera.stats(), flight: { ...window.tesseraFlight, gaps: [] }, time: performance.now() }));
      samples.push({ heap, gpu: s.gpuBytes, cpuGeometry: s.geometryBytes, cached: s.cachedBytes, budget: s.tileBudget, loaded: s.tilesLoaded, frames: s.flight.frames, time: s.time, done: s.flight.done });
      assert.deepEqual(errors, [], 'errors during the flight');
      return s.flight.done;
    };
    const deadline = Date.now() + flight.seconds * 1000 * 6 + 60000;
    while (!(await sample())) {
      assert.ok(Date.now() < deadline, `the flight of ${flight.seconds.toFixed(0)} s did not end`);
      await page.waitForTimeout(500);
    }
    const final = await page.evaluate(() => window.tesseraFlight);
    await page.evaluate(() => { for (const id of ['overlay', 'atlas']) document.getElementById(id).hidden = true; });
    const png = await page.screenshot();
    writeFileSync(join(work, `flythrough-${limitMiB}.png`), png);
    const image = colourStatistics(decodePng(png));
    await cdp.detach();
    return { page, errors, samples, final, image, seconds: flight.seconds };
  }

  function report(t, limitMiB, { samples, final, seconds, image }) {
    const peak = (key) => Math.max(...samples.map((s) => s[key]));
    const total = Math.max(...samples.map((s) => s.heap + s.gpu + s.cpuGeometry));
    const wallSeconds = (samples[samples.length - 1].time - samples[0].time) / 1000;
    const gaps = [...final.gaps].sort((a, b) => a - b);
    t.diagnostic(`limit ${limitMiB} MiB: path ${seconds.toFixed(1)} s, flown in ${wallSeconds.toFixed(1)} s; ${final.frames} frames `
      + `(${(final.frames / wallSeconds).toFixed(1)} / s), median gap ${gaps[Math.floor(gaps.length / 2)].toFixed(0)} ms, longest gap ${final.maxGapMs.toFixed(0)} ms; peak JS heap ${(peak('heap') / MIB).toFixed(1)} MiB, `
      + `peak GPU ${(peak('gpu') / MIB).toFixed(1)} MiB, peak heap + GPU + CPU copies of the geometry ${(total / MIB).toFixed(1)} MiB; tiles loaded at most ${peak('loaded')}`);
    t.diagnostic(`samples (s, heap MiB, GPU MiB, frames): ${samples.map((s) => `${((s.time - samples[0].time) / 1000).toFixed(1)},${(s.heap / MIB).toFixed(0)},${(s.gpu / MIB).toFixed(0)},${s.frames}`).join(' ')}`);
    t.diagnostic(`last view: ${JSON.stringify(image)}`);
    return { total, peakGpu: peak('gpu') };
  }

  test('at the default 512 MiB limit, JS heap + GPU memory stay under it and frames keep coming', async (t) => {
    const result = await fly(t, 512);
    const { total } = report(t, 512, result);
    assert.ok(total < 512 * MIB, `JS heap + GPU memory (+ CPU copies of the geometry) reached ${(total / MIB).toFixed(1)} MiB`);
    assert.ok(result.final.maxGapMs < stallBound(result.final), `frames stalled for ${result.final.maxGapMs.toFixed(0)} ms (bound ${stallBound(result.final).toFixed(0)} ms)`);
    assert.ok(result.final.frames >= result.seconds, `only ${result.final.frames} frames in a ${result.seconds.toFixed(0)} s flight`);
    // Every sample saw frames advance: no stretch without frames.
    for (let i = 1; i < result.samples.length; i++) {
      assert.ok(result.samples[i].frames > result.samples[i - 1].frames || result.samples[i].done, `no frame between samples ${i - 1} and ${i}`);
    }
    assert.ok(result.image.distinctColours > 150, `the last view has only ${result.image.distinctColours} colours: not the textured dome`);
    assert.deepEqual(result.errors, [], 'console errors');

    // Picking: the same rays with the tiles' BVHs and without (every triangle of every tile).
    await waitForIdle(result.page);
    const picks = await result.page.evaluate(() => {
      const { tiles, bvh } = window.tessera;
      const rays = [];
      for (let i = 0; i < 8; i++) for (let j = 0; j < 6; j++) rays.push([(i + 0.5) * innerWidth / 8, (j + 0.5) * innerHeight / 6]);
      const time = () => {
        const start = performance.now();
        let hits = 0;
        for (const [x, y] of rays) if (window.tessera.pick(x, y)) hits++;
        return { ms: (performance.now() - start) / rays.length, hits };
      };
      const meshes = [];
      for (const tile of tiles.lruCache.itemSet.keys()) tile.engineData?.scene?.traverse((o) => { if (o.isMesh) meshes.push(o); });
      const triangles = meshes.reduce((n, m) => n + (m.geometry.index ? m.geometry.index.count : m.geometry.attributes.position.count) / 3, 0);
      const withBvh = time();
      const trees = meshes.map((m) => m.geometry.boundsTree);
      for (const m of meshes) m.geometry.boundsTree = undefined;
      const without = time();
      meshes.forEach((m, i) => { m.geometry.boundsTree = trees[i]; });
      return { withBvh, without, meshes: meshes.length, indexed: trees.filter(Boolean).length, triangles, built: bvh.built, buildMs: bvh.buildMs };
    });
    t.diagnostic(`pick: ${picks.withBvh.ms.toFixed(2)} ms with BVHs, ${picks.without.ms.toFixed(2)} ms without `
      + `(${(picks.without.ms / picks.withBvh.ms).toFixed(0)}×), over ${picks.meshes} tile meshes, ${picks.triangles} triangles loaded; `
      + `${picks.built} BVHs built, ${(picks.buildMs / Math.max(picks.built, 1)).toFixed(0)} ms each in the worker (request to hierarchy)`);
    assert.equal(picks.indexed, picks.meshes, 'a loaded tile mesh has no BVH');
    assert.equal(picks.withBvh.hits, picks.without.hits, 'the BVH and the triangles disagree on what the rays hit');
    assert.ok(picks.withBvh.ms < picks.without.ms, 'picking with BVHs is not faster');
    await result.page.close();
  });

  test('at a 64 MiB limit, tiles are evicted and memory stays under it', async (t) => {
    const result = await fly(t, 64);
    const { total, peakGpu } = report(t, 64, result);
    const evicted = await result.page.evaluate(() => window.tessera.stats().tilesEvicted);
    t.diagnostic(`${evicted} tile contents evicted during the flight`);
    assert.ok(evicted > 0, 'no tile was evicted: the limit was never reached');
    assert.ok(peakGpu < 64 * MIB, `the tiles held ${(peakGpu / MIB).toFixed(1)} MiB of GPU memory`);
    assert.ok(result.final.maxGapMs < stallBound(result.final, 2), `frames stalled for ${result.final.maxGapMs.toFixed(0)} ms (bound ${stallBound(result.final, 2).toFixed(0)} ms)`);
    t.diagnostic(`heap + GPU (+ CPU geometry) peak ${(total / MIB).toFixed(1)} MiB against the 64 MiB limit`);
    assert.deepEqual(result.errors, [], 'console errors');
    await result.page.close();
  });
});
