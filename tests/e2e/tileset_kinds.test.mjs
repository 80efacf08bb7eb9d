// The web viewer on tilesets of other kinds than Tessera's textured explicit trees: an untextured
// cave that tessera-build tiled, 3D Tiles 1.1 implicit tiling (a sparse octree and a sparse quadtree
// with child subtrees) and multiple contents, written here; and tilesets it cannot draw, which must
// say so on the page. Headless Chromium against a real tessera-serve.
import assert from 'node:assert/strict';
import { readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { after, before, describe, test } from 'node:test';
import { colourStatistics, decodePng, run, startCaveSite, waitForIdle, waitForReady } from './lib/browser.mjs';
import {
  boxPrimitive, glb, morton, pointGridPrimitive, quadPrimitive, subtree, writeTileset,
} from './lib/tileset_writer.mjs';

const BACKGROUND = [0x1d, 0x1f, 0x22];   // the viewer's clear colour (web/src/main.js)
const SMALL_READY_MS = 90000;            // these tilesets are a few kilobytes
const GREY = [0.5, 0.5, 0.5], RED = [1, 0, 0], GREEN = [0, 1, 0], BLUE = [0, 0, 1];
const LEVEL_COLOURS = [GREY, GREEN, BLUE];

// A sparse octree in one subtree: four of the root's eight children exist, three of them with content.
function writeImplicitOctree(dir) {
  const centre = [0, 0, 1], half = 1;
  const available = [[0, 0, 0], [1, 1, 0], [1, 0, 1], [0, 1, 1]];
  const withContent = available.slice(0, 3);
  const bits = (list) => [1, ...Array.from({ length: 8 }, (_, m) => (list.some(([x, y, z]) => morton(x, y, z) === m) ? 1 : 0))];
  const files = {
    'subtrees/0/0/0/0.subtree': subtree({ tileAvailability: bits(available), contentAvailability: bits(withContent), childSubtreeAvailability: 0 }),
    'content/0/0/0/0.glb': glb([boxPrimitive(centre.map((c) => c - half), centre.map((c) => c + half), GREY)]),
  };
  for (const [x, y, z] of withContent) {
    const min = [x, y, z].map((i, axis) => centre[axis] - half + i * half + 0.05);
    files[`content/1/${x}/${y}/${z}.glb`] = glb([boxPrimitive(min, min.map((m) => m + half - 0.1), LEVEL_COLOURS[1])]);
  }
  writeTileset(dir, {
    asset: { version: '1.1' },
    geometricError: 8,
    root: {
      boundingVolume: { box: [...centre, half, 0, 0, 0, half, 0, 0, 0, half] },
      geometricError: 4,
      refine: 'REPLACE',
      content: { uri: 'content/{level}/{x}/{y}/{z}.glb' },
      implicitTiling: { subdivisionScheme: 'OCTREE', subtreeLevels: 2, availableLevels: 2, subtrees: { uri: 'subtrees/{level}/{x}/{y}/{z}.subtree' } },
    },
  }, files);
  return { leaves: withContent.map(([x, y, z]) => `content/1/${x}/${y}/${z}.glb`).sort(), contents: Object.keys(files).filter((f) => f.endsWith('.glb')) };
}

// A quadtree of three levels in subtrees of two: the root subtree holds levels 0 and 1 (all present),
// and two child subtrees hold one level-2 tile each, under level-1 tiles (0, 0) and (1, 1).
function writeImplicitQuadtree(dir) {
  const half = 2;
  const quad = (level, x, y) => {
    const size = (2 * half) / 2 ** level;
    const min = [-half + x * size, -half + y * size];
    return glb([quadPrimitive(min.map((m) => m + size * 0.03), min.map((m) => m + size * 0.97), 0, LEVEL_COLOURS[level])]);
  };
  const deep = [[0, 0], [3, 3]];
  const files = {
    'subtrees/0/0/0.subtree': subtree({
      tileAvailability: [1, 1, 1, 1, 1], contentAvailability: [1, 1, 1, 1, 1],
      childSubtreeAvailability: Array.from({ length: 16 }, (_, m) => (deep.some(([x, y]) => morton(x, y) === m) ? 1 : 0)),
    }),
    'content/0/0/0.glb': quad(0, 0, 0),
  };
  for (let x = 0; x < 2; x++) for (let y = 0; y < 2; y++) files[`content/1/${x}/${y}.glb`] = quad(1, x, y);
  for (const [x, y] of deep) {
    files[`subtrees/2/${x}/${y}.subtree`] = subtree({ tileAvailability: [1, 0, 0, 0, 0], contentAvailability: [1, 0, 0, 0, 0], childSubtreeAvailability: 0 });
    files[`content/2/${x}/${y}.glb`] = quad(2, x, y);
  }
  writeTileset(dir, {
    asset: { version: '1.1' },
    geometricError: 16,
    root: {
      boundingVolume: { box: [0, 0, 0, half, 0, 0, 0, half, 0, 0, 0, 0.1] },
      geometricError: 8,
      refine: 'REPLACE',
      content: { uri: 'content/{level}/{x}/{y}.glb' },
      implicitTiling: { subdivisionScheme: 'QUADTREE', subtreeLevels: 2, availableLevels: 3, subtrees: { uri: 'subtrees/{level}/{x}/{y}.subtree' } },
    },
  }, files);
  return {
    leaves: ['content/1/0/1.glb', 'content/1/1/0.glb', 'content/2/0/0.glb', 'content/2/3/3.glb'],
    contents: Object.keys(files).filter((f) => f.endsWith('.glb')),
  };
}

// One tile with two contents: a red quad (triangles) on the left, a blue grid of points on the right.
function writeMultipleContents(dir) {
  writeTileset(dir, {
    asset: { version: '1.1' },
    geometricError: 2,
    root: {
      boundingVolume: { box: [0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0.1] },
      geometricError: 0,
      refine: 'REPLACE',
      contents: [{ uri: 'triangles.glb' }, { uri: 'points.glb' }],
    },
  }, {
    'triangles.glb': glb([quadPrimitive([-2, -1], [-0.2, 1], 0, RED)]),
    'points.glb': glb([pointGridPrimitive([0.2, -1], [2, 1], 0, 24, BLUE)]),
  });
}

function writeUndrawable(dir) {
  const box = { box: [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1] };
  writeTileset(join(dir, 'unknown-content'), {
    asset: { version: '1.1' }, geometricError: 1,
    root: { boundingVolume: box, geometricError: 0, refine: 'REPLACE', content: { uri: 'tile.bin' } },
  }, { 'tile.bin': Buffer.from('not a tile format anyone knows') });
  writeTileset(join(dir, 'required-extension'), {
    asset: { version: '1.1' }, geometricError: 1,
    extensionsUsed: ['3DTILES_made_up_extension'], extensionsRequired: ['3DTILES_made_up_extension'],
    root: { boundingVolume: box, geometricError: 0, refine: 'REPLACE', content: { uri: 'box.glb' } },
  }, { 'box.glb': glb([boxPrimitive([-1, -1, -1], [1, 1, 1], GREY)]) });
}

// Pixels whose colour is mostly `channel` (0 red, 1 green, 2 blue).
function dominantPixels({ width, height, channels, pixels }, channel) {
  let count = 0;
  for (let i = 0; i < width * height; i++) {
    const p = pixels.subarray(i * channels, i * channels + 3);
    if (p[channel] > 150 && [0, 1, 2].every((c) => c === channel || p[c] < 60)) count++;
  }
  return count;
}

describe('viewer on other kinds of tileset', () => {
  let site, work, base, browser, octree, quadtree;

  before(async () => {
    site = await startCaveSite({
      name: 'tileset-kinds', triangles: 20000, viewport: { width: 640, height: 480 },
      prepare: ({ build, cave, work: folder }) => {
        // The cave without its texture coordinates and materials, as an untextured scan comes.
        const obj = readFileSync(join(cave, 'cave.obj'), 'utf8').split('\n')
          .filter((line) => !/^(vt |usemtl|mtllib)/.test(line))
          .map((line) => (line.startsWith('f ') ? line.replace(/\/\d+/g, '') : line)).join('\n');
        writeFileSync(join(folder, 'cave-plain.obj'), obj);
        run(build, [join(folder, 'cave-plain.obj'), '-o', join(folder, 'tilesets', 'cave-plain')]);
        const tilesets = join(folder, 'tilesets');
        octree = writeImplicitOctree(join(tilesets, 'implicit-octree'));
        quadtree = writeImplicitQuadtree(join(tilesets, 'implicit-quadtree'));
        writeMultipleContents(join(tilesets, 'multiple-contents'));
        writeUndrawable(tilesets);
      },
    });
    ({ work, base, browser } = site);
  });

  after(async () => { await site?.close(); });

  // Opens a tileset and collects the requests for it and every failed response.
  async function open(name) {
    const opened = await browser.openPage();
    opened.requests = [];
    opened.failedResponses = [];
    opened.page.on('request', (request) => {
      const path = new URL(request.url()).pathname;
      if (path.startsWith(`/tilesets/${name}/`)) opened.requests.push(path.slice(`/tilesets/${name}/`.length));
    });
    opened.page.on('response', (response) => {
      if (response.status() >= 400 && !new URL(response.url()).pathname.endsWith('/api/me')) {
        opened.failedResponses.push(`${response.status()} ${response.url()}`);
      }
    });
    await opened.page.goto(`${base}/?tileset=/tilesets/${name}/tileset.json`);
    return opened;
  }

  async function screenshot(page, file) {
    await page.evaluate(async () => {
      await window.tessera.atlasReady;   // it unhides its panel once open
      for (const id of ['overlay', 'atlas']) document.getElementById(id).hidden = true;
    });
    await page.waitForTimeout(200);
    const png = await page.screenshot();
    writeFileSync(join(work, file), png);
    return decodePng(png);
  }

  // The content URIs of the visible tiles, relative to the tileset, sorted.
  const visibleContents = (page) => page.evaluate(() => [...window.tessera.tiles.visibleTiles]
    .filter((tile) => tile.engineData.scene).map((tile) => tile.content.uri).sort());

  test('an untextured cave: ready resolves once its first tiles are drawn', async (t) => {
    const { page, errors } = await open('cave-plain');
    const ready = await waitForReady(page, SMALL_READY_MS);
    t.diagnostic(`first frame ${ready.sinceNavigationMs.toFixed(0)} ms after navigation, textured: ${ready.textured}`);
    assert.equal(ready.textured, false, 'the untextured cave counted as textured');
    await waitForIdle(page);
    const stats = await page.evaluate(() => window.tessera.stats());
    assert.ok(stats.tilesVisible >= 1 && stats.triangles >= 100, `stats: ${JSON.stringify(stats)}`);
    assert.equal(stats.texturedVisible, 0);
    const image = colourStatistics(await screenshot(page, 'cave-plain.png'), BACKGROUND);
    t.diagnostic(`screenshot ${join(work, 'cave-plain.png')}: ${JSON.stringify(image)}`);
    assert.ok(image.foregroundFraction > 0.08, `the cave covers only ${(image.foregroundFraction * 100).toFixed(1)} % of the view`);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('an implicit sparse octree: only available tiles are requested, the leaves with content drawn', async (t) => {
    const { page, errors, requests, failedResponses } = await open('implicit-octree');
    await waitForReady(page, SMALL_READY_MS);
    await waitForIdle(page);
    assert.deepEqual(failedResponses, [], 'failed requests');
    t.diagnostic(`requested: ${requests.join(' ')}`);
    assert.ok(requests.includes('subtrees/0/0/0/0.subtree'), 'the subtree was not requested');
    const contentRequests = requests.filter((r) => r.startsWith('content/'));
    assert.deepEqual(contentRequests.filter((r) => !octree.contents.includes(r)), [], 'requests for unavailable content');
    assert.deepEqual(await visibleContents(page), octree.leaves);
    const image = await screenshot(page, 'implicit-octree.png');
    const green = dominantPixels(image, 1);
    t.diagnostic(`screenshot ${join(work, 'implicit-octree.png')}: ${green} green pixels`);
    assert.ok(green > 0.02 * image.width * image.height, `only ${green} pixels of the level-1 boxes`);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('an implicit sparse quadtree with child subtrees: its deepest available tiles are drawn', async (t) => {
    const { page, errors, requests, failedResponses } = await open('implicit-quadtree');
    await waitForReady(page, SMALL_READY_MS);
    await waitForIdle(page);
    assert.deepEqual(failedResponses, [], 'failed requests');
    t.diagnostic(`requested: ${requests.join(' ')}`);
    for (const file of ['subtrees/0/0/0.subtree', 'subtrees/2/0/0.subtree', 'subtrees/2/3/3.subtree']) {
      assert.ok(requests.includes(file), `${file} was not requested`);
    }
    assert.deepEqual(requests.filter((r) => r.startsWith('content/') && !quadtree.contents.includes(r)), [], 'requests for unavailable content');
    assert.deepEqual(await visibleContents(page), quadtree.leaves);
    const image = await screenshot(page, 'implicit-quadtree.png');
    const green = dominantPixels(image, 1), blue = dominantPixels(image, 2);
    t.diagnostic(`screenshot ${join(work, 'implicit-quadtree.png')}: ${green} green (level 1), ${blue} blue (level 2) pixels`);
    assert.ok(green > 0.02 * image.width * image.height, `only ${green} pixels of level-1 quads`);
    assert.ok(blue > 0.005 * image.width * image.height, `only ${blue} pixels of level-2 quads`);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('a tile with multiple contents draws all of them', async (t) => {
    const { page, errors, requests, failedResponses } = await open('multiple-contents');
    await waitForReady(page, SMALL_READY_MS);
    await waitForIdle(page);
    assert.deepEqual(failedResponses, [], 'failed requests');
    assert.deepEqual(requests.filter((r) => r.endsWith('.glb')).sort(), ['points.glb', 'triangles.glb']);
    const drawn = await page.evaluate(() => {
      const kinds = { meshes: 0, points: 0 };
      for (const tile of window.tessera.tiles.visibleTiles) {
        tile.engineData.scene?.traverse((object) => { if (object.isMesh) kinds.meshes++; if (object.isPoints) kinds.points++; });
      }
      return { ...kinds, bytes: window.tessera.stats().bytesDownloaded };
    });
    t.diagnostic(`drawn: ${JSON.stringify(drawn)}`);
    assert.ok(drawn.meshes >= 1 && drawn.points >= 1, 'the tile lacks one of its contents');
    const image = await screenshot(page, 'multiple-contents.png');
    const red = dominantPixels(image, 0), blue = dominantPixels(image, 2);
    t.diagnostic(`screenshot ${join(work, 'multiple-contents.png')}: ${red} red (triangles), ${blue} blue (points) pixels`);
    assert.ok(red > 0.03 * image.width * image.height, `only ${red} pixels of the triangles`);
    assert.ok(blue > 100, `only ${blue} pixels of the points`);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  for (const [name, expected] of [
    ['unknown-content', /none of its tiles could be drawn: .*tile\.bin/],
    ['required-extension', /requires 3DTILES_made_up_extension, which this viewer does not support/],
  ]) {
    test(`a tileset the viewer cannot draw says so on the page (${name})`, async () => {
      const { page } = await open(name);
      const failure = await page.evaluate((ms) => Promise.race([
        window.tessera.ready.then(() => 'resolved', (error) => error.message),
        new Promise((resolve) => setTimeout(() => resolve('still waiting'), ms)),
      ]), SMALL_READY_MS);
      assert.match(failure, expected);
      const message = page.locator('#message');
      assert.ok(await message.isVisible(), 'no message shown');
      assert.match(await message.textContent(), expected);
      writeFileSync(join(work, `${name}.png`), await page.screenshot());
      if (name === 'required-extension') {
        assert.equal(await page.evaluate(() => window.tessera.tiles.group.visible), false, 'the tileset is drawn regardless');
      }
      if (name === 'unknown-content') {
        // The statistics panel counts the failed tile.
        await page.waitForFunction(() => document.querySelector('#overlay [data-stat="failed"]').textContent === '1', null, { timeout: 10000 });
      }
      await page.close();
    });
  }
});
