// The 3D view: the deformed mesh (smooth shaded, updated in place), control point markers,
// the twist axis, camera controls and picking. Knows nothing about the protocol.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { TransformControls } from 'three/addons/controls/TransformControls.js';
import { VertexNormals, vertexRuns } from './normals.js';

export const MARKER_KINDS = ['inner', 'outer', 'master'];
const MARKER_COLORS = { inner: 0xf59e0b, outer: 0x38bdf8, master: 0xe11d48 };
const MARKER_SCALE = { inner: 1, outer: 1, master: 2 };
const HOVER_COLOR = new THREE.Color(0xffffff);
const SELECTED_COLOR = new THREE.Color(0x22c55e);
const BACKGROUND = 0x1e2230;

export class Viewport {
  /** @param {HTMLElement} container the element the canvas fills */
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true });
    this.renderer.setPixelRatio(Math.min(globalThis.devicePixelRatio || 1, 2));
    this.renderer.setClearColor(BACKGROUND);
    this.canvas = this.renderer.domElement;
    this.canvas.setAttribute('aria-label', 'Mesh view: drag control points, orbit with the mouse');
    this.canvas.tabIndex = 0;
    container.appendChild(this.canvas);

    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1000);
    this.scene.add(this.camera);
    this.scene.add(new THREE.HemisphereLight(0xdde6ff, 0x30261c, 1.2));
    const headLight = new THREE.DirectionalLight(0xffffff, 1.6);
    headLight.position.set(0.3, 0.6, 1);
    this.camera.add(headLight);

    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.addEventListener('change', () => this.requestRender());
    this.gizmo = new TransformControls(this.camera, this.canvas);
    this.gizmo.addEventListener('change', () => this.requestRender());
    this.gizmo.addEventListener('dragging-changed', (event) => { this.controls.enabled = !event.value; });
    this.gizmoTarget = new THREE.Object3D();
    this.scene.add(this.gizmoTarget);
    this.gizmo.getHelper().visible = false;
    this.scene.add(this.gizmo.getHelper());

    this.raycaster = new THREE.Raycaster();
    this.mesh = null;
    this.normals = null;
    this.wholeUploadPending = false; // the next render uploads the whole vertex buffers
    this.lastPositionUpdate = null;
    this.markers = {}; // kind -> {mesh: InstancedMesh, ids: number[]}
    this.markerOf = new Map(); // control point id -> {kind, index}
    this.markerVisible = { inner: true, outer: true, master: true };
    this.hovered = null;
    this.selected = null;
    this.axis = this.makeAxis_();
    this.scene.add(this.axis);

    this.needsRender = true;
    this.frameCallbacks = [];
    this.renderTimes = [];
    this.animationFrame = requestAnimationFrame(this.loop_);
    this.resizeObserver = new ResizeObserver(() => this.resize_());
    this.resizeObserver.observe(container);
    this.resize_();
  }

  dispose() {
    cancelAnimationFrame(this.animationFrame);
    this.resizeObserver.disconnect();
    this.gizmo.detach();
    this.gizmo.dispose();
    this.controls.dispose();
    this.scene.traverse((object) => {
      object.geometry?.dispose();
      if (object.material) [object.material].flat().forEach((m) => m.dispose());
    });
    this.renderer.dispose();
    this.canvas.remove();
  }

  requestRender() { this.needsRender = true; }

  /** Calls fn(time) once per displayed frame (before rendering). */
  onFrame(fn) { this.frameCallbacks.push(fn); }

  /** Frames rendered during the last second. */
  renderedPerSecond() {
    const cutoff = performance.now() - 1000;
    while (this.renderTimes.length && this.renderTimes[0] < cutoff) this.renderTimes.shift();
    return this.renderTimes.length;
  }

  loop_ = (time) => {
    this.animationFrame = requestAnimationFrame(this.loop_);
    for (const fn of this.frameCallbacks) fn(time);
    if (!this.needsRender) return;
    this.needsRender = false;
    this.renderer.render(this.scene, this.camera);
    this.renderTimes.push(performance.now());
  };

  resize_() {
    const width = Math.max(1, this.container.clientWidth);
    const height = Math.max(1, this.container.clientHeight);
    this.renderer.setSize(width, height, false);
    this.canvas.style.width = '100%';
    this.canvas.style.height = '100%';
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  // ---- mesh ---------------------------------------------------------------------------------

  /**
   * Shows a mesh. `positions` (3V floats) is used as the vertex buffer itself: whoever updates
   * it in place calls updatePositions() afterwards.
   */
  setMesh({ positions, triangles, bbox }) {
    if (this.mesh) {
      this.scene.remove(this.mesh);
      this.mesh.geometry.dispose();
      this.mesh.material.dispose();
    }
    const geometry = new THREE.BufferGeometry();
    const position = new THREE.BufferAttribute(positions, 3).setUsage(THREE.DynamicDrawUsage);
    const normal = new THREE.BufferAttribute(new Float32Array(positions.length), 3).setUsage(THREE.DynamicDrawUsage);
    geometry.setAttribute('position', position);
    geometry.setAttribute('normal', normal);
    geometry.setIndex(new THREE.BufferAttribute(triangles, 1));
    // Created whole at the first render; from then on, until updatePositions(null), in ranges.
    this.wholeUploadPending = true;
    position.onUpload(() => { this.wholeUploadPending = false; });
    this.normals = new VertexNormals(triangles, positions.length / 3);
    this.normals.computeAll(positions, normal.array);
    const material = new THREE.MeshStandardMaterial({
      color: 0xb9c3d6, roughness: 0.55, metalness: 0.05, side: THREE.DoubleSide,
      polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1,
    });
    this.mesh = new THREE.Mesh(geometry, material);
    this.mesh.frustumCulled = false; // the mesh deforms: its first bounding sphere would go stale
    this.scene.add(this.mesh);
    this.bbox = bbox;
    const size = new THREE.Vector3().fromArray(bbox.max).sub(new THREE.Vector3().fromArray(bbox.min));
    this.diagonal = size.length() || 1;
    this.requestRender();
  }

  /**
   * The vertex buffer changed: all of it (ids null) or the vertices in ids (ascending). Only
   * the changed runs go to the GPU at the next render; the runs of every call since the last
   * render add up (three.js clears them once uploaded), and a whole upload still waiting
   * covers them all.
   */
  updatePositions(ids) {
    if (!this.mesh) return;
    const { position, normal } = this.mesh.geometry.attributes;
    if (ids === null) {
      this.normals.computeAll(position.array, normal.array);
      position.clearUpdateRanges(); // no ranges: the whole buffer
      normal.clearUpdateRanges();
      this.wholeUploadPending = true;
    } else {
      if (ids.length === 0) return;
      const touched = this.normals.updateAround(ids, position.array, normal.array);
      if (!this.wholeUploadPending) {
        addRanges(position, vertexRuns(ids));
        addRanges(normal, vertexRuns(touched));
      }
    }
    // For tests: what goes to the GPU at the next render (no ranges: the whole buffers).
    const ranges = (attribute) => attribute.updateRanges.map(({ start, count }) => ({ start, count }));
    this.lastPositionUpdate = { changed: ids === null ? null : ids.length, position: ranges(position), normal: ranges(normal) };
    position.needsUpdate = true;
    normal.needsUpdate = true;
    this.requestRender();
  }

  setXRay(on) {
    if (!this.mesh) return;
    this.mesh.material.transparent = on;
    this.mesh.material.opacity = on ? 0.45 : 1;
    this.mesh.material.depthWrite = !on;
    this.mesh.material.needsUpdate = true;
    this.requestRender();
  }

  /** Points the camera at the box {min, max} (default: the mesh's rest box) so it fills the view. */
  frame(bbox = this.bbox) {
    if (!bbox) return;
    const min = new THREE.Vector3().fromArray(bbox.min);
    const max = new THREE.Vector3().fromArray(bbox.max);
    const centre = min.clone().add(max).multiplyScalar(0.5);
    const radius = Math.max(1e-6, max.distanceTo(min) / 2);
    const fov = THREE.MathUtils.degToRad(this.camera.fov);
    const fit = Math.min(fov, 2 * Math.atan(Math.tan(fov / 2) * this.camera.aspect));
    const distance = (radius / Math.sin(fit / 2)) * 1.05;
    const direction = new THREE.Vector3(0.35, 0.3, 1).normalize();
    this.camera.position.copy(centre).addScaledVector(direction, distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(centre);
    this.controls.update();
    this.requestRender();
  }

  // ---- control point markers -----------------------------------------------------------------

  /** Rebuilds the markers. points: [{id, kind, position}] */
  setControlPoints(points) {
    for (const { mesh } of Object.values(this.markers)) {
      this.scene.remove(mesh);
      mesh.geometry.dispose();
      mesh.material.dispose();
    }
    this.markers = {};
    this.markerOf.clear();
    this.hovered = null;
    this.selected = null;
    const radius = 0.006 * (this.diagonal ?? 1);
    for (const kind of MARKER_KINDS) {
      const ids = points.filter((p) => p.kind === kind).map((p) => p.id);
      if (ids.length === 0) continue;
      const geometry = new THREE.SphereGeometry(radius * MARKER_SCALE[kind], 12, 8);
      const material = new THREE.MeshBasicMaterial({ depthTest: false, transparent: true, opacity: 0.9 });
      const mesh = new THREE.InstancedMesh(geometry, material, ids.length);
      mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
      mesh.renderOrder = 10;
      mesh.frustumCulled = false;
      mesh.visible = this.markerVisible[kind];
      mesh.userData.kind = kind;
      ids.forEach((id, index) => {
        this.markerOf.set(id, { kind, index });
        mesh.setColorAt(index, new THREE.Color(MARKER_COLORS[kind]));
      });
      this.markers[kind] = { mesh, ids };
      this.scene.add(mesh);
    }
    for (const p of points) this.setMarkerPosition(p.id, p.position);
    this.requestRender();
  }

  setMarkerPosition(id, position) {
    const where = this.markerOf.get(id);
    if (!where) return;
    const { mesh } = this.markers[where.kind];
    _matrix.makeTranslation(position[0], position[1], position[2]);
    mesh.setMatrixAt(where.index, _matrix);
    mesh.instanceMatrix.needsUpdate = true;
    if (this.selected === id && !this.gizmoDragging) this.gizmoTarget.position.fromArray(position);
    this.requestRender();
  }

  markerPosition(id) {
    const where = this.markerOf.get(id);
    if (!where) return null;
    this.markers[where.kind].mesh.getMatrixAt(where.index, _matrix);
    return new THREE.Vector3().setFromMatrixPosition(_matrix);
  }

  setMarkersVisible(kind, visible) {
    this.markerVisible[kind] = visible;
    if (this.markers[kind]) this.markers[kind].mesh.visible = visible;
    if (!visible && this.hovered !== null && this.markerOf.get(this.hovered)?.kind === kind) this.setHovered(null);
    if (!visible && this.selected !== null && this.markerOf.get(this.selected)?.kind === kind) this.setSelected(null);
    this.requestRender();
  }

  setHovered(id) {
    if (id === this.hovered) return;
    const previous = this.hovered;
    this.hovered = id;
    this.recolour_(previous);
    this.recolour_(id);
    this.canvas.style.cursor = id === null ? '' : 'grab';
  }

  /** Selects a control point (it gets the axis gizmo when the gizmo is on), or none. */
  setSelected(id) {
    const previous = this.selected;
    this.selected = id;
    this.recolour_(previous);
    this.recolour_(id);
    this.updateGizmo_();
  }

  setGizmoEnabled(on) {
    this.gizmoEnabled = on;
    this.updateGizmo_();
  }

  get gizmoDragging() { return this.gizmo.dragging; }

  /** True while the pointer is over the gizmo's handles (so a click belongs to the gizmo). */
  get gizmoHot() { return Boolean(this.gizmo.object) && this.gizmo.axis !== null; }

  updateGizmo_() {
    if (this.gizmoEnabled && this.selected !== null) {
      this.gizmoTarget.position.copy(this.markerPosition(this.selected));
      this.gizmo.size = 0.8;
      this.gizmo.attach(this.gizmoTarget);
    } else {
      this.gizmo.detach();
    }
    this.gizmo.getHelper().visible = Boolean(this.gizmo.object);
    this.requestRender();
  }

  recolour_(id) {
    if (id === null || id === undefined) return;
    const where = this.markerOf.get(id);
    if (!where) return;
    const { mesh } = this.markers[where.kind];
    const colour = id === this.hovered ? HOVER_COLOR : id === this.selected ? SELECTED_COLOR : new THREE.Color(MARKER_COLORS[where.kind]);
    mesh.setColorAt(where.index, colour);
    mesh.instanceColor.needsUpdate = true;
    this.requestRender();
  }

  // ---- picking ------------------------------------------------------------------------------

  setPointer_(clientX, clientY) {
    const rect = this.canvas.getBoundingClientRect();
    _pointer.set(((clientX - rect.left) / rect.width) * 2 - 1, -((clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(_pointer, this.camera);
  }

  /** The visible control point under the pointer (nearest the camera), or null. */
  pickControlPoint(clientX, clientY) {
    this.setPointer_(clientX, clientY);
    const targets = Object.values(this.markers).map((m) => m.mesh).filter((m) => m.visible);
    const hits = this.raycaster.intersectObjects(targets, false);
    if (hits.length === 0) return null;
    const hit = hits[0];
    return this.markers[hit.object.userData.kind].ids[hit.instanceId];
  }

  /**
   * A point on the mesh under the pointer: the surface point, or with `inside` the middle of
   * the part the ray passes through first (between where it enters and where it leaves).
   * Returns a THREE.Vector3 or null.
   */
  pickMeshPoint(clientX, clientY, { inside = true } = {}) {
    if (!this.mesh) return null;
    this.setPointer_(clientX, clientY);
    this.mesh.geometry.computeBoundingSphere();
    const hits = this.raycaster.intersectObject(this.mesh, false);
    if (hits.length === 0) return null;
    const entry = hits[0].point;
    if (!inside) return entry.clone();
    const exit = hits.find((h) => h.distance > hits[0].distance + 1e-6 * this.diagonal);
    return exit ? entry.clone().add(exit.point).multiplyScalar(0.5) : entry.clone();
  }

  /** Where the pointer's ray meets the plane through `point` facing the camera. */
  pointOnViewPlane(clientX, clientY, point) {
    this.setPointer_(clientX, clientY);
    const normal = this.camera.getWorldDirection(new THREE.Vector3());
    _plane.setFromNormalAndCoplanarPoint(normal, point);
    return this.raycaster.ray.intersectPlane(_plane, new THREE.Vector3());
  }

  /** Page (CSS pixel) coordinates of a world point. */
  toPage(point) {
    const rect = this.canvas.getBoundingClientRect();
    const p = new THREE.Vector3().copy(point).project(this.camera);
    return { x: rect.left + ((p.x + 1) / 2) * rect.width, y: rect.top + ((1 - p.y) / 2) * rect.height };
  }

  // ---- twist axis ---------------------------------------------------------------------------

  makeAxis_() {
    const group = new THREE.Group();
    const material = (color) => new THREE.MeshBasicMaterial({ color, depthTest: false, transparent: true, opacity: 0.85 });
    group.userData.shaft = new THREE.Mesh(new THREE.CylinderGeometry(1, 1, 1, 12), material(0xfacc15));
    group.userData.start = new THREE.Mesh(new THREE.SphereGeometry(1, 16, 12), material(0x4ade80));
    group.userData.end = new THREE.Mesh(new THREE.ConeGeometry(1, 1, 16), material(0xf87171));
    for (const part of [group.userData.shaft, group.userData.start, group.userData.end]) {
      part.renderOrder = 11;
      group.add(part);
    }
    group.visible = false;
    return group;
  }

  /** Draws the twist axis from -> to ([x,y,z] or null to hide; either end may be missing). */
  setAxis(from, to) {
    const { shaft, start, end } = this.axis.userData;
    const r = 0.004 * (this.diagonal ?? 1);
    this.axis.visible = Boolean(from || to);
    start.visible = Boolean(from);
    end.visible = Boolean(to);
    shaft.visible = Boolean(from && to);
    if (from) start.position.fromArray(from);
    start.scale.setScalar(2.5 * r);
    if (from && to) {
      const a = new THREE.Vector3().fromArray(from);
      const b = new THREE.Vector3().fromArray(to);
      const direction = b.clone().sub(a);
      const length = direction.length();
      if (length > 0) {
        direction.divideScalar(length);
        shaft.position.copy(a).add(b).multiplyScalar(0.5);
        shaft.quaternion.setFromUnitVectors(_up, direction);
        shaft.scale.set(r, length, r);
        end.quaternion.setFromUnitVectors(_up, direction);
      }
    }
    if (to) end.position.fromArray(to);
    end.scale.set(3 * r, 8 * r, 3 * r);
    this.requestRender();
  }

  // ---- for tests ----------------------------------------------------------------------------

  /**
   * Renders the mesh alone now (no markers, axis or gizmo) and reads the drawing buffer back.
   * @returns {{width, height, pixels: Uint8Array}} RGBA rows, bottom row first (gl.readPixels)
   */
  readMeshPixels() {
    const markersShown = Object.values(this.markers).map((m) => m.mesh.visible);
    const axisShown = this.axis.visible;
    Object.values(this.markers).forEach((m) => { m.mesh.visible = false; });
    this.axis.visible = false;
    this.gizmo.getHelper().visible = false;
    this.renderer.render(this.scene, this.camera);
    const gl = this.renderer.getContext();
    const width = gl.drawingBufferWidth;
    const height = gl.drawingBufferHeight;
    const pixels = new Uint8Array(4 * width * height);
    gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    Object.values(this.markers).forEach((m, k) => { m.mesh.visible = markersShown[k]; });
    this.axis.visible = axisShown;
    this.gizmo.getHelper().visible = Boolean(this.gizmo.object);
    this.requestRender();
    return { width, height, pixels };
  }

  /**
   * Renders now and counts the canvas pixels that are not background.
   * @returns {{width, height, meshPixels, fraction, distinctColours}}
   */
  pixelStats() {
    const { width, height, pixels } = this.readMeshPixels();
    const [br, bg8, bb] = [(BACKGROUND >> 16) & 255, (BACKGROUND >> 8) & 255, BACKGROUND & 255];
    let meshPixels = 0;
    const colours = new Set();
    for (let i = 0; i < pixels.length; i += 4) {
      const d = Math.abs(pixels[i] - br) + Math.abs(pixels[i + 1] - bg8) + Math.abs(pixels[i + 2] - bb);
      if (d > 24) {
        meshPixels++;
        colours.add(((pixels[i] >> 3) << 10) | ((pixels[i + 1] >> 3) << 5) | (pixels[i + 2] >> 3));
      }
    }
    return { width, height, meshPixels, fraction: meshPixels / (width * height), distinctColours: colours.size };
  }
}

function addRanges(attribute, runs) {
  for (let k = 0; k < runs.length; k += 2) attribute.addUpdateRange(3 * runs[k], 3 * (runs[k + 1] - runs[k] + 1));
}

const _matrix = new THREE.Matrix4();
const _pointer = new THREE.Vector2();
const _plane = new THREE.Plane();
const _up = new THREE.Vector3(0, 1, 0);
