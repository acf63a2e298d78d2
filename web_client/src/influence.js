// The influence view: the vertices a control point moves, coloured by their weight for it (its
// column of W, GET /api/meshes/{id}/weights?point=K), and its radius as a sphere. Off by
// default; it follows the hovered point, else the selected one.

/**
 * Decodes a sparse weights buffer (PROTOCOL.md 3, "Weights" and "Twist region"): a 4-byte
 * magic, a u32 tag, u32 n, n u32 vertex ids ascending, n f32 weights, little-endian. Safe for
 * untrusted bytes: every length and value is checked before use (ids below `vertexCount`,
 * strictly ascending; weights finite and in (0, 1]). Returns {tag, ids: Uint32Array, weights:
 * Float32Array}; throws Error naming what is wrong (`kind` starts its message).
 */
function decodeSparse(buffer, vertexCount, magic, kind) {
  const bytes = buffer instanceof ArrayBuffer ? new Uint8Array(buffer) : new Uint8Array(buffer.buffer, buffer.byteOffset, buffer.byteLength);
  if (bytes.length < 12) throw new Error(`${kind}: ${bytes.length} bytes, the header needs 12`);
  if (String.fromCharCode(...bytes.subarray(0, 4)) !== magic) throw new Error(`${kind}: not a ${magic} buffer`);
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const tag = view.getUint32(4, true);
  const n = view.getUint32(8, true);
  if (n > vertexCount) throw new Error(`${kind}: ${n} vertices, the mesh has ${vertexCount}`);
  if (bytes.length !== 12 + 8 * n) throw new Error(`${kind}: ${bytes.length} bytes, expected ${12 + 8 * n} for ${n} vertices`);
  const ids = new Uint32Array(n);
  const weights = new Float32Array(n);
  for (let k = 0; k < n; ++k) {
    const id = view.getUint32(12 + 4 * k, true);
    const w = view.getFloat32(12 + 4 * n + 4 * k, true);
    if (id >= vertexCount) throw new Error(`${kind}: vertex ${id} of ${vertexCount}`);
    if (k > 0 && id <= ids[k - 1]) throw new Error(`${kind}: vertex ids not ascending`);
    if (!(w > 0 && w <= 1)) throw new Error(`${kind}: weight ${w} of vertex ${id} not in (0, 1]`);
    ids[k] = id;
    weights[k] = w;
  }
  return { tag, ids, weights };
}

/**
 * Decodes a weights answer ("DWGT", u32 point, ...: decodeSparse). Returns {point, ids:
 * Uint32Array, weights: Float32Array}; throws Error naming what is wrong.
 */
export function decodeWeights(buffer, vertexCount) {
  const { tag, ids, weights } = decodeSparse(buffer, vertexCount, 'DWGT', 'weights');
  return { point: tag, ids, weights };
}

/**
 * Decodes a twist region answer ("DTWR", u32 0, ...: decodeSparse): {ids, weights}, each
 * weight the share of the twist's angle the vertex turns by. Throws Error naming what is wrong.
 */
export function decodeTwistRegion(buffer, vertexCount) {
  const { tag, ids, weights } = decodeSparse(buffer, vertexCount, 'DTWR', 'twist region');
  if (tag !== 0) throw new Error('twist region: bytes 4..7 are not zero');
  return { ids, weights };
}

export class InfluenceView {
  constructor({ api, meshId, viewport, client }) {
    Object.assign(this, { api, meshId, viewport, client });
    this.enabled = false;
    this.hovered = null;
    this.shown = null; // the point shown now
    this.cache = new Map(); // point -> Promise<{ids, weights}>
    this.generation = 0;
    this.suspended = false; // another view (the twist preview) colours the mesh meanwhile
  }

  /** While suspended the view shows nothing of its own; resumed, it shows its target again. */
  setSuspended(on) {
    if (on === this.suspended) return;
    this.suspended = on;
    this.shown = null;
    this.generation++;
    if (!on) {
      this.viewport.setInfluence(null);
      this.refresh();
    }
  }

  dispose() {
    this.enabled = false;
    this.cache.clear();
  }

  setEnabled(on) {
    this.enabled = on;
    this.refresh();
  }

  setHovered(id) {
    if (id === this.hovered) return;
    this.hovered = id;
    this.refresh();
  }

  /** The point the view shows: the hovered one, else the selection's primary one. */
  target() {
    return this.hovered ?? this.viewport.selected ?? null;
  }

  /** Shows the target's weights (fetched once per point), or nothing when off or none. */
  async refresh() {
    if (this.suspended) return;
    const point = this.enabled ? this.target() : null;
    const mesh = this.client.mesh;
    if (point === null || !mesh) {
      if (this.shown !== null) this.viewport.setInfluence(null);
      this.shown = null;
      this.generation++;
      return;
    }
    if (point === this.shown) { // the same colours: only the sphere follows the point
      this.viewport.moveInfluenceSphere(this.viewport.markerPosition(point)?.toArray());
      return;
    }
    const generation = ++this.generation;
    if (!this.cache.has(point)) {
      const loading = this.api.weights(this.meshId, point).then((buffer) => decodeWeights(buffer, mesh.vertexCount));
      loading.catch(() => this.cache.delete(point));
      this.cache.set(point, loading);
    }
    let column;
    try {
      column = await this.cache.get(point);
    } catch (error) {
      if (generation === this.generation) {
        this.shown = null;
        this.viewport.setInfluence(null);
      }
      return;
    }
    if (generation !== this.generation || !this.enabled || this.suspended) return;
    const cp = mesh.controlPoints[point];
    const position = this.viewport.markerPosition(point)?.toArray() ?? cp?.position;
    this.shown = point;
    this.viewport.setInfluence({ ids: column.ids, weights: column.weights, centre: position, radius: cp?.radius ?? 0 });
  }
}
