// Annotation geometry in the tileset's local metric frame: W3C selectors ⇄ vertex lists, and the
// client-side measures (lengths along picked vertices) the viewer shows before the server measures.
import { ShapeUtils, Vector2, Vector3 } from 'three';

const number = (v) => Number(v.toFixed(4)).toString();   // 0.1 mm: far below any surface's accuracy

// kind: 'point' | 'line' | 'polygon'; points: Vector3[] (a polygon's ring without the closing vertex).
export function selectorFromPoints(kind, points) {
  if (kind === 'point') {
    const [p] = points;
    return { type: 'PointSelector', x: Number(number(p.x)), y: Number(number(p.y)), z: Number(number(p.z)) };
  }
  const ring = kind === 'polygon' ? [...points, points[0]] : points;
  const coordinates = ring.map((p) => `${number(p.x)} ${number(p.y)} ${number(p.z)}`).join(', ');
  return { type: 'WktSelector', value: kind === 'polygon' ? `POLYGON Z ((${coordinates}))` : `LINESTRING Z (${coordinates})` };
}

// Returns { kind, points } of an annotation's target, or null for a selector this viewer cannot draw.
export function pointsFromSelector(selector) {
  if (!selector) return null;
  if (selector.type === 'PointSelector') return { kind: 'point', points: [new Vector3(selector.x, selector.y, selector.z)] };
  if (selector.type !== 'WktSelector' || typeof selector.value !== 'string') return null;
  const match = selector.value.trim().match(/^(POLYGON|LINESTRING)\s*Z\s*\(+([^()]*)\)/i);
  if (!match) return null;
  const points = match[2].split(',').map((xyz) => new Vector3(...xyz.trim().split(/\s+/).map(Number)));
  if (points.some((p) => !Number.isFinite(p.x + p.y + p.z))) return null;
  const polygon = match[1].toUpperCase() === 'POLYGON';
  if (polygon && points.length > 1 && points[0].equals(points[points.length - 1])) points.pop();
  return { kind: polygon ? 'polygon' : 'line', points };
}

export function polylineLength(points, closed = false) {
  let length = 0;
  for (let i = 1; i < points.length; i++) length += points[i].distanceTo(points[i - 1]);
  if (closed && points.length > 2) length += points[0].distanceTo(points[points.length - 1]);
  return length;
}

export function centroid(points) {
  const c = new Vector3();
  for (const p of points) c.add(p);
  return c.multiplyScalar(1 / Math.max(points.length, 1));
}

// Newell's normal of a (possibly non-planar) ring; zero for fewer than three points.
export function ringNormal(points) {
  const n = new Vector3();
  for (let i = 0; i < points.length; i++) {
    const a = points[i], b = points[(i + 1) % points.length];
    n.x += (a.y - b.y) * (a.z + b.z);
    n.y += (a.z - b.z) * (a.x + b.x);
    n.z += (a.x - b.x) * (a.y + b.y);
  }
  return n.lengthSq() > 0 ? n.normalize() : n;
}

// Triangle indices of a ring, triangulated in the plane of its Newell normal.
export function triangulateRing(points) {
  if (points.length < 3) return [];
  const n = ringNormal(points);
  if (n.lengthSq() === 0) return [];
  const u = new Vector3().crossVectors(Math.abs(n.z) < 0.9 ? new Vector3(0, 0, 1) : new Vector3(1, 0, 0), n).normalize();
  const v = new Vector3().crossVectors(n, u);
  const flat = points.map((p) => new Vector2(p.dot(u), p.dot(v)));
  return ShapeUtils.triangulateShape(flat, []).flat();
}

export function formatMetres(metres) {
  if (!Number.isFinite(metres)) return '–';
  if (metres < 1) return `${(metres * 100).toFixed(1)} cm`;
  return `${metres.toFixed(metres < 10 ? 3 : 2)} m`;
}

export function formatSquareMetres(area) {
  if (!Number.isFinite(area)) return '–';
  if (area < 0.01) return `${(area * 1e4).toFixed(1)} cm²`;
  return `${area.toFixed(area < 10 ? 4 : 2)} m²`;
}
