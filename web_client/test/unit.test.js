// Unit tests of the web client's pure parts: frame decoding (against PROTOCOL.md's example),
// local normal updates, buffer update runs. Run: node --test web_client/test/

import assert from 'node:assert/strict';
import { test } from 'node:test';
import { decodeFrame, FrameError, FRAME_DELTA, FRAME_POSITIONS, FRAME_TRIANGLES } from '../src/frames.js';
import { VertexNormals, vertexRuns } from '../src/normals.js';

const DOC_EXAMPLE = `44 46 4d 44 01 03 00 00 06 00 00 00 70 69 6c 6c
61 72 00 00 03 00 00 00 00 00 00 00 02 00 00 00
00 00 00 00 42 04 00 00 01 00 00 00 05 00 00 00
00 00 80 3f 00 00 00 40 00 00 40 40`;

function bytes(hex) {
  return Uint8Array.from(hex.trim().split(/\s+/), (h) => parseInt(h, 16)).buffer;
}

/** Encodes a frame the way PROTOCOL.md section 2 lays it out. */
function encode({ type, mesh, revision, baseRevision = revision, vertexCount, count, u32 = [], f32 = [] }) {
  const padded = (mesh.length + 3) & ~3;
  const header = 12 + padded + 24;
  const buffer = new ArrayBuffer(header + 4 * (u32.length + f32.length));
  const dv = new DataView(buffer);
  dv.setUint32(0, 0x444d4644, true);
  dv.setUint8(4, 1);
  dv.setUint8(5, type);
  dv.setUint32(8, mesh.length, true);
  for (let i = 0; i < mesh.length; ++i) dv.setUint8(12 + i, mesh.charCodeAt(i));
  dv.setBigUint64(12 + padded, BigInt(revision), true);
  dv.setBigUint64(20 + padded, BigInt(baseRevision), true);
  dv.setUint32(28 + padded, vertexCount, true);
  dv.setUint32(32 + padded, count, true);
  u32.forEach((v, k) => dv.setUint32(header + 4 * k, v, true));
  f32.forEach((v, k) => dv.setFloat32(header + 4 * (u32.length + k), v, true));
  return buffer;
}

test('decodes the DELTA example of PROTOCOL.md', () => {
  const frame = decodeFrame(bytes(DOC_EXAMPLE));
  assert.equal(frame.type, FRAME_DELTA);
  assert.equal(frame.mesh, 'pillar');
  assert.equal(frame.revision, 3);
  assert.equal(frame.baseRevision, 2);
  assert.equal(frame.vertexCount, 1090);
  assert.deepEqual([...frame.ids], [5]);
  assert.deepEqual([...frame.positions], [1, 2, 3]);
});

test('decodes TRIANGLES and POSITIONS as views of the frame', () => {
  const triangles = decodeFrame(encode({ type: FRAME_TRIANGLES, mesh: 'tet', revision: 0, vertexCount: 4, count: 2, u32: [0, 1, 2, 0, 2, 3] }));
  assert.deepEqual([...triangles.indices], [0, 1, 2, 0, 2, 3]);
  const positions = decodeFrame(encode({ type: FRAME_POSITIONS, mesh: 'a', revision: 7, vertexCount: 2, count: 2, f32: [1, 2, 3, 4, 5, 6] }));
  assert.equal(positions.revision, 7);
  assert.deepEqual([...positions.positions], [1, 2, 3, 4, 5, 6]);
});

test('rejects malformed frames', () => {
  const good = { type: FRAME_DELTA, mesh: 'm', revision: 2, baseRevision: 1, vertexCount: 10, count: 2, u32: [3, 4], f32: [0, 0, 0, 1, 1, 1] };
  assert.doesNotThrow(() => decodeFrame(encode(good)));
  const broken = [
    encode({ ...good, u32: [4, 3] }), // not ascending
    encode({ ...good, u32: [3, 10] }), // out of range
    encode({ ...good, count: 3 }), // size does not match the count
    encode({ ...good, type: 9 }),
    encode({ type: FRAME_TRIANGLES, mesh: 'm', revision: 0, vertexCount: 3, count: 1, u32: [0, 1, 3] }),
    encode({ type: FRAME_POSITIONS, mesh: 'm', revision: 0, vertexCount: 2, count: 1, f32: [0, 0, 0] }),
    bytes(DOC_EXAMPLE).slice(0, 40),
    new ArrayBuffer(4),
  ];
  const flagged = encode(good);
  new DataView(flagged).setUint16(6, 1, true);
  const wrongMagic = encode(good);
  new DataView(wrongMagic).setUint8(0, 0);
  const wrongVersion = encode(good);
  new DataView(wrongVersion).setUint8(4, 2);
  for (const frame of [...broken, flagged, wrongMagic, wrongVersion]) {
    assert.throws(() => decodeFrame(frame), FrameError);
  }
});

/** A bumpy grid of n x n vertices in two triangles per cell. */
function grid(n) {
  const positions = new Float32Array(3 * n * n);
  for (let i = 0; i < n; ++i) {
    for (let j = 0; j < n; ++j) positions.set([i, j, Math.sin(i) * Math.cos(j)], 3 * (i * n + j));
  }
  const indices = [];
  for (let i = 0; i + 1 < n; ++i) {
    for (let j = 0; j + 1 < n; ++j) {
      const a = i * n + j;
      indices.push(a, a + n, a + 1, a + 1, a + n, a + n + 1);
    }
  }
  return { positions, indices: Uint32Array.from(indices) };
}

test('local normal updates equal a full recomputation', () => {
  const n = 20;
  const { positions, indices } = grid(n);
  const normals = new VertexNormals(indices, n * n);
  const local = new Float32Array(positions.length);
  normals.computeAll(positions, local);
  for (let round = 0; round < 3; ++round) {
    const changed = Uint32Array.from([7 + round, 55, 56, 200 + 13 * round, n * n - 1]);
    for (const v of changed) positions[3 * v + 2] += 0.7 * (round + 1);
    const touched = normals.updateAround(changed, positions, local);
    const full = new Float32Array(positions.length);
    normals.computeAll(positions, full);
    for (let i = 0; i < full.length; ++i) assert.ok(Math.abs(full[i] - local[i]) < 1e-6, `normal component ${i}`);
    for (const v of changed) assert.ok(touched.includes(v), 'changed vertices are rewritten');
    assert.ok(touched.length < n * n / 4, 'only the neighbourhood is rewritten');
    for (let k = 1; k < touched.length; ++k) assert.ok(touched[k] > touched[k - 1], 'ascending');
  }
});

test('vertex runs cover every id and nothing far from them', () => {
  const ids = Uint32Array.from([2, 3, 4, 40, 41, 500, 1000]);
  const runs = vertexRuns(ids, 8, 32);
  assert.deepEqual(runs, [2, 4, 40, 41, 500, 500, 1000, 1000]);
  const joined = vertexRuns(ids, 100, 32);
  assert.deepEqual(joined, [2, 41, 500, 500, 1000, 1000]);
  const capped = vertexRuns(ids, 8, 2);
  assert.deepEqual(capped, [2, 1000], 'too many runs: one from the first to the last');
  assert.deepEqual(vertexRuns(new Uint32Array(0)), []);
});
