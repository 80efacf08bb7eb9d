// Orbit around the site, or walk through it in first person. The scene is z-up (3D Tiles' frame).
import { Raycaster, Vector3 } from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';

const UP = new Vector3(0, 0, 1);
const EYE_HEIGHT = 1.6;       // metres above the floor while walking (less on small objects)
const FLOOR_SEARCH = 2.5;     // floor further below than this: keep flying at the same height
const LOOK_SPEED = 0.0025;    // radians per pixel of mouse motion

const MOVE_KEYS = {
  KeyW: 'forward', ArrowUp: 'forward', KeyS: 'back', ArrowDown: 'back',
  KeyA: 'left', ArrowLeft: 'left', KeyD: 'right', ArrowRight: 'right', KeyE: 'up', KeyQ: 'down',
};

export class Navigation {
  constructor(camera, canvas, surface) {
    this.camera = camera;
    this.canvas = canvas;
    this.surface = surface;   // Object3D to walk on (the tiles group)
    this.mode = 'orbit';
    this.home = null;
    this.bounds = null;     // root bounding box in the local frame
    this.walkSpeed = 1.4;     // m/s, rescaled to the site by setHome
    this.eyeHeight = EYE_HEIGHT;
    this.onModeChange = () => {};
    this.capturePointer = true;   // false while a drawing tool wants the clicks
    this.flight = null;

    camera.up.copy(UP);
    this.orbit = new OrbitControls(camera, canvas);
    this.orbit.enableDamping = true;

    this.yaw = 0;
    this.pitch = 0;
    this.held = new Set();
    this.dragging = false;
    this.raycaster = new Raycaster();
    this.raycaster.firstHitOnly = true;

    this.listen();
  }

  listen() {
    addEventListener('keydown', (event) => {
      if (event.target instanceof HTMLInputElement || event.target instanceof HTMLSelectElement
        || event.target instanceof HTMLTextAreaElement) return;
      if (event.code === 'KeyF') this.setMode(this.mode === 'orbit' ? 'walk' : 'orbit');
      else if (event.code === 'KeyH') this.goHome();
      else if (this.mode === 'walk' && MOVE_KEYS[event.code]) {
        this.held.add(MOVE_KEYS[event.code]);
        event.preventDefault();
      }
      if (event.shiftKey) this.held.add('fast');
    });
    addEventListener('keyup', (event) => {
      if (MOVE_KEYS[event.code]) this.held.delete(MOVE_KEYS[event.code]);
      if (!event.shiftKey) this.held.delete('fast');
    });
    addEventListener('blur', () => this.held.clear());

    // Mouse look: pointer lock where the browser grants it, dragging otherwise.
    this.canvas.addEventListener('pointerdown', () => {
      if (this.mode !== 'walk') return;
      this.dragging = true;
      if (this.capturePointer && document.pointerLockElement !== this.canvas && this.canvas.requestPointerLock) {
        Promise.resolve(this.canvas.requestPointerLock()).catch(() => {});
      }
    });
    addEventListener('pointerup', () => { this.dragging = false; });
    addEventListener('pointermove', (event) => {
      if (this.mode !== 'walk') return;
      if (!this.dragging && document.pointerLockElement !== this.canvas) return;
      this.look(event.movementX, event.movementY);
    });
  }

  // Home view: the whole root bounding box seen obliquely from the south-west, just fitting the view.
  setHome(box) {
    this.bounds = box.clone();
    const center = box.getCenter(new Vector3());
    const radius = Math.max(box.getSize(new Vector3()).length() / 2, 1e-3);
    const forward = new Vector3(0.5, 1, -0.6).normalize();
    const right = new Vector3().crossVectors(forward, UP).normalize();
    const up = new Vector3().crossVectors(right, forward);
    const tanV = Math.tan((this.camera.fov * Math.PI) / 360);
    const tanH = tanV * this.camera.aspect;
    let distance = 0;
    for (let i = 0; i < 8; i++) {
      const offset = new Vector3(i & 1 ? box.max.x : box.min.x, i & 2 ? box.max.y : box.min.y, i & 4 ? box.max.z : box.min.z).sub(center);
      const depth = -offset.dot(forward);   // how much nearer the camera the corner is than the centre
      distance = Math.max(distance, depth + Math.abs(offset.dot(right)) / tanH, depth + Math.abs(offset.dot(up)) / tanV);
    }
    distance *= 1.1;
    this.home = { target: center, position: center.clone().addScaledVector(forward, -distance) };
    this.walkSpeed = Math.min(Math.max(radius / 8, 0.05), 50);
    this.eyeHeight = Math.min(EYE_HEIGHT, radius / 4);
    this.camera.near = Math.max(radius * 1e-4, 0.01);
    this.camera.far = distance + radius * 4;
    this.camera.updateProjectionMatrix();
    this.orbit.maxDistance = distance * 4;
    this.goHome();
  }

  goHome() {
    if (!this.home) return;
    this.flight = null;
    this.setMode('orbit');
    this.camera.position.copy(this.home.position);
    this.orbit.target.copy(this.home.target);
    this.orbit.update();
  }

  setMode(mode) {
    if (mode === this.mode) return;
    const forward = this.camera.getWorldDirection(new Vector3());
    if (mode === 'walk') {
      this.yaw = Math.atan2(forward.y, forward.x);
      this.pitch = Math.asin(Math.max(-1, Math.min(1, forward.z)));
      this.orbit.enabled = false;
      // From outside the site, step in at its centre, onto the floor if there is one (a cave's).
      if (this.bounds && !this.bounds.containsPoint(this.camera.position)) {
        this.bounds.getCenter(this.camera.position);
        this.pitch = 0;
        this.followFloor(this.camera.position.z - this.bounds.min.z);
      }
    } else {
      if (document.pointerLockElement) document.exitPointerLock();
      const reach = this.home ? this.home.position.distanceTo(this.home.target) / 4 : 5;
      this.orbit.target.copy(this.camera.position).addScaledVector(forward, reach);
      this.orbit.enabled = true;
      this.orbit.update();
    }
    this.held.clear();
    this.mode = mode;
    this.onModeChange(mode);
  }

  look(dx, dy) {
    this.yaw -= dx * LOOK_SPEED;
    this.pitch = Math.max(-1.5, Math.min(1.5, this.pitch - dy * LOOK_SPEED));
  }

  // Flies in orbit mode to look at `target` from `position` (smoothly, over `seconds`).
  flyTo(target, position, seconds = 0.8) {
    this.setMode('orbit');
    this.flight = {
      fromTarget: this.orbit.target.clone(), fromPosition: this.camera.position.clone(),
      target: target.clone(), position: position.clone(), elapsed: 0, seconds,
    };
  }

  // Advances by dt seconds; returns true while the view is changing.
  update(dt) {
    if (this.flight) {
      const f = this.flight;
      f.elapsed += dt;
      const t = Math.min(f.elapsed / f.seconds, 1);
      const eased = t * t * (3 - 2 * t);
      this.orbit.target.lerpVectors(f.fromTarget, f.target, eased);
      this.camera.position.lerpVectors(f.fromPosition, f.position, eased);
      if (t >= 1) this.flight = null;
    }
    if (this.mode === 'orbit') return this.orbit.update();

    const forward = new Vector3(Math.cos(this.yaw), Math.sin(this.yaw), 0);
    const right = new Vector3(Math.sin(this.yaw), -Math.cos(this.yaw), 0);
    const step = new Vector3();
    const h = this.held;
    if (h.has('forward')) step.add(forward);
    if (h.has('back')) step.sub(forward);
    if (h.has('right')) step.add(right);
    if (h.has('left')) step.sub(right);
    if (h.has('up')) step.z += 1;
    if (h.has('down')) step.z -= 1;
    const moving = step.lengthSq() > 0;
    if (moving) {
      const speed = this.walkSpeed * (h.has('fast') ? 4 : 1);
      this.camera.position.addScaledVector(step.normalize(), speed * dt);
      if (!h.has('up') && !h.has('down')) this.followFloor();
    }
    const look = new Vector3(
      Math.cos(this.pitch) * Math.cos(this.yaw), Math.cos(this.pitch) * Math.sin(this.yaw), Math.sin(this.pitch));
    this.camera.lookAt(look.add(this.camera.position));
    return moving;
  }

  // Keeps eye height above the floor when there is one close below.
  followFloor(search = this.eyeHeight + FLOOR_SEARCH) {
    this.raycaster.set(this.camera.position, new Vector3(0, 0, -1));
    this.raycaster.far = search;
    const [hit] = this.raycaster.intersectObject(this.surface, true);
    if (hit) this.camera.position.z = hit.point.z + this.eyeHeight;
  }
}
