// Tessera web viewer: streams a 3D Tiles tileset and lets you orbit or walk through the site.
import { AmbientLight, DirectionalLight, PerspectiveCamera, Scene, WebGLRenderer } from 'three';
import { createTiles, enterLocalFrame, isTextured, resolveTilesetUrl, tileMemory } from './tileset.js';
import { Navigation } from './navigation.js';
import { Overlay } from './overlay.js';
import { tilesetName } from './api.js';
import { SurfacePicker } from './picking.js';
import { SurfaceBvh } from './surface_bvh.js';

const startTime = performance.now();   // when this script began (the bundle is loaded and parsed)
const container = document.getElementById('viewport');
const messageBox = document.getElementById('message');

function showMessage(text) {
  messageBox.textContent = text;
  messageBox.hidden = false;
}

// Settled exactly once: with the time of the first frame that drew a textured tile, or the failure.
let settleReady;
const ready = new Promise((resolve, reject) => { settleReady = { resolve, reject }; });
ready.catch(() => {});   // failures are shown on the page; tests await it explicitly
window.tessera = { ready };

function fail(text) {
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
  // tiles' ray-cast hierarchies, once the first textured frame is drawn (their requests, DOM work and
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
  tiles.addEventListener('load-error', ({ tile, error, url: failedUrl }) => {
    if (!tile) fail(`Could not load the tileset ${failedUrl}: ${error.message.replace(/^TilesRenderer: /, '')}`);
    else console.warn(`tessera: tile ${failedUrl} failed: ${error.message}`);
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
  let readySettled = false;

  const stats = () => {
    const memory = tileMemory(tiles);
    return {
      tileset: url,
      tilesLoaded: tiles.stats.loaded,
      tilesVisible: tiles.visibleTiles.size,
      tilesEvicted: evicted,
      texturedVisible: [...tiles.visibleTiles].filter((tile) => textured.has(tile)).length,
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
    triangles = renderer.info.render.triangles;

    framesInSecond++;
    if (now - secondStart >= 1000) {
      fps = (framesInSecond * 1000) / (now - secondStart);
      framesInSecond = 0;
      secondStart = now;
      overlay.budgetTiles(performance.memory?.usedJSHeapSize ?? 0);   // Chromium only; elsewhere the tiles get it all
      overlay.show(stats());
    }
    if (!readySettled && triangles > 0 && [...tiles.visibleTiles].some((tile) => textured.has(tile))) {
      readySettled = true;
      // Once drawn: since navigation started (the page's time origin), and since this script began.
      const drawn = performance.now();
      performance.mark('tessera:first-textured-frame');
      overlay.show(stats());
      settleReady.resolve({ firstTexturedFrameMs: drawn - startTime, sinceNavigationMs: drawn, scriptStartMs: startTime });
    }
  });
}

// The atlas's modules load only then (a separate chunk), so they do not delay the first frame.
async function openAtlas(url, { scene, renderer, ...parts }) {
  const name = tilesetName(url);
  if (!name) return null;
  const [{ AtlasClient }, { AnnotationLayer }, { AtlasPanel }, { Vocabulary }] = await Promise.all([
    import('./api.js'), import('./annotation_layer.js'), import('./atlas_panel.js'), import('./vocabulary.js')]);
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
