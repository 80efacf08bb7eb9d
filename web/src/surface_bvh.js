// Fast ray casts against tile meshes: every mesh of a loaded tile gets a bounding-volume hierarchy
// (three-mesh-bvh), built in a worker so that loading tiles does not cost frames; until it arrives,
// or where a geometry cannot go to the worker, a ray tests the mesh's triangles one by one. Nothing
// is built before start() (the first frame drawn): until then the worker would only compete with it.
import { Mesh } from 'three';

let MeshBVH = null;   // three-mesh-bvh, loaded by start() (a chunk of its own)

export class SurfaceBvh {
  constructor(tiles) {
    this.pending = new Map();   // job id → geometry
    this.nextId = 0;
    this.built = 0;             // hierarchies in place
    this.buildMs = 0;           // worker time from request to hierarchy, summed
    this.waiting = [];          // geometries loaded before start()
    tiles.addEventListener('load-model', ({ scene }) => {
      scene.traverse((object) => { if (object.isMesh) this.index(object.geometry); });
    });
    tiles.addEventListener('dispose-model', ({ scene }) => {
      scene.traverse((object) => {
        if (!object.isMesh) return;
        object.geometry.boundsTree = undefined;
        object.geometry.userData.tesseraDisposed = true;
      });
    });
  }

  async start() {
    if (this.started) return;
    this.started = true;
    const bvh = await import('three-mesh-bvh');
    MeshBVH = bvh.MeshBVH;
    Mesh.prototype.raycast = bvh.acceleratedRaycast;
    try {
      this.worker = new Worker(new URL('./surface_bvh.worker.js', import.meta.url), { type: 'module' });
      this.worker.onmessage = ({ data }) => this.receive(data);
      this.worker.onerror = (event) => {
        console.warn(`tessera: the ray-cast index worker failed (${event.message}); building on the main thread`);
        this.worker = null;
      };
    } catch {
      this.worker = null;
    }
    for (const geometry of this.waiting) if (!geometry.userData.tesseraDisposed) this.index(geometry);
    this.waiting = [];
  }

  index(geometry) {
    if (!MeshBVH) { this.waiting.push(geometry); return; }
    const position = geometry.getAttribute('position');
    const index = geometry.getIndex();
    const plain = position && !position.isInterleavedBufferAttribute && !position.normalized
      && position.array instanceof Float32Array && position.itemSize === 3 && (!index || !index.isInterleavedBufferAttribute);
    if (this.worker && plain) {
      const id = this.nextId++;
      this.pending.set(id, { geometry, started: performance.now() });
      const copy = { id, position: position.array.slice(), index: index ? index.array.slice() : null };
      this.worker.postMessage(copy, [copy.position.buffer, ...(copy.index ? [copy.index.buffer] : [])]);
      return;
    }
    try {
      geometry.boundsTree = new MeshBVH(geometry, { indirect: true });
      this.built++;
    } catch (error) {
      console.warn(`tessera: no ray-cast index for a tile mesh (${error.message})`);
    }
  }

  receive({ id, roots, indirectBuffer, error }) {
    const job = this.pending.get(id);
    this.pending.delete(id);
    if (!job) return;
    const { geometry, started } = job;
    if (error) { console.warn(`tessera: no ray-cast index for a tile mesh (${error})`); return; }
    if (geometry.userData.tesseraDisposed) return;   // the tile was unloaded meanwhile
    geometry.boundsTree = MeshBVH.deserialize({ version: 1, roots, indirectBuffer, index: null }, geometry, { setIndex: false });
    this.built++;
    this.buildMs += performance.now() - started;
  }
}
