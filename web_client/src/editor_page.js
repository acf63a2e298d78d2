// The editor: one mesh, its control points and the twist tool, kept live over one WebSocket.
// With a read token (role `read`) it is view only: the mesh shows and follows others' edits,
// every editing control is disabled.

import { DeformdClient } from './client.js';
import { LatestStream } from './latest_stream.js';
import { describeError, toast } from './messages.js';
import { TwistTool } from './twist_tool.js';
import { MARKER_KINDS, Viewport } from './viewport.js';
import { STAGE_WORDS } from './stages.js';

const STATUS_WORDS = { idle: '', connecting: 'Connecting…', open: 'Connected', reconnecting: 'Reconnecting…', closed: 'Offline' };
const CLICK_SLOP_PX = 4;

export class EditorPage {
  constructor({ meshId, api, access, wsUrl, hooks }) {
    this.meshId = meshId;
    this.api = api;
    this.access = access;
    this.hooks = hooks;
    this.section = document.getElementById('editor-page');
    this.abort = new AbortController();
    this.client = new DeformdClient({ url: wsUrl, mesh: meshId, token: access.token() });
    this.readOnly = access.readOnly; // hello's role decides once connected
    this.viewport = null;
    this.shownPositions = null; // the positions array the viewport draws
    this.markersStale = true;
    this.framed = false;
    this.drag = null; // {id, gesture, offset, pointerId}
    this.press = null; // pointer down not on a marker: {x, y} to tell clicks from orbits
    this.gestureCount = 0;
    this.moveStream = new LatestStream(
      ({ id, to, gesture }) => this.client.move([{ point: id, to }], { gesture }),
      { onError: (error) => this.reportCommandError_(error) },
    );
  }

  start() {
    this.section.hidden = false;
    this.hooks.page = 'editor';
    document.title = `deformd: ${this.meshId}`;
    document.getElementById('mesh-title').textContent = this.meshId;
    this.viewport = new Viewport(document.getElementById('view'));
    this.twist = new TwistTool({
      client: this.client,
      viewport: this.viewport,
      newGesture: () => this.newGesture_('twist'),
      onError: (error) => this.reportCommandError_(error),
      signal: this.abort.signal,
    });
    this.viewport.onFrame(() => {
      this.moveStream.flush();
      this.twist.flush();
    });
    this.bindClient_();
    this.bindControls_();
    this.bindPointer_();
    this.exposeHooks_();
    for (const download of this.downloads_()) {
      const link = document.getElementById(download.element);
      link.href = download.url;
      link.download = download.fileName;
      link.setAttribute('aria-label', download.label);
      // A link cannot send the token: with one, fetch the file and save it from memory.
      link.addEventListener('click', (event) => {
        if (!this.api.currentToken() || event.button !== 0) return;
        event.preventDefault();
        this.download_(download);
      }, { signal: this.abort.signal });
    }
    this.applyReadOnly_();
    this.readoutTimer = setInterval(() => this.updateReadout_(), 500);
    this.showOverlay_('Connecting to the server…');
    this.client.connect().catch(() => {}); // states are shown through the client's events
  }

  dispose() {
    this.abort.abort();
    this.readOnly = false;
    this.applyReadOnly_();
    clearInterval(this.readoutTimer);
    this.client.close();
    this.twist.dispose();
    this.viewport.dispose();
    this.section.hidden = true;
    document.getElementById('overlay').hidden = true;
    document.getElementById('hover-info').textContent = '';
  }

  // ---- the client's events ------------------------------------------------------------------

  bindClient_() {
    const on = (type, fn) => this.client.addEventListener(type, (event) => fn(event.detail), { signal: this.abort.signal });
    on('status', ({ status, retryInMs, role }) => {
      if (status === 'open' && role) {
        this.access.noteRole(role);
        this.readOnly = role === 'read';
        this.applyReadOnly_();
      }
      const pill = document.getElementById('connection');
      pill.dataset.status = status;
      pill.textContent = status === 'reconnecting' && retryInMs
        ? `Reconnecting in ${Math.max(1, Math.round(retryInMs / 1000))} s…` : STATUS_WORDS[status];
      if (status !== 'open') this.endDrag_();
      this.updateButtons_();
    });
    on('connectfailed', () => this.onConnectFailed_());
    on('meshstate', (detail) => this.onMeshState_(detail));
    on('metadata', ({ mesh }) => {
      this.markersStale = true;
      document.getElementById('count-inner').textContent = mesh.controlPointCounts?.inner ?? '';
      document.getElementById('count-outer').textContent = mesh.controlPointCounts?.outer ?? '';
      const counts = mesh.controlPointCounts ?? {};
      document.getElementById('mesh-info').textContent =
        `${mesh.vertexCount.toLocaleString()} vertices · ${mesh.faceCount.toLocaleString()} faces · ` +
        `${(counts.inner ?? 0) + (counts.outer ?? 0) + (counts.master ?? 0)} control points`;
      this.showEditLogIfStored_();
    });
    on('triangles', () => { this.shownPositions = null; });
    on('positions', ({ ids }) => this.onPositions_(ids));
    on('points', ({ points }) => {
      if (!this.viewport || this.markersStale) return;
      for (const p of points) { // poses as the server sends them: `point` names the control point
        if (this.drag?.id === p.point || (this.viewport.gizmoDragging && this.viewport.selected === p.point)) continue;
        this.viewport.setMarkerPosition(p.point, p.position);
      }
    });
    on('update', () => this.twist.endGesture()); // another editor's command closed our gesture
    on('notice', ({ message, level }) => toast(message, level, 6000));
    on('protocolerror', ({ error }) => {
      console.error('deformd protocol:', error);
      toast(`Unexpected message from the server: ${error.message}`, 'error');
    });
  }

  /** The WebSocket was refused or the server is away: a refused token stops the reconnecting. */
  async onConnectFailed_() {
    if (this.checkingAccess) return;
    this.checkingAccess = true;
    try {
      const signal = this.abort.signal;
      const result = await this.access.check();
      if (signal.aborted || result !== 'unauthorized') return;
      this.client.close();
      this.showOverlay_('The server needs a valid access token for this mesh.', null, true);
      // The dialog (unless dismissed before); a token taken there reopens the page.
      this.access.askForToken('The server did not accept the access token. Enter one for this server.');
    } finally {
      this.checkingAccess = false;
    }
  }

  /** The download links: the current mesh as OBJ and PLY, and its edit log (JSON lines). */
  downloads_() {
    const id = this.meshId;
    const mesh = (format) => ({
      element: `download-${format}`,
      url: this.api.meshFileUrl(id, format),
      fileName: `${id}.${format}`,
      label: `Download the current mesh as ${format.toUpperCase()}`,
      fetch: () => this.api.download(id, format),
    });
    return [mesh('obj'), mesh('ply'), {
      element: 'download-history',
      url: this.api.historyUrl(id),
      fileName: `${id}-edits.jsonl`,
      label: 'Download edit log (one JSON command a line, for deformd apply)',
      fetch: () => this.api.downloadHistory(id),
    }];
  }

  /**
   * Only a mesh the server stores has an edit log (not with --ephemeral): the link hides when
   * the mesh's summary does not say `stored` (a summary that cannot be read leaves it as it is).
   */
  async showEditLogIfStored_() {
    const signal = this.abort.signal;
    let summary;
    try {
      summary = await this.api.getMesh(this.meshId);
    } catch {
      return;
    }
    if (!signal.aborted) document.getElementById('download-history').hidden = summary?.stored !== true;
  }

  /** Fetches a download with the token and saves it under its file name. */
  async download_({ fileName, fetch }) {
    try {
      const blob = await fetch();
      const url = URL.createObjectURL(blob);
      const link = document.createElement('a');
      link.href = url;
      link.download = fileName;
      document.body.appendChild(link);
      link.click();
      link.remove();
      setTimeout(() => URL.revokeObjectURL(url), 60_000);
    } catch (error) {
      if (error.status === 401) this.access.refused();
      toast(`Download failed: ${describeError(error)}`, 'error');
    }
  }

  /** View only (a read token): editing controls off, the note in the top bar on. */
  applyReadOnly_() {
    const readOnly = this.readOnly;
    for (const id of ['history-tools', 'drag-tools', 'twist-tools']) document.getElementById(id).disabled = readOnly;
    this.section.classList.toggle('read-only', readOnly);
    if (readOnly) {
      this.endDrag_();
      this.twist?.cancelPick();
      this.viewport?.setSelected(null);
    }
    this.viewport?.setGizmoEnabled(!readOnly && this.dragMode_() === 'gizmo');
    if (this.twist) this.updateButtons_();
  }

  onMeshState_({ state, stage, progress, error }) {
    if (state === 'precomputing') {
      this.showOverlay_(`The server is preparing this mesh: ${STAGE_WORDS[stage] ?? 'working'}… ${Math.round(100 * (progress ?? 0))}%`, progress ?? 0);
    } else if (state === 'ready') {
      if (this.shownPositions) this.hideOverlay_();
    } else if (state === 'failed') {
      this.showOverlay_(`The server could not prepare "${this.meshId}": ${describeError(error)}`, null, true);
    } else if (state === 'missing') {
      this.showOverlay_(`There is no mesh "${this.meshId}" on the server.`, null, true);
    } else if (state === 'deleted') {
      this.showOverlay_(`The mesh "${this.meshId}" was deleted from the server.`, null, true);
    }
    this.updateButtons_();
  }

  onPositions_(ids) {
    const mesh = this.client.mesh;
    if (this.shownPositions !== mesh.positions || !this.viewport.mesh) {
      this.viewport.setMesh(mesh);
      this.shownPositions = mesh.positions;
      this.markersStale = true;
      if (!this.framed) {
        this.viewport.frame(mesh.bbox);
        this.framed = true;
      }
    } else {
      this.viewport.updatePositions(ids);
    }
    if (this.markersStale) {
      this.viewport.setControlPoints(mesh.controlPoints);
      this.markersStale = false;
    }
    this.hideOverlay_();
    this.updateButtons_();
  }

  showOverlay_(text, progress = null, offerBack = false) {
    document.getElementById('overlay').hidden = false;
    document.getElementById('overlay-text').textContent = text;
    const bar = document.getElementById('overlay-progress');
    bar.hidden = progress === null;
    if (progress !== null) bar.value = progress;
    document.getElementById('overlay-back').hidden = !offerBack;
  }

  hideOverlay_() {
    document.getElementById('overlay').hidden = true;
  }

  updateButtons_() {
    const editable = !this.readOnly && this.client.status === 'open' && this.client.meshState === 'ready' &&
      Boolean(this.shownPositions);
    for (const id of ['undo', 'redo', 'reset']) document.getElementById(id).disabled = !editable;
    this.twist.setEnabled(editable);
  }

  updateReadout_() {
    const mesh = this.client.mesh;
    const latency = this.client.latencyMs();
    document.getElementById('readout').textContent = mesh
      ? `rev ${mesh.revision ?? '–'} · ${latency === null ? '–' : latency.toFixed(1)} ms · ` +
        `${this.client.framesPerSecond()} frames/s · ${this.viewport.renderedPerSecond()} fps`
      : '';
  }

  // ---- buttons and keys ---------------------------------------------------------------------

  bindControls_() {
    const signal = this.abort.signal;
    const click = (id, fn) => document.getElementById(id).addEventListener('click', fn, { signal });
    click('undo', () => this.history_('undo'));
    click('redo', () => this.history_('redo'));
    click('reset', () => this.history_('reset'));
    click('frame', () => this.viewport.frame());
    for (const kind of MARKER_KINDS) {
      const box = document.getElementById(`show-${kind}`);
      this.viewport.setMarkersVisible(kind, box.checked);
      box.addEventListener('change', () => this.viewport.setMarkersVisible(kind, box.checked), { signal });
    }
    const xray = document.getElementById('xray');
    xray.addEventListener('change', () => this.viewport.setXRay(xray.checked), { signal });
    for (const radio of document.querySelectorAll('input[name="drag-mode"]')) {
      radio.addEventListener('change', () => this.viewport.setGizmoEnabled(!this.readOnly && this.dragMode_() === 'gizmo'), { signal });
    }
    this.viewport.setGizmoEnabled(!this.readOnly && this.dragMode_() === 'gizmo');
    this.viewport.gizmo.addEventListener('dragging-changed', (event) => {
      if (event.value) {
        this.twist.endGesture();
        this.gizmoGesture = this.newGesture_('gizmo');
      } else {
        this.gizmoGesture = null;
        this.snapMarkerWhenIdle_(this.viewport.selected);
      }
    });
    this.viewport.gizmo.addEventListener('objectChange', () => {
      const id = this.viewport.selected;
      if (id === null || !this.gizmoGesture || this.readOnly) return;
      const to = this.viewport.gizmoTarget.position.toArray();
      this.viewport.setMarkerPosition(id, to);
      this.moveStream.push({ id, to, gesture: this.gizmoGesture });
    });
    window.addEventListener('keydown', (event) => {
      const target = event.target;
      const typing = target instanceof HTMLElement && (target.isContentEditable ||
        (['INPUT', 'TEXTAREA', 'SELECT'].includes(target.tagName) && target.type !== 'range' && target.type !== 'checkbox' && target.type !== 'radio'));
      if (typing) return;
      const key = event.key.toLowerCase();
      const mod = event.ctrlKey || event.metaKey;
      if (mod && key === 'z') {
        event.preventDefault();
        this.history_(event.shiftKey ? 'redo' : 'undo');
      } else if (mod && key === 'y') {
        event.preventDefault();
        this.history_('redo');
      } else if (!mod && key === 'f') {
        this.viewport.frame();
      } else if (key === 'escape') {
        this.twist.cancelPick();
        this.viewport.setSelected(null);
      }
    }, { signal });
  }

  dragMode_() {
    return document.querySelector('input[name="drag-mode"]:checked')?.value ?? 'plane';
  }

  async history_(op) {
    if (this.readOnly || this.client.status !== 'open' || this.client.meshState !== 'ready') return;
    this.twist.endGesture();
    await Promise.all([this.moveStream.whenIdle(), this.twist.whenIdle()]);
    try {
      await this.client[op]();
    } catch (error) {
      if (error.code === 'nothing_to_undo' || error.code === 'nothing_to_redo') toast(describeError(error));
      else this.reportCommandError_(error);
    }
  }

  reportCommandError_(error) {
    if (error.code === 'disconnected') return; // the status pill says it
    if (error.code === 'forbidden') {
      // The server says this token may not edit: show that, whatever the page thought.
      this.readOnly = true;
      this.access.noteRole('read');
      this.applyReadOnly_();
    }
    toast(describeError(error), 'error');
  }

  newGesture_(kind) {
    return `${kind}-${this.client.session ?? 'local'}-${++this.gestureCount}`;
  }

  // ---- pointer: hover, drag, pick -----------------------------------------------------------

  bindPointer_() {
    const signal = this.abort.signal;
    const view = document.getElementById('view');
    const canvas = this.viewport.canvas;
    // Capture phase on the container: runs before the orbit and gizmo controls see the event.
    view.addEventListener('pointerdown', (event) => this.onPointerDown_(event), { capture: true, signal });
    canvas.addEventListener('pointermove', (event) => this.onPointerMove_(event), { signal });
    canvas.addEventListener('pointerup', (event) => this.onPointerUp_(event), { signal });
    canvas.addEventListener('pointercancel', () => this.endDrag_(), { signal });
    canvas.addEventListener('pointerleave', () => {
      if (!this.drag) this.setHover_(null);
    }, { signal });
  }

  onPointerDown_(event) {
    if (event.target !== this.viewport.canvas || event.button !== 0) return;
    this.press = { x: event.clientX, y: event.clientY };
    if (this.twist.picking || this.viewport.gizmoHot || !this.shownPositions) return;
    const id = this.viewport.pickControlPoint(event.clientX, event.clientY);
    if (id === null) return;
    this.press = null;
    this.viewport.setSelected(id);
    if (this.readOnly || this.dragMode_() !== 'plane' || this.client.status !== 'open') return;
    this.viewport.controls.enabled = false;
    this.viewport.canvas.setPointerCapture(event.pointerId);
    this.twist.endGesture();
    const start = this.viewport.markerPosition(id);
    const onPlane = this.viewport.pointOnViewPlane(event.clientX, event.clientY, start);
    this.drag = {
      id,
      gesture: this.newGesture_('drag'),
      planePoint: start,
      offset: onPlane ? start.clone().sub(onPlane) : start.clone().multiplyScalar(0),
      pointerId: event.pointerId,
    };
    this.viewport.canvas.style.cursor = 'grabbing';
    event.stopPropagation();
  }

  onPointerMove_(event) {
    const drag = this.drag;
    if (drag) {
      if (event.pointerId !== drag.pointerId) return;
      const hit = this.viewport.pointOnViewPlane(event.clientX, event.clientY, drag.planePoint);
      if (!hit) return;
      const to = hit.add(drag.offset).toArray();
      this.viewport.setMarkerPosition(drag.id, to);
      this.moveStream.push({ id: drag.id, to, gesture: drag.gesture });
      this.setHover_(drag.id);
      return;
    }
    if (event.buttons !== 0 || !this.shownPositions) return;
    this.setHover_(this.twist.picking ? null : this.viewport.pickControlPoint(event.clientX, event.clientY));
  }

  onPointerUp_(event) {
    if (this.drag) {
      if (event.pointerId === this.drag.pointerId) this.endDrag_();
      return;
    }
    const press = this.press;
    this.press = null;
    if (!press || event.button !== 0) return;
    const isClick = Math.hypot(event.clientX - press.x, event.clientY - press.y) <= CLICK_SLOP_PX;
    if (!isClick) return;
    if (this.twist.picking) {
      const inside = document.getElementById('pick-inside').checked;
      const point = this.viewport.pickMeshPoint(event.clientX, event.clientY, { inside });
      if (point) this.twist.setPicked(point.toArray());
      else toast('Click on the mesh to place the axis end.', 'warning');
    } else if (!this.viewport.gizmoHot && !this.viewport.gizmoDragging) {
      this.viewport.setSelected(null);
    }
  }

  endDrag_() {
    const drag = this.drag;
    if (!drag) return;
    this.drag = null;
    this.viewport.controls.enabled = true;
    if (this.viewport.canvas.hasPointerCapture?.(drag.pointerId)) this.viewport.canvas.releasePointerCapture(drag.pointerId);
    this.viewport.canvas.style.cursor = '';
    this.snapMarkerWhenIdle_(drag.id);
  }

  /** After a drag: once its last move is answered, show the server's pose of the point. */
  async snapMarkerWhenIdle_(id) {
    await this.moveStream.whenIdle();
    const point = this.client.mesh?.controlPoints[id];
    if (point && !this.drag && !this.viewport.gizmoDragging) this.viewport.setMarkerPosition(id, point.position);
  }

  setHover_(id) {
    this.viewport.setHovered(id);
    const info = document.getElementById('hover-info');
    const point = id === null ? null : this.client.mesh?.controlPoints[id];
    info.textContent = point
      ? `${point.kind} point #${point.id} at (${point.position.map((c) => c.toFixed(3)).join(', ')})`
      : '';
  }

  // ---- hooks for tests and scripts (web_client/README.md) -----------------------------------

  exposeHooks_() {
    const client = this.client;
    const viewport = this.viewport;
    Object.assign(this.hooks, {
      client,
      viewport,
      meshId: () => this.meshId,
      status: () => client.status,
      meshState: () => client.meshState,
      revision: () => client.mesh?.revision ?? null,
      positions: () => (client.mesh?.positions ? client.mesh.positions.slice() : null),
      drawnPositions: () => viewport.mesh?.geometry.attributes.position.array.slice() ?? null,
      controlPoints: () => client.mesh?.controlPoints.map((p) => ({ ...p })) ?? [],
      pagePositionOf: (id) => {
        const p = viewport.markerPosition(id);
        return p ? viewport.toPage(p) : null;
      },
      pagePositionOfPoint: (xyz) => viewport.toPage({ x: xyz[0], y: xyz[1], z: xyz[2] }),
      pixelStats: () => viewport.pixelStats(),
      /** The mesh alone rendered now: {width, height, rgba} (base64 of the RGBA rows, bottom first). */
      meshPixels: () => {
        const { width, height, pixels } = viewport.readMeshPixels();
        let text = '';
        for (let k = 0; k < pixels.length; k += 0x8000) text += String.fromCharCode(...pixels.subarray(k, k + 0x8000));
        return { width, height, rgba: btoa(text) };
      },
      /** The last vertex buffer update: {changed, position, normal} (the GPU update ranges), or null. */
      lastPositionUpdate: () => viewport.lastPositionUpdate ?? null,
      latencyMs: () => client.latencyMs(),
      readOnly: () => this.readOnly,
      /** Resolves with true once every command the page sent has been answered (false after 10 s). */
      idle: async () => {
        await Promise.all([this.moveStream.whenIdle(), this.twist.whenIdle()]);
        for (let i = 0; i < 1000 && client.pendingCount > 0; ++i) await new Promise((r) => setTimeout(r, 10));
        return client.pendingCount === 0;
      },
    });
  }
}
