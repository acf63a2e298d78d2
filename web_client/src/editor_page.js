// The editor: one mesh, its control points and the twist tool, kept live over one WebSocket.
// With a read token (role `read`) it is view only: the mesh shows and follows others' edits,
// every editing control is disabled.

import { DeformdClient } from './client.js';
import { Collaboration, storedName } from './collaboration.js';
import { HelpDialog } from './help_dialog.js';
import { InfluenceView } from './influence.js';
import { actionOf, currentLayout, keysFor } from './keymap.js';
import { describeError, toast } from './messages.js';
import { TransformTool } from './transform_tool.js';
import { TwistTool } from './twist_tool.js';
import { MARKER_KINDS, Viewport } from './viewport.js';
import { STAGE_WORDS } from './stages.js';

/** The view directions of the view actions (from the mesh towards the camera). */
const VIEW_DIRECTIONS = {
  'view-front': [0, 0, 1], 'view-back': [0, 0, -1], 'view-right': [1, 0, 0],
  'view-left': [-1, 0, 0], 'view-top': [0, 1, 0], 'view-bottom': [0, -1, 0],
};

const STATUS_WORDS = { idle: '', connecting: 'Connecting…', open: 'Connected', reconnecting: 'Reconnecting…', closed: 'Offline' };
const CLICK_SLOP_PX = 4;
// Below this width the panel starts collapsed.
const NARROW_PX = 900;

export class EditorPage {
  constructor({ meshId, api, access, wsUrl, hooks }) {
    this.meshId = meshId;
    this.api = api;
    this.access = access;
    this.hooks = hooks;
    this.section = document.getElementById('editor-page');
    this.abort = new AbortController();
    this.client = new DeformdClient({
      url: wsUrl, mesh: meshId, token: access.token(), name: storedName(), presence: true,
    });
    this.readOnly = access.readOnly; // hello's role decides once connected
    this.viewport = null;
    this.shownPositions = null; // the positions array the viewport draws
    this.markersStale = true;
    this.framed = false;
    this.press = null; // pointer down not on a marker: {x, y} to tell clicks from orbits
    this.gestureCount = 0;
    this.twisted = false; // a twist changed the surface since the last reset: markers greyed
  }

  start() {
    this.section.hidden = false;
    this.hooks.page = 'editor';
    document.title = `deformd: ${this.meshId}`;
    document.getElementById('mesh-title').textContent = this.meshId;
    document.getElementById('mesh-title').title = this.meshId;
    this.viewport = new Viewport(document.getElementById('view'));
    this.twist = new TwistTool({
      client: this.client,
      viewport: this.viewport,
      newGesture: () => this.newGesture_('twist'),
      onError: (error) => this.reportCommandError_(error),
      signal: this.abort.signal,
      api: this.api,
      meshId: this.meshId,
      onPreview: (region) => this.showTwistPreview_(region),
    });
    this.transform = new TransformTool({
      client: this.client,
      viewport: this.viewport,
      newGesture: (kind) => this.newGesture_(kind),
      canEdit: () => this.editable_(),
      onError: (error) => this.reportCommandError_(error),
      onHover: (id) => this.setHover_(id),
      beforeEdit: () => this.twist.endGesture(),
      onSelect: () => this.influence.refresh(),
      signal: this.abort.signal,
    });
    this.influence = new InfluenceView({ api: this.api, meshId: this.meshId, viewport: this.viewport, client: this.client });
    this.help = new HelpDialog({ onLayout: () => this.updateKeyTitles_() });
    this.collaboration = new Collaboration({ client: this.client, api: this.api, meshId: this.meshId, signal: this.abort.signal });
    this.viewport.onFrame(() => {
      this.transform.flush();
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
    // Performance marks (see onPositions_): from here to the mesh's first rendered frame.
    performance.clearMarks('deformd:open');
    performance.mark('deformd:open');
    this.client.connect().catch(() => {}); // states are shown through the client's events
  }

  dispose() {
    this.abort.abort();
    this.readOnly = false;
    this.applyReadOnly_();
    clearInterval(this.readoutTimer);
    this.client.close();
    this.twist.dispose();
    this.transform.dispose();
    this.influence.dispose();
    this.collaboration.dispose();
    this.viewport.dispose();
    document.body.classList.remove('panel-collapsed');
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
      if (status !== 'open') this.transform.release();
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
    on('positions', ({ ids, receivedAt }) => this.onPositions_(ids, receivedAt));
    on('points', ({ points }) => {
      if (!this.viewport || this.markersStale) return;
      for (const p of points) { // poses as the server sends them: `point` names the control point
        if (this.transform.isDragging(p.point)) continue;
        this.viewport.setMarkerPosition(p.point, p.position, p.frame);
      }
      this.transform.refreshTyped();
      this.influence.refresh();
    });
    on('update', ({ commands }) => {
      this.twist.endGesture(); // another editor's command closed our gesture
      for (const c of commands) this.noteOp_(c?.op);
    });
    on('edited', ({ op }) => this.noteOp_(op));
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

  /** The download links: the current mesh as OBJ, PLY and GLB, and its edit log (JSON lines). */
  downloads_() {
    const id = this.meshId;
    const mesh = (format) => ({
      element: `download-${format}`,
      url: this.api.meshFileUrl(id, format),
      fileName: `${id}.${format}`,
      label: `Download the current mesh as ${format.toUpperCase()}`,
      fetch: () => this.api.download(id, format),
    });
    return [mesh('obj'), mesh('ply'), mesh('glb'), {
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
      this.transform?.release();
      this.twist?.cancelPick();
    }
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

  /**
   * Shows the client's new positions: a new mesh whole, else the changed `ids` (null: all).
   * Leaves two kinds of performance measures (User Timing, for tests and benchmarks):
   * 'deformd:open-to-first-frame' from the page's 'deformd:open' mark to the first frame
   * rendered with this mesh, and per update 'deformd:delta' from the frame's arrival
   * (`receivedAt`, performance.now()) to after the vertex buffer and normals were updated and
   * handed to WebGL, with detail {changed} (the vertex count).
   */
  onPositions_(ids, receivedAt) {
    const mesh = this.client.mesh;
    if (this.shownPositions !== mesh.positions || !this.viewport.mesh) {
      if (!this.firstFrameMarked && performance.getEntriesByName('deformd:open').length) {
        this.firstFrameMarked = true;
        this.viewport.afterNextRender(() => {
          performance.measure('deformd:open-to-first-frame', { start: 'deformd:open', detail: { vertices: mesh.vertexCount } });
        });
      }
      this.viewport.setMesh(mesh);
      this.shownPositions = mesh.positions;
      this.markersStale = true;
      if (!this.framed) {
        this.viewport.frame(mesh.bbox);
        this.framed = true;
      }
    } else {
      this.viewport.updatePositions(ids);
      this.twist.measureStretch();
      if (receivedAt !== undefined) {
        performance.measure('deformd:delta', { start: receivedAt, end: performance.now(), detail: { changed: ids ? ids.length : mesh.vertexCount } });
      }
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
    const editable = this.editable_();
    for (const id of ['undo', 'redo', 'reset']) document.getElementById(id).disabled = !editable;
    this.twist.setEnabled(editable);
    this.transform.updateGizmo();
    this.transform.refreshTyped();
  }

  editable_() {
    return !this.readOnly && this.client.status === 'open' && this.client.meshState === 'ready' && Boolean(this.shownPositions);
  }

  /** A twist leaves the points where they were while the surface moved: markers go grey. */
  noteOp_(op) {
    if (op === 'twist') this.twisted = true;
    else if (op === 'reset') this.twisted = false;
    this.viewport.setMarkersDimmed(this.twisted);
    document.getElementById('markers-note').hidden = !this.twisted;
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
    click('panel-toggle', () => this.togglePanel_());
    click('help-button', () => this.help.toggle());
    for (const button of document.querySelectorAll('.view-tools [data-action]')) {
      button.addEventListener('click', () => this.run_(button.dataset.action), { signal });
    }
    for (const kind of MARKER_KINDS) {
      const box = document.getElementById(`show-${kind}`);
      this.viewport.setMarkersVisible(kind, box.checked);
      box.addEventListener('change', () => this.viewport.setMarkersVisible(kind, box.checked), { signal });
    }
    const xray = document.getElementById('xray');
    xray.addEventListener('change', () => this.viewport.setXRay(xray.checked), { signal });
    const influence = document.getElementById('influence');
    influence.addEventListener('change', () => this.influence.setEnabled(influence.checked), { signal });
    document.getElementById('panel-toggle').hidden = false;
    this.setPanelOpen_(window.innerWidth >= NARROW_PX);
    this.updateKeyTitles_();
    window.addEventListener('keydown', (event) => {
      const target = event.target;
      const typing = target instanceof HTMLElement && (target.isContentEditable ||
        (['INPUT', 'TEXTAREA', 'SELECT'].includes(target.tagName) && target.type !== 'range' && target.type !== 'checkbox' && target.type !== 'radio'));
      if (typing || this.help.isOpen) return;
      const action = actionOf(event, currentLayout());
      if (action === null) return;
      event.preventDefault();
      this.run_(action);
    }, { signal });
  }

  /** Runs a keyboard or toolbar action (keymap.js names them). */
  run_(action) {
    const viewport = this.viewport;
    const toggle = (id) => {
      const button = document.getElementById(id);
      const on = button.getAttribute('aria-pressed') !== 'true';
      button.setAttribute('aria-pressed', String(on));
      return on;
    };
    if (action.startsWith('mode-')) this.transform.setMode(action.slice(5));
    else if (VIEW_DIRECTIONS[action]) viewport.viewFrom(VIEW_DIRECTIONS[action]);
    else if (action === 'undo' || action === 'redo') this.history_(action);
    else if (action === 'cancel') {
      if (!this.transform.cancel()) {
        this.twist.cancelPick();
        this.transform.select([]);
      }
    } else if (action === 'select-all') this.transform.selectAll();
    else if (action === 'select-none') this.transform.select([]);
    else if (action === 'influence') {
      const box = document.getElementById('influence');
      box.checked = !box.checked;
      this.influence.setEnabled(box.checked);
    } else if (action === 'frame') viewport.frame();
    else if (action === 'frame-selection') this.frameSelection_();
    else if (action === 'ortho') viewport.setOrthographic(toggle('view-ortho'));
    else if (action === 'wireframe') viewport.setShading({ wireframe: toggle('view-wireframe') });
    else if (action === 'flat') viewport.setShading({ flat: toggle('view-flat') });
    else if (action === 'xray') {
      const box = document.getElementById('xray');
      box.checked = !box.checked;
      viewport.setXRay(box.checked);
    } else if (action === 'panel') this.togglePanel_();
    else if (action === 'help') this.help.toggle();
    else if (action === 'history') this.collaboration.toggleHistory();
  }

  /** Frames the selected points (with room for their markers), or the shape without a selection. */
  frameSelection_() {
    const viewport = this.viewport;
    if (viewport.selection.size === 0) return viewport.frame();
    const min = [Infinity, Infinity, Infinity];
    const max = [-Infinity, -Infinity, -Infinity];
    for (const id of viewport.selection) {
      const p = viewport.markerPosition(id).toArray();
      for (let k = 0; k < 3; ++k) {
        min[k] = Math.min(min[k], p[k]);
        max[k] = Math.max(max[k], p[k]);
      }
    }
    const pad = 0.05 * (viewport.diagonal ?? 1);
    viewport.frame({ min: min.map((c) => c - pad), max: max.map((c) => c + pad) });
  }

  togglePanel_() {
    this.setPanelOpen_(document.body.classList.contains('panel-collapsed'));
  }

  setPanelOpen_(open) {
    document.body.classList.toggle('panel-collapsed', !open);
    document.getElementById('panel-toggle').setAttribute('aria-expanded', String(open));
  }

  /** Buttons' titles name their keys (from the keymap, in the layout chosen). */
  updateKeyTitles_() {
    const layout = currentLayout();
    for (const element of document.querySelectorAll('#editor-page [data-action], #panel-toggle, #help-button, #history-button, #undo, #redo')) {
      const action = element.dataset.action ?? { 'panel-toggle': 'panel', 'help-button': 'help', 'history-button': 'history', undo: 'undo', redo: 'redo' }[element.id];
      const keys = keysFor(action, layout);
      if (!element.dataset.baseTitle) element.dataset.baseTitle = element.title || element.textContent.trim();
      element.title = keys ? `${element.dataset.baseTitle} (${keys})` : element.dataset.baseTitle;
    }
  }

  async history_(op) {
    if (this.readOnly || this.client.status !== 'open' || this.client.meshState !== 'ready') return;
    this.twist.endGesture();
    await Promise.all([this.transform.whenIdle(), this.twist.whenIdle()]);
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
    canvas.addEventListener('pointercancel', () => this.transform.release(), { signal });
    canvas.addEventListener('pointerleave', () => {
      if (!this.transform.dragging) this.setHover_(null);
    }, { signal });
  }

  onPointerDown_(event) {
    if (event.target !== this.viewport.canvas || event.button !== 0) return;
    // A press on the gizmo's handles is the gizmo's, except with Shift/Ctrl (selection clicks).
    const modified = event.shiftKey || event.ctrlKey || event.metaKey;
    const gizmo = this.viewport.gizmoHot && !modified;
    this.press = { x: event.clientX, y: event.clientY, gizmo };
    if (this.twist.picking || gizmo || !this.shownPositions) return;
    if (!this.transform.pointerDown(event)) return;
    this.press = null;
    event.stopPropagation();
  }

  onPointerMove_(event) {
    if (this.transform.pointerMove(event)) return;
    if (event.buttons !== 0 || !this.shownPositions) return;
    this.setHover_(this.twist.picking ? null : this.viewport.pickControlPoint(event.clientX, event.clientY));
  }

  onPointerUp_(event) {
    if (this.transform.pointerUp(event)) return;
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
    } else if (!press.gizmo && !this.viewport.gizmoHot && !this.viewport.gizmoDragging) {
      this.transform.select([]); // a click on empty space
    }
  }

  setHover_(id) {
    this.viewport.setHovered(id);
    this.influence.setHovered(id);
    const info = document.getElementById('hover-info');
    const point = id === null ? null : this.client.mesh?.controlPoints[id];
    info.textContent = point
      ? `${point.kind} point #${point.id} at (${point.position.map((c) => c.toFixed(3)).join(', ')})`
      : '';
  }

  // ---- hooks for tests and scripts (web_client/README.md) -----------------------------------

  /** The twist tool's region before its first angle (null: none): it takes the mesh's colours from the influence view meanwhile. */
  showTwistPreview_(region) {
    this.influence.setSuspended(region !== null);
    if (region) this.viewport.setInfluence({ ids: region.ids, weights: region.weights });
    this.viewport.requestRender();
  }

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
      transform: this.transform,
      twist: this.twist,
      influence: this.influence,
      collaboration: this.collaboration,
      historyEntries: () => this.collaboration.entries,
      selection: () => [...viewport.selection].sort((a, b) => a - b),
      select: (ids) => this.transform.select(ids),
      /** The last transform: {kind, ids, commands (as sent), cancelled, restoredBy}. */
      lastTransform: () => this.transform.lastGesture,
      markersDimmed: () => viewport.markersDimmed,
      influencedVertices: () => viewport.influencedVertices(),
      /** Resolves with true once every command the page sent has been answered (false after 10 s). */
      idle: async () => {
        await Promise.all([this.transform.whenIdle(), this.twist.whenIdle()]);
        for (let i = 0; i < 1000 && client.pendingCount > 0; ++i) await new Promise((r) => setTimeout(r, 10));
        return client.pendingCount === 0;
      },
    });
  }
}
