// A client for the deformd wire protocol (protocol/PROTOCOL.md), version 2: one WebSocket bound
// to one mesh (`/ws?mesh=ID`), the mesh's current state (positions, triangles, control points,
// revision) kept exactly as the server's, automatic reconnection, and requests as promises.
// Each connection starts with {"op":"hello","version":2}. On the wire a control point is always
// `point` (in commands and in the server's poses) and `id` is always a request id; every server
// text message has a `type`: "reply" and "error" answer the oldest request not answered yet
// (the server answers in order), "metadata", "update", "state", "mesh_state" and "presence" are
// pushes.
// Works in browsers and in Node (pass a WebSocket constructor, e.g. from the `ws` package or
// Node 22's global one). The page uses it; other tools may import it.

import { EditJournal } from './edit_journal.js';
import {
  applyCompact, compactFramesReady, decodeFrame, FRAME_COMPACT, FRAME_DELTA, FRAME_POSITIONS, FRAME_TRIANGLES,
} from './frames.js';
import { redactToken, webSocketProtocols } from './token.js';

export {
  applyCompact, compactFramesReady, decodeFrame, FrameError, FRAME_COMPACT, FRAME_DELTA, FRAME_POSITIONS,
  FRAME_TRIANGLES,
} from './frames.js';

export const PROTOCOL_VERSION = 2;

/** A request the server rejected (`code` is one of PROTOCOL.md 1.4), or `disconnected`. */
export class ProtocolError extends Error {
  constructor(code, message) {
    super(message);
    this.name = 'ProtocolError';
    this.code = code;
  }
}

const EDIT_OPS = new Set(['move', 'rotate', 'scale', 'twist', 'undo', 'redo', 'reset']);
const PUSH_TYPES = new Set(['metadata', 'update', 'state', 'mesh_state', 'presence']);
const ANSWER_TYPES = new Set(['reply', 'error']);
const LATENCY_SAMPLES = 64;

/**
 * Events (CustomEvent, payload in `detail`):
 * - `status`     {status: 'connecting'|'open'|'reconnecting'|'closed', retryInMs?, reason?, role?}
 * - `connectfailed` {code, everConnected} a WebSocket closed before it opened (close code 1006
 *                                        for a refused upgrade: a wrong or missing token, a
 *                                        foreign origin, or no server); ask GET /api/access why
 * - `meshstate`  {state: 'precomputing'|'ready'|'failed'|'deleted'|'missing', stage?, progress?, error?}
 * - `metadata`   {mesh}                  new METADATA (after every open, reconnects included)
 * - `triangles`  {mesh}                  the triangles changed (first open, or another mesh)
 * - `positions`  {revision, ids}         positions applied in place; ids: Uint32Array of the
 *                                        changed vertices (DELTA), or null (all: POSITIONS)
 * - `points`     {points, revision, by}  control point poses changed, as the server sent them:
 *                                        points [{point, position, frame}] (by: session id,
 *                                        'http', 'self', or 'state')
 * - `update`     {message, commands, revision, baseRevision, by}  another client's edit batch
 *                                        (PROTOCOL.md 1.2): `commands` are the commands it
 *                                        applied, in order, as the command log writes them
 *                                        (`point` names control points; no request id, no mesh):
 *                                        commands.length == revision - baseRevision, so the
 *                                        updates, chained by baseRevision, are a replayable log
 *                                        (with `deformd apply` or POST .../commands). A `state`
 *                                        instead of updates (a connection that fell behind) stands
 *                                        for commands this client was not sent: its `points`
 *                                        event says by 'state'; GET /api/meshes/{id}/history has them.
 * - `edited`     {op, revision, undone, redone}  this client's own edit was applied (its reply;
 *                                        an undo's `undone` / a redo's `redone`: the history
 *                                        entry {revision, op, commands, by} it took back / again)
 * - `notice`     {message, level}        something the user should know (words, not codes)
 * - `presence`   {sessions}              who has the mesh open ([{session, name, role}], this
 *                                        client included; only with options.presence)
 * - `protocolerror` {error}              a server message this client could not use
 */
export class DeformdClient extends EventTarget {
  /**
   * @param {object} options
   * @param {string} options.url  WebSocket URL of the server's /ws endpoint (e.g. ws://127.0.0.1:8080/ws)
   * @param {string} options.mesh the mesh to open (bound in the URL: /ws?mesh=ID)
   * @param {Function} [options.WebSocket] WebSocket constructor (default: globalThis.WebSocket)
   * @param {string|null} [options.token] access token, offered as the subprotocol
   *   `deformd.bearer.TOKEN` next to `deformd` (browsers cannot set headers on a WebSocket);
   *   `client.token` may be changed, the next (re)connect uses it
   * @param {boolean} [options.reconnect=true] reconnect with backoff when the connection drops
   * @param {boolean} [options.resendUnacknowledged=true] after a reconnect, send again the edits
   *   the server never answered when it is at the revision this client last knew (none of them
   *   was applied; see edit_journal.js). Acknowledged edits are never sent again.
   * @param {string|null} [options.name] a name the others see in their presence lists (1 to
   *   64 bytes, no control characters); `setName()` changes it
   * @param {boolean} [options.presence=false] ask for presence pushes (the `presence` event)
   * @param {boolean} [options.compact=true] ask for COMPACT frames during gestures (PROTOCOL.md
   *   1.2: quantised offsets while a big drag or twist goes on, exact positions once it
   *   settles), when this runtime can decode them (compactFramesReady)
   * @param {number} [options.minRetryMs=200] @param {number} [options.maxRetryMs=5000]
   */
  constructor({ url, mesh, WebSocket: WebSocketImpl = globalThis.WebSocket, token = null, reconnect = true,
    resendUnacknowledged = true, name = null, presence = false, compact = true, minRetryMs = 200,
    maxRetryMs = 5000 } = {}) {
    super();
    if (!url) throw new TypeError('DeformdClient: options.url is required');
    if (!mesh) throw new TypeError('DeformdClient: options.mesh is required');
    if (!WebSocketImpl) throw new TypeError('DeformdClient: no WebSocket implementation');
    this.url = url;
    this.meshId = mesh;
    this.WebSocketImpl = WebSocketImpl;
    this.token = token || null;
    this.reconnect = reconnect;
    this.resendUnacknowledged = resendUnacknowledged;
    this.minRetryMs = minRetryMs;
    this.maxRetryMs = maxRetryMs;
    this.name = name || null;
    this.wantsPresence = presence;
    this.wantsCompact = compact;
    /** Who has the mesh open (the last presence push): [{session, name, role}], [] before. */
    this.presence = [];

    /** 'idle' | 'connecting' | 'open' | 'reconnecting' | 'closed' */
    this.status = 'idle';
    /** Server session id (from hello), null when not connected. */
    this.session = null;
    /** The protocol version the server's hello reply names (2), null before. */
    this.protocolVersion = null;
    /** Server limits (from hello). */
    this.limits = {};
    /** What this connection may do, from hello: 'edit' | 'read' (null before, or from a server without access control). */
    this.role = null;
    /** Mesh state: null until the first METADATA; see the `metadata` event. */
    this.mesh = null;
    /** 'unknown' | 'precomputing' | 'ready' | 'failed' | 'deleted' | 'missing' */
    this.meshState = 'unknown';

    this.socket_ = null;
    this.pending_ = []; // FIFO of {message, sentAt, resolve, reject}: replies come in order
    this.nextRequestId_ = 1;
    this.retries_ = 0;
    this.retryTimer_ = null;
    this.stopped_ = false;
    this.latencies_ = [];
    this.frameTimes_ = [];
    this.journal_ = new EditJournal();
    this.everConnected_ = false;
    this.metadataRevision_ = null;
    this.reopenPlan_ = null; // the journal's plan from the last METADATA, carried out after its POSITIONS
    this.opening_ = false; // from a connection's open to its mesh's first POSITIONS: edits wait
  }

  /** Connects (and keeps reconnecting until close()). Resolves once the mesh is ready. */
  connect() {
    this.stopped_ = false;
    this.openSocket_();
    return this.whenReady();
  }

  /** Resolves when the mesh is ready and its positions are loaded (rejects if it cannot be). */
  whenReady() {
    if (this.meshState === 'ready' && this.mesh?.positions) return Promise.resolve(this.mesh);
    return new Promise((resolve, reject) => {
      const onPositions = () => {
        if (this.meshState !== 'ready' || !this.mesh?.positions) return;
        cleanup();
        resolve(this.mesh);
      };
      const onState = (event) => {
        const { state, error } = event.detail;
        if (state === 'failed' || state === 'missing' || state === 'deleted') {
          cleanup();
          reject(new ProtocolError(error?.code ?? state, error?.message ?? `mesh ${this.meshId}: ${state}`));
        }
      };
      const onStatus = (event) => {
        if (event.detail.status === 'closed') {
          cleanup();
          reject(new ProtocolError('disconnected', 'the client was closed'));
        }
      };
      const cleanup = () => {
        this.removeEventListener('positions', onPositions);
        this.removeEventListener('meshstate', onState);
        this.removeEventListener('status', onStatus);
      };
      this.addEventListener('positions', onPositions);
      this.addEventListener('meshstate', onState);
      this.addEventListener('status', onStatus);
    });
  }

  /**
   * Sets the name the others see (null keeps the server's; it holds for later reconnects).
   * Resolves with the hello reply, or at once when not connected.
   */
  async setName(name) {
    this.name = name || null;
    if (this.status !== 'open' || !this.session || !this.name) return null;
    return this.request({ op: 'hello', name: this.name });
  }

  /** Closes the connection for good (no reconnect). */
  close() {
    this.stopped_ = true;
    clearTimeout(this.retryTimer_);
    this.retryTimer_ = null;
    if (this.socket_) {
      const socket = this.socket_;
      this.socket_ = null;
      detach(socket);
      socket.close(1000, 'client closed');
    }
    this.failPending_('the client was closed');
    this.setStatus_('closed');
  }

  /**
   * Sends one request as it is (protocol version 2: name control points `point`) and resolves
   * with its reply, the server's `{"type":"reply", ...}` message (rejects with ProtocolError on
   * an error reply or a lost connection). A request id (`id`) is added unless it has one.
   */
  request(message) {
    const socket = this.socket_;
    if (!socket || socket.readyState !== 1 || this.status !== 'open') {
      return Promise.reject(new ProtocolError('disconnected', 'not connected to the server'));
    }
    if (this.opening_ && EDIT_OPS.has(message.op)) {
      // Edits left unanswered by the last connection go first (afterOpen_).
      return Promise.reject(new ProtocolError('disconnected', 'opening the mesh again'));
    }
    const outgoing = { ...message };
    if (outgoing.id === undefined) outgoing.id = this.nextRequestId_++;
    return new Promise((resolve, reject) => {
      this.pending_.push({ message: outgoing, sentAt: now(), resolve, reject });
      socket.send(JSON.stringify(outgoing));
    });
  }

  /**
   * Moves control points: points = [{point, to:[x,y,z]} | {point, by:[dx,dy,dz]}]. `id` is
   * taken for `point` too (as the page's control points name themselves); on the wire it is
   * always {"op":"move","points":[{"point":12,"to":[...]}],"id":REQUEST_ID}.
   */
  move(points, { gesture } = {}) {
    return this.request(withGesture({ op: 'move', points: points.map(wirePoint) }, gesture));
  }

  /**
   * Turns control point `point`'s frame by `angle` radians about `axis` (through the point):
   * {"op":"rotate","point":12,"axis":[...],"angle":0.5,"id":REQUEST_ID}. With an array of
   * points and a `pivot` [x,y,z], turns them all about the pivot, positions and frames, in one
   * command: {"op":"rotate","points":[3,7],"axis":[...],"angle":0.5,"pivot":[...]}.
   */
  rotate(point, axis, angle, { gesture, pivot } = {}) {
    return this.request(withGesture({ op: 'rotate', ...pointsField(point), axis, angle, ...pivotField(pivot) }, gesture));
  }

  /**
   * Scales control point `point`'s frame by `factor` (a number or [fx, fy, fz]):
   * {"op":"scale","point":12,"factor":1.2,"id":REQUEST_ID}; several points about a `pivot` as
   * rotate().
   */
  scale(point, factor, { gesture, pivot } = {}) {
    return this.request(withGesture({ op: 'scale', ...pointsField(point), factor, ...pivotField(pivot) }, gesture));
  }

  /**
   * Twists about the axis from -> to by `angle` radians (PROTOCOL.md 1.2; `options` may hold
   * start_angle/end_angle instead of angle, region, limits, ramp, falloff, mask). Within one
   * gesture a twist is absolute: scrub the angle with the same gesture id.
   */
  twist(from, to, angle, { gesture, ...options } = {}) {
    const message = { op: 'twist', from, to, ...options };
    if (angle !== undefined && angle !== null) message.angle = angle;
    return this.request(withGesture(message, gesture));
  }

  undo() { return this.request({ op: 'undo' }); }
  redo() { return this.request({ op: 'redo' }); }
  reset() { return this.request({ op: 'reset' }); }

  /** Number of requests sent and not answered yet. */
  get pendingCount() { return this.pending_.length; }

  /** Median command round trip over the last replies, in ms (null before the first). */
  latencyMs() {
    if (this.latencies_.length === 0) return null;
    const sorted = [...this.latencies_].sort((a, b) => a - b);
    return sorted[Math.floor(sorted.length / 2)];
  }

  /** Position frames (POSITIONS or DELTA) applied during the last second. */
  framesPerSecond() {
    const cutoff = now() - 1000;
    while (this.frameTimes_.length && this.frameTimes_[0] < cutoff) this.frameTimes_.shift();
    return this.frameTimes_.length;
  }

  // ---- connection ---------------------------------------------------------------------------

  openSocket_() {
    clearTimeout(this.retryTimer_);
    this.retryTimer_ = null;
    const separator = this.url.includes('?') ? '&' : '?';
    const token = this.token;
    let socket;
    try {
      // The token only ever goes in the subprotocol list, never in the URL.
      const protocols = webSocketProtocols(token);
      const url = `${this.url}${separator}mesh=${encodeURIComponent(this.meshId)}`;
      socket = protocols.length ? new this.WebSocketImpl(url, protocols) : new this.WebSocketImpl(url);
    } catch (error) {
      this.scheduleReconnect_(redactToken(error?.message ?? error, token));
      return;
    }
    this.socket_ = socket;
    socket.opened_ = false;
    socket.binaryType = 'arraybuffer';
    this.setStatus_(this.everConnected_ ? 'reconnecting' : 'connecting');
    socket.onopen = () => { socket.opened_ = true; this.onOpen_(); };
    socket.onmessage = (event) => this.onMessage_(event.data);
    socket.onerror = () => {
      // An open socket's close event carries what we need. A handshake that failed (a refused
      // upgrade is a non-101 answer) ends here: browsers send close 1006 next, Node 20's
      // WebSocket may send nothing more, so this is the end of the attempt either way.
      if (socket.opened_ || this.socket_ !== socket) return;
      detach(socket);
      try { socket.close(); } catch { /* not open */ }
      this.onClose_({ code: 1006 });
    };
    socket.onclose = (event) => {
      if (this.socket_ === socket) this.onClose_(event);
    };
  }

  async onOpen_() {
    this.everConnected_ = true;
    this.retries_ = 0;
    this.status = 'open';
    this.opening_ = true;
    try {
      const compact = this.wantsCompact && await compactFramesReady;
      const hello = await this.request({
        op: 'hello', version: PROTOCOL_VERSION,
        ...(this.name ? { name: this.name } : {}), ...(this.wantsPresence ? { presence: true } : {}),
        ...(compact ? { compact: true } : {}),
      });
      this.session = hello.session ?? null;
      this.protocolVersion = hello.version ?? null;
      this.limits = hello.limits ?? {};
      this.role = hello.role ?? null;
      this.setStatus_('open', { server: hello.server, role: this.role });
      const reply = await this.request({ op: 'open', mesh: this.meshId });
      this.setMeshState_({ state: reply.state ?? 'ready', progress: reply.state === 'ready' ? 1 : 0 });
    } catch (error) {
      if (error.code === 'disconnected') return;
      if (error.code === 'unknown_mesh') {
        this.setMeshState_({ state: 'missing', error: { code: error.code, message: error.message } });
      } else if (error.code === 'not_ready') {
        this.setMeshState_({ state: 'failed', error: { code: error.code, message: error.message } });
      } else if (error.code === 'mesh_moved') {
        // A cluster's instance that is handing the mesh over: try again (through the proxy).
        this.socket_?.close(1000, 'mesh moved');
      } else {
        this.emit_('protocolerror', { error });
      }
    }
  }

  onClose_(event) {
    const socket = this.socket_;
    if (socket === null) return;
    this.socket_ = null;
    this.session = null;
    this.opening_ = false;
    if (this.presence.length > 0) {
      this.presence = [];
      this.emit_('presence', { sessions: this.presence });
    }
    this.journal_.dropped(this.pending_.filter((entry) => EDIT_OPS.has(entry.message.op)).map((entry) => entry.message));
    this.failPending_('the connection to the server was lost');
    if (this.stopped_) return;
    if (!socket.opened_) {
      // Refused before the upgrade (or no server): the listener may stop us (close()) here.
      this.emit_('connectfailed', { code: event?.code ?? null, everConnected: this.everConnected_ });
      if (this.stopped_) return;
    }
    const reason = event?.code === 1001 ? 'the server closed the idle connection'
      : event?.code === 1009 ? 'a message was too large'
        : event?.code === 1012 ? 'the mesh moved to another server' : 'connection lost';
    this.scheduleReconnect_(reason);
  }

  scheduleReconnect_(reason) {
    if (!this.reconnect || this.stopped_) {
      this.setStatus_('closed', { reason });
      return;
    }
    const base = Math.min(this.maxRetryMs, this.minRetryMs * 2 ** this.retries_);
    const delay = Math.round(base * (0.75 + 0.5 * Math.random()));
    this.retries_ = Math.min(this.retries_ + 1, 16);
    this.setStatus_('reconnecting', { retryInMs: delay, reason });
    this.retryTimer_ = setTimeout(() => this.openSocket_(), delay);
  }

  failPending_(why) {
    const pending = this.pending_;
    this.pending_ = [];
    for (const entry of pending) entry.reject(new ProtocolError('disconnected', why));
  }

  // ---- incoming -----------------------------------------------------------------------------

  onMessage_(data) {
    if (typeof data === 'string') {
      let message;
      try {
        message = JSON.parse(data);
      } catch {
        this.emit_('protocolerror', { error: new Error('server sent text that is not JSON') });
        return;
      }
      this.onText_(message);
    } else {
      this.onBinary_(data instanceof ArrayBuffer ? data : toArrayBuffer(data));
    }
  }

  onText_(message) {
    const type = message && typeof message === 'object' ? message.type : undefined;
    if (PUSH_TYPES.has(type)) {
      switch (type) {
        case 'metadata': this.onMetadata_(message); break;
        case 'update': this.onUpdate_(message); break;
        case 'state': this.onState_(message); break;
        case 'mesh_state': this.onMeshState_(message); break;
        case 'presence':
          if (message.mesh === this.meshId && Array.isArray(message.sessions)) {
            this.presence = message.sessions;
            this.emit_('presence', { sessions: this.presence });
          }
          break;
      }
      return;
    }
    const text = () => JSON.stringify(message).slice(0, 200);
    if (!ANSWER_TYPES.has(type)) {
      if (type !== undefined) return; // a push this client does not know yet: ignored
      // No "type": not protocol version 2. An error still answers (e.g. a server that refuses
      // hello version 2), so that the request does not wait for ever.
      this.emit_('protocolerror', { error: new Error(`a server message without "type" (not protocol version 2): ${text()}`) });
      if (!message?.error || this.pending_.length === 0) return;
    }
    const entry = this.pending_.shift();
    if (!entry) {
      this.emit_('protocolerror', { error: new Error(`unexpected reply: ${text()}`) });
      return;
    }
    if (message.id !== undefined && message.id !== null && message.id !== entry.message.id) {
      // Replies come in order: another id is a server bug; the oldest request takes it anyway.
      this.emit_('protocolerror', { error: new Error(`reply for request ${JSON.stringify(message.id)} while request ${JSON.stringify(entry.message.id)} waits`) });
    }
    if (type !== 'reply' || message.error) {
      const error = message.error ?? {};
      entry.reject(new ProtocolError(error.code ?? 'internal', error.message ?? 'error'));
      return;
    }
    if (EDIT_OPS.has(entry.message.op)) {
      this.onEditReply_(entry, message);
      this.emit_('edited', {
        op: entry.message.op, revision: message.revision, undone: message.undone ?? null, redone: message.redone ?? null,
      });
    }
    entry.resolve(message);
  }

  onEditReply_(entry, reply) {
    this.latencies_.push(now() - entry.sentAt);
    if (this.latencies_.length > LATENCY_SAMPLES) this.latencies_.shift();
    this.journal_.saw(reply.revision);
    if (this.mesh && Array.isArray(reply.points) && reply.points.length) {
      this.applyPoses_(reply.points);
      this.emit_('points', { points: reply.points, revision: reply.revision, by: 'self' });
    }
  }

  onMetadata_(message) {
    if (message.mesh !== this.meshId) return;
    const previous = this.mesh;
    const vertexCount = message.vertices;
    const keepPositions = previous?.vertexCount === vertexCount;
    const mesh = {
      id: message.mesh,
      // The revision of `positions`: set by the POSITIONS frame that follows.
      revision: keepPositions ? previous.revision : null,
      vertexCount,
      faceCount: message.faces,
      bbox: message.bbox,
      controlPointCounts: message.control_point_counts,
      // `id` here is the control point's number: the wire's `point`.
      controlPoints: message.control_points.map((p) => ({
        id: p.point,
        kind: p.kind,
        restPosition: p.rest_position,
        position: p.position,
        frame: p.frame,
        radius: p.radius,
      })),
      timingsMs: message.timings_ms,
      // Kept across reconnects when the shape is the same, so views can keep their buffers.
      positions: keepPositions ? previous.positions : null,
      triangles: previous?.faceCount === message.faces ? previous.triangles : null,
    };
    this.mesh = mesh;
    this.metadataRevision_ = message.revision;
    this.reopenPlan_ = this.journal_.reopened(message.revision);
    this.emit_('metadata', { mesh });
  }

  onBinary_(buffer) {
    const receivedAt = now();
    let frame;
    try {
      frame = decodeFrame(buffer);
    } catch (error) {
      this.emit_('protocolerror', { error });
      return;
    }
    const mesh = this.mesh;
    if (!mesh || frame.mesh !== mesh.id) return;
    if (frame.vertexCount !== mesh.vertexCount) {
      this.emit_('protocolerror', { error: new Error(`frame for ${frame.vertexCount} vertices, mesh has ${mesh.vertexCount}`) });
      return;
    }
    if (frame.type === FRAME_TRIANGLES) {
      const changed = !mesh.triangles || !equalArrays(mesh.triangles, frame.indices);
      if (changed) mesh.triangles = frame.indices.slice();
      if (changed) this.emit_('triangles', { mesh });
      return;
    }
    if (frame.type === FRAME_POSITIONS) {
      if (!mesh.positions) mesh.positions = new Float32Array(3 * mesh.vertexCount);
      mesh.positions.set(frame.positions);
      mesh.revision = frame.revision;
      mesh.exact = null;
      this.frameApplied_(frame.revision, null, receivedAt);
      return;
    }
    // The exact positions: after a COMPACT frame they are kept apart from the shown ones
    // (PROTOCOL.md 1.2), and DELTA and COMPACT frames apply to them.
    const exactRevision = mesh.exact ? mesh.exactRevision : mesh.revision;
    if (!mesh.positions || frame.baseRevision !== exactRevision) {
      // PROTOCOL.md 1.2: a gap is a bug. Get a clean state by opening again.
      this.emit_('protocolerror', { error: new Error(`frame from revision ${frame.baseRevision} while at ${exactRevision}: reopening`) });
      this.request({ op: 'open', mesh: this.meshId }).catch(() => {});
      return;
    }
    if (frame.type === FRAME_COMPACT) {
      if (!mesh.exact) {
        mesh.exact = mesh.positions.slice();
        mesh.exactRevision = mesh.revision;
      }
      if (!applyCompact(frame, mesh.exact, mesh.positions)) {
        this.emit_('protocolerror', { error: new Error('COMPACT frame beyond the float range') });
        return;
      }
      mesh.revision = frame.revision;
      // The shown positions differ from the exact ones in the frame's range only.
      const count = frame.q.length / 4;
      const ids = 2 * count < mesh.vertexCount ? rangeIds(frame.first, count) : null;
      this.frameApplied_(frame.revision, ids, receivedAt);
      return;
    }
    if (frame.type === FRAME_DELTA) {
      const { ids, positions } = frame;
      const target = mesh.exact ?? mesh.positions;
      for (let k = 0; k < ids.length; ++k) {
        const i = 3 * ids[k];
        target[i] = positions[3 * k];
        target[i + 1] = positions[3 * k + 1];
        target[i + 2] = positions[3 * k + 2];
      }
      mesh.revision = frame.revision;
      if (mesh.exact) {
        // The gesture settled: what was shown approximately is exact again everywhere.
        mesh.positions.set(mesh.exact);
        mesh.exact = null;
        this.frameApplied_(frame.revision, null, receivedAt);
        return;
      }
      this.frameApplied_(frame.revision, ids, receivedAt);
    }
  }

  /** `receivedAt`: now() when the frame arrived; the 'positions' event carries it. */
  frameApplied_(revision, ids, receivedAt) {
    this.frameTimes_.push(now());
    if (this.frameTimes_.length > 1000) this.frameTimes_.shift();
    if (this.meshState !== 'ready') this.setMeshState_({ state: 'ready', progress: 1 });
    if (ids === null && this.metadataRevision_ === revision) {
      this.metadataRevision_ = null;
      this.afterOpen_();
    }
    this.emit_('positions', { revision, ids, receivedAt });
  }

  /**
   * After the POSITIONS that follows METADATA: edits may go out again. When the connection
   * dropped with edits unanswered, send them again if none was applied, else say they were not.
   */
  afterOpen_() {
    this.opening_ = false;
    const plan = this.reopenPlan_;
    this.reopenPlan_ = null;
    if (!plan) return;
    const { outcome, knownRevision, serverRevision } = plan;
    const resend = this.resendUnacknowledged ? plan.resend : [];
    const notSent = this.resendUnacknowledged ? plan.dropped : [...plan.dropped, ...plan.resend];
    if (outcome === 'behind') {
      this.emit_('notice', {
        level: 'warning',
        message: `The server is at revision ${serverRevision}, behind revision ${knownRevision} this page had seen: ` +
          'it lost edits (restarted without its data?). Showing its current state.',
      });
    } else if (notSent.length > 0) {
      const why = outcome === 'ahead'
        ? `the mesh changed meanwhile (revision ${knownRevision} to ${serverRevision}), so they may have been applied`
        : outcome === 'first' ? 'the mesh had not been opened yet' : 'sending edits again is off';
      this.emit_('notice', {
        level: 'warning',
        message: `${plural(notSent.length, 'edit')} sent as the connection dropped got no answer and ${why}: ` +
          'not sent again. Showing the server\'s state.',
      });
    }
    if (resend.length > 0) this.resend_(resend);
  }

  /** Sends again, in order, the edits the last connection left unanswered (none was applied). */
  resend_(commands) {
    this.emit_('notice', { level: 'info', message: `Reconnected: sending again ${plural(commands.length, 'edit')} the server had not confirmed.` });
    Promise.allSettled(commands.map((command) => this.request(command))).then((results) => {
      const failed = results.find((r) => r.status === 'rejected' && r.reason?.code !== 'disconnected');
      if (failed) this.emit_('notice', { level: 'error', message: `Could not send an edit again: ${failed.reason.message}` });
    });
  }

  onUpdate_(message) {
    if (message.mesh !== this.meshId || !this.mesh) return;
    this.journal_.saw(message.revision);
    if (Array.isArray(message.points) && message.points.length) {
      this.applyPoses_(message.points);
      this.emit_('points', { points: message.points, revision: message.revision, by: message.by });
    }
    const commands = Array.isArray(message.commands) ? message.commands : [];
    this.emit_('update', { message, commands, revision: message.revision, baseRevision: message.base_revision, by: message.by });
  }

  onState_(message) {
    if (message.mesh !== this.meshId || !this.mesh) return;
    this.journal_.saw(message.revision); // coalesced: stands for the updates it replaced
    this.applyPoses_(message.points ?? []);
    this.emit_('points', { points: message.points ?? [], revision: message.revision, by: 'state' });
  }

  onMeshState_(message) {
    if (message.mesh !== this.meshId) return;
    this.setMeshState_({ state: message.state, stage: message.stage, progress: message.progress, error: message.error });
  }

  applyPoses_(points) {
    const list = this.mesh.controlPoints;
    for (const p of points) {
      const cp = list[p.point];
      if (!cp) continue;
      if (p.position) cp.position = p.position;
      if (p.frame) cp.frame = p.frame;
    }
  }

  setMeshState_(detail) {
    this.meshState = detail.state;
    this.emit_('meshstate', detail);
  }

  setStatus_(status, extra = {}) {
    this.status = status;
    this.emit_('status', { status, ...extra });
  }

  emit_(type, detail) {
    this.dispatchEvent(new CustomEvent(type, { detail }));
  }
}

/** A move's point as the wire has it: `point` names the control point (`id` taken for it). */
function wirePoint(p) {
  if (!p || typeof p !== 'object' || p.point !== undefined || p.id === undefined) return p;
  const { id, ...rest } = p;
  return { point: id, ...rest };
}

function pointsField(point) {
  return Array.isArray(point) ? { points: [...point] } : { point };
}

function pivotField(pivot) {
  return pivot ? { pivot: [...pivot] } : {};
}

function withGesture(message, gesture) {
  if (gesture !== undefined && gesture !== null) message.gesture = gesture;
  return message;
}

function plural(count, noun) {
  return `${count} ${noun}${count === 1 ? '' : 's'}`;
}

function rangeIds(first, count) {
  const ids = new Uint32Array(count);
  for (let k = 0; k < count; ++k) ids[k] = first + k;
  return ids;
}

function equalArrays(a, b) {
  if (a.length !== b.length) return false;
  for (let i = 0; i < a.length; ++i) if (a[i] !== b[i]) return false;
  return true;
}

function detach(socket) {
  socket.onopen = socket.onmessage = socket.onclose = null;
  socket.onerror = () => {};
}

function toArrayBuffer(data) {
  // Node's `ws` delivers Buffers (or arrays of them) unless binaryType is 'arraybuffer'.
  if (ArrayBuffer.isView(data)) return data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  return data;
}

function now() {
  return globalThis.performance?.now() ?? Date.now();
}
