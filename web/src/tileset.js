// Opening a tileset: which URL, the TilesRenderer with its glTF decoders, and the local frame.
import { Box3, DoubleSide, Matrix4, Sphere, Vector3 } from 'three';
import { TilesRenderer } from '3d-tiles-renderer';
import { GLTFExtensionsPlugin } from '3d-tiles-renderer/three/plugins';
import { ImplicitTilingPlugin } from '3d-tiles-renderer/core/plugins';
import { MultipleContentsPlugin } from './multiple_contents_plugin.js';
import { DRACO_GLTF_CONFIG, DRACOLoader } from 'three/examples/jsm/loaders/DRACOLoader.js';

// ?tileset=URL wins; otherwise the first tileset tessera-serve lists.
export async function resolveTilesetUrl(search = location.search) {
  const fromQuery = new URLSearchParams(search).get('tileset');
  if (fromQuery) return fromQuery;
  let response;
  try {
    response = await fetch('/api/tilesets');
  } catch (error) {
    throw new Error(`Could not reach the server to list tilesets (${error.message}).`);
  }
  if (!response.ok) throw new Error(`Listing tilesets failed: GET /api/tilesets answered ${response.status}.`);
  const list = await response.json();
  if (!Array.isArray(list) || list.length === 0) {
    throw new Error('The server has no tilesets. Build one with tessera-build into the folder tessera-serve --tilesets points at.');
  }
  if (typeof list[0].url !== 'string') throw new Error('GET /api/tilesets: the first entry has no "url".');
  return list[0].url;
}

// Counts the bytes of every tileset and tile response: all of Tessera's content arrives through here
// (glb is self-contained), so the sum is what the viewer downloaded.
class ByteCounterPlugin {
  constructor() {
    this.name = 'TESSERA_BYTE_COUNTER';
    this.bytes = 0;
    this.requests = 0;
  }

  async fetchData(url, options) {
    const response = await fetch(url, options);
    if (!response.ok) return response;
    const body = await response.arrayBuffer();
    this.bytes += body.byteLength;
    this.requests++;
    return new Response(body, { status: response.status, statusText: response.statusText, headers: response.headers });
  }
}

export function createTiles(url) {
  const tiles = new TilesRenderer(url);
  const draco = new DRACOLoader();
  draco.setDecoderPath(DRACO_GLTF_CONFIG);   // the glTF-only decoder, bundled as a local asset
  draco.preload();   // fetched and compiled while tileset.json and the root tile download
  tiles.registerPlugin(new GLTFExtensionsPlugin({ dracoLoader: draco }));
  // 3D Tiles 1.1 beyond Tessera's own explicit trees; multiple contents first, as it hands the implicit
  // tiling plugin a tile's content template.
  tiles.registerPlugin(new MultipleContentsPlugin());
  tiles.registerPlugin(new ImplicitTilingPlugin());
  const bytes = new ByteCounterPlugin();
  tiles.registerPlugin(bytes);

  // Photogrammetry surfaces are often open or seen from both sides (a cave from outside, then inside).
  tiles.addEventListener('load-model', ({ scene }) => {
    scene.traverse((object) => {
      if (object.material) object.material.side = DoubleSide;
    });
  });
  return { tiles, bytes };
}

// Places the tileset in its local metric frame (z up): a georeferenced Tessera tileset carries a root
// ENU→ECEF transform, which the group undoes so that coordinates stay small and match annotations.
// Returns the root bounding volume as an axis-aligned box in that frame.
export function enterLocalFrame(tiles) {
  const rootTransform = tiles.rootTileset.root.transform;
  const toLocal = new Matrix4();
  if (rootTransform) {
    toLocal.fromArray(rootTransform).invert();
  } else {
    // Coordinates already in ECEF without a transform: take the ENU frame at the centre.
    const sphere = new Sphere();
    tiles.getBoundingSphere(sphere);
    if (sphere.center.length() > 1e6) {
      const carto = {};
      tiles.ellipsoid.getPositionToCartographic(sphere.center, carto);
      tiles.ellipsoid.getEastNorthUpFrame(carto.lat, carto.lon, carto.height, toLocal).invert();
    }
  }
  toLocal.decompose(tiles.group.position, tiles.group.quaternion, tiles.group.scale);
  tiles.group.updateMatrixWorld(true);

  const obb = new Box3();
  const obbToGroup = new Matrix4();
  tiles.getOrientedBoundingBox(obb, obbToGroup);
  const obbToLocal = obbToGroup.premultiply(tiles.group.matrixWorld);
  const corners = [];
  for (let i = 0; i < 8; i++) {
    const corner = new Vector3(i & 1 ? obb.max.x : obb.min.x, i & 2 ? obb.max.y : obb.min.y, i & 4 ? obb.max.z : obb.min.z);
    corners.push(corner.applyMatrix4(obbToLocal));
  }
  return new Box3().setFromPoints(corners);
}

export function isTextured(scene) {
  let textured = false;
  scene.traverse((object) => {
    if (object.material && object.material.map) textured = true;
  });
  return textured;
}

// Bytes the loaded tiles hold for the GPU: vertex and index buffers and textures (RGBA8, with mip
// levels), each counted once; tiles in the cache but not drawn count too.
export function tileMemory(tiles) {
  const seen = new Set();
  let geometryBytes = 0, textureBytes = 0, meshes = 0;
  for (const tile of tiles.lruCache.itemSet.keys()) {
    const scene = tile.engineData?.scene;
    if (!scene) continue;
    scene.traverse((object) => {
      const geometry = object.geometry;
      if (geometry && !seen.has(geometry)) {
        seen.add(geometry);
        meshes++;
        for (const attribute of [...Object.values(geometry.attributes), geometry.index]) {
          const array = attribute?.array;
          if (array && !seen.has(array)) { seen.add(array); geometryBytes += array.byteLength; }
        }
      }
      const map = object.material?.map;
      if (map && !seen.has(map) && map.image) {
        seen.add(map);
        const { width = 0, height = 0 } = map.image;
        textureBytes += width * height * 4 * (map.generateMipmaps ? 4 / 3 : 1);
      }
    });
  }
  return { geometryBytes, textureBytes, bytes: geometryBytes + textureBytes, meshes };
}
