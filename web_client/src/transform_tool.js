// Transforms of the selected control points: selection (click, Shift/Ctrl+click, Shift+drag
// box, A / Alt+A), the mode (move, rotate, scale), the TransformControls gizmo of each mode,
// dragging markers in the screen plane, typed values, and Esc to cancel a drag in progress.
//
// Every transform acts on the whole selection as one command (a move of every point, or a
// rotate / scale of every point about the selection's centre, PROTOCOL.md 1.2); a drag is one
// gesture, so one history entry. The master point is the global handle: with it selected a
// transform acts on every control point about the master, which moves the mesh rigidly.

import { LatestStream } from './latest_stream.js';
import {
  conjugate, GIZMO_MODE, moveCommand, multiplyQuaternions, parseAngle, quaternionToAxisAngle, rotateCommand,
  scaleCommand, sub, TRANSFORM_MODES, transformTargets,
} from './transform_math.js';

const CLICK_SLOP_PX = 4;

/** `value` in at most `length` characters where its size allows (fewer significant digits). */
export function shortNumber(value, length) {
  let text = String(value);
  for (let digits = 6; digits >= 1 && text.length > length; --digits) text = String(Number(value.toPrecision(digits)));
  return text;
}

export class TransformTool {
  /**
   * @param {object} options
   * @param {import('./client.js').DeformdClient} options.client
   * @param {import('./viewport.js').Viewport} options.viewport
   * @param {(kind: string) => string} options.newGesture a new gesture id
   * @param {() => boolean} options.canEdit editing allowed now (connected, ready, not view only)
   * @param {(error) => void} options.onError
   * @param {(id: number|null) => void} options.onHover
   * @param {() => void} options.beforeEdit called before a transform starts (ends a twist gesture)
   * @param {() => void} options.onSelect called after the selection changed
   * @param {AbortSignal} options.signal
   */
  constructor({ client, viewport, newGesture, canEdit, onError, onHover, beforeEdit, onSelect, signal }) {
    Object.assign(this, { client, viewport, newGesture, canEdit, onError, onHover, beforeEdit, onSelect });
    this.mode = 'move';
    this.gesture = null; // the drag in progress: see startGesture_
    this.box = null; // a box selection in progress: {x, y, pointerId, element}
    this.lastGesture = null; // the last gesture, for tests: {kind, ids, commands, cancelled}
    this.stream = new LatestStream((state) => this.send_(state), { onError: (error) => this.onError(error) });
    this.el = (id) => document.getElementById(id);

    const on = (target, type, fn, options = {}) => target.addEventListener(type, fn, { signal, ...options });
    for (const mode of TRANSFORM_MODES) on(this.el(`mode-${mode}`), 'click', () => this.setMode(mode));
    on(this.el('show-gizmo'), 'change', () => this.updateGizmo());
    on(this.el('numeric-form'), 'submit', (event) => {
      event.preventDefault();
      this.applyTyped();
    });
    const gizmo = viewport.gizmo;
    on(gizmo, 'dragging-changed', (event) => (event.value ? this.startGizmoGesture_() : this.endGesture_()));
    on(gizmo, 'objectChange', () => this.onGizmoChange_());
    viewport.pivotOf = () => this.targets_()?.pivot ?? null;
    this.setMode('move');
  }

  flush() { this.stream.flush(); }
  whenIdle() { return this.stream.whenIdle(); }
  dispose() { this.stream.drop(); }

  /** True while `id` is being dragged (its marker follows the pointer, not the server). */
  isDragging(id) { return Boolean(this.gesture?.ids.includes(id)); }
  get dragging() { return this.gesture !== null; }

  setMode(mode) {
    if (!TRANSFORM_MODES.includes(mode)) return;
    if (this.gesture) return; // not while a drag runs
    this.mode = mode;
    for (const m of TRANSFORM_MODES) this.el(`mode-${m}`).setAttribute('aria-pressed', String(m === mode));
    for (const m of TRANSFORM_MODES) this.el(`numeric-${m}`).hidden = m !== mode;
    this.viewport.setGizmoMode(GIZMO_MODE[mode]);
    this.refreshTyped();
    this.updateGizmo();
  }

  updateGizmo() {
    this.viewport.setGizmoEnabled(this.canEdit() && this.el('show-gizmo').checked);
  }

  // ---- selection ----------------------------------------------------------------------------

  select(ids, primary) {
    this.viewport.setSelection(ids, primary);
    this.refreshTyped();
    this.onSelect();
  }

  selectAll() { this.select(this.viewport.visibleMarkerIds()); }

  /** Adds `id` to the selection, or takes it out when it is in. */
  toggle(id) {
    const next = new Set(this.viewport.selection);
    if (next.has(id)) next.delete(id);
    else next.add(id);
    this.select(next, next.has(id) ? id : undefined);
  }

  /** What a transform of the selection acts on now, or null for an empty selection. */
  targets_() {
    const selection = [...this.viewport.selection];
    const points = this.client.mesh?.controlPoints;
    if (selection.length === 0 || !points) return null;
    // The positions the markers show (a drag's own, else the server's).
    const shown = points.map((p) => ({ ...p, position: this.viewport.markerPosition(p.id)?.toArray() ?? p.position }));
    return transformTargets(selection, shown);
  }

  // ---- pointer (called by the editor page) --------------------------------------------------

  /**
   * A press on the canvas: on a marker (selects it; Shift/Ctrl+click toggles it; a plain press
   * starts dragging the selection in the screen plane), or with Shift on empty space (starts a
   * box). Returns true when the press is taken (the orbit controls must not see it).
   */
  pointerDown(event) {
    const id = this.viewport.pickControlPoint(event.clientX, event.clientY);
    const additive = event.shiftKey || event.ctrlKey || event.metaKey;
    if (id === null) {
      if (!event.shiftKey) return false;
      this.startBox_(event);
      return true;
    }
    if (additive) {
      this.toggle(id);
      return true;
    }
    if (!this.viewport.selection.has(id)) this.select([id], id);
    else this.select(this.viewport.selection, id);
    if (!this.canEdit()) return true;
    const start = this.viewport.markerPosition(id);
    const onPlane = this.viewport.pointOnViewPlane(event.clientX, event.clientY, start);
    if (!onPlane) return true;
    this.startGesture_('drag', { planePoint: start, grabOffset: start.clone().sub(onPlane), pointerId: event.pointerId });
    this.viewport.controls.enabled = false;
    this.viewport.canvas.setPointerCapture(event.pointerId);
    this.viewport.canvas.style.cursor = 'grabbing';
    return true;
  }

  /** Returns true when the move belongs to a drag or box of this tool. */
  pointerMove(event) {
    if (this.box) {
      this.updateBox_(event);
      return true;
    }
    const g = this.gesture;
    if (!g || g.kind !== 'drag' || event.pointerId !== g.pointerId) return Boolean(g);
    const hit = this.viewport.pointOnViewPlane(event.clientX, event.clientY, g.planePoint);
    if (!hit) return true;
    const delta = sub(hit.add(g.grabOffset).toArray(), g.planePoint.toArray());
    this.showMoved_(delta);
    this.stream.push({ gesture: g, delta });
    this.onHover(this.viewport.selected);
    return true;
  }

  /** Returns true when the release ends a drag or box of this tool. */
  pointerUp(event) {
    if (this.box) {
      this.endBox_(event);
      return true;
    }
    const g = this.gesture;
    if (!g || g.kind !== 'drag') return false;
    if (event.pointerId === g.pointerId) this.endGesture_();
    return true;
  }

  startBox_(event) {
    const element = document.createElement('div');
    element.className = 'select-box';
    this.viewport.container.appendChild(element);
    this.box = { x: event.clientX, y: event.clientY, pointerId: event.pointerId, element, rect: null };
    this.viewport.controls.enabled = false;
    this.viewport.canvas.setPointerCapture(event.pointerId);
    this.updateBox_(event);
  }

  updateBox_(event, b = this.box) {
    const rect = {
      left: Math.min(b.x, event.clientX), right: Math.max(b.x, event.clientX),
      top: Math.min(b.y, event.clientY), bottom: Math.max(b.y, event.clientY),
    };
    b.rect = rect;
    const origin = this.viewport.container.getBoundingClientRect();
    Object.assign(b.element.style, {
      left: `${rect.left - origin.left}px`, top: `${rect.top - origin.top}px`,
      width: `${rect.right - rect.left}px`, height: `${rect.bottom - rect.top}px`,
    });
  }

  endBox_(event) {
    const b = this.box;
    this.box = null;
    b.element.remove();
    this.viewport.controls.enabled = true;
    if (this.viewport.canvas.hasPointerCapture?.(b.pointerId)) this.viewport.canvas.releasePointerCapture(b.pointerId);
    this.updateBox_(event, b);
    const { rect } = b;
    if (rect.right - rect.left <= CLICK_SLOP_PX && rect.bottom - rect.top <= CLICK_SLOP_PX) return;
    this.select([...this.viewport.selection, ...this.viewport.markersInRect(rect)]);
  }

  // ---- gestures -----------------------------------------------------------------------------

  /**
   * A drag begins: what it acts on is fixed now (ids, pivot, start positions). `kind` is
   * 'drag' (markers in the screen plane), or the gizmo's 'move' | 'rotate' | 'scale'.
   */
  startGesture_(kind, extra = {}) {
    const targets = this.targets_();
    if (!targets || !this.canEdit()) return false;
    this.beforeEdit();
    const start = new Map(targets.ids.map((id) => [id, this.viewport.markerPosition(id).toArray()]));
    this.gesture = {
      kind, id: this.newGesture(kind === 'drag' ? 'drag' : `gizmo-${kind}`), ...targets, start,
      sentQuaternion: [0, 0, 0, 1], sentScale: [1, 1, 1], sent: 0, lastRevision: null, commands: [], ...extra,
    };
    return true;
  }

  startGizmoGesture_() {
    if (!this.startGesture_(this.mode, { gizmoStart: this.viewport.gizmoTarget.position.toArray() })) {
      this.viewport.gizmo.pointerUp(null); // nothing to act on (or view only): let go
    }
  }

  onGizmoChange_() {
    const g = this.gesture;
    if (!g || g.kind === 'drag') return;
    const target = this.viewport.gizmoTarget;
    if (g.kind === 'move') {
      const delta = sub(target.position.toArray(), g.gizmoStart);
      this.showMoved_(delta);
      this.stream.push({ gesture: g, delta });
    } else if (g.kind === 'rotate') {
      this.stream.push({ gesture: g, quaternion: target.quaternion.toArray() });
    } else {
      this.stream.push({ gesture: g, scale: target.scale.toArray() });
    }
  }

  /** The markers of a move gesture where `delta` takes them (before the server answers). */
  showMoved_(delta) {
    const g = this.gesture;
    for (const id of g.ids) this.viewport.setMarkerPosition(id, g.start.get(id).map((c, k) => c + delta[k]));
  }

  /** Sends one state of a gesture (at most once per frame: LatestStream). */
  async send_(state) {
    const g = state.gesture;
    let command;
    if (state.delta) {
      command = moveCommand(g.ids, g.start, state.delta);
    } else if (state.quaternion) {
      // The turn since the last one sent: commands compose (each acts on the frames as they are).
      const step = multiplyQuaternions(state.quaternion, conjugate(g.sentQuaternion));
      const { axis, angle } = quaternionToAxisAngle(step);
      if (angle === 0) return;
      g.sentQuaternion = state.quaternion;
      command = rotateCommand(g.ids, axis, angle, g.ids.length > 1 ? g.pivot : null);
    } else if (state.scale) {
      const factor = state.scale.map((s, k) => s / g.sentScale[k]);
      if (factor.some((f) => !(f > 0) || !Number.isFinite(f))) return; // the gizmo passed through 0
      if (factor.every((f) => f === 1)) return;
      g.sentScale = state.scale;
      command = scaleCommand(g.ids, factor, g.ids.length > 1 ? g.pivot : null);
    } else {
      command = state.command;
    }
    return this.sendCommand_(command, g);
  }

  async sendCommand_(command, gesture = null) {
    const message = gesture ? { ...command, gesture: gesture.id } : command;
    if (gesture) {
      gesture.sent++;
      gesture.commands.push(command);
    }
    const reply = await this.client.request(message);
    if (gesture && typeof reply?.revision === 'number') gesture.lastRevision = reply.revision;
    return reply;
  }

  /** The drag ends (pointer up, gizmo let go, or cancel): markers go back to the server's poses. */
  endGesture_() {
    const g = this.gesture;
    if (!g) return;
    this.gesture = null;
    this.lastGesture = { kind: g.kind, ids: g.ids, commands: g.commands, cancelled: Boolean(g.cancelled), gesture: g.id };
    if (g.kind === 'drag') {
      this.viewport.controls.enabled = true;
      if (this.viewport.canvas.hasPointerCapture?.(g.pointerId)) this.viewport.canvas.releasePointerCapture(g.pointerId);
      this.viewport.canvas.style.cursor = '';
    }
    if (g.cancelled) return;
    this.afterGesture_(g);
  }

  async afterGesture_(g) {
    await this.stream.whenIdle();
    this.showServerPoses_(g.ids);
    this.refreshTyped();
  }

  showServerPoses_(ids) {
    const points = this.client.mesh?.controlPoints;
    if (!points || this.gesture) return;
    for (const id of ids) {
      const p = points[id];
      if (p) this.viewport.setMarkerPosition(id, p.position, p.frame);
    }
    this.viewport.placeGizmo_();
  }

  /** Ends a drag in progress where it is (the pointer was lost, the connection closed). */
  release() {
    const g = this.gesture;
    if (!g) return;
    if (g.kind !== 'drag') this.viewport.gizmo.pointerUp(null);
    this.endGesture_();
  }

  /**
   * Esc: cancels the drag in progress and restores the poses it started from. When nothing
   * else changed the mesh since, the gesture's history entry is undone (no entry is left);
   * otherwise the inverse transform joins the gesture (one entry that restores the poses).
   * Returns true when there was a drag to cancel.
   */
  cancel() {
    const g = this.gesture;
    if (!g) return false;
    g.cancelled = true;
    this.stream.drop();
    if (g.kind !== 'drag') this.viewport.gizmo.pointerUp(null); // dragging-changed: endGesture_
    this.endGesture_();
    this.restore_(g).catch((error) => this.onError(error));
    return true;
  }

  async restore_(g) {
    await this.stream.whenIdle();
    if (g.sent > 0) {
      if (g.lastRevision !== null && this.client.mesh?.revision === g.lastRevision) {
        await this.client.undo();
        g.restoredBy = 'undo';
      } else {
        await this.sendCommand_(this.inverseOf_(g), g);
        g.restoredBy = 'inverse';
      }
    }
    if (this.lastGesture?.gesture === g.id) this.lastGesture.restoredBy = g.restoredBy ?? 'nothing sent';
    this.showServerPoses_(g.ids);
    this.viewport.placeGizmo_();
    this.refreshTyped();
  }

  inverseOf_(g) {
    if (g.kind === 'rotate') {
      const { axis, angle } = quaternionToAxisAngle(conjugate(g.sentQuaternion));
      return rotateCommand(g.ids, axis, angle, g.ids.length > 1 ? g.pivot : null);
    }
    if (g.kind === 'scale') return scaleCommand(g.ids, g.sentScale.map((s) => 1 / s), g.ids.length > 1 ? g.pivot : null);
    return moveCommand(g.ids, g.start, [0, 0, 0]);
  }

  // ---- typed values -------------------------------------------------------------------------

  /** Fills the move fields with the selection's centre (unless the user is typing in them). */
  refreshTyped() {
    const targets = this.targets_();
    const fields = ['x', 'y', 'z'].map((a) => this.el(`numeric-move-${a}`));
    if (fields.some((f) => f === document.activeElement)) return;
    // Shown in at most 7 characters (they fit their boxes); a value left as shown means the
    // exact centre.
    this.shownMove = targets ? targets.pivot.map((c) => shortNumber(c, 7)) : null;
    fields.forEach((field, k) => { field.value = this.shownMove ? this.shownMove[k] : ''; });
    const count = this.viewport.selection.size;
    this.el('selection-info').textContent = count === 0 ? 'Click a point to select it (Shift for more).'
      : targets.rigid ? `The master point: transforms act on all ${targets.ids.length} points (the whole mesh, rigidly).`
        : `${count} point${count === 1 ? '' : 's'} selected${count > 1 ? ' (transforms act about their centre)' : ''}.`;
    this.el('numeric-apply').disabled = count === 0 || !this.canEdit();
  }

  /** The command the typed values of the current mode make, or throws an Error in words. */
  typedCommand() {
    const targets = this.targets_();
    if (!targets) throw new Error('Select a control point first.');
    const number = (id, what) => {
      const value = Number(this.el(id).value);
      if (this.el(id).value.trim() === '' || !Number.isFinite(value)) throw new Error(`${what} is not a number.`);
      return value;
    };
    const vector = (prefix, what) => ['x', 'y', 'z'].map((a) => number(`${prefix}-${a}`, `${what} ${a}`));
    const { ids, pivot } = targets;
    const several = ids.length > 1;
    if (this.mode === 'move') {
      const to = vector('numeric-move', 'Position')
        .map((c, k) => (this.el(`numeric-move-${'xyz'[k]}`).value === this.shownMove?.[k] ? pivot[k] : c));
      const start = new Map(ids.map((id) => [id, this.viewport.markerPosition(id).toArray()]));
      if (!several) return { op: 'move', points: [{ point: ids[0], to }] };
      return moveCommand(ids, start, sub(to, pivot));
    }
    if (this.mode === 'rotate') {
      const axis = vector('numeric-rotate', 'Axis');
      if (axis.every((c) => c === 0)) throw new Error('The axis must not be zero.');
      const angle = parseAngle(this.el('numeric-rotate-angle').value);
      if (angle === null) throw new Error('The angle is not an angle (e.g. 90, 90°, 1.2 rad).');
      return rotateCommand(ids, axis, angle, several ? pivot : null);
    }
    const factor = vector('numeric-scale', 'Factor');
    if (factor.some((f) => !(f > 0))) throw new Error('Scale factors must be greater than 0.');
    return scaleCommand(ids, factor, several ? pivot : null);
  }

  /** Applies the typed values to the selection: one command, one history entry. */
  async applyTyped() {
    if (!this.canEdit()) return;
    let command;
    try {
      command = this.typedCommand();
    } catch (error) {
      this.onError({ code: 'typed', message: error.message });
      return;
    }
    this.beforeEdit();
    const ids = this.targets_().ids;
    try {
      await this.sendCommand_(command);
      this.lastGesture = { kind: `typed-${this.mode}`, ids, commands: [command], cancelled: false };
    } catch (error) {
      this.onError(error);
    }
    this.showServerPoses_(ids);
    this.refreshTyped();
  }
}
