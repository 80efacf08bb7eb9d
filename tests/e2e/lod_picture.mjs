// The README's LOD picture: one area of the generated cave at three levels of the tree, rendered by
// the viewer in headless Chromium (textured above, wireframe below), labelled with each level's
// geometric error, saved as one JPEG.
//   node tests/e2e/lod_picture.mjs [BUILD_DIR] [OUT.jpg]     (defaults: build, builder/doc/lod-levels.jpg)
// Environment: TRIANGLES (1000000: the demo cave), LEVELS (0,1,2: the demo cave's root, level 1 and leaves), NICHE (1: which niche of cave.json).
//
// Each level is pinned, not left to the renderer's error target: the tileset is written again per
// level as tileset-L<d>.json, the tree cut at depth d (children removed there), beside the tiles, so
// the renderer can only show depth d (above it every tile declares an error no view accepts). The script fails unless every drawn tile is of that depth, every
// one is textured, and the three renders differ.
import assert from 'node:assert/strict';
import { readFileSync, statSync, writeFileSync } from 'node:fs';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { decodePng, startCaveSite, waitForIdle, waitForReady } from './lib/browser.mjs';

const source = resolve(dirname(fileURLToPath(import.meta.url)), '..', '..');
const buildDir = resolve(process.argv[2] ?? join(source, 'build'));
const output = resolve(process.argv[3] ?? join(source, 'builder', 'doc', 'lod-levels.jpg'));
const TRIANGLES = Number(process.env.TRIANGLES ?? 1000000);
const LEVELS = (process.env.LEVELS ?? '0,1,2').split(',').map(Number);
const NICHE = Number(process.env.NICHE ?? 1);
const PANEL = { width: 480, height: 360 };
const MAX_BYTES = 300 * 1024;

process.env.TESSERA_BUILD ??= join(buildDir, 'builder', 'tessera-build');
process.env.TESSERA_SERVE ??= join(buildDir, 'server', 'tessera-serve');
process.env.TESSERA_SOURCE_DIR ??= source;
process.env.TESSERA_WORK_DIR ??= join(buildDir, 'e2e-work');

// The tree cut at `depth`: tiles there lose their children, and the tiles above declare an error so
// large that any view refines them (the renderer's error target is left alone: at 0 it stops
// traversing deep trees altogether).
const FORCED_ERROR = 1e4;
function cutAt(tile, depth) {
  const copy = { ...tile };
  if (depth === 0) delete copy.children;
  else {
    copy.geometricError = FORCED_ERROR;
    copy.children = (tile.children ?? []).map((child) => cutAt(child, depth - 1));
  }
  return copy;
}

function depthOf(uri) {
  const match = /_L(\d+)(_|\.)/.exec(uri);
  assert.ok(match, `no level in tile name ${uri}`);
  return Number(match[1]);
}

function meanDifference(a, b) {
  let sum = 0;
  for (let i = 0; i < a.pixels.length; i++) sum += Math.abs(a.pixels[i] - b.pixels[i]);
  return sum / a.pixels.length;
}

let shift = [0, 0, 0];   // the viewer shows a LOCAL tileset in its tiles' frame: the model's, less the root translation
const site = await startCaveSite({
  name: 'lod-picture', triangles: TRIANGLES, viewport: PANEL,
  prepare: ({ tilesetDir }) => {
    const tileset = JSON.parse(readFileSync(join(tilesetDir, 'tileset.json'), 'utf8'));
    if (tileset.root.transform) shift = tileset.root.transform.slice(12, 15);
    for (const depth of LEVELS) {
      writeFileSync(join(tilesetDir, `tileset-L${depth}.json`), JSON.stringify({ ...tileset, geometricError: 2 * FORCED_ERROR, root: cutAt(tileset.root, depth) }));
    }
  },
});
try {
  const niche = JSON.parse(readFileSync(join(site.cave, 'cave.json'), 'utf8')).niches[NICHE];
  assert.ok(niche, `cave.json has no niche ${NICHE}`);
  const [cx, cy, cz] = niche.center.map((v, k) => v - shift[k]), [nx, ny] = niche.normal;
  // In front of the niche, a little to one side, so its jambs and the wall around it show.
  const distance = 1.3 * Math.max(niche.width, niche.height) + 0.6;
  const target = [cx, cy, cz];
  const eye = [cx + distance * nx + 0.25 * distance * ny, cy + distance * ny - 0.25 * distance * nx, cz + 0.2];

  const panels = [];
  for (const depth of LEVELS) {
    const { page, errors } = await site.browser.openPage();
    await page.goto(`${site.base}/?tileset=/tilesets/cave/tileset-L${depth}.json`);
    await waitForReady(page);
    await page.evaluate(([t, e]) => {
      for (const id of ['overlay', 'atlas']) document.getElementById(id).hidden = true;
      const Vector3 = window.tessera.camera.position.constructor;   // three's, from the page's bundle
      window.tessera.navigation.flyTo(new Vector3(...t), new Vector3(...e), 0.01);
    }, [target, eye]);
    await page.waitForTimeout(500);
    await waitForIdle(page);
    const shown = await page.evaluate(() => {
      const tiles = [...window.tessera.tiles.visibleTiles];
      return {
        uris: tiles.map((tile) => tile.content?.uri ?? ''),
        errors: tiles.map((tile) => tile.geometricError),
        textured: window.tessera.stats().texturedVisible,
        triangles: window.tessera.stats().triangles,
      };
    });
    assert.ok(shown.uris.length > 0, `level ${depth}: no tile drawn (${JSON.stringify(await page.evaluate(() => window.tessera.stats()))})`);
    const depths = [...new Set(shown.uris.map(depthOf))];
    assert.deepEqual(depths, [depth], `level ${depth}: drawn tiles are of depths ${depths} (${shown.uris.join(', ')})`);
    assert.equal(shown.textured, shown.uris.length, `level ${depth}: only ${shown.textured} of ${shown.uris.length} drawn tiles textured`);
    const textured = await page.screenshot();
    await page.evaluate(() => window.tessera.tiles.group.traverse((o) => { if (o.material) o.material.wireframe = true; }));
    await page.waitForTimeout(700);
    const wireframe = await page.screenshot();
    assert.deepEqual(errors, [], `level ${depth}: console errors`);
    await page.close();
    // The error the tiles drawn here declare (the cut's own leaves: the error of the level's tiles).
    const declared = shown.errors.map((e) => e * 1000);
    const [lo, hi] = [Math.min(...declared), Math.max(...declared)];
    const errorText = depth === Math.max(...LEVELS) && hi === 0 ? 'full resolution (error 0)'
      : lo.toFixed(1) === hi.toFixed(1) ? `geometric error ${hi.toFixed(1)} mm` : `geometric error ${lo.toFixed(1)}–${hi.toFixed(1)} mm`;
    panels.push({ depth, textured, wireframe, label: `level ${depth} · ${errorText}`,
      detail: `${shown.uris.length} tile${shown.uris.length === 1 ? '' : 's'}, ${shown.triangles.toLocaleString('en')} triangles drawn` });
    console.log(`level ${depth}: ${shown.uris.length} tiles of depth ${depth}, ${shown.triangles} triangles, declared error ${lo.toFixed(2)}–${hi.toFixed(2)} mm`);
  }

  // The levels must look different: mean absolute pixel difference between each pair of renders.
  for (let i = 0; i < panels.length; i++) {
    for (let j = i + 1; j < panels.length; j++) {
      for (const kind of ['textured', 'wireframe']) {
        const d = meanDifference(decodePng(panels[i][kind]), decodePng(panels[j][kind]));
        console.log(`${kind} level ${panels[i].depth} vs ${panels[j].depth}: mean pixel difference ${d.toFixed(2)}`);
        assert.ok(d > 2, `${kind} renders of levels ${panels[i].depth} and ${panels[j].depth} hardly differ (${d.toFixed(2)})`);
      }
    }
  }

  // One image: a column per level, textured above wireframe, each labelled.
  const page = await site.browser.context.newPage();
  await page.setViewportSize({ width: 200, height: 200 });
  const jpeg = await page.evaluate(async ({ panels: list, panel, maxBytes }) => {
    const load = (base64) => new Promise((ok, fail) => {
      const image = new Image();
      image.onload = () => ok(image);
      image.onerror = fail;
      image.src = `data:image/png;base64,${base64}`;
    });
    const band = 40;
    const canvas = document.createElement('canvas');
    canvas.width = panel.width * list.length;
    canvas.height = band + 2 * panel.height;
    const g = canvas.getContext('2d');
    g.fillStyle = '#1d1f22';
    g.fillRect(0, 0, canvas.width, canvas.height);
    for (let i = 0; i < list.length; i++) {
      g.drawImage(await load(list[i].textured), i * panel.width, band);
      g.drawImage(await load(list[i].wireframe), i * panel.width, band + panel.height);
      g.fillStyle = '#f0f0f0';
      g.font = 'bold 16px sans-serif';
      g.fillText(list[i].label, i * panel.width + 10, 18);
      g.font = '13px sans-serif';
      g.fillStyle = '#c8c8c8';
      g.fillText(list[i].detail, i * panel.width + 10, 34);
      g.fillStyle = '#1d1f22';
      g.fillRect(i * panel.width, band, 2, 2 * panel.height);
    }
    for (let quality = 0.85; quality > 0.3; quality -= 0.05) {
      const url = canvas.toDataURL('image/jpeg', quality);
      if (url.length * 0.75 <= maxBytes || quality < 0.35) return url.slice(url.indexOf(',') + 1);
    }
    return null;
  }, { panels: panels.map((p) => ({ ...p, textured: p.textured.toString('base64'), wireframe: p.wireframe.toString('base64') })),
    panel: PANEL, maxBytes: MAX_BYTES });
  await page.close();
  writeFileSync(output, Buffer.from(jpeg, 'base64'));
  const bytes = statSync(output).size;
  assert.ok(bytes <= MAX_BYTES, `${output} is ${bytes} bytes`);
  console.log(`wrote ${output} (${(bytes / 1024).toFixed(0)} KB)`);
} finally {
  await site.close();
}
