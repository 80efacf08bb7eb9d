// The web viewer in headless Chromium, served by a real tessera-serve on a cave that tessera-build
// generated and tiled: it must draw textured tiles, navigate, and say so clearly when it cannot load.
import assert from 'node:assert/strict';
import { readdirSync, statSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { after, before, describe, test } from 'node:test';
import {
  colourStatistics, decodePng, run, startCaveSite, waitForIdle, waitForReady,
} from './lib/browser.mjs';

const TRIANGLES = 50000;
const BACKGROUND = [0x1d, 0x1f, 0x22];   // the viewer's clear colour (web/src/main.js)

function directoryBytes(dir) {
  let total = 0;
  for (const entry of readdirSync(dir, { withFileTypes: true })) {
    const path = join(dir, entry.name);
    total += entry.isDirectory() ? directoryBytes(path) : statSync(path).size;
  }
  return total;
}

describe('web viewer', () => {
  let site, work, tilesetDir, base, browser;

  before(async () => {
    site = await startCaveSite({
      name: 'viewer', triangles: TRIANGLES, viewport: { width: 800, height: 600 },
      prepare: ({ build, cave, work: folder }) => {
        run(build, [join(cave, 'cave.obj'), '--origin-lla', '40.11,113.12,1100', '-o', join(folder, 'tilesets', 'cave-geo')]);
      },
    });
    ({ work, tilesetDir, base, browser } = site);
  });

  after(async () => { await site?.close(); });

  test('draws textured tiles of the cave, with statistics, and no console errors', async (t) => {
    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    const { sinceNavigationMs, scriptStartMs, textured } = await waitForReady(page);
    assert.equal(textured, true, 'the first frame drew no textured tile');
    // The target is 2 s on localhost; timings on a shared machine are noisy, so this prints the figure
    // (tests/e2e/flythrough.test.mjs prints it too) and only fails far beyond it.
    t.diagnostic(`first frame drawn ${sinceNavigationMs.toFixed(0)} ms after navigation (the script started at ${scriptStartMs.toFixed(0)} ms)`);
    assert.ok(sinceNavigationMs < 10000, `first frame ${sinceNavigationMs.toFixed(0)} ms after navigation`);

    await waitForIdle(page);
    const stats = await page.evaluate(() => window.tessera.stats());
    t.diagnostic(`stats after loading: ${JSON.stringify(stats)}`);
    assert.ok(stats.tilesLoaded >= 1, 'no tile loaded');
    assert.ok(stats.tilesVisible >= 1, 'no tile visible');
    assert.ok(stats.texturedVisible >= 1, 'no visible tile carries a texture');
    assert.ok(stats.triangles >= 100, `only ${stats.triangles} triangles drawn`);
    const tilesetJsonBytes = statSync(join(tilesetDir, 'tileset.json')).size;
    assert.ok(stats.bytesDownloaded > tilesetJsonBytes, `downloaded ${stats.bytesDownloaded} B: no tile content counted`);
    assert.ok(stats.bytesDownloaded <= directoryBytes(tilesetDir), 'downloaded more bytes than the tileset holds');

    // What a person would see, without the overlay panel in the way.
    await page.evaluate(() => { for (const id of ['overlay', 'atlas']) document.getElementById(id).hidden = true; });
    await page.waitForTimeout(200);
    const png = await page.screenshot();
    writeFileSync(join(work, 'viewer-home.png'), png);
    const image = colourStatistics(decodePng(png), BACKGROUND);
    t.diagnostic(`screenshot (${join(work, 'viewer-home.png')}): ${JSON.stringify(image)}`);
    assert.ok(image.foregroundFraction > 0.08, `the cave covers only ${(image.foregroundFraction * 100).toFixed(1)} % of the view`);
    assert.ok(image.distinctColours > 150, `only ${image.distinctColours} distinct colours: not a textured surface`);
    assert.ok(image.luminanceStdDev > 6, `luminance deviation ${image.luminanceStdDev.toFixed(1)}: a flat surface`);

    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('walks inside the cave with the keyboard and returns home', async (t) => {
    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    await waitForReady(page);
    const home = await page.evaluate(() => window.tessera.stats().camera);

    // Walk mode from outside steps in at the centre of the site, on its floor.
    await page.keyboard.press('KeyF');
    const entered = await page.evaluate(() => window.tessera.stats());
    assert.equal(entered.mode, 'walk');
    await page.keyboard.down('KeyW');
    await page.waitForTimeout(1500);
    await page.keyboard.up('KeyW');
    const walked = await page.evaluate(() => window.tessera.stats().camera);
    const moved = Math.hypot(walked[0] - entered.camera[0], walked[1] - entered.camera[1]);
    assert.ok(moved > 0.05, `W moved the camera only ${moved} m`);

    // Inside, the walls fill the whole view with texture.
    await waitForIdle(page);
    t.diagnostic(`stats inside: ${JSON.stringify(await page.evaluate(() => window.tessera.stats()))}`);
    await page.evaluate(() => { for (const id of ['overlay', 'atlas']) document.getElementById(id).hidden = true; });
    await page.waitForTimeout(200);
    const png = await page.screenshot();
    writeFileSync(join(work, 'viewer-walk.png'), png);
    const image = colourStatistics(decodePng(png), BACKGROUND);
    t.diagnostic(`inside (${join(work, 'viewer-walk.png')}): ${JSON.stringify(image)}`);
    assert.ok(image.foregroundFraction > 0.9, `walls cover only ${(image.foregroundFraction * 100).toFixed(1)} % of the view`);
    assert.ok(image.distinctColours > 150, `only ${image.distinctColours} distinct colours inside`);

    await page.keyboard.press('KeyH');
    const back = await page.evaluate(() => window.tessera.stats());
    assert.equal(back.mode, 'orbit');
    const offset = Math.hypot(back.camera[0] - home[0], back.camera[1] - home[1], back.camera[2] - home[2]);
    assert.ok(offset < 1e-3 * Math.max(1, Math.hypot(...home)), `home view is ${offset} m off`);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('shows a georeferenced tileset in its local east-north-up frame', async () => {
    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    await waitForReady(page);
    const local = await page.evaluate(() => window.tessera.stats().camera);
    await page.goto(`${base}/?tileset=/tilesets/cave-geo/tileset.json`);
    await waitForReady(page);
    const geo = await page.evaluate(() => ({
      camera: window.tessera.stats().camera,
      up: window.tessera.camera.up.toArray(),
      transform: window.tessera.tiles.rootTileset.root.transform,
    }));
    assert.ok(geo.transform && Math.hypot(geo.transform[12], geo.transform[13], geo.transform[14]) > 6e6,
      'the georeferenced tileset has no ENU→ECEF root transform');
    // Same mesh, same local frame: the same home view, in small metric coordinates, z up.
    const offset = Math.hypot(geo.camera[0] - local[0], geo.camera[1] - local[1], geo.camera[2] - local[2]);
    assert.ok(offset < 1e-3, `home view ${offset} m away from the local tileset's`);
    assert.deepEqual(geo.up, [0, 0, 1]);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('opens the first tileset the server lists when no tileset is given', async () => {
    const listed = await (await fetch(`${base}/api/tilesets`)).json();
    assert.ok(Array.isArray(listed) && listed.length >= 1, 'GET /api/tilesets lists no tileset');
    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/`);
    await waitForReady(page);
    assert.equal(await page.evaluate(() => window.tessera.stats().tileset), listed[0].url);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('says so on the page when the tileset cannot be loaded', async () => {
    const { page } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/no-such-site/tileset.json`);
    const failure = await page.evaluate(() => window.tessera.ready.then(() => 'resolved', (error) => error.message));
    assert.match(failure, /Could not load the tileset \/tilesets\/no-such-site\/tileset\.json/);
    const message = page.locator('#message');
    assert.ok(await message.isVisible(), 'no message shown');
    assert.match(await message.textContent(), /no-such-site/);
    await page.close();
  });
});
