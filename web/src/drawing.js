// The drawing and measuring tools: clicks on the canvas (not drags, which navigate) place vertices
// on the picked surface; undo, cancel and finish end or correct the drawing.
import { polylineLength } from './annotation_geometry.js';

const CLICK_SLOP_PX = 4;
const MIN_VERTICES = { point: 1, line: 2, polygon: 3, measure: 2 };

export class DrawingTool {
  // onChange({ tool, points }) after every change; onFinish({ kind, points }) for a finished drawing.
  constructor(canvas, picker, { onChange, onFinish, onClick }) {
    this.canvas = canvas;
    this.picker = picker;
    this.onChange = onChange;
    this.onFinish = onFinish;
    this.onClick = onClick;     // a click while no tool is active (selection)
    this.tool = null;           // 'point' | 'line' | 'polygon' | 'measure' | null
    this.points = [];
    this.enabled = true;

    let down = null;
    canvas.addEventListener('pointerdown', (event) => { down = { x: event.clientX, y: event.clientY }; });
    canvas.addEventListener('pointerup', (event) => {
      if (!down || event.button !== 0) return;
      const moved = Math.hypot(event.clientX - down.x, event.clientY - down.y);
      down = null;
      if (moved > CLICK_SLOP_PX) return;
      if (this.tool) this.place(event.clientX, event.clientY);
      else this.onClick(event.clientX, event.clientY);
    });
    canvas.addEventListener('dblclick', (event) => {
      if (this.tool && this.tool !== 'point') { event.preventDefault(); this.finish(); }
    });
    addEventListener('keydown', (event) => {
      if (!this.tool || event.target instanceof HTMLInputElement || event.target instanceof HTMLTextAreaElement
        || event.target instanceof HTMLSelectElement) return;
      if (event.code === 'Escape') this.cancel();
      else if (event.code === 'Backspace') { event.preventDefault(); this.undo(); }
      else if (event.code === 'Enter') this.finish();
    });
  }

  start(tool) {
    this.tool = tool;
    this.points = [];
    this.changed();
  }

  place(clientX, clientY) {
    const hit = this.picker.pick(clientX, clientY);
    if (!hit) return false;
    this.points.push(hit.point);
    this.changed();
    if (this.tool === 'point') this.finish();
    return true;
  }

  undo() {
    this.points.pop();
    this.changed();
  }

  cancel() {
    this.tool = null;
    this.points = [];
    this.changed();
  }

  canFinish() { return this.tool !== null && this.points.length >= MIN_VERTICES[this.tool]; }

  finish() {
    if (!this.canFinish()) return false;
    const drawing = { kind: this.tool, points: this.points };
    if (this.tool === 'measure') {
      // The measurement stays on screen; the next click starts a new one.
      this.points = [];
      this.tool = 'measure';
      this.onFinish(drawing);
      return true;
    }
    this.tool = null;
    this.points = [];
    this.finishing = true;   // the change below ends a drawing rather than cancelling it
    this.changed();
    this.finishing = false;
    this.onFinish(drawing);
    return true;
  }

  changed() { this.onChange({ tool: this.tool, points: this.points }); }
}

// Distances of a measuring polyline: the last segment, the whole polyline, and first to last.
export function measureSummary(points) {
  if (points.length < 2) return null;
  return {
    segment: points[points.length - 1].distanceTo(points[points.length - 2]),
    along: polylineLength(points),
    straight: points[points.length - 1].distanceTo(points[0]),
    vertices: points.length,
  };
}
