// The twist tool: an axis (two ends picked on the mesh or typed), an angle slider that twists
// live while it moves (one gesture: within it a twist is absolute, PROTOCOL.md 1.2), and the
// region options. The axis is drawn in the view.

import { LatestStream } from './latest_stream.js';

const AXES = ['x', 'y', 'z'];

export class TwistTool {
  constructor({ client, viewport, newGesture, onError, signal }) {
    this.client = client;
    this.viewport = viewport;
    this.newGesture = newGesture;
    this.from = null;
    this.to = null;
    this.gesture = null;
    this.picking = null; // 'from' | 'to' | null
    this.enabled = false;
    this.el = (id) => document.getElementById(id);
    this.slider = this.el('twist-angle');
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
    this.slider.addEventListener('input', () => this.onAngle_(), { signal });
    this.slider.addEventListener('change', () => this.onAngle_(), { signal });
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
  }

  setEnabled(enabled) {
    this.enabled = enabled;
    if (!enabled) this.cancelPick();
    this.refresh_();
  }

  flush() { this.stream.flush(); }
  whenIdle() { return this.stream.whenIdle(); }

  /** Keeps the current twist as it is: the slider starts again from 0 with a new gesture. */
  endGesture() {
    this.gesture = null;
    this.slider.value = '0';
    this.showAngle_();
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

  options_() {
    const mode = this.el('twist-region').value;
    if (mode === 'paper') {
      const distance = Number(this.el('twist-distance').value);
      return Number.isFinite(distance) && distance > 0 ? { region: { mode, distance } } : null;
    }
    return { region: { mode: 'auto' }, ramp: this.el('twist-ramp').value };
  }

  axisReady_() {
    return Boolean(this.from && this.to) && Math.hypot(...this.from.map((c, k) => c - this.to[k])) > 0;
  }

  onAngle_() {
    this.showAngle_();
    this.sendTwist_();
  }

  onOptions_() {
    const paper = this.el('twist-region').value === 'paper';
    this.el('twist-distance-row').hidden = !paper;
    this.el('twist-ramp-row').hidden = paper;
    this.refresh_();
    if (this.gesture) this.sendTwist_(); // same gesture: the server redoes the twist with these options
  }

  sendTwist_() {
    if (!this.enabled || !this.axisReady_()) return;
    const options = this.options_();
    if (!options) {
      this.el('twist-hint').textContent = 'The paper region needs a distance greater than 0.';
      return;
    }
    this.gesture ??= this.newGesture();
    this.stream.push({
      from: this.from,
      to: this.to,
      angle: (Number(this.slider.value) * Math.PI) / 180,
      options: { ...options, gesture: this.gesture },
    });
  }

  showAngle_() {
    this.el('twist-angle-value').textContent = `${this.slider.value}°`;
  }

  refresh_() {
    this.viewport.setAxis(this.from, this.to);
    this.el('pick-from').setAttribute('aria-pressed', String(this.picking === 'from'));
    this.el('pick-to').setAttribute('aria-pressed', String(this.picking === 'to'));
    for (const id of ['pick-from', 'pick-to', 'twist-done', 'twist-clear']) this.el(id).disabled = !this.enabled;
    document.getElementById('view').classList.toggle('picking', this.picking !== null);
    const ready = this.enabled && this.axisReady_();
    this.slider.disabled = !ready;
    const hint = this.picking
      ? `Click the mesh to place the axis ${this.picking === 'from' ? 'start' : 'end'} (Esc to stop).`
      : !this.from || !this.to ? 'Pick the axis\'s two ends on the mesh, or type them.'
        : !this.axisReady_() ? 'The two ends of the axis must differ.'
          : 'Move the slider to twist about the axis; "New twist" keeps it and starts again.';
    this.el('twist-hint').textContent = hint;
  }
}

function formatCoordinate(value) {
  return String(Number(value.toPrecision(4)));
}
