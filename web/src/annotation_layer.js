// Draws annotations on the surface, coloured by disease family, and finds the one under the mouse.
// Coarse tiles can lie a little in front of the fine surface an annotation was drawn on; every
// annotation vertex is therefore pulled toward the camera by the relative depth error the current
// screen-space error allows, so it stays visible at every level of detail without showing through walls.
import {
  BufferGeometry, DoubleSide, Float32BufferAttribute, Group, Mesh, MeshBasicMaterial, Points, PointsMaterial, Vector2, Vector3,
} from 'three';
import { LineMaterial } from 'three/examples/jsm/lines/LineMaterial.js';
import { LineSegments2 } from 'three/examples/jsm/lines/LineSegments2.js';
import { LineSegmentsGeometry } from 'three/examples/jsm/lines/LineSegmentsGeometry.js';
import { triangulateRing } from './annotation_geometry.js';

// One colour per ICOMOS-ISCS family, chosen to stand out against stone and pigment.
const FAMILY_PALETTE = ['#ff2d55', '#ffb000', '#00c8ff', '#c060ff', '#30e060', '#ff7a00', '#00e0b0', '#f0f000'];
export const UNKNOWN_COLOUR = '#a0a0a0';
export const SELECTED_COLOUR = '#ffffff';
export const DRAFT_COLOUR = '#ffff00';
export const MEASURE_COLOUR = '#00ffff';
export const HANDLE_COLOUR = '#ff8c00';

const pull = { value: 0.98 };

function pullTowardCamera(material) {
  material.onBeforeCompile = (shader) => {
    shader.uniforms.tesseraPull = pull;
    shader.vertexShader = `uniform float tesseraPull;\n${shader.vertexShader}`
      .replace('#include <project_vertex>', '#include <project_vertex>\nmvPosition.xyz *= tesseraPull;\ngl_Position = projectionMatrix * mvPosition;')
      .replace('vec4 end = modelViewMatrix * vec4( instanceEnd, 1.0 );',
        'vec4 end = modelViewMatrix * vec4( instanceEnd, 1.0 );\nstart.xyz *= tesseraPull;\nend.xyz *= tesseraPull;');
  };
  material.customProgramCacheKey = () => 'tessera-pull';
  return material;
}

function segmentPositions(points, closed) {
  const out = [];
  const n = points.length;
  for (let i = 0; i + 1 < n || (closed && n > 2 && i < n); i++) {
    const a = points[i], b = points[(i + 1) % n];
    out.push(a.x, a.y, a.z, b.x, b.y, b.z);
  }
  return out;
}

export class AnnotationLayer {
  constructor(scene, camera, renderer) {
    this.camera = camera;
    this.renderer = renderer;
    this.group = new Group();
    this.group.name = 'annotations';
    scene.add(this.group);
    this.entries = [];           // { id, annotation, kind, points, family, object }
    this.selectedId = null;
    this.familyColours = new Map();
    this.colourOverride = null;  // Map id → colour (the campaign comparison), or null: by family
    this.lineMaterials = new Set();
    this.draft = null;
    this.measure = null;
    this.handles = null;
    this.hiddenId = null;        // the annotation whose vertices are being edited (drawn as handles instead)
  }

  setFamilies(families) {
    families.forEach((family, i) => this.familyColours.set(family, FAMILY_PALETTE[i % FAMILY_PALETTE.length]));
  }

  colourOf(family) { return this.familyColours.get(family) || UNKNOWN_COLOUR; }

  // entries: { id, annotation, kind, points, family }
  setAnnotations(entries) {
    for (const entry of this.entries) this.dispose(entry.object);
    this.entries = entries;
    for (const entry of entries) this.build(entry);
  }

  setColourOverride(colours) {
    this.colourOverride = colours;
    this.setSelected(this.selectedId);
  }

  setSelected(id) {
    this.selectedId = id;
    for (const entry of this.entries) {
      this.dispose(entry.object);
      this.build(entry);
    }
  }

  build(entry) {
    if (entry.id === this.hiddenId) { entry.object = null; return; }
    const selected = entry.id === this.selectedId;
    const colour = selected ? SELECTED_COLOUR : this.colourOverride?.get(entry.id) ?? (this.colourOverride ? UNKNOWN_COLOUR : this.colourOf(entry.family));
    entry.object = this.shape(entry.kind, entry.points, colour, selected ? 5 : 3, selected ? 0.5 : 0.35);
    entry.object.userData.annotationId = entry.id;
    this.group.add(entry.object);
  }

  // The drawing in progress (yellow) and the measuring polyline (cyan).
  setDraft(kind, points) { this.draft = this.replace(this.draft, kind && points.length ? this.shape(kind, points, DRAFT_COLOUR, 3, 0.3) : null); }

  // Vertex editing: the shape being edited in the draft colour, its vertices as handles (the chosen
  // one white) and its edges' midpoints as smaller handles; the saved shape is hidden meanwhile.
  setEditing(id, kind, points, selected, midpoints) {
    if (this.hiddenId !== id) {
      this.hiddenId = id;
      this.setSelected(this.selectedId);
    }
    let handles = null;
    if (kind) {
      handles = this.shape(kind, points, DRAFT_COLOUR, 3, 0.3);
      const handle = (list, colour, size) => {
        const geometry = new BufferGeometry();
        geometry.setAttribute('position', new Float32BufferAttribute(list.flatMap((p) => [p.x, p.y, p.z]), 3));
        const object = new Points(geometry, pullTowardCamera(new PointsMaterial({ color: colour, size, sizeAttenuation: false })));
        object.renderOrder = 13;
        handles.add(object);
      };
      handle(points, HANDLE_COLOUR, 11);
      if (midpoints.length) handle(midpoints, HANDLE_COLOUR, 6);
      if (selected >= 0 && points[selected]) handle([points[selected]], SELECTED_COLOUR, 13);
    }
    this.handles = this.replace(this.handles, handles);
  }

  setMeasure(points) { this.measure = this.replace(this.measure, points.length ? this.shape('line', points, MEASURE_COLOUR, 3, 0) : null); }

  replace(previous, next) {
    if (previous) this.dispose(previous);
    if (next) this.group.add(next);
    return next;
  }

  shape(kind, points, colour, lineWidth, fillOpacity) {
    const object = new Group();
    object.renderOrder = 10;
    const positions = points.flatMap((p) => [p.x, p.y, p.z]);
    if (kind === 'polygon' && points.length >= 3 && fillOpacity > 0) {
      const geometry = new BufferGeometry();
      geometry.setAttribute('position', new Float32BufferAttribute(positions, 3));
      geometry.setIndex(triangulateRing(points));
      const fill = new Mesh(geometry, pullTowardCamera(new MeshBasicMaterial({
        color: colour, transparent: true, opacity: fillOpacity, depthWrite: false, side: DoubleSide,
      })));
      fill.renderOrder = 10;
      object.add(fill);
    }
    if (kind !== 'point' && points.length >= 2) {
      const geometry = new LineSegmentsGeometry().setPositions(segmentPositions(points, kind === 'polygon'));
      const material = pullTowardCamera(new LineMaterial({ color: colour, linewidth: lineWidth }));
      material.resolution.copy(this.renderer.getSize(new Vector2()));
      this.lineMaterials.add(material);
      const line = new LineSegments2(geometry, material);
      line.renderOrder = 11;
      object.add(line);
    }
    const vertexGeometry = new BufferGeometry();
    vertexGeometry.setAttribute('position', new Float32BufferAttribute(positions, 3));
    const vertices = new Points(vertexGeometry, pullTowardCamera(new PointsMaterial({
      color: colour, size: kind === 'point' ? 12 : 7, sizeAttenuation: false,
    })));
    vertices.renderOrder = 12;
    object.add(vertices);
    return object;
  }

  dispose(object) {
    if (!object) return;
    object.removeFromParent();
    object.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      if (o.material) {
        this.lineMaterials.delete(o.material);
        o.material.dispose();
      }
    });
  }

  // Per frame: the pull follows the screen-space error target, the fat lines the canvas size.
  update(errorTarget) {
    const height = this.renderer.domElement.clientHeight || 1;
    const relativeError = (errorTarget * 2 * Math.tan((this.camera.fov * Math.PI) / 360)) / height;
    pull.value = 1 - Math.min(Math.max(2 * relativeError, 0.002), 0.05);
    const size = this.renderer.getSize(new Vector2());
    for (const material of this.lineMaterials) material.resolution.copy(size);
  }

  // The annotation drawn under a client pixel, in screen space (points before lines before areas).
  hitTest(clientX, clientY, canvas) {
    const rect = canvas.getBoundingClientRect();
    const mouse = new Vector2(clientX - rect.left, clientY - rect.top);
    const toScreen = (p) => {
      const v = new Vector3().copy(p).project(this.camera);
      return v.z > 1 || v.z < -1 ? null : new Vector2((v.x + 1) * rect.width / 2, (1 - v.y) * rect.height / 2);
    };
    let best = null, bestScore = Infinity;
    for (const entry of this.entries) {
      const screen = entry.points.map(toScreen);
      if (screen.some((p) => p === null)) continue;
      let score = Infinity;
      if (entry.kind === 'point') score = screen[0].distanceTo(mouse) <= 9 ? 0 : Infinity;
      else {
        const closed = entry.kind === 'polygon';
        for (let i = 0; i + 1 < screen.length || (closed && i < screen.length); i++) {
          if (distanceToSegment(mouse, screen[i], screen[(i + 1) % screen.length]) <= 6) score = 1;
        }
        if (closed && score > 1 && insidePolygon(mouse, screen)) score = 2 + polygonArea(screen) * 1e-9;
      }
      if (score < bestScore) { best = entry; bestScore = score; }
    }
    return best;
  }
}

function distanceToSegment(p, a, b) {
  const ab = new Vector2().subVectors(b, a);
  const t = ab.lengthSq() ? Math.max(0, Math.min(1, new Vector2().subVectors(p, a).dot(ab) / ab.lengthSq())) : 0;
  return p.distanceTo(a.clone().addScaledVector(ab, t));
}

function insidePolygon(p, ring) {
  let inside = false;
  for (let i = 0, j = ring.length - 1; i < ring.length; j = i++) {
    const a = ring[i], b = ring[j];
    if ((a.y > p.y) !== (b.y > p.y) && p.x < ((b.x - a.x) * (p.y - a.y)) / (b.y - a.y) + a.x) inside = !inside;
  }
  return inside;
}

function polygonArea(ring) {
  let area = 0;
  for (let i = 0, j = ring.length - 1; i < ring.length; j = i++) area += (ring[j].x + ring[i].x) * (ring[j].y - ring[i].y);
  return Math.abs(area / 2);
}
