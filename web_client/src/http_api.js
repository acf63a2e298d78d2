// The HTTP side of the deformd protocol (protocol/PROTOCOL.md section 3).

import { ProtocolError } from './client.js';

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

export class HttpApi {
  /** @param {string} [base] the server's origin, e.g. http://127.0.0.1:8080 (default: this page's). */
  constructor(base = globalThis.location?.origin ?? '') {
    this.base = base.replace(/\/$/, '');
  }

  /** GET /api/meshes -> [SUMMARY, ...] */
  async listMeshes() {
    const body = await this.json_('GET', '/api/meshes');
    return body.meshes;
  }

  /** GET /api/meshes/{id} -> SUMMARY (plus METADATA's fields when ready). */
  getMesh(id) {
    return this.json_('GET', `/api/meshes/${encodeURIComponent(id)}`);
  }

  /** DELETE /api/meshes/{id} */
  async deleteMesh(id) {
    await this.json_('DELETE', `/api/meshes/${encodeURIComponent(id)}`);
  }

  /** POST /api/meshes/{id}/commands with one command or an array of them. */
  commands(id, commands) {
    return this.json_('POST', `/api/meshes/${encodeURIComponent(id)}/commands`, commands);
  }

  /** URL of the current deformed mesh as a file (format: obj, ply or off). */
  meshFileUrl(id, format = 'obj') {
    return `${this.base}/api/meshes/${encodeURIComponent(id)}/mesh?format=${format}`;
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
    return new Promise((resolve, reject) => {
      const xhr = new XMLHttpRequest();
      xhr.open(method, url);
      xhr.responseType = 'text';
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

  async json_(method, path, body, raw = false) {
    let response;
    try {
      response = await fetch(`${this.base}${path}`, {
        method,
        headers: body !== undefined && !raw ? { 'Content-Type': 'application/json' } : undefined,
        body: body === undefined ? undefined : raw ? body : JSON.stringify(body),
      });
    } catch {
      throw new ProtocolError('disconnected', 'the server cannot be reached');
    }
    return parseResponse(response.status, await response.text());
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
