// Decoding of the server's binary frames (protocol/PROTOCOL.md section 2).

import { MeshoptDecoder } from 'meshoptimizer/decoder';

export const FRAME_TRIANGLES = 1;
export const FRAME_POSITIONS = 2;
export const FRAME_DELTA = 3;
export const FRAME_COMPACT = 4;

const COMPACT_FIXED_BYTES = 20; // first, chunk_vertices, step[3]
const MAX_CHUNK_VERTICES = 1 << 20;
const CODEC_VERTEX_BYTES = 8; // the four int16 of a vertex: qx, qy, qz, 0

let codecReady = false;
/**
 * Resolves with true once COMPACT frames can be decoded (meshoptimizer's WebAssembly decoder
 * is instantiated), false where WebAssembly is missing. Ask the server for COMPACT frames
 * (hello "compact": true) only after it said true.
 */
export const compactFramesReady = MeshoptDecoder.supported
  ? MeshoptDecoder.ready.then(() => { codecReady = true; return true; }, () => false)
  : Promise.resolve(false);

const MAGIC = 0x444d4644; // "DFMD" read as a little-endian u32
const VERSION = 1;
const MAX_ID_BYTES = 64;

/** A frame that does not follow PROTOCOL.md section 2. */
export class FrameError extends Error {
  constructor(message) {
    super(message);
    this.name = 'FrameError';
  }
}

/**
 * Decodes one binary frame. The arrays are views into `buffer` (no copy): copy them if the
 * buffer is reused. Throws FrameError for anything malformed (wrong magic, version, flags,
 * size, ids out of range or not ascending).
 * @param {ArrayBuffer} buffer
 * @returns {{type: number, mesh: string, revision: number, baseRevision: number,
 *   vertexCount: number, count: number, indices?: Uint32Array, positions?: Float32Array,
 *   ids?: Uint32Array}}
 *   TRIANGLES: indices (3 * count); POSITIONS: positions (3 * vertexCount);
 *   DELTA: ids (count, ascending) and positions (3 * count, the new position of ids[k]);
 *   COMPACT: first, step [sx, sy, sz] and q (Int16Array, 4 * count, a copy): vertex
 *   first + k is at base + q[4k + a] * step[a] on axis a, base being the exact positions of
 *   baseRevision (applyCompact). Needs compactFramesReady to have resolved true.
 */
export function decodeFrame(buffer) {
  if (!(buffer instanceof ArrayBuffer)) throw new FrameError('frame: expected an ArrayBuffer');
  if (buffer.byteLength < 12) throw new FrameError(`frame: ${buffer.byteLength} bytes is too short`);
  const dv = new DataView(buffer);
  if (dv.getUint32(0, true) !== MAGIC) throw new FrameError('frame: bad magic (expected DFMD)');
  const version = dv.getUint8(4);
  if (version !== VERSION) throw new FrameError(`frame: version ${version}, this client speaks ${VERSION}`);
  const type = dv.getUint8(5);
  if (dv.getUint16(6, true) !== 0) throw new FrameError('frame: non-zero flags');
  const idLength = dv.getUint32(8, true);
  if (idLength < 1 || idLength > MAX_ID_BYTES) throw new FrameError(`frame: mesh id length ${idLength}`);
  const padded = (idLength + 3) & ~3;
  const header = 12 + padded + 24;
  if (buffer.byteLength < header) throw new FrameError('frame: truncated header');
  const mesh = String.fromCharCode(...new Uint8Array(buffer, 12, idLength));
  const revision = toNumber(dv.getBigUint64(12 + padded, true));
  const baseRevision = toNumber(dv.getBigUint64(20 + padded, true));
  const vertexCount = dv.getUint32(28 + padded, true);
  const count = dv.getUint32(32 + padded, true);
  const frame = { type, mesh, revision, baseRevision, vertexCount, count };
  const expectSize = (size) => {
    if (buffer.byteLength !== size) {
      throw new FrameError(`frame: type ${type} with count ${count} must be ${size} bytes, got ${buffer.byteLength}`);
    }
  };
  switch (type) {
    case FRAME_TRIANGLES: {
      expectSize(header + 12 * count);
      const indices = new Uint32Array(buffer, header, 3 * count);
      for (let i = 0; i < indices.length; ++i) {
        if (indices[i] >= vertexCount) throw new FrameError(`frame: triangle index ${indices[i]} >= ${vertexCount}`);
      }
      frame.indices = indices;
      break;
    }
    case FRAME_POSITIONS:
      if (count !== vertexCount) throw new FrameError('frame: POSITIONS count differs from vertex count');
      expectSize(header + 12 * count);
      frame.positions = new Float32Array(buffer, header, 3 * count);
      break;
    case FRAME_DELTA: {
      expectSize(header + 16 * count);
      const ids = new Uint32Array(buffer, header, count);
      for (let k = 0; k < count; ++k) {
        if (ids[k] >= vertexCount || (k > 0 && ids[k] <= ids[k - 1])) {
          throw new FrameError(`frame: DELTA ids must be ascending and < ${vertexCount}`);
        }
      }
      frame.ids = ids;
      frame.positions = new Float32Array(buffer, header + 4 * count, 3 * count);
      break;
    }
    case FRAME_COMPACT:
      if (baseRevision >= revision) throw new FrameError('frame: COMPACT base_revision is not before its revision');
      decodeCompact(frame, buffer, header);
      break;
    default:
      throw new FrameError(`frame: unknown type ${type}`);
  }
  return frame;
}

function decodeCompact(frame, buffer, header) {
  if (!codecReady) throw new FrameError('frame: COMPACT before the decoder is ready (await compactFramesReady)');
  const { count, vertexCount } = frame;
  const arrays = buffer.byteLength - header;
  if (arrays < COMPACT_FIXED_BYTES) throw new FrameError('frame: COMPACT shorter than its fields');
  const dv = new DataView(buffer, header);
  const first = dv.getUint32(0, true);
  const chunk = dv.getUint32(4, true);
  const step = [dv.getFloat32(8, true), dv.getFloat32(12, true), dv.getFloat32(16, true)];
  if (count === 0) throw new FrameError('frame: COMPACT of no vertices');
  if (first + count > vertexCount) throw new FrameError('frame: COMPACT range beyond the vertex count');
  if (chunk === 0 || chunk > MAX_CHUNK_VERTICES) throw new FrameError('frame: COMPACT chunk size not in 1..2^20');
  if (!step.every((s) => Number.isFinite(s) && s >= 0)) throw new FrameError('frame: a COMPACT step is not finite and >= 0');
  const chunks = Math.ceil(count / chunk);
  const tableEnd = COMPACT_FIXED_BYTES + 4 * chunks;
  if (tableEnd > arrays) throw new FrameError('frame: COMPACT shorter than its chunk table');
  let end = tableEnd;
  const sizes = [];
  for (let k = 0; k < chunks; ++k) {
    const size = dv.getUint32(COMPACT_FIXED_BYTES + 4 * k, true);
    const vertices = Math.min(chunk, count - k * chunk);
    if (size === 0 || vertices > 8 * size) throw new FrameError('frame: a COMPACT chunk is too short');
    end += (size + 3) & ~3;
    if (end > arrays) throw new FrameError('frame: COMPACT chunks run past the frame');
    sizes.push(size);
  }
  if (end !== arrays) throw new FrameError(`frame: ${arrays} bytes of COMPACT arrays, its chunks say ${end}`);
  const q = new Int16Array(4 * count);
  const bytes = new Uint8Array(q.buffer);
  let at = header + tableEnd;
  for (let k = 0; k < chunks; ++k) {
    const begin = k * chunk;
    const vertices = Math.min(chunk, count - begin);
    const target = bytes.subarray(CODEC_VERTEX_BYTES * begin, CODEC_VERTEX_BYTES * (begin + vertices));
    try {
      MeshoptDecoder.decodeVertexBuffer(target, vertices, CODEC_VERTEX_BYTES, new Uint8Array(buffer, at, sizes[k]));
    } catch (error) {
      throw new FrameError(`frame: COMPACT chunk ${k} is not valid codec data (${error.message})`);
    }
    const padding = new Uint8Array(buffer, at + sizes[k], ((sizes[k] + 3) & ~3) - sizes[k]);
    if (padding.some((b) => b !== 0)) throw new FrameError('frame: COMPACT chunk padding is not zero');
    at += (sizes[k] + 3) & ~3;
  }
  for (let k = 0; k < count; ++k) {
    if (q[4 * k + 3] !== 0) throw new FrameError('frame: COMPACT vertex padding is not zero');
    if (q[4 * k] === -32768 || q[4 * k + 1] === -32768 || q[4 * k + 2] === -32768) {
      throw new FrameError('frame: COMPACT offset -32768');
    }
  }
  frame.first = first;
  frame.chunkVertices = chunk;
  frame.step = step;
  frame.q = q;
}

const FLOAT_MAX = 3.4028234663852886e38;

/**
 * Shows a decoded COMPACT frame: out = base, with vertex first + k at base + q * step.
 * base, out: Float32Array of 3 * vertexCount (may be the same array). Returns false, out
 * untouched, when a size differs or a result could leave float's range (the largest |base| of
 * an axis in the range plus 32767 of its steps is beyond it), as protocol/frames.hpp does.
 */
export function applyCompact(frame, base, out) {
  const n = 3 * frame.vertexCount;
  if (frame.type !== FRAME_COMPACT || base.length !== n || out.length !== n) return false;
  const { first, q, step } = frame;
  const count = q.length / 4;
  const largest = [0, 0, 0];
  for (let k = 0; k < count; ++k) {
    for (let a = 0; a < 3; ++a) {
      const v = Math.abs(base[3 * (first + k) + a]);
      if (!(v <= FLOAT_MAX)) return false;
      if (v > largest[a]) largest[a] = v;
    }
  }
  for (let a = 0; a < 3; ++a) {
    if (largest[a] + 32767 * step[a] > FLOAT_MAX) return false;
  }
  if (out !== base) out.set(base);
  const [sx, sy, sz] = step;
  for (let k = 0; k < count; ++k) {
    const i = 3 * (first + k);
    out[i] += q[4 * k] * sx;
    out[i + 1] += q[4 * k + 1] * sy;
    out[i + 2] += q[4 * k + 2] * sz;
  }
  return true;
}

function toNumber(big) {
  if (big > BigInt(Number.MAX_SAFE_INTEGER)) throw new FrameError('frame: revision out of range');
  return Number(big);
}
