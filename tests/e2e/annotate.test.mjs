// Mapping deterioration in the web viewer, in headless Chromium against a real tessera-serve with API
// tokens: read-only without a token, sign in, draw an area on the cave wall by clicking, classify and
// save it, then find it through the API (on the surface, measured by the server), in the list with
// filters, and on screen in its family's colour; measure a distance between two picked points.
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { after, before, describe, test } from 'node:test';
import {
  decodePng, startCaveSite, waitForIdle, waitForReady,
} from './lib/browser.mjs';

const TRIANGLES = 20000;
const EDITOR_TOKEN = 'editor-token-for-the-test';
const OTHER_EDITOR_TOKEN = 'another-editor-token';
const VIEWER_TOKEN = 'viewer-token-for-the-test';
const CONCEPT = 'iscs:efflorescence';
const FAMILY = 'iscs:discoloration-deposit';
const FAMILY_COLOUR = [0xc0, 0x60, 0xff];   // web/src/annotation_layer.js: the fourth family's colour
const CAMPAIGN = '2026-survey';

// The root bounding box of tileset.json as an axis-aligned box, in the tileset's frame.
function rootExtent(tilesetJson) {
  const box = tilesetJson.root.boundingVolume.box;
  assert.ok(box, 'the root has no box bounding volume');
  const half = [0, 1, 2].map((axis) => Math.abs(box[3 + axis]) + Math.abs(box[6 + axis]) + Math.abs(box[9 + axis]));
  return { min: half.map((h, axis) => box[axis] - h), max: half.map((h, axis) => box[axis] + h) };
}

// The middle of the cave's floor in the tileset frame: the generator's plan is centred on the
// source's origin with the floor at z = 0 (within a centimetre of relief), and the tileset frame
// is the source minus asset.extras.tessera.origin. Geometry sent through the API must lie on the
// surface (the server refuses what is farther than a few centimetres).
function floorCentre(tilesetJson) {
  const origin = tilesetJson.asset.extras.tessera.origin;
  return [0, 1, 2].map((axis) => -origin[axis]);
}

function parsePolygon(wkt) {
  const match = wkt.match(/^POLYGON Z \(\((.*)\)\)$/);
  assert.ok(match, `not a POLYGON Z: ${wkt}`);
  return match[1].split(',').map((xyz) => xyz.trim().split(/\s+/).map(Number));
}

function pixelsNear({ width, height, channels, pixels }, colour, tolerance = 45) {
  let count = 0;
  for (let i = 0; i < width * height; i++) {
    const p = i * channels;
    if (Math.abs(pixels[p] - colour[0]) + Math.abs(pixels[p + 1] - colour[1]) + Math.abs(pixels[p + 2] - colour[2]) <= tolerance) count++;
  }
  return count;
}

describe('annotating in the web viewer', () => {
  let site, work, tilesetDir, base, browser;

  before(async () => {
    site = await startCaveSite({
      name: 'annotate', triangles: TRIANGLES, viewport: { width: 800, height: 600 },
      prepare: ({ serve, work: folder }) => {
        const tokens = join(folder, 'tokens.json');
        // Role names: viewer < surveyor < reviewer < admin (older servers: reader < editor < admin).
        const help = execFileSync(serve, ['--help'], { encoding: 'utf8' });
        const [reader, editor] = /surveyor/.test(help) ? ['viewer', 'surveyor'] : ['reader', 'editor'];
        writeFileSync(tokens, JSON.stringify([
          { token: EDITOR_TOKEN, user: 'conservator', role: editor },
          { token: OTHER_EDITOR_TOKEN, user: 'colleague', role: editor },
          { token: VIEWER_TOKEN, user: 'visitor', role: reader },
        ]));
        return ['--tokens', tokens];
      },
    });
    ({ work, tilesetDir, base, browser } = site);
  });

  after(async () => { await site?.close(); });

  test('draws an area on the wall, saves it, finds it through the API, the list and on screen', async (t) => {
    const started = Date.now();
    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    const { firstFrameMs } = await waitForReady(page);
    t.diagnostic(`first frame after ${firstFrameMs.toFixed(0)} ms`);
    assert.ok(await page.evaluate(() => window.tessera.atlasReady), 'the annotation panel did not open');

    // Without a token: read-only, and the panel says why.
    assert.match(await page.locator('#access-status').textContent(), /Read-only/);
    assert.ok(await page.locator('[data-tool=polygon]').isDisabled(), 'drawing is enabled without a token');

    // Into the cave, looking at a wall.
    await page.keyboard.press('KeyF');
    await waitForIdle(page);

    await page.fill('#token', EDITOR_TOKEN);
    await page.click('#sign-in button[type=submit]');
    await page.waitForFunction(() => /Signed in/.test(document.getElementById('access-status').textContent));
    assert.ok(await page.locator('[data-tool=polygon]').isEnabled(), 'drawing still disabled after signing in');
    assert.equal(await page.evaluate(() => sessionStorage.getItem('tessera.token')), EDITOR_TOKEN);

    // Four corners around the middle of the free part of the view (panels sit on both sides).
    const corners = [[330, 240], [450, 240], [450, 340], [330, 340]];
    const picked = [];
    for (const [x, y] of corners) {
      const hit = await page.evaluate(([cx, cy]) => window.tessera.pick(cx, cy), [x, y]);
      assert.ok(hit, `no surface under the canvas pixel ${x},${y}`);
      picked.push(hit.point);
    }
    await page.click('[data-tool=polygon]');
    for (const [x, y] of corners) {
      await page.mouse.click(x, y);
      await page.waitForTimeout(100);
    }
    assert.match(await page.locator('#tool-hint').textContent(), /4 vertices/);
    await page.click('#finish');
    await page.locator('#annotation-form').waitFor({ state: 'visible' });

    // Classify: search the vocabulary, choose the concept, severity, campaign, note.
    await page.fill('#concept-search', 'efflorescence');
    assert.ok(await page.locator(`#concept option[value="${CONCEPT}"]`).count() === 1, 'search hides the concept');
    assert.equal(await page.locator('#concept option').count() < 10, true, 'the search does not narrow the list');
    await page.selectOption('#concept', CONCEPT);
    await page.selectOption('#severity', '4');
    await page.fill('#campaign', CAMPAIGN);
    await page.fill('#description', 'salt crust on the wall');
    await page.click('#save');
    await page.waitForFunction(() => /Saved|Not saved/.test(document.getElementById('save-result').textContent), null, { timeout: 60000 });
    const saved = await page.locator('#save-result').textContent();
    assert.match(saved, /^Saved/, saved);

    // Through the API: one annotation, a POLYGON Z on the cave's surface, measured by the server.
    const listing = await (await fetch(`${base}/api/tilesets/cave/annotations`)).json();
    assert.equal(listing.partOf.total, 1);
    const [annotation] = listing.items;
    const selector = annotation.target.selector;
    assert.equal(selector.type, 'WktSelector');
    const ring = parsePolygon(selector.value);
    assert.equal(ring.length, 5, 'four corners and the closing vertex');
    const extent = rootExtent(JSON.parse(readFileSync(join(tilesetDir, 'tileset.json'), 'utf8')));
    for (const [i, vertex] of ring.slice(0, 4).entries()) {
      for (let axis = 0; axis < 3; axis++) {
        assert.ok(vertex[axis] >= extent.min[axis] - 1e-3 && vertex[axis] <= extent.max[axis] + 1e-3,
          `vertex ${vertex} outside the cave's extent ${JSON.stringify(extent)}`);
        assert.ok(Math.abs(vertex[axis] - picked[i][axis]) < 1e-3, `vertex ${vertex} is not where the click hit ${picked[i]}`);
      }
    }
    assert.equal(annotation.body.find((b) => b.purpose === 'classifying').source, CONCEPT);
    assert.equal(annotation.body.find((b) => b.purpose === 'assessing').severity, 4);
    assert.equal(annotation.target.state.campaign, CAMPAIGN);
    t.diagnostic(`measurement: ${JSON.stringify(annotation.measurement)}`);
    assert.equal(annotation.measurement.method, 'surface-draped-area', 'the server did not measure on the surface');
    assert.ok(annotation.measurement.area > 0);
    // The area the page shows is the server's.
    assert.match(saved, /on the full-resolution surface/);
    const shownArea = Number(saved.match(/area ([\d.]+) (m²|cm²)/)[1]) * (saved.includes('cm²') ? 1e-4 : 1);
    assert.ok(Math.abs(shownArea - annotation.measurement.area) <= 1e-4 + annotation.measurement.area * 1e-3,
      `UI shows ${shownArea} m², the server measured ${annotation.measurement.area} m²`);

    // The list and its filters (server-side query parameters).
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(1)');
    await page.fill('#filter-campaign', 'another-campaign');
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(0)');
    await page.fill('#filter-campaign', CAMPAIGN);
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(1)');
    await page.selectOption('#filter-family', 'iscs:biological-colonization');
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(0)');
    await page.selectOption('#filter-family', FAMILY);
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(1)');
    await page.selectOption('#filter-severity', '5-5');
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(0)');
    await page.selectOption('#filter-severity', '4-5');
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(1)');
    await page.fill('#filter-q', 'salt crust');
    await page.waitForTimeout(400);
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(1)');
    // "In view": the wall ahead holds it; looking the other way, it is out of view.
    await page.check('#filter-in-view');
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(1)');
    await page.evaluate(() => {
      const { navigation } = window.tessera;
      navigation.yaw += Math.PI;
    });
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(0)', null, { timeout: 20000 });
    await page.evaluate(() => { window.tessera.navigation.yaw -= Math.PI; });
    await page.waitForFunction(() => document.getElementById('list-count').textContent === '(1)', null, { timeout: 20000 });
    await page.uncheck('#filter-in-view');

    // Clicking the item flies to it; Escape drops the selection so it shows in its family's colour.
    const before = await page.evaluate(() => window.tessera.camera.position.toArray());
    await page.click('#annotation-list li[data-id]');
    await page.waitForTimeout(300);
    await page.waitForFunction(() => !window.tessera.navigation.flight, null, { timeout: 30000 });
    const after = await page.evaluate(() => window.tessera.camera.position.toArray());
    assert.ok(Math.hypot(after[0] - before[0], after[1] - before[1], after[2] - before[2]) > 1e-3, 'the camera did not fly');
    await page.locator('#selection').waitFor({ state: 'visible' });
    assert.match(await page.locator('#selection').textContent(), /盐霜/);
    await waitForIdle(page);
    await page.keyboard.press('Escape');
    await page.evaluate(() => { for (const id of ['overlay', 'atlas']) document.getElementById(id).hidden = true; });
    await page.waitForTimeout(300);
    const png = await page.screenshot();
    writeFileSync(join(work, 'annotated.png'), png);
    const coloured = pixelsNear(decodePng(png), FAMILY_COLOUR);
    t.diagnostic(`screenshot ${join(work, 'annotated.png')}: ${coloured} pixels in the family colour`);
    assert.ok(coloured > 300, `only ${coloured} pixels in the annotation's colour`);

    // Hovering the area names it.
    const centre = await page.evaluate(() => {
      const { camera } = window.tessera;
      const entry = window.tessera.atlas.entries[0];
      const c = entry.points.reduce((sum, p) => sum.add(p), entry.points[0].clone().multiplyScalar(0)).multiplyScalar(1 / entry.points.length);
      const v = c.project(camera);
      return [(v.x + 1) * innerWidth / 2, (1 - v.y) * innerHeight / 2];
    });
    await page.mouse.move(centre[0], centre[1]);
    await page.locator('#tooltip').waitFor({ state: 'visible' });
    assert.match(await page.locator('#tooltip').textContent(), /Efflorescence/);

    // Redrawing the shape: a smaller triangle, saved with If-Match and measured again.
    await page.evaluate(() => { for (const id of ['overlay', 'atlas']) document.getElementById(id).hidden = false; });
    await page.click('#annotation-list li[data-id]');
    await page.waitForFunction(() => !window.tessera.navigation.flight, null, { timeout: 30000 });
    await page.click('#selection #redraw');
    // The tool starts once the server has given the annotation's current version.
    await page.waitForFunction(() => /0 vertices/.test(document.getElementById('tool-hint').textContent));
    for (const [x, y] of [[350, 260], [430, 260], [390, 330]]) {
      assert.ok(await page.evaluate(([cx, cy]) => window.tessera.pick(cx, cy), [x, y]), `no surface under ${x},${y}`);
      await page.mouse.click(x, y);
      await page.waitForTimeout(100);
    }
    await page.click('#finish');
    await page.waitForFunction(() => /Shape saved|Shape not saved/.test(document.getElementById('save-result').textContent), null, { timeout: 60000 });
    assert.match(await page.locator('#save-result').textContent(), /^Shape saved/);
    const redrawn = await (await fetch(annotation.id)).json();
    assert.equal(parsePolygon(redrawn.target.selector.value).length, 4, 'a closed triangle');
    assert.ok(redrawn.measurement.area > 0 && redrawn.measurement.area < annotation.measurement.area,
      `redrawn area ${redrawn.measurement.area} m², first ${annotation.measurement.area} m²`);

    // Editing vertices: drag one along the surface, insert one at an edge's midpoint, remove it,
    // undo, then save with If-Match; the panel shows the server's new area.
    await page.locator('#selection #edit-vertices').waitFor();
    await page.click('#selection #edit-vertices');
    await page.locator('#vertex-edit').waitFor({ state: 'visible' });
    const handles = () => page.evaluate(() => {
      const editor = window.tessera.atlas.vertices;
      return { screen: editor.points.map((p) => editor.toScreen(p).toArray()), points: editor.points.map((p) => p.toArray()) };
    });
    const start = await handles();
    assert.equal(start.points.length, 3);
    const cameraBefore = await page.evaluate(() => window.tessera.camera.position.toArray());
    const [gx, gy] = start.screen[2];
    const drop = [gx, gy + 45];
    await page.mouse.move(gx, gy);
    await page.mouse.down();
    for (let step = 1; step <= 5; step++) await page.mouse.move(gx, gy + (45 * step) / 5);
    await page.mouse.up();
    const dragged = await handles();
    const dropHit = await page.evaluate(([x, y]) => window.tessera.pick(x, y), drop);
    assert.ok(dropHit, 'no surface under the drop point');
    assert.ok(Math.hypot(...dragged.points[2].map((v, i) => v - dropHit.point[i])) < 1e-4, 'the vertex is not where it was dropped');
    assert.ok(Math.hypot(...dragged.points[0].map((v, i) => v - start.points[0][i])) < 1e-9, 'another vertex moved');
    assert.deepEqual(await page.evaluate(() => window.tessera.camera.position.toArray()), cameraBefore, 'dragging a vertex moved the view');
    // Insert at the midpoint of the first edge, choose it, remove it with Delete.
    const mid = [(dragged.screen[0][0] + dragged.screen[1][0]) / 2, (dragged.screen[0][1] + dragged.screen[1][1]) / 2];
    await page.mouse.click(mid[0], mid[1]);
    assert.equal((await handles()).points.length, 4, 'clicking a midpoint inserts a vertex');
    assert.match(await page.locator('#vertex-info').textContent(), /^4 vertices.*; vertex 2 chosen/);
    await page.keyboard.press('Delete');
    assert.equal((await handles()).points.length, 3, 'Delete removes the chosen vertex');
    assert.ok(await page.locator('#vertex-remove').isDisabled(), 'a triangle cannot lose a vertex');
    await page.click('#vertex-undo');
    assert.equal((await handles()).points.length, 4, 'undo brings the removed vertex back');
    await page.click('#vertex-undo');
    assert.deepEqual((await handles()).points, dragged.points, 'undo takes the inserted vertex out');
    await page.click('#vertex-save');
    await page.waitForFunction(() => /Vertices saved|Vertices not saved/.test(document.getElementById('save-result').textContent), null, { timeout: 60000 });
    const savedVertices = await page.locator('#save-result').textContent();
    assert.match(savedVertices, /^Vertices saved: area/, savedVertices);
    const moved = await (await fetch(annotation.id)).json();
    const movedRing = parsePolygon(moved.target.selector.value);
    assert.equal(movedRing.length, 4);
    assert.ok(Math.hypot(...movedRing[2].map((v, i) => v - dropHit.point[i])) < 1e-3, 'the API does not have the dragged vertex');
    t.diagnostic(`area ${redrawn.measurement.area} m² → ${moved.measurement.area} m² after dragging a vertex`);
    assert.ok(moved.measurement.area > redrawn.measurement.area * 1.1, `area ${moved.measurement.area} m², before ${redrawn.measurement.area} m²`);
    const shownMoved = Number(savedVertices.match(/area ([\d.]+) (m²|cm²)/)[1]) * (savedVertices.includes('cm²') ? 1e-4 : 1);
    assert.ok(Math.abs(shownMoved - moved.measurement.area) <= 1e-4 + moved.measurement.area * 1e-3,
      `UI shows ${shownMoved} m², the server measured ${moved.measurement.area} m²`);
    await page.waitForFunction((text) => document.querySelector('#selection [data-measured]')?.textContent.includes(text),
      savedVertices.match(/area [\d.]+ (m²|cm²)/)[0]);
    // Cancel: a dragged vertex goes back and nothing is sent.
    await page.click('#selection #edit-vertices');
    await page.locator('#vertex-edit').waitFor({ state: 'visible' });
    const again = await handles();
    await page.mouse.move(...again.screen[0]);
    await page.mouse.down();
    await page.mouse.move(again.screen[0][0] - 30, again.screen[0][1]);
    await page.mouse.up();
    await page.keyboard.press('Escape');
    await page.locator('#vertex-edit').waitFor({ state: 'hidden' });
    const unchanged = await (await fetch(annotation.id)).json();
    assert.equal(unchanged.target.selector.value, moved.target.selector.value, 'cancelled edit reached the server');
    assert.equal(unchanged.modified, moved.modified);

    assert.deepEqual(errors, [], 'console errors');
    t.diagnostic(`test took ${Date.now() - started} ms`);
    await page.close();
  });

  test('edits and deletes the selected annotation with If-Match, and charts the statistics', async () => {
    // Another editor's crack across the floor, saved straight through the API.
    const c = floorCentre(JSON.parse(readFileSync(join(tilesetDir, 'tileset.json'), 'utf8')));
    const auth = { Authorization: `Bearer ${EDITOR_TOKEN}`, 'Content-Type': 'application/ld+json' };
    const created = await fetch(`${base}/api/tilesets/cave/annotations`, {
      method: 'POST', headers: auth, body: JSON.stringify({
        type: 'Annotation', motivation: 'assessing',
        body: [{ purpose: 'classifying', source: 'iscs:crack' }, { purpose: 'assessing', severity: 2 }],
        target: { selector: { type: 'WktSelector', value: `LINESTRING Z (${c[0] - 0.5} ${c[1]} ${c[2]}, ${c[0] + 0.5} ${c[1]} ${c[2]})` },
          state: { type: 'TimeState', campaign: '2025-survey' } },
      }),
    });
    assert.equal(created.status, 201, await created.text());
    const url = `${base}${new URL(created.headers.get('location'), base).pathname}`;

    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    await waitForReady(page);
    await page.evaluate(() => window.tessera.atlasReady);
    await page.fill('#token', EDITOR_TOKEN);
    await page.click('#sign-in button[type=submit]');
    await page.waitForFunction(() => /Signed in/.test(document.getElementById('access-status').textContent));

    // Statistics: bars for the crack's family, in SVG.
    await page.click('#statistics summary');
    await page.locator('#charts svg').first().waitFor();
    assert.match(await page.locator('#charts').textContent(), /Crack and deformation/);
    assert.ok(await page.locator('#charts rect').count() >= 2, 'no bars');
    // By zone, where the server groups by zone: a chart, and the zone filter narrows the list.
    const stats = await (await fetch(`${base}/api/tilesets/cave/statistics`)).json();
    if (Array.isArray(stats.byZone) && stats.byZone.some((g) => g.zone)) {
      const zone = stats.byZone.find((g) => g.zone);
      assert.match(await page.locator('#charts').textContent(), /count by zone/);
      assert.ok(await page.locator('#filter-zone').isVisible(), 'no zone filter');
      const inZone = await (await fetch(`${base}/api/tilesets/cave/annotations?zone=${encodeURIComponent(zone.zone)}`)).json();
      await page.selectOption('#filter-zone', zone.zone);
      await page.waitForFunction((n) => document.getElementById('list-count').textContent === `(${n})`, inZone.partOf.total);
      assert.equal(inZone.partOf.total, zone.count);
      await page.selectOption('#filter-zone', '');
    } else {
      assert.doesNotMatch(await page.locator('#charts').textContent(), /by zone/);
      assert.ok(await page.locator('#filter-zone').isHidden(), 'a zone filter without zones');
    }

    await page.click('#annotation-list li[data-id]:has-text("Crack")');
    await page.locator('#selection #edit').waitFor();
    await page.click('#selection #edit');
    await page.locator('#annotation-form').waitFor({ state: 'visible' });
    assert.equal(await page.inputValue('#concept'), 'iscs:crack');
    // Meanwhile someone else changes it: the viewer's save must not overwrite that.
    const current = await fetch(url);
    const other = await fetch(url, { method: 'PATCH', headers: { ...auth, 'If-Match': current.headers.get('etag') },
      body: JSON.stringify({ target: { state: { campaign: '2025-survey-b' } } }) });
    assert.equal(other.status, 200, await other.text());
    await page.selectOption('#severity', '5');
    await page.click('#save');
    await page.waitForFunction(() => /Not saved|Updated/.test(document.getElementById('save-result').textContent));
    assert.match(await page.locator('#save-result').textContent(), /someone changed/);

    await page.click('#selection #edit');
    await page.locator('#annotation-form').waitFor({ state: 'visible' });
    assert.equal(await page.inputValue('#campaign'), '2025-survey-b', 'the form does not show the other editor\'s version');
    await page.selectOption('#severity', '5');
    await page.click('#save');
    await page.waitForFunction(() => /^Updated/.test(document.getElementById('save-result').textContent));
    const edited = await (await fetch(url)).json();
    assert.equal(edited.body.find((b) => b.purpose === 'assessing').severity, 5);
    assert.equal(edited.target.state.campaign, '2025-survey-b');

    await page.click('#annotation-list li[data-id]:has-text("Crack")');
    await page.click('#selection #delete');
    await page.waitForFunction(() => document.querySelector('#selection #delete')?.textContent === 'Confirm delete');
    await page.click('#selection #delete');
    await page.waitForFunction(() => /^Deleted/.test(document.getElementById('save-result').textContent));
    assert.equal((await fetch(url)).status, 410);
    await page.waitForFunction(() => ![...document.querySelectorAll('#annotation-list li')].some((li) => /Crack/.test(li.textContent)));

    // The refused save is the one expected error (Chromium logs the 412 response).
    assert.deepEqual(errors.filter((e) => !/status of 412/.test(e)), [], 'console errors');
    await page.close();
  });

  test('shows who is signed in and enables only what the role allows', async (t) => {
    // A colleague's annotation: editable by conservator only where the role may edit anyone's.
    const auth = { Authorization: `Bearer ${OTHER_EDITOR_TOKEN}`, 'Content-Type': 'application/ld+json' };
    const extent = rootExtent(JSON.parse(readFileSync(join(tilesetDir, 'tileset.json'), 'utf8')));
    const [x, y, z] = [0, 1, 2].map((axis) => (extent.min[axis] + extent.max[axis]) / 2);
    const created = await fetch(`${base}/api/tilesets/cave/annotations`, {
      method: 'POST', headers: auth, body: JSON.stringify({
        type: 'Annotation', motivation: 'assessing', body: [{ purpose: 'classifying', source: 'iscs:crack' }],
        target: { selector: { type: 'PointSelector', x, y, z }, state: { type: 'TimeState', campaign: 'colleague-2026' } },
      }),
    });
    assert.equal(created.status, 201, await created.text());
    const me = async (token) => {
      const response = await fetch(`${base}/api/me`, { headers: token ? { Authorization: `Bearer ${token}` } : {} });
      return response.status === 404 ? null : response.json();
    };
    const editorMe = await me(EDITOR_TOKEN);
    t.diagnostic(editorMe ? `GET /api/me: ${JSON.stringify(editorMe)}` : 'the server has no GET /api/me: the viewer guesses from the token');

    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    await waitForReady(page);
    await page.evaluate(() => window.tessera.atlasReady);
    const signIn = async (token) => {
      if (await page.locator('#sign-out').isVisible()) await page.click('#sign-out');
      await page.waitForFunction(() => !document.getElementById('sign-in').hidden);
      await page.fill('#token', token);
      await page.click('#sign-in button[type=submit]');
      await page.waitForFunction(() => /Signed in/.test(document.getElementById('access-status').textContent));
      return page.locator('#access-status').textContent();
    };
    const editButtonsFor = async (campaign) => {
      await page.click(`#annotation-list li[data-id]:has-text("${campaign}")`);
      await page.locator('#selection').waitFor({ state: 'visible' });
      return page.locator('#selection #edit-vertices').count();
    };

    // A viewer token reads only: no drawing tools, no edit buttons.
    const viewerText = await signIn(VIEWER_TOKEN);
    if (editorMe) {
      const viewerMe = await me(VIEWER_TOKEN);
      assert.equal(viewerMe.can.create, false, 'a viewer token may create');
      assert.ok(viewerText.includes(`Signed in as visitor (${viewerMe.role})`), viewerText);
      assert.match(viewerText, /read-only/);
      assert.equal(await page.getAttribute('#access-status', 'data-role'), viewerMe.role);
      assert.ok(await page.locator('[data-tool=polygon]').isDisabled(), 'drawing enabled for a viewer');
      assert.equal(await editButtonsFor('colleague-2026'), 0, 'a viewer is offered editing');
    }
    assert.ok(await page.locator('[data-tool=measure]').isEnabled(), 'measuring needs no role');

    // A surveyor draws, and edits its own annotations (anyone's where the role allows it).
    const editorText = await signIn(EDITOR_TOKEN);
    assert.ok(await page.locator('[data-tool=polygon]').isEnabled(), 'drawing disabled for an editor');
    if (editorMe) {
      assert.ok(editorText.includes(`Signed in as conservator (${editorMe.role})`), editorText);
      assert.match(editorText, /draw and save annotations/);
      const mayEditOthers = Boolean(editorMe.can.editAny);
      assert.equal(await editButtonsFor('colleague-2026'), mayEditOthers ? 1 : 0,
        `the colleague's annotation ${mayEditOthers ? 'is not' : 'is'} offered for editing`);
    } else {
      assert.match(editorText, /you can draw and save annotations/);
      assert.equal(await editButtonsFor('colleague-2026'), 1);
    }
    await page.click('#sign-out');
    await page.waitForFunction(() => /Read-only/.test(document.getElementById('access-status').textContent));
    assert.ok(await page.locator('[data-tool=polygon]').isDisabled(), 'drawing still enabled after signing out');
    assert.equal(await page.locator('#selection #edit').count(), 0, 'edit buttons stay after signing out');

    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('compares two campaigns: new, grown and resolved, coloured in 3D', async () => {
    const [x, y, z] = floorCentre(JSON.parse(readFileSync(join(tilesetDir, 'tileset.json'), 'utf8')));
    const auth = { Authorization: `Bearer ${EDITOR_TOKEN}`, 'Content-Type': 'application/ld+json' };
    // Squares lying on the floor.
    const square = (h, dx) => `POLYGON Z ((${x + dx} ${y} ${z}, ${x + dx + h} ${y} ${z}, ${x + dx + h} ${y + h} ${z}, ${x + dx} ${y + h} ${z}, ${x + dx} ${y} ${z}))`;
    const post = async (campaign, side, continues, dx = 0) => {
      const response = await fetch(`${base}/api/tilesets/cave/annotations`, {
        method: 'POST', headers: auth, body: JSON.stringify({
          type: 'Annotation', motivation: 'assessing', ...(continues ? { continues } : {}),
          body: [{ purpose: 'classifying', source: 'iscs:flaking' }],
          target: { selector: { type: 'WktSelector', value: square(side, dx) }, state: { type: 'TimeState', campaign } },
        }),
      });
      assert.equal(response.status, 201, await response.text());
      return response.headers.get('location').split('/').pop();
    };
    const earlier = await post('c1', 0.2);
    await post('c2', 0.4, earlier);   // grown
    await post('c2', 0.1, null, 1);   // new (1 m away: where it overlaps nothing of c1, the server does not pair it)
    await post('c1', 0.1);            // resolved

    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    await waitForReady(page);
    await page.evaluate(() => window.tessera.atlasReady);
    await page.click('#statistics summary');
    await page.selectOption('#compare-from', 'c1');
    await page.selectOption('#compare-to', 'c2');
    await page.click('#compare');
    await page.locator('[data-change=new]').waitFor();
    const counts = Object.fromEntries(await page.$$eval('[data-change]', (cells) => cells.map((c) => [c.dataset.change, Number(c.textContent)])));
    assert.deepEqual(counts, { new: 1, grown: 1, shrunk: 0, unchanged: 0, resolved: 1 });
    await page.check('#compare-colour');
    const coloured = await page.evaluate(() => [...window.tessera.atlas.layer.colourOverride.values()].sort());
    assert.deepEqual(coloured, ['#0a84ff', '#8e8e93', '#ff3b30', '#ff9500']);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });

  test('measures the distance between two picked points in metres', async (t) => {
    const { page, errors } = await browser.openPage();
    await page.goto(`${base}/?tileset=/tilesets/cave/tileset.json`);
    await waitForReady(page);
    await page.evaluate(() => window.tessera.atlasReady);
    await page.keyboard.press('KeyF');
    await waitForIdle(page);
    // Measuring needs no token.
    assert.ok(await page.locator('[data-tool=measure]').isEnabled());
    const a = await page.evaluate(() => window.tessera.pick(320, 300));
    const b = await page.evaluate(() => window.tessera.pick(470, 300));
    assert.ok(a && b, 'no surface under the measuring clicks');
    await page.click('[data-tool=measure]');
    await page.mouse.click(320, 300);
    await page.mouse.click(470, 300);
    const shown = await page.locator('[data-measure=along]').textContent();
    const expected = Math.hypot(a.point[0] - b.point[0], a.point[1] - b.point[1], a.point[2] - b.point[2]);
    const value = Number(shown.match(/[\d.]+/)[0]) * (shown.endsWith('cm') ? 0.01 : 1);
    assert.ok(Math.abs(value - expected) < 0.002, `shows ${shown}, the picked points are ${expected} m apart`);
    // Finishing a two-point measure asks the server for the path along the full-resolution surface.
    await page.keyboard.press('Enter');
    await page.locator('[data-measure=surface]').waitFor({ timeout: 60000 });
    const surface = await page.locator('[data-measure=surface]').textContent();
    const along = Number(surface.match(/[\d.]+/)[0]) * (surface.endsWith('cm') ? 0.01 : 1);
    t.diagnostic(`picked ${expected.toFixed(4)} m apart; ${along} m along the surface (server)`);
    assert.ok(along >= expected - 0.002 && along < expected * 1.5, `along the surface ${surface}, straight ${expected} m`);
    assert.deepEqual(errors, [], 'console errors');
    await page.close();
  });
});
