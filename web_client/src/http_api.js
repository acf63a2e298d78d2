// The HTTP side of the deformd protocol (protocol/PROTOCOL.md section 3). HTTP is not versioned:
// replies and errors carry "type" ("reply" / "error"), and every control point pose ("points" of
// a reply, "control_points" of a mesh) carries `point` (read that) and the same number as a
// deprecated `id`. Command bodies name control points with `point`, as WebSocket version 2 does.

import { ProtocolError } from './client.js';
import { authorizationHeaders } from './token.js';

/** Mesh formats an upload may have, by file extension. */
export const UPLOAD_FORMATS = ['obj', 'off', 'ply', 'stl'];

/** Mesh ids: 1 to 64 characters from A-Z a-z 0-9 . _ -, not starting with '.'. */
export const MESH_ID_PATTERN = /^[A-Za-z0-9_\-][A-Za-z0-9._\-]{0,63}$/;

/** The upload format of a file name (from its extension), or null. */
export function formatOfFileName(name) {
  const match = /\.([A-Za-z0-9]+)$/.exec(name);
  const ext = match?.[1].toLowerCase();
  return UPLOAD_FORMATS.includes(ext) ? ext : null;
}

/** A mesh id made from a file name: "My Bunny (2).obj" -> "My_Bunny_2". */
export function meshIdFromFileName(name) {
  const stem = name.replace(/\.[^.]*$/, '');
  let id = stem.replace(/[^A-Za-z0-9._-]+/g, '_').replace(/^[._]+|_+$/g, '').slice(0, 56);
  if (!MESH_ID_PATTERN.test(id)) id = 'mesh';
  return id;
}

/** Content types of uploads (the server also takes application/octet-stream with ?format=). */
export const UPLOAD_CONTENT_TYPE = 'application/octet-stream';

export class HttpApi {
  /**
   * @param {string} [base] the server's origin, e.g. http://127.0.0.1:8080 (default: this page's).
   * @param {object} [options]
   * @param {string|null|(() => string|null)} [options.token] access token (or a function giving
   *   the current one), sent as `Authorization: Bearer` on every request
   */
  constructor(base = globalThis.location?.origin ?? '', { token = null } = {}) {
    this.base = base.replace(/\/$/, '');
    this.token = token;
  }

  /** The token requests carry now (null: none). */
  currentToken() {
    const token = typeof this.token === 'function' ? this.token() : this.token;
    return token || null;
  }

  /**
   * GET /api/access -> {role: 'edit'|'read', auth: 'token'|'none'}: what the token (by default
   * the current one; null: none) may do. Rejects with ProtocolError {code:'unauthorized',
   * status:401} when the server needs a token and this one is missing or wrong.
   */
  access(token = this.currentToken()) {
    return this.json_('GET', '/api/access', undefined, false, token);
  }

  /** GET /api/meshes -> [SUMMARY, ...] */
  async listMeshes() {
    const body = await this.json_('GET', '/api/meshes');
    return body.meshes;
  }

  /** GET /api/meshes/{id} -> SUMMARY (plus METADATA's fields when ready; control_points [{point, ...}]). */
  getMesh(id) {
    return this.json_('GET', `/api/meshes/${encodeURIComponent(id)}`);
  }

  /**
   * GET /api/meshes/{id}/entries -> the shared history: {mesh, revision, undo: [...oldest
   * first], redo: [...next first]}, each entry {revision, op, commands, by} (by: the session
   * that made it, "http", or null when unknown).
   */
  entries(id) {
    return this.json_('GET', `/api/meshes/${encodeURIComponent(id)}/entries`);
  }

  /** DELETE /api/meshes/{id} */
  async deleteMesh(id) {
    await this.json_('DELETE', `/api/meshes/${encodeURIComponent(id)}`);
  }

  /**
   * POST /api/meshes/{id}/commands with one command or an array of them, control points named
   * by `point` (e.g. {op: 'rotate', point: 12, axis: [0, 1, 0], angle: 0.5}) -> the reply
   * ({type: 'reply', ok, revision, points: [{point, position, frame}], ...}), or an array of them.
   */
  commands(id, commands) {
    return this.json_('POST', `/api/meshes/${encodeURIComponent(id)}/commands`, commands);
  }

  /**
   * URL of the current deformed mesh as a file (format: obj, ply, off or glb). It carries no token:
   * with one, use download() (a link cannot send the Authorization header).
   */
  meshFileUrl(id, format = 'obj') {
    return `${this.base}/api/meshes/${encodeURIComponent(id)}/mesh?format=${format}`;
  }

  /** GET /api/meshes/{id}/mesh?format=... -> Blob (with the token). */
  download(id, format = 'obj') {
    return this.blob_(`/api/meshes/${encodeURIComponent(id)}/mesh?format=${format}`);
  }

  /**
   * URL of the mesh's edit log: its commands as JSON lines (application/x-ndjson), each with
   * its `revision`, `by` (who sent it) and `crc32c`, replayable with `deformd apply`. It carries no token: with
   * one, use downloadHistory().
   */
  historyUrl(id) {
    return `${this.base}/api/meshes/${encodeURIComponent(id)}/history`;
  }

  /**
   * GET /api/meshes/{id}/weights?point=K -> ArrayBuffer: control point K's column of the
   * weights (PROTOCOL.md 3; influence.js decodes it).
   */
  async weights(id, point) {
    const response = await this.fetch_('GET', `/api/meshes/${encodeURIComponent(id)}/weights?point=${point}`);
    if (!response.ok) return parseResponse(response.status, await response.text()); // throws
    return response.arrayBuffer();
  }

  /**
   * POST /api/meshes/{id}/twist-region -> {buffer: ArrayBuffer, revision}: the region the twist
   * `command` ({op:'twist', from, to, angle, ...options}) would turn now (a "DTWR" buffer,
   * decodeTwistRegion), found on the positions of `revision`; nothing changes.
   */
  async twistRegion(id, command) {
    const response = await this.fetch_('POST', `/api/meshes/${encodeURIComponent(id)}/twist-region`, command);
    if (!response.ok) return parseResponse(response.status, await response.text()); // throws
    return { buffer: await response.arrayBuffer(), revision: Number(response.headers.get('X-Deformd-Revision')) };
  }

  /** GET /api/meshes/{id}/history -> Blob (with the token). */
  downloadHistory(id) {
    return this.blob_(`/api/meshes/${encodeURIComponent(id)}/history`);
  }

  /**
   * Uploads a mesh file. With `id`: PUT /api/meshes/{id}; without: POST /api/meshes.
   * @param {Blob} body the file
   * @param {object} options
   * @param {string} options.format obj, off, ply or stl
   * @param {string} [options.id]
   * @param {object} [options.modelOptions] query parameters (inner, outer, ...)
   * @param {(fraction: number) => void} [options.onProgress] bytes sent / size (browsers)
   * @returns {Promise<object>} the SUMMARY (state "precomputing")
   */
  upload(body, { format, id, modelOptions = {}, onProgress } = {}) {
    const query = new URLSearchParams({ format });
    for (const [key, value] of Object.entries(modelOptions)) {
      if (value !== undefined && value !== null && value !== '') query.set(key, String(value));
    }
    const path = id ? `/api/meshes/${encodeURIComponent(id)}` : '/api/meshes';
    const method = id ? 'PUT' : 'POST';
    const url = `${this.base}${path}?${query}`;
    if (typeof XMLHttpRequest === 'undefined') return this.json_(method, `${path}?${query}`, body, true);
    const token = this.currentToken();
    return new Promise((resolve, reject) => {
      const xhr = new XMLHttpRequest();
      xhr.open(method, url);
      xhr.responseType = 'text';
      // The format is in the query; the body's own type (a file's, often '' or text/plain) is
      // not one the server takes.
      xhr.setRequestHeader('Content-Type', UPLOAD_CONTENT_TYPE);
      if (token) xhr.setRequestHeader('Authorization', `Bearer ${token}`);
      xhr.upload.onprogress = (event) => {
        if (event.lengthComputable && onProgress) onProgress(event.loaded / event.total);
      };
      xhr.onload = () => {
        try {
          resolve(parseResponse(xhr.status, xhr.responseText));
        } catch (error) {
          reject(error);
        }
      };
      xhr.onerror = () => reject(new ProtocolError('disconnected', 'the upload could not reach the server'));
      xhr.send(body);
    });
  }

  /** GET `path` with the token -> Blob; an error answer rejects as json_ does. */
  async blob_(path) {
    const response = await this.fetch_('GET', path);
    if (!response.ok) return parseResponse(response.status, await response.text()); // throws
    return response.blob();
  }

  async json_(method, path, body, raw = false, token = this.currentToken()) {
    const response = await this.fetch_(method, path, body, raw, token);
    return parseResponse(response.status, await response.text());
  }

  /** fetch with the token; bodies: JSON (application/json) or raw (an upload). */
  async fetch_(method, path, body, raw = false, token = this.currentToken()) {
    const headers = { ...authorizationHeaders(token) };
    if (body !== undefined) headers['Content-Type'] = raw ? UPLOAD_CONTENT_TYPE : 'application/json';
    try {
      return await fetch(`${this.base}${path}`, {
        method,
        headers,
        body: body === undefined ? undefined : raw ? body : JSON.stringify(body),
      });
    } catch {
      throw new ProtocolError('disconnected', 'the server cannot be reached');
    }
  }
}

function parseResponse(status, text) {
  let body = null;
  if (text) {
    try {
      body = JSON.parse(text);
    } catch {
      throw new ProtocolError('internal', `the server answered ${status} with a body that is not JSON`);
    }
  }
  if (status >= 200 && status < 300) return body;
  const error = body?.error;
  const failure = new ProtocolError(error?.code ?? 'internal', error?.message ?? `HTTP ${status}`);
  failure.status = status;
  if (error?.index !== undefined) failure.index = error.index;
  throw failure;
}
