// Picks points on the loaded surface by ray casting the tiles, preferring the finest tile hit.
import { Raycaster, Vector2, Vector3 } from 'three';

export class SurfacePicker {
  constructor(tiles, camera, canvas) {
    this.tiles = tiles;
    this.camera = camera;
    this.canvas = canvas;
    this.raycaster = new Raycaster();
    this.errorOf = new WeakMap();   // tile scene → its geometric error
    tiles.addEventListener('load-model', ({ scene, tile }) => this.errorOf.set(scene, tile.geometricError ?? 0));
  }

  // Client pixel (event.clientX/Y) → normalised device coordinates.
  toNdc(clientX, clientY) {
    const rect = this.canvas.getBoundingClientRect();
    return new Vector2(((clientX - rect.left) / rect.width) * 2 - 1, -((clientY - rect.top) / rect.height) * 2 + 1);
  }

  tileErrorOf(object) {
    for (let o = object; o; o = o.parent) if (this.errorOf.has(o)) return this.errorOf.get(o);
    return Infinity;
  }

  // Returns { point, normal, distance, tileError } of the surface under the pixel, or null.
  // While a tile refines, parent and children can both be drawn; a coarse tile may then be hit a
  // little in front of the true surface, so among hits within the coarse tile's error of the nearest
  // one, the finest tile's wins.
  pick(clientX, clientY) {
    this.raycaster.setFromCamera(this.toNdc(clientX, clientY), this.camera);
    const hits = this.raycaster.intersectObject(this.tiles.group, true).filter((hit) => hit.object.visible !== false);
    if (hits.length === 0) return null;
    const nearest = hits[0];
    const reach = nearest.distance + 2 * Math.min(this.tileErrorOf(nearest.object), nearest.distance);
    let best = nearest, bestError = this.tileErrorOf(nearest.object);
    for (const hit of hits) {
      if (hit.distance > reach) break;
      const error = this.tileErrorOf(hit.object);
      if (error < bestError) { best = hit; bestError = error; }
    }
    const normal = best.face ? best.face.normal.clone().transformDirection(best.object.matrixWorld) : new Vector3(0, 0, 1);
    // A wall seen from inside: the normal faces the viewer.
    if (normal.dot(this.raycaster.ray.direction) > 0) normal.negate();
    return { point: best.point.clone(), normal, distance: best.distance, tileError: bestError };
  }
}
