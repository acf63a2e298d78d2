// The twist tool: an axis (two ends picked on the mesh or typed), an angle slider that twists
// live while it moves (one gesture: within it a twist is absolute, PROTOCOL.md 1.2), and the
// region options. The axis is drawn in the view. Before the first angle the vertices the twist
// would turn are shown (the server's POST /api/meshes/{id}/twist-region, coloured by how much of
// the angle each takes); the server keeps that region for the twist, so the preview costs it
// nothing.

import { decodeTwistRegion } from './influence.js';
import { LatestStream } from './latest_stream.js';
import { parseAngle } from './transform_math.js';

const AXES = ['x', 'y', 'z'];
const FINE_DEGREES_PER_PX = 0.1; // Shift+drag on the slider
const FINE_STEP_DEGREES = 0.1; // Shift+arrow keys
const STRETCH_EVERY_MS = 250;
const PREVIEW_DELAY_MS = 200; // after the last change of the axis or options

/**
 * The largest ratio |e'| / |e| over the edges of `triangles` (3F vertex ids) between positions
 * `before` and `after` (3V floats each); edges of zero length before are skipped. 1 when nothing
 * stretched. O(F).
 */
export function largestStretch(triangles, before, after) {
  let worst = 1;
  const length = (p, a, b) => Math.hypot(p[3 * a] - p[3 * b], p[3 * a + 1] - p[3 * b + 1], p[3 * a + 2] - p[3 * b + 2]);
  for (let f = 0; f < triangles.length; f += 3) {
    for (let e = 0; e < 3; ++e) {
      const a = triangles[f + e];
      const b = triangles[f + ((e + 1) % 3)];
      const was = length(before, a, b);
      if (was > 0) worst = Math.max(worst, length(after, a, b) / was);
    }
  }
  return worst;
}

export class TwistTool {
  /**
   * @param {object} options
   * @param {object} [options.api] HttpApi for the region preview (none: no preview)
   * @param {string} [options.meshId]
   * @param {(region: {ids, weights, revision}|null) => void} [options.onPreview] the region to
   *   show before the first angle, or null when none is to be shown any more
   */
  constructor({ client, viewport, newGesture, onError, signal, api = null, meshId = null, onPreview = null }) {
    this.client = client;
    this.viewport = viewport;
    this.api = api;
    this.meshId = meshId;
    this.onPreview = onPreview;
    this.preview = null; // the region shown before the first angle: {ids, weights, revision}
    this.previewGeneration = 0;
    this.newGesture = newGesture;
    this.from = null;
    this.to = null;
    this.gesture = null;
    this.picking = null; // 'from' | 'to' | null
    this.enabled = false;
    this.angle = 0; // degrees: the slider's, or a typed value (finer than the slider)
    this.radians = 0; // the same angle as sent (a typed radian value exactly)
    this.stretch = null; // the paper region's largest edge stretch in this gesture, or null
    this.gestureStart = null; // positions before the gesture's first twist (for the stretch)
    this.el = (id) => document.getElementById(id);
    this.slider = this.el('twist-angle');
    this.angleText = this.el('twist-angle-text');
    this.stream = new LatestStream(
      (command) => this.client.twist(command.from, command.to, command.angle, command.options),
      { maxInFlight: 1, onError },
    );

    const on = (id, type, fn) => this.el(id).addEventListener(type, fn, { signal });
    on('pick-from', 'click', () => this.startPick('from'));
    on('pick-to', 'click', () => this.startPick('to'));
    for (const end of ['from', 'to']) {
      for (const axis of AXES) on(`twist-${end}-${axis}`, 'change', () => this.readTypedEnd_(end));
    }
    this.slider.addEventListener('input', () => this.setAngle_(Number(this.slider.value)), { signal });
    this.slider.addEventListener('change', () => this.setAngle_(Number(this.slider.value)), { signal });
    this.slider.addEventListener('pointerdown', (event) => this.startFineDrag_(event), { signal });
    this.slider.addEventListener('keydown', (event) => {
      if (!event.shiftKey || (event.key !== 'ArrowLeft' && event.key !== 'ArrowRight')) return;
      event.preventDefault(); // Shift+arrows: fine steps
      this.setAngle_(this.angle + (event.key === 'ArrowRight' ? FINE_STEP_DEGREES : -FINE_STEP_DEGREES));
    }, { signal });
    on('twist-angle-text', 'change', () => this.readTypedAngle_());
    on('twist-angle-text', 'keydown', (event) => {
      if (event.key === 'Enter') this.readTypedAngle_();
    });
    on('twist-limit-lo', 'change', () => this.onOptions_());
    on('twist-limit-hi', 'change', () => this.onOptions_());
    on('twist-region', 'change', () => this.onOptions_());
    on('twist-distance', 'change', () => this.onOptions_());
    on('twist-ramp', 'change', () => this.onOptions_());
    on('twist-done', 'click', () => this.endGesture());
    on('twist-clear', 'click', () => {
      this.cancelPick();
      this.endGesture();
      this.setEnd_('from', null);
      this.setEnd_('to', null);
    });
    this.refresh_();
  }

  dispose() {
    this.cancelPick();
    this.stream.drop();
    clearTimeout(this.stretchTimer);
    clearTimeout(this.previewTimer);
    this.previewGeneration++;
  }

  setEnabled(enabled) {
    this.enabled = enabled;
    if (!enabled) this.cancelPick();
    this.refresh_();
    this.schedulePreview_();
  }

  flush() { this.stream.flush(); }
  whenIdle() { return this.stream.whenIdle(); }

  /** Keeps the current twist as it is: the slider starts again from 0 with a new gesture. */
  endGesture() {
    this.gesture = null;
    this.gestureStart = null;
    this.angle = 0;
    this.radians = 0;
    this.slider.value = '0';
    this.showAngle_();
    this.schedulePreview_(); // the next twist starts from the mesh as it is now
  }

  /** Asks for the preview once the axis and options have held still for PREVIEW_DELAY_MS. */
  schedulePreview_() {
    clearTimeout(this.previewTimer);
    this.previewGeneration++; // an answer on its way is for an older axis or mesh
    if (!this.wantsPreview_()) {
      this.showPreview_(null);
      return;
    }
    this.previewTimer = setTimeout(() => this.loadPreview_(), PREVIEW_DELAY_MS);
  }

  wantsPreview_() {
    return Boolean(this.api && this.enabled && !this.gesture && this.axisReady_() && typeof this.options_() !== 'string' && this.client.mesh);
  }

  async loadPreview_() {
    if (!this.wantsPreview_()) return this.showPreview_(null);
    const generation = ++this.previewGeneration;
    const command = { op: 'twist', from: this.from, to: this.to, angle: 0, ...this.options_() };
    let region;
    try {
      const answer = await this.api.twistRegion(this.meshId, command);
      region = { ...decodeTwistRegion(answer.buffer, this.client.mesh.vertexCount), revision: answer.revision };
    } catch (error) {
      if (generation !== this.previewGeneration) return;
      this.showPreview_(null);
      this.el('twist-hint').textContent = `No preview of the region: ${error.message}`;
      return;
    }
    if (generation !== this.previewGeneration || !this.wantsPreview_()) return;
    this.showPreview_(region);
  }

  showPreview_(region) {
    const had = this.preview !== null;
    this.preview = region;
    if (region || had) this.onPreview?.(region);
    this.refresh_();
  }

  /** Shift+drag on the slider: FINE_DEGREES_PER_PX of the pointer's way, not the slider's scale. */
  startFineDrag_(event) {
    if (!event.shiftKey || this.slider.disabled) return;
    event.preventDefault();
    const startX = event.clientX;
    const startAngle = this.angle;
    this.slider.setPointerCapture(event.pointerId);
    const move = (e) => this.setAngle_(startAngle + (e.clientX - startX) * FINE_DEGREES_PER_PX);
    const up = () => {
      this.slider.removeEventListener('pointermove', move);
      this.slider.removeEventListener('pointerup', up);
      this.slider.removeEventListener('pointercancel', up);
    };
    this.slider.addEventListener('pointermove', move);
    this.slider.addEventListener('pointerup', up);
    this.slider.addEventListener('pointercancel', up);
  }

  readTypedAngle_() {
    if (this.angleText.value === this.shownText) return; // what the page wrote: nothing typed
    const radians = parseAngle(this.angleText.value);
    if (radians === null) {
      this.el('twist-hint').textContent = 'Type an angle: 90, 90°, -45 deg or 1.2 rad.';
      this.showAngle_(true);
      return;
    }
    this.setAngle_((radians * 180) / Math.PI, radians);
  }

  /** The twist angle: degrees, and radians (sent as typed, else from the degrees); twists live. */
  setAngle_(degrees, radians = (degrees * Math.PI) / 180) {
    if (!Number.isFinite(degrees) || !Number.isFinite(radians)) return;
    this.angle = degrees;
    this.radians = radians;
    this.slider.value = String(degrees);
    this.showAngle_(true);
    this.sendTwist_();
  }

  startPick(end) {
    if (!this.enabled) return;
    this.picking = this.picking === end ? null : end;
    this.refresh_();
  }

  cancelPick() {
    if (!this.picking) return;
    this.picking = null;
    this.refresh_();
  }

  /** The point the user clicked on the mesh, for the end being picked. */
  setPicked(point) {
    const end = this.picking;
    if (!end) return;
    this.picking = end === 'from' && !this.to ? 'to' : null; // go on with the other end
    this.setEnd_(end, point);
  }

  setEnd_(end, point) {
    this.endGesture(); // a new axis: the previous twist stays, a new one starts
    this[end] = point;
    for (let k = 0; k < 3; ++k) {
      this.el(`twist-${end}-${AXES[k]}`).value = point ? formatCoordinate(point[k]) : '';
    }
    if (this.el('twist-distance').value === '' && this.viewport.diagonal) {
      this.el('twist-distance').value = formatCoordinate(0.1 * this.viewport.diagonal);
    }
    this.refresh_();
    this.schedulePreview_();
  }

  readTypedEnd_(end) {
    const values = AXES.map((axis) => this.el(`twist-${end}-${axis}`).value);
    if (values.every((v) => v === '')) {
      this.setEnd_(end, null);
      return;
    }
    const numbers = values.map(Number);
    if (values.some((v) => v === '') || !numbers.every(Number.isFinite)) {
      this.el('twist-hint').textContent = `Type three numbers for the axis ${end === 'from' ? 'start' : 'end'}.`;
      return;
    }
    this.setEnd_(end, numbers);
  }

  /** The twist's options from the fields, or a sentence saying what is wrong. */
  options_() {
    const mode = this.el('twist-region').value;
    if (mode === 'paper') {
      const distance = Number(this.el('twist-distance').value);
      return Number.isFinite(distance) && distance > 0 ? { region: { mode, distance } } : 'The paper region needs a distance greater than 0.';
    }
    const lo = Number(this.el('twist-limit-lo').value);
    const hi = Number(this.el('twist-limit-hi').value);
    if (this.el('twist-limit-lo').value === '' || this.el('twist-limit-hi').value === '' || !Number.isFinite(lo) || !Number.isFinite(hi) || !(lo < hi)) {
      return 'The limits must be two numbers, the first smaller (0 is the axis start, 1 its end).';
    }
    return { region: { mode: 'auto' }, limits: [lo, hi], ramp: this.el('twist-ramp').value };
  }

  axisReady_() {
    return Boolean(this.from && this.to) && Math.hypot(...this.from.map((c, k) => c - this.to[k])) > 0;
  }

  onOptions_() {
    const paper = this.el('twist-region').value === 'paper';
    this.el('twist-distance-row').hidden = !paper;
    this.el('twist-ramp-row').hidden = paper;
    this.showWarning_();
    this.refresh_();
    if (this.gesture) this.sendTwist_(); // same gesture: the server redoes the twist with these options
    else this.schedulePreview_();
  }

  sendTwist_() {
    if (!this.enabled || !this.axisReady_()) return;
    const options = this.options_();
    if (typeof options === 'string') {
      this.el('twist-hint').textContent = options;
      return;
    }
    if (!this.gesture) {
      clearTimeout(this.previewTimer);
      this.previewGeneration++;
      this.showPreview_(null); // from the first angle on, the mesh itself shows the twist
      this.gesture = this.newGesture();
      this.gestureStart = this.client.mesh?.positions?.slice() ?? null;
      this.stretch = null;
    }
    this.stream.push({
      from: this.from,
      to: this.to,
      angle: this.radians,
      options: { ...options, gesture: this.gesture },
    });
  }

  showAngle_(typed = false) {
    if (document.activeElement !== this.angleText || typed) {
      this.shownText = `${Number(this.angle.toFixed(6))}°`;
      this.angleText.value = this.shownText;
    }
  }

  /**
   * After positions changed: the paper region's largest edge stretch since the gesture began
   * (at most every STRETCH_EVERY_MS), shown in the warning.
   */
  measureStretch() {
    if (this.el('twist-region').value !== 'paper' || !this.gestureStart || !this.client.mesh?.triangles) return;
    const now = performance.now();
    if (this.stretchAt && now - this.stretchAt < STRETCH_EVERY_MS) {
      clearTimeout(this.stretchTimer);
      this.stretchTimer = setTimeout(() => this.measureStretch(), STRETCH_EVERY_MS);
      return;
    }
    this.stretchAt = now;
    const mesh = this.client.mesh;
    this.stretch = { value: largestStretch(mesh.triangles, this.gestureStart, mesh.positions), revision: mesh.revision };
    this.showWarning_();
  }

  showWarning_() {
    const paper = this.el('twist-region').value === 'paper';
    const warning = this.el('twist-warning');
    warning.hidden = !paper;
    if (!paper) return;
    const measured = this.stretch && this.gesture ? ` Largest edge stretch: ${this.stretch.value.toFixed(2)}×.` : '';
    warning.textContent = `May tear at the region's edge.${measured}`;
    warning.title = 'Every vertex in the paper\'s region turns by its angle, its neighbours outside do not: the edges between them stretch.';
  }

  refresh_() {
    this.viewport.setAxis(this.from, this.to);
    this.el('pick-from').setAttribute('aria-pressed', String(this.picking === 'from'));
    this.el('pick-to').setAttribute('aria-pressed', String(this.picking === 'to'));
    for (const id of ['pick-from', 'pick-to', 'twist-done', 'twist-clear']) this.el(id).disabled = !this.enabled;
    document.getElementById('view').classList.toggle('picking', this.picking !== null);
    const ready = this.enabled && this.axisReady_();
    this.slider.disabled = !ready;
    this.angleText.disabled = !ready;
    const hint = this.picking
      ? `Click the mesh to place the axis ${this.picking === 'from' ? 'start' : 'end'} (Esc to stop).`
      : !this.from || !this.to ? 'Pick the axis\'s two ends on the mesh, or type them.'
        : !this.axisReady_() ? 'The two ends of the axis must differ.'
          : this.preview && this.preview.ids.length === 0 && !this.gesture ? 'No vertex would turn: the axis runs outside the mesh.'
            : this.preview && !this.gesture ? `${this.preview.ids.length} vertices would turn (coloured by their share of the angle). Move the slider or type an angle.`
              : 'Move the slider to twist about the axis; "New twist" keeps it and starts again.';
    this.el('twist-hint').textContent = hint;
  }
}

function formatCoordinate(value) {
  return String(Number(value.toPrecision(4)));
}
