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
const MESH_COLOR = 0xb9c3d6;
const DIMMED_COLOR = new THREE.Color(0x8a8f99);
const FRONT = new THREE.Vector3(0, 0.25, 1); // the first view: from +Z, a little from above
const UP = new THREE.Vector3(0, 1, 0);
const BACK_UP = new THREE.Vector3(0, 0, -1); // "up" on screen for the top and bottom views

/** Heat map colour of a weight in [0, 1]: blue, cyan, green, yellow, red. */
export function heatColour(weight, target = new THREE.Color()) {
  const t = Math.min(1, Math.max(0, weight));
  return target.setHSL((2 / 3) * (1 - t), 0.9, 0.5);
}

/** A marker's radius for `count` control points in a mesh of box diagonal `diagonal`. */
export function markerRadius(count, diagonal) {
  return diagonal * Math.min(0.007, Math.max(0.0028, 0.03 / Math.cbrt(Math.max(1, count))));
}

/** The opacity of markers behind the surface: fainter as they get many, so the mesh shows. */
export function hiddenMarkerOpacity(count) {
  return Math.min(0.3, Math.max(0.12, 0.3 * (200 / Math.max(1, count)) ** 0.3));
}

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
    this.perspectiveCamera = new THREE.PerspectiveCamera(40, 1, 0.01, 1000);
    this.orthographicCamera = new THREE.OrthographicCamera(-1, 1, 1, -1, 0.01, 1000);
    this.camera = this.perspectiveCamera;
    this.scene.add(this.perspectiveCamera);
    this.scene.add(this.orthographicCamera);
    this.scene.add(new THREE.HemisphereLight(0xdde6ff, 0x30261c, 1.2));
    const headLight = new THREE.DirectionalLight(0xffffff, 1.6);
    headLight.position.set(0.3, 0.6, 1);
    this.perspectiveCamera.add(headLight);
    const orthoLight = headLight.clone();
    this.orthographicCamera.add(orthoLight);

    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.zoomToCursor = true; // the wheel zooms towards the point under the cursor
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
    this.selected = null; // the selection's primary point (the last one clicked), or null
    this.selection = new Set(); // every selected control point id
    this.markersDimmed = false; // drawn grey: the poses do not explain the surface (a twist)
    this.axis = this.makeAxis_();
    this.scene.add(this.axis);
    this.influenceSphere = new THREE.LineSegments(
      new THREE.WireframeGeometry(new THREE.SphereGeometry(1, 24, 12)),
      new THREE.LineBasicMaterial({ color: 0xfacc15, transparent: true, opacity: 0.35, depthTest: false }));
    this.influenceSphere.visible = false;
    this.influenceSphere.renderOrder = 9;
    this.scene.add(this.influenceSphere);
    this.frameTriads = new THREE.LineSegments(new THREE.BufferGeometry(),
      new THREE.LineBasicMaterial({ vertexColors: true, depthTest: false, transparent: true }));
    this.frameTriads.renderOrder = 12;
    this.frameTriads.frustumCulled = false;
    this.scene.add(this.frameTriads);

    this.needsRender = true;
    this.frameCallbacks = [];
    this.renderTimes = [];
    this.afterRender = []; // afterNextRender callbacks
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

  /** Calls fn() once, right after the next frame is rendered (and asks for one). */
  afterNextRender(fn) {
    this.afterRender.push(fn);
    this.requestRender();
  }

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
    if (this.selectionMoved_) {
      this.selectionMoved_ = false;
      if (!this.gizmoDragging) this.placeGizmo_();
      this.updateTriads_();
    }
    if (!this.needsRender) return;
    this.needsRender = false;
    this.renderer.render(this.scene, this.camera);
    this.renderTimes.push(performance.now());
    for (const fn of this.afterRender.splice(0)) fn();
  };

  resize_() {
    const width = Math.max(1, this.container.clientWidth);
    const height = Math.max(1, this.container.clientHeight);
    this.renderer.setSize(width, height, false);
    this.canvas.style.width = '100%';
    this.canvas.style.height = '100%';
    this.perspectiveCamera.aspect = width / height;
    this.perspectiveCamera.updateProjectionMatrix();
    this.fitOrthographic_();
    this.requestRender();
  }

  // ---- camera -------------------------------------------------------------------------------

  get orthographic() { return this.camera === this.orthographicCamera; }

  /** Switches between the perspective and an orthographic camera showing the same view. */
  setOrthographic(on) {
    if (on === this.orthographic) return;
    const from = this.camera;
    const to = on ? this.orthographicCamera : this.perspectiveCamera;
    to.position.copy(from.position);
    to.quaternion.copy(from.quaternion);
    to.near = from.near;
    to.far = from.far;
    if (on) {
      to.zoom = 1;
      this.orthoHeight_ = 2 * from.position.distanceTo(this.controls.target) * Math.tan(THREE.MathUtils.degToRad(from.fov) / 2) / from.zoom;
    } else {
      // The distance at which the perspective view shows what the orthographic one showed.
      const height = this.orthoHeight_ / from.zoom;
      const distance = height / (2 * Math.tan(THREE.MathUtils.degToRad(to.fov) / 2));
      const direction = from.position.clone().sub(this.controls.target).normalize();
      to.position.copy(this.controls.target).addScaledVector(direction, distance);
    }
    this.camera = to;
    this.fitOrthographic_();
    to.updateProjectionMatrix();
    this.controls.object = to;
    this.gizmo.camera = to;
    this.controls.update();
    this.requestRender();
  }

  fitOrthographic_() {
    const camera = this.orthographicCamera;
    const height = this.orthoHeight_ ?? 2;
    const aspect = this.perspectiveCamera.aspect;
    camera.left = (-height * aspect) / 2;
    camera.right = (height * aspect) / 2;
    camera.top = height / 2;
    camera.bottom = -height / 2;
    camera.updateProjectionMatrix();
  }

  /**
   * Points the camera at `box` ({min, max}; default: the current shape's box, else the rest
   * box) from `direction` (default: the current one; the first time, the front: +Z, a little
   * from above) so the box fills the view.
   */
  frame(box = this.currentBox() ?? this.bbox, direction = null) {
    if (!box) return;
    const min = new THREE.Vector3().fromArray(box.min);
    const max = new THREE.Vector3().fromArray(box.max);
    const centre = min.clone().add(max).multiplyScalar(0.5);
    const radius = Math.max(1e-6 * (this.diagonal ?? 1), max.distanceTo(min) / 2);
    const camera = this.perspectiveCamera;
    const fov = THREE.MathUtils.degToRad(camera.fov);
    const fit = Math.min(fov, 2 * Math.atan(Math.tan(fov / 2) * camera.aspect));
    const distance = (radius / Math.sin(fit / 2)) * 1.05;
    const look = direction ? new THREE.Vector3().fromArray(direction)
      : this.framedOnce_ ? this.camera.position.clone().sub(this.controls.target) : FRONT.clone();
    this.framedOnce_ = true;
    look.normalize();
    const far = Math.max(distance, this.diagonal ?? distance);
    for (const c of [this.perspectiveCamera, this.orthographicCamera]) {
      c.position.copy(centre).addScaledVector(look, distance);
      c.up.copy(Math.abs(look.y) > 0.99 ? BACK_UP : UP);
      c.near = distance / 100;
      c.far = far * 100;
      c.zoom = 1;
      c.lookAt(centre);
    }
    this.orthoHeight_ = 2 * radius * 1.05 * Math.max(1, 1 / camera.aspect);
    this.fitOrthographic_();
    this.perspectiveCamera.updateProjectionMatrix();
    this.controls.target.copy(centre);
    this.controls.update();
    this.requestRender();
  }

  /** Looks at the current view's centre from `direction` ([x,y,z]), framing the current shape. */
  viewFrom(direction) {
    this.frame(this.currentBox() ?? this.bbox, direction);
  }

  /** The box of the current positions, or null without a mesh. */
  currentBox() {
    if (!this.mesh) return null;
    const p = this.mesh.geometry.attributes.position.array;
    const min = [Infinity, Infinity, Infinity];
    const max = [-Infinity, -Infinity, -Infinity];
    for (let i = 0; i < p.length; i += 3) {
      for (let k = 0; k < 3; ++k) {
        const v = p[i + k];
        if (v < min[k]) min[k] = v;
        if (v > max[k]) max[k] = v;
      }
    }
    return p.length ? { min, max } : null;
  }

  /** The camera's view direction (unit, from the target towards the camera). */
  viewDirection() {
    return this.camera.position.clone().sub(this.controls.target).normalize().toArray();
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
      color: MESH_COLOR, roughness: 0.55, metalness: 0.05, side: THREE.DoubleSide,
      polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1,
    });
    this.mesh = new THREE.Mesh(geometry, material);
    this.mesh.frustumCulled = false; // the mesh deforms: its first bounding sphere would go stale
    this.scene.add(this.mesh);
    this.influence = null;
    this.influenceSphere.visible = false;
    this.applyMaterial_();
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
    this.xray = on;
    this.applyMaterial_();
  }

  /** Wireframe and flat shading of the mesh (both off by default). */
  setShading({ wireframe = this.wireframe, flat = this.flat } = {}) {
    this.wireframe = Boolean(wireframe);
    this.flat = Boolean(flat);
    this.applyMaterial_();
  }

  applyMaterial_() {
    if (!this.mesh) return;
    const material = this.mesh.material;
    material.transparent = Boolean(this.xray);
    material.opacity = this.xray ? 0.45 : 1;
    material.depthWrite = !this.xray;
    material.wireframe = Boolean(this.wireframe);
    material.flatShading = Boolean(this.flat);
    material.vertexColors = Boolean(this.influence);
    material.color.setHex(this.influence ? 0xffffff : MESH_COLOR);
    material.needsUpdate = true;
    this.requestRender();
  }

  // ---- influence view -----------------------------------------------------------------------

  /**
   * Colours the vertices `ids` (Uint32Array) by `weights` (Float32Array, each in (0, 1]) with a
   * heat map (blue for small weights, through yellow, to red for 1), every other vertex in the
   * mesh's colour; shows a sphere of `radius` about `centre` ([x,y,z]) when given. null: off.
   */
  setInfluence(influence) {
    this.influence = influence ? { ...influence } : null;
    if (!this.mesh) return;
    const geometry = this.mesh.geometry;
    if (influence) {
      const count = geometry.attributes.position.count;
      let colour = geometry.attributes.color;
      if (!colour || colour.count !== count) {
        colour = new THREE.BufferAttribute(new Float32Array(3 * count), 3);
        geometry.setAttribute('color', colour);
      }
      const base = new THREE.Color(MESH_COLOR);
      const a = colour.array;
      for (let i = 0; i < count; ++i) base.toArray(a, 3 * i);
      const c = new THREE.Color();
      const { ids, weights } = influence;
      for (let k = 0; k < ids.length; ++k) heatColour(weights[k], c).toArray(a, 3 * ids[k]);
      colour.needsUpdate = true;
      this.influenceSphere.visible = Boolean(influence.centre && influence.radius > 0);
      if (this.influenceSphere.visible) {
        this.influenceSphere.position.fromArray(influence.centre);
        this.influenceSphere.scale.setScalar(influence.radius);
      }
    } else {
      this.influenceSphere.visible = false;
    }
    this.applyMaterial_();
  }

  moveInfluenceSphere(centre) {
    if (!centre || !this.influenceSphere.visible) return;
    this.influenceSphere.position.fromArray(centre);
    this.requestRender();
  }

  /** The vertices the influence view colours (not in the mesh's colour), ascending; [] when off. */
  influencedVertices() {
    const colour = this.mesh?.geometry.attributes.color;
    if (!this.influence || !colour) return [];
    const base = new THREE.Color(MESH_COLOR).toArray();
    const out = [];
    for (let i = 0; i < colour.count; ++i) {
      const a = colour.array;
      if (a[3 * i] !== Math.fround(base[0]) || a[3 * i + 1] !== Math.fround(base[1]) || a[3 * i + 2] !== Math.fround(base[2])) out.push(i);
    }
    return out;
  }

  // ---- control point markers -----------------------------------------------------------------

  /**
   * Rebuilds the markers. points: [{id, kind, position, frame?}]. Each kind is drawn twice from
   * the same instance buffers: where the mesh hides a marker it shows dimmed (a second pass
   * that draws only behind the surface), elsewhere in full.
   */
  setControlPoints(points) {
    for (const { mesh, hidden } of Object.values(this.markers)) {
      for (const m of [mesh, hidden]) {
        this.scene.remove(m);
        m.material.dispose();
      }
      mesh.geometry.dispose();
    }
    this.markers = {};
    this.markerOf.clear();
    this.hovered = null;
    this.selected = null;
    this.selection.clear();
    this.frames = new Map();
    const radius = markerRadius(points.length, this.diagonal ?? 1);
    this.markerRadius = radius;
    for (const kind of MARKER_KINDS) {
      const ids = points.filter((p) => p.kind === kind).map((p) => p.id);
      if (ids.length === 0) continue;
      const geometry = new THREE.SphereGeometry(radius * MARKER_SCALE[kind], 12, 8);
      const mesh = new THREE.InstancedMesh(geometry, new THREE.MeshBasicMaterial({ transparent: true, opacity: 0.95 }), ids.length);
      mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
      ids.forEach((id, index) => {
        this.markerOf.set(id, { kind, index });
        mesh.setColorAt(index, new THREE.Color(MARKER_COLORS[kind]));
      });
      // Behind the surface: the same instances, drawn where the depth test fails, faint.
      const hidden = new THREE.InstancedMesh(geometry, new THREE.MeshBasicMaterial({
        transparent: true, opacity: hiddenMarkerOpacity(points.length), depthWrite: false, depthFunc: THREE.GreaterDepth,
      }), ids.length);
      hidden.instanceMatrix = mesh.instanceMatrix;
      hidden.instanceColor = mesh.instanceColor;
      for (const [m, order] of [[mesh, 10], [hidden, 11]]) {
        m.renderOrder = order;
        m.frustumCulled = false;
        m.visible = this.markerVisible[kind];
        m.userData.kind = kind;
        this.scene.add(m);
      }
      this.markers[kind] = { mesh, hidden, ids };
    }
    for (const p of points) {
      this.frames.set(p.id, p.frame ?? null);
      this.setMarkerPosition(p.id, p.position);
    }
    this.recolourAll_();
    this.requestRender();
  }

  /** Moves a marker (and its frame, [9] row major, when given). */
  setMarkerPosition(id, position, frame = undefined) {
    const where = this.markerOf.get(id);
    if (!where) return;
    const { mesh } = this.markers[where.kind];
    _matrix.makeTranslation(position[0], position[1], position[2]);
    mesh.setMatrixAt(where.index, _matrix);
    mesh.instanceMatrix.needsUpdate = true;
    if (frame !== undefined) this.frames.set(id, frame);
    if (this.selection.has(id)) this.selectionMoved_ = true; // gizmo and frames: once per frame
    this.requestRender();
  }

  markerPosition(id) {
    const where = this.markerOf.get(id);
    if (!where) return null;
    this.markers[where.kind].mesh.getMatrixAt(where.index, _matrix);
    return new THREE.Vector3().setFromMatrixPosition(_matrix);
  }

  /** The kind of control point `id` ('inner', 'outer', 'master'), or null. */
  markerKind(id) { return this.markerOf.get(id)?.kind ?? null; }

  setMarkersVisible(kind, visible) {
    this.markerVisible[kind] = visible;
    if (this.markers[kind]) {
      this.markers[kind].mesh.visible = visible;
      this.markers[kind].hidden.visible = visible;
    }
    if (!visible && this.hovered !== null && this.markerOf.get(this.hovered)?.kind === kind) this.setHovered(null);
    if (!visible) this.setSelection([...this.selection].filter((id) => this.markerOf.get(id)?.kind !== kind));
    this.requestRender();
  }

  /** The control points shown now (their kind's markers are on). */
  visibleMarkerIds() {
    return Object.entries(this.markers).filter(([kind]) => this.markerVisible[kind]).flatMap(([, m]) => m.ids);
  }

  /** Markers drawn grey (true) or in their kinds' colours. */
  setMarkersDimmed(on) {
    if (this.markersDimmed === on) return;
    this.markersDimmed = on;
    this.recolourAll_();
  }

  setHovered(id) {
    if (id === this.hovered) return;
    const previous = this.hovered;
    this.hovered = id;
    this.recolour_(previous);
    this.recolour_(id);
    this.canvas.style.cursor = id === null ? '' : 'grab';
  }

  /** Selects one control point (it gets the gizmo when the gizmo is on), or none (null). */
  setSelected(id) {
    this.setSelection(id === null || id === undefined ? [] : [id], id ?? null);
  }

  /**
   * Selects `ids` (an iterable of control point ids; unknown ones are left out); `primary` is
   * the one last clicked (default: the last of ids). The gizmo sits at their centroid.
   */
  setSelection(ids, primary = undefined) {
    const next = new Set([...ids].filter((id) => this.markerOf.has(id)));
    const changed = [...this.selection, ...next];
    this.selection = next;
    const last = [...next].pop() ?? null;
    this.selected = primary !== undefined && next.has(primary) ? primary : next.has(this.selected) ? this.selected : last;
    for (const id of new Set(changed)) this.recolour_(id);
    this.updateGizmo_();
    this.updateTriads_();
  }

  setGizmoEnabled(on) {
    this.gizmoEnabled = on;
    this.updateGizmo_();
  }

  /** 'translate' | 'rotate' | 'scale' */
  setGizmoMode(mode) {
    this.gizmo.setMode(mode);
    this.gizmo.setSpace(mode === 'scale' ? 'local' : 'world');
    this.placeGizmo_();
    this.requestRender();
  }

  get gizmoDragging() { return this.gizmo.dragging; }

  /** True while the pointer is over the gizmo's handles (so a click belongs to the gizmo). */
  get gizmoHot() { return Boolean(this.gizmo.object) && this.gizmo.axis !== null; }

  /** The centroid of the selected markers, or null. */
  selectionCentre() {
    if (this.selection.size === 0) return null;
    const c = new THREE.Vector3();
    for (const id of this.selection) c.add(this.markerPosition(id));
    return c.divideScalar(this.selection.size);
  }

  /** The gizmo at the selection's centre, unturned and unscaled (between gestures). */
  placeGizmo_() {
    const pivot = this.pivotOf?.();
    const centre = pivot ? new THREE.Vector3().fromArray(pivot) : this.selectionCentre();
    if (centre) this.gizmoTarget.position.copy(centre);
    this.gizmoTarget.quaternion.identity();
    this.gizmoTarget.scale.set(1, 1, 1);
    this.gizmoTarget.updateMatrixWorld();
  }

  updateGizmo_() {
    if (this.gizmoEnabled && this.selection.size > 0) {
      if (!this.gizmoDragging) this.placeGizmo_();
      this.gizmo.size = 0.8;
      this.gizmo.attach(this.gizmoTarget);
    } else {
      this.gizmo.detach();
    }
    this.gizmo.getHelper().visible = Boolean(this.gizmo.object);
    this.requestRender();
  }

  /** Short axes at each selected point showing its frame (its columns: x red, y green, z blue). */
  updateTriads_() {
    const positions = [];
    const colours = [];
    const length = 4 * (this.markerRadius ?? 0.01);
    for (const id of this.selection) {
      const p = this.markerPosition(id);
      const m = this.frames?.get(id) ?? [1, 0, 0, 0, 1, 0, 0, 0, 1];
      for (let axis = 0; axis < 3; ++axis) {
        positions.push(p.x, p.y, p.z,
          p.x + length * m[axis], p.y + length * m[3 + axis], p.z + length * m[6 + axis]);
        const c = TRIAD_COLOURS[axis];
        colours.push(...c, ...c);
      }
    }
    const geometry = this.frameTriads.geometry;
    geometry.setAttribute('position', new THREE.Float32BufferAttribute(positions, 3));
    geometry.setAttribute('color', new THREE.Float32BufferAttribute(colours, 3));
    this.frameTriads.visible = positions.length > 0;
    this.requestRender();
  }

  recolourAll_() {
    for (const id of this.markerOf.keys()) this.recolour_(id);
  }

  recolour_(id) {
    if (id === null || id === undefined) return;
    const where = this.markerOf.get(id);
    if (!where) return;
    const { mesh } = this.markers[where.kind];
    const colour = id === this.hovered ? HOVER_COLOR : this.selection.has(id) ? SELECTED_COLOR
      : this.markersDimmed ? DIMMED_COLOR : new THREE.Color(MARKER_COLORS[where.kind]);
    mesh.setColorAt(where.index, colour);
    mesh.instanceColor.needsUpdate = true;
    this.requestRender();
  }

  /** The shown control points whose markers' page positions lie in the rectangle (page px). */
  markersInRect({ left, top, right, bottom }) {
    const out = [];
    for (const id of this.visibleMarkerIds()) {
      const p = this.markerPosition(id);
      const ndc = p.clone().project(this.camera);
      if (ndc.z < -1 || ndc.z > 1) continue;
      const { x, y } = this.toPage(p);
      if (x >= left && x <= right && y >= top && y <= bottom) out.push(id);
    }
    return out;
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
    const extras = [...Object.values(this.markers).flatMap((m) => [m.mesh, m.hidden]), this.axis, this.frameTriads, this.influenceSphere];
    const shown = extras.map((m) => m.visible);
    extras.forEach((m) => { m.visible = false; });
    this.gizmo.getHelper().visible = false;
    this.renderer.render(this.scene, this.camera);
    const gl = this.renderer.getContext();
    const width = gl.drawingBufferWidth;
    const height = gl.drawingBufferHeight;
    const pixels = new Uint8Array(4 * width * height);
    gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    extras.forEach((m, k) => { m.visible = shown[k]; });
    this.gizmo.getHelper().visible = Boolean(this.gizmo.object);
    this.requestRender();
    return { width, height, pixels };
  }

  /**
   * Renders everything now (markers, axis, gizmo too) and reads the drawing buffer back, as
   * readMeshPixels() does for the mesh alone.
   * @returns {{width, height, pixels: Uint8Array}}
   */
  readScenePixels() {
    this.renderer.render(this.scene, this.camera);
    const gl = this.renderer.getContext();
    const width = gl.drawingBufferWidth;
    const height = gl.drawingBufferHeight;
    const pixels = new Uint8Array(4 * width * height);
    gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    return { width, height, pixels };
  }

  /**
   * The share of the mesh's pixels that the markers (and whatever else is drawn over the mesh)
   * change by more than `threshold` (sum of the RGB differences): how much of the mesh they hide.
   */
  meshCoveredFraction(threshold = 24) {
    const mesh = this.readMeshPixels().pixels;
    const scene = this.readScenePixels().pixels;
    const [br, bg8, bb] = [(BACKGROUND >> 16) & 255, (BACKGROUND >> 8) & 255, BACKGROUND & 255];
    let meshPixels = 0;
    let covered = 0;
    for (let i = 0; i < mesh.length; i += 4) {
      if (Math.abs(mesh[i] - br) + Math.abs(mesh[i + 1] - bg8) + Math.abs(mesh[i + 2] - bb) <= 24) continue;
      meshPixels++;
      if (Math.abs(mesh[i] - scene[i]) + Math.abs(mesh[i + 1] - scene[i + 1]) + Math.abs(mesh[i + 2] - scene[i + 2]) > threshold) covered++;
    }
    return meshPixels ? covered / meshPixels : 0;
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
const TRIAD_COLOURS = [[0.97, 0.44, 0.44], [0.29, 0.87, 0.5], [0.38, 0.65, 0.98]];
