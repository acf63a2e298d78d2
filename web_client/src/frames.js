// Decoding of the server's binary frames (protocol/PROTOCOL.md section 2).

export const FRAME_TRIANGLES = 1;
export const FRAME_POSITIONS = 2;
export const FRAME_DELTA = 3;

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
 *   DELTA: ids (count, ascending) and positions (3 * count, the new position of ids[k]).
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
    default:
      throw new FrameError(`frame: unknown type ${type}`);
  }
  return frame;
}

function toNumber(big) {
  if (big > BigInt(Number.MAX_SAFE_INTEGER)) throw new FrameError('frame: revision out of range');
  return Number(big);
}
