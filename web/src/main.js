// Tessera web viewer: streams a 3D Tiles tileset and lets you orbit or walk through the site.
import { AmbientLight, DirectionalLight, PerspectiveCamera, Scene, WebGLRenderer } from 'three';
import { createTiles, enterLocalFrame, isTextured, resolveTilesetUrl, tileMemory } from './tileset.js';
import { Navigation } from './navigation.js';
import { Overlay } from './overlay.js';
import { tilesetName } from './api.js';
import { SurfacePicker } from './picking.js';
import { SurfaceBvh } from './surface_bvh.js';
import { FirstFrameWatch, undrawableMessage } from './first_frame.js';
import { unsupportedRequiredExtensions } from './tileset_contents.js';

const startTime = performance.now();   // when this script began (the bundle is loaded and parsed)
const container = document.getElementById('viewport');
const messageBox = document.getElementById('message');

function showMessage(text) {
  messageBox.textContent = text;
  messageBox.hidden = false;
}

// Settled exactly once: with the time of the first frame that drew tile content, or the failure.
let settleReady;
const ready = new Promise((resolve, reject) => { settleReady = { resolve, reject }; });
ready.catch(() => {});   // failures are shown on the page; tests await it explicitly
window.tessera = { ready };

let failed = false;
function fail(text) {
  if (failed) return;   // the first failure is the cause; later ones follow from it
  failed = true;
  showMessage(text);
  console.error(`tessera: ${text}`);
  settleReady.reject(new Error(text));
}

async function start() {
  let url;
  try {
    url = await resolveTilesetUrl();
  } catch (error) {
    fail(error.message);
    return;
  }

  const renderer = new WebGLRenderer({ antialias: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(container.clientWidth, container.clientHeight);
  renderer.setClearColor(0x1d1f22);
  container.appendChild(renderer.domElement);

  const scene = new Scene();
  // Photo textures come unlit (KHR_materials_unlit); lights only matter for lit content.
  scene.add(new AmbientLight(0xffffff, 1.5), new DirectionalLight(0xffffff, 1.5));
  const camera = new PerspectiveCamera(60, container.clientWidth / container.clientHeight, 0.1, 1e5);

  const { tiles, bytes } = createTiles(url);
  tiles.setCamera(camera);
  tiles.setResolutionFromRenderer(camera, renderer);
  scene.add(tiles.group);

  const navigation = new Navigation(camera, renderer.domElement, tiles.group);
  const overlay = new Overlay(document.getElementById('overlay'), { tiles, navigation });
  const bvh = new SurfaceBvh(tiles);
  const picker = new SurfacePicker(tiles, camera, renderer.domElement);
  let layer = null;   // the annotations drawn in 3D, once the atlas is open
  window.tessera.pick = (clientX, clientY) => {
    const hit = picker.pick(clientX, clientY);
    return hit && { point: hit.point.toArray(), normal: hit.normal.toArray(), tileError: hit.tileError };
  };
  // The annotation atlas, for tilesets tessera-serve names (/tilesets/{name}/tileset.json), and the
  // tiles' ray-cast hierarchies, once the first frame is drawn (their requests, DOM work and
  // worker would delay it), or 3 s after the tileset loaded if none comes. atlasReady resolves with
  // the panel, or null where there is none.
  let settleAtlas;
  window.tessera.atlasReady = new Promise((resolve) => { settleAtlas = resolve; });
  tiles.addEventListener('load-root-tileset', async () => {
    await Promise.race([ready.catch(() => {}), new Promise((resolve) => setTimeout(resolve, 3000))]);
    bvh.start();
    openAtlas(url, { scene, renderer, picker, navigation, canvas: renderer.domElement }).then((panel) => {
      layer = panel?.layer ?? null;
      settleAtlas(panel);
    }, (error) => {
      console.warn(`tessera: the annotation atlas failed to open (${error.message})`);
      settleAtlas(null);
    });
  });

  tiles.addEventListener('load-root-tileset', () => navigation.setHome(enterLocalFrame(tiles)));
  // Marks on the page's performance timeline: how the first frame comes about.
  tiles.addEventListener('load-root-tileset', () => performance.mark('tessera:tileset'));
  let firstModel = true;
  tiles.addEventListener('load-model', () => { if (firstModel) performance.mark('tessera:first-tile'); firstModel = false; });
  const failures = [];   // tiles that failed to load: { url, message }
  tiles.addEventListener('load-error', ({ tile, error, url: failedUrl }) => {
    if (!tile) fail(`Could not load the tileset ${failedUrl}: ${error.message.replace(/^TilesRenderer: /, '')}`);
    else {
      failures.push({ url: failedUrl, message: error.message.replace(/^TilesRenderer: /, '') });
      console.warn(`tessera: tile ${failedUrl} failed: ${error.message}`);
    }
  });
  tiles.addEventListener('load-tileset', ({ tileset, url: tilesetUrl }) => {
    const missing = unsupportedRequiredExtensions(tileset);
    if (missing.length === 0) return;
    const message = `it requires ${missing.join(', ')}, which this viewer does not support`;
    if (tileset === tiles.rootTileset) {
      tiles.group.visible = false;   // what it draws without the extension may be wrong
      fail(`Could not show the tileset ${tilesetUrl}: ${message}.`);
    } else failures.push({ url: tilesetUrl, message });
  });

  // Textures go to the GPU as their tile arrives (one tile at a time), not all in the frame that first
  // shows several new tiles: on software WebGL a 2k atlas takes a noticeable part of a second.
  tiles.addEventListener('load-model', ({ scene: model }) => {
    model.traverse((object) => { if (object.material?.map) renderer.initTexture(object.material.map); });
  });
  const textured = new Set();   // tiles whose content carries a base colour texture
  tiles.addEventListener('load-model', ({ scene: model, tile }) => { if (isTextured(model)) textured.add(tile); });
  let evicted = 0;   // tile contents unloaded (to keep the cache within its limit)
  tiles.addEventListener('dispose-model', ({ tile }) => { textured.delete(tile); evicted++; });

  let triangles = 0;
  let fps = 0;
  let framesInSecond = 0;
  let secondStart = startTime;
  const firstFrame = new FirstFrameWatch();

  const stats = () => {
    const memory = tileMemory(tiles);
    return {
      tileset: url,
      tilesLoaded: tiles.stats.loaded,
      tilesVisible: tiles.visibleTiles.size,
      tilesEvicted: evicted,
      texturedVisible: [...tiles.visibleTiles].filter((tile) => textured.has(tile)).length,
      tilesFailed: failures.length,
      triangles,
      bytesDownloaded: bytes.bytes,
      requests: bytes.requests,
      cachedBytes: tiles.lruCache.cachedBytes,
      memoryLimit: overlay.memoryLimit,
      tileBudget: tiles.lruCache.maxBytesSize,
      heapBytes: performance.memory?.usedJSHeapSize ?? null,
      gpuBytes: memory.bytes,
      geometryBytes: memory.geometryBytes,
      bvhBuilt: bvh.built,
      fps,
      errorTarget: tiles.errorTarget,
      mode: navigation.mode,
      camera: camera.position.toArray(),
    };
  };
  Object.assign(window.tessera, { tiles, camera, navigation, stats, bvh, renderer });

  addEventListener('resize', () => {
    camera.aspect = container.clientWidth / container.clientHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(container.clientWidth, container.clientHeight);
    tiles.setResolutionFromRenderer(camera, renderer);
  });

  let lastFrame = performance.now();
  renderer.setAnimationLoop(() => {
    const now = performance.now();
    navigation.update(Math.min((now - lastFrame) / 1000, 0.1));
    lastFrame = now;
    camera.updateMatrixWorld();
    tiles.update();
    layer?.update(tiles.errorTarget);
    renderer.render(scene, camera);
    const { triangles: drawnTriangles, lines, points } = renderer.info.render;
    triangles = drawnTriangles;

    framesInSecond++;
    if (now - secondStart >= 1000) {
      fps = (framesInSecond * 1000) / (now - secondStart);
      framesInSecond = 0;
      secondStart = now;
      overlay.budgetTiles(performance.memory?.usedJSHeapSize ?? 0);   // Chromium only; elsewhere the tiles get it all
      overlay.show(stats());
    }
    const verdict = !firstFrame.verdict && firstFrame.update({
      now,
      rootLoaded: Boolean(tiles.root),
      loading: tiles.downloadQueue.running || tiles.parseQueue.running || tiles.processNodeQueue.running,
      drawnPrimitives: drawnTriangles + lines + points,
      contentVisible: [...tiles.visibleTiles].some((tile) => tile.engineData.scene),
    });
    if (verdict === 'drawn') {
      // Once drawn: since navigation started (the page's time origin), and since this script began.
      const drawn = performance.now();
      performance.mark('tessera:first-frame');
      overlay.show(stats());
      settleReady.resolve({
        firstFrameMs: drawn - startTime, sinceNavigationMs: drawn, scriptStartMs: startTime,
        textured: [...tiles.visibleTiles].some((tile) => textured.has(tile)),
      });
    } else if (verdict === 'undrawable') {
      fail(undrawableMessage(url, failures));
    }
  });
}

// The atlas's modules load only then (a separate chunk), so they do not delay the first frame.
async function openAtlas(url, { scene, renderer, ...parts }) {
  const name = tilesetName(url);
  if (!name) return null;
  const [{ AtlasClient }, { AnnotationLayer }, { AtlasPanel }, { Vocabulary }] = await Promise.all([
    import('./api.js'), import('./annotation_layer.js'), import('./atlas/panel.js'), import('./vocabulary.js')]);
  const client = new AtlasClient(name, url);
  let vocabulary;
  try {
    vocabulary = new Vocabulary(await client.vocabulary());
  } catch (error) {
    if (error.status === 401) {
      client.setToken('');   // a stale token from an earlier session
      vocabulary = new Vocabulary(await client.vocabulary());
    } else {
      console.warn(`tessera: no annotation atlas (${error.message})`);
      return null;
    }
  }
  const element = document.getElementById('atlas');
  element.hidden = false;
  const layer = new AnnotationLayer(scene, parts.navigation.camera, renderer);
  const panel = new AtlasPanel(element, { client, vocabulary, layer, ...parts, tooltip: document.getElementById('tooltip') });
  window.tessera.atlas = panel;
  try {
    await panel.identify().catch((error) => {
      if (error.status !== 401) throw error;
      client.setToken('');   // a token the server no longer knows
      return panel.identify();
    });
  } catch (error) {
    console.warn(`tessera: could not ask the server who the token is (${error.message})`);
  }
  panel.showAccess();
  await panel.reload();
  return panel;
}

start();
