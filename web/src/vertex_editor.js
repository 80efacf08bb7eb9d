// Edits the vertices of a saved shape on the surface: drag a vertex (it follows the picked surface),
// drag or click an edge's midpoint to insert one, click a vertex then Delete to remove it; every
// change can be undone, Cancel brings back the shape as it was. The caller saves the result.
import { Vector2, Vector3 } from 'three';

const GRAB_PX = 10;          // how near (screen pixels) a vertex or a midpoint must be to grab it
const MIN_VERTICES = { point: 1, line: 2, polygon: 3 };

export class VertexEditor {
  // onChange({ kind, points, selected, changed }) after every change; onEnd() when editing stops.
  constructor(canvas, picker, camera, { onChange, onSave, onEnd }) {
    Object.assign(this, { canvas, picker, camera, onChange, onSave, onEnd });
    this.kind = null;
    this.points = [];
    this.original = [];
    this.history = [];       // earlier vertex lists, for undo
    this.selected = -1;      // index of the chosen vertex (Delete removes it)
    this.drag = null;        // { index, moved } while a vertex follows the pointer

    // Capture phase on the window: a grab must reach us before the orbit / walk controls see it.
    addEventListener('pointerdown', (event) => this.pointerDown(event), { capture: true });
    addEventListener('pointermove', (event) => this.pointerMove(event));
    addEventListener('pointerup', (event) => this.pointerUp(event));
    addEventListener('keydown', (event) => {
      if (!this.active || event.target instanceof HTMLInputElement || event.target instanceof HTMLTextAreaElement
        || event.target instanceof HTMLSelectElement) return;
      if (event.code === 'Escape') { event.preventDefault(); this.cancel(); }
      else if (event.code === 'Delete' || event.code === 'Backspace') { event.preventDefault(); this.removeSelected(); }
      else if (event.code === 'KeyZ' && (event.ctrlKey || event.metaKey)) { event.preventDefault(); this.undo(); }
      else if (event.code === 'Enter') this.onSave();
    });
  }

  get active() { return this.kind !== null; }

  get changed() { return !sameShape(this.points, this.original); }

  start(kind, points) {
    this.kind = kind;
    this.points = points.map((p) => p.clone());
    this.original = points.map((p) => p.clone());
    this.history = [];
    this.selected = -1;
    this.drag = null;
    this.notify();
  }

  stop() {
    if (!this.active) return;
    this.kind = null;
    this.points = [];
    this.drag = null;
    this.notify();
    this.onEnd();
  }

  cancel() {
    this.points = this.original.map((p) => p.clone());
    this.stop();
  }

  undo() {
    if (this.history.length === 0) return;
    this.points = this.history.pop();
    this.selected = Math.min(this.selected, this.points.length - 1);
    this.notify();
  }

  canRemove() { return this.selected >= 0 && this.points.length > MIN_VERTICES[this.kind]; }

  removeSelected() {
    if (!this.canRemove()) return false;
    this.remember();
    this.points.splice(this.selected, 1);
    this.selected = -1;
    this.notify();
    return true;
  }

  // Midpoints of the edges (where a new vertex can be inserted): { index to insert at, point }.
  midpoints() {
    if (this.kind === 'point') return [];
    const n = this.points.length;
    const edges = this.kind === 'polygon' ? n : n - 1;
    const out = [];
    for (let i = 0; i < edges; i++) {
      out.push({ index: i + 1, point: this.points[i].clone().lerp(this.points[(i + 1) % n], 0.5) });
    }
    return out;
  }

  remember() { this.history.push(this.points.map((p) => p.clone())); }

  notify() {
    this.onChange({ kind: this.kind, points: this.points, selected: this.selected, changed: this.active && this.changed });
  }

  toScreen(point) {
    const rect = this.canvas.getBoundingClientRect();
    const v = new Vector3().copy(point).project(this.camera);
    if (v.z > 1 || v.z < -1) return null;
    return new Vector2(rect.left + ((v.x + 1) * rect.width) / 2, rect.top + ((1 - v.y) * rect.height) / 2);
  }

  nearest(points, clientX, clientY) {
    const mouse = new Vector2(clientX, clientY);
    let best = -1, bestDistance = GRAB_PX;
    points.forEach((point, i) => {
      const screen = this.toScreen(point);
      const d = screen ? screen.distanceTo(mouse) : Infinity;
      if (d <= bestDistance) { best = i; bestDistance = d; }
    });
    return best;
  }

  pointerDown(event) {
    if (!this.active || event.button !== 0 || event.target !== this.canvas) return;
    let index = this.nearest(this.points, event.clientX, event.clientY);
    if (index < 0) {
      const midpoints = this.midpoints();
      const m = this.nearest(midpoints.map((mp) => mp.point), event.clientX, event.clientY);
      if (m < 0) return;   // not on a handle: the view navigates as usual
      this.remember();
      index = midpoints[m].index;
      this.points.splice(index, 0, midpoints[m].point);
      this.moveTo(index, event.clientX, event.clientY);
      this.drag = { index, moved: true, remembered: true };
    } else {
      this.drag = { index, moved: false, remembered: false };
    }
    this.selected = index;
    event.stopPropagation();
    event.preventDefault();
    this.notify();
  }

  pointerMove(event) {
    if (!this.drag) return;
    if (!this.drag.remembered) { this.remember(); this.drag.remembered = true; }
    if (this.moveTo(this.drag.index, event.clientX, event.clientY)) {
      this.drag.moved = true;
      this.notify();
    }
  }

  pointerUp(event) {
    if (!this.drag) return;
    if (this.drag.moved) this.moveTo(this.drag.index, event.clientX, event.clientY);
    this.drag = null;
    this.notify();
  }

  // Puts vertex `index` on the surface under the pointer; false where no surface is hit.
  moveTo(index, clientX, clientY) {
    const hit = this.picker.pick(clientX, clientY);
    if (!hit) return false;
    this.points[index].copy(hit.point);
    return true;
  }
}

function sameShape(a, b) {
  return a.length === b.length && a.every((p, i) => p.distanceToSquared(b[i]) < 1e-12);
}
