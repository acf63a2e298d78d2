// Unit tests of the web client's pure parts: frame decoding (against PROTOCOL.md's example;
// COMPACT frames coded by meshoptimizer's own encoder, both codec versions),
// local normal updates, buffer update runs, access tokens (the URL fragment, storage, how they
// travel). Run: node --test web_client/test/

import assert from 'node:assert/strict';
import { test } from 'node:test';
import { MeshoptEncoder } from 'meshoptimizer/encoder';
import {
  applyCompact, compactFramesReady, decodeFrame, FrameError, FRAME_COMPACT, FRAME_DELTA, FRAME_POSITIONS,
  FRAME_TRIANGLES,
} from '../src/frames.js';
import { VertexNormals, vertexRuns } from '../src/normals.js';
import {
  authorizationHeaders, isValidToken, redactToken, takeTokenFromHash, takeTokenFromUrl, TOKEN_STORAGE_KEY,
  TokenStore, webSocketProtocols,
} from '../src/token.js';
import { HttpApi } from '../src/http_api.js';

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

/**
 * A COMPACT frame as PROTOCOL.md section 2 lays it out: the int16 offsets q (4 a vertex) of the
 * vertices first .. first + q.length / 4 - 1, chunks of `chunk` vertices coded by meshoptimizer
 * (codec `version` 0, as the server writes, or 1).
 */
function encodeCompact({ mesh, revision, baseRevision, vertexCount, first, step, q, chunk, version = 0 }) {
  const count = q.length / 4;
  const coded = [];
  for (let begin = 0; begin < count; begin += chunk) {
    const part = new Uint8Array(q.buffer, 8 * begin, 8 * Math.min(chunk, count - begin));
    coded.push(MeshoptEncoder.encodeVertexBufferLevel(part, part.length / 8, 8, 2, version));
  }
  const padded = (mesh.length + 3) & ~3;
  const header = 12 + padded + 24;
  const arrays = 20 + 4 * coded.length + coded.reduce((sum, c) => sum + ((c.length + 3) & ~3), 0);
  const buffer = encode({ type: FRAME_COMPACT, mesh, revision, baseRevision, vertexCount, count, u32: [] });
  const out = new Uint8Array(header + arrays);
  out.set(new Uint8Array(buffer, 0, header));
  const dv = new DataView(out.buffer);
  dv.setUint32(header, first, true);
  dv.setUint32(header + 4, chunk, true);
  step.forEach((s, a) => dv.setFloat32(header + 8 + 4 * a, s, true));
  let at = header + 20;
  for (const c of coded) { dv.setUint32(at, c.length, true); at += 4; }
  for (const c of coded) { out.set(c, at); at += (c.length + 3) & ~3; }
  return out.buffer;
}

test('decodes COMPACT frames and shows them within half a step of the positions', async () => {
  assert.equal(await compactFramesReady, true);
  await MeshoptEncoder.ready;
  const vertexCount = 3000, first = 200, count = 2500;
  const base = new Float32Array(3 * vertexCount);
  const moved = new Float32Array(3 * vertexCount);
  for (let i = 0; i < vertexCount; ++i) {
    base.set([Math.cos(0.01 * i) * 2, Math.sin(0.01 * i) * 2, 0.05 * i], 3 * i);
    const t = i >= first && i < first + count ? 0.002 * (i - first) : 0;
    moved.set([base[3 * i] * Math.cos(t) - base[3 * i + 1] * Math.sin(t),
      base[3 * i] * Math.sin(t) + base[3 * i + 1] * Math.cos(t), base[3 * i + 2]], 3 * i);
  }
  // Quantised as the server does: 12 bits, step = largest |offset| / 2047 per axis.
  const step = [0, 1, 2].map((a) => {
    let largest = 0;
    for (let i = first; i < first + count; ++i) largest = Math.max(largest, Math.abs(moved[3 * i + a] - base[3 * i + a]));
    return Math.fround(largest / 2047);
  });
  const q = new Int16Array(4 * count);
  for (let k = 0; k < count; ++k) {
    for (let a = 0; a < 3; ++a) {
      const i = 3 * (first + k) + a;
      q[4 * k + a] = step[a] > 0 ? Math.round((moved[i] - base[i]) / step[a]) : 0;
    }
  }
  for (const version of [0, 1]) {
    const buffer = encodeCompact({ mesh: 'scan', revision: 9, baseRevision: 4, vertexCount, first, step, q, chunk: 1000, version });
    const frame = decodeFrame(buffer);
    assert.equal(frame.type, FRAME_COMPACT);
    assert.equal(frame.baseRevision, 4);
    assert.equal(frame.first, first);
    assert.deepEqual(frame.q, q);
    const shown = new Float32Array(base.length);
    assert.ok(applyCompact(frame, base, shown));
    for (let i = 0; i < vertexCount; ++i) {
      for (let a = 0; a < 3; ++a) {
        const j = 3 * i + a;
        if (i < first || i >= first + count) assert.equal(shown[j], base[j]);
        else assert.ok(Math.abs(shown[j] - moved[j]) <= 0.5 * step[a] * 1.001 + 1e-6, `vertex ${i} axis ${a}`);
      }
    }
    assert.equal(applyCompact(frame, base.subarray(3), shown), false); // another vertex count
  }

  // Every truncation, a trailing byte and random corruptions: a FrameError or a frame that keeps
  // its promises, never another exception.
  const good = new Uint8Array(encodeCompact({ mesh: 'm', revision: 2, baseRevision: 1, vertexCount, first, step, q, chunk: 700 }));
  for (let n = 0; n < good.length; ++n) {
    assert.throws(() => decodeFrame(good.slice(0, n).buffer), FrameError, `prefix of ${n} bytes`);
  }
  const longer = new Uint8Array(good.length + 1);
  longer.set(good);
  assert.throws(() => decodeFrame(longer.buffer), FrameError);
  let seed = 7;
  const random = () => { seed = (seed * 1103515245 + 12345) >>> 0; return seed; };
  let refused = 0;
  for (let trial = 0; trial < 2000; ++trial) {
    const bad = good.slice();
    for (let f = 0; f < 1 + (random() % 4); ++f) bad[random() % bad.length] = random() & 255;
    try {
      const frame = decodeFrame(bad.buffer);
      assert.equal(frame.q.length % 4, 0);
      assert.ok(frame.first + frame.q.length / 4 <= frame.vertexCount);
      for (let k = 0; k < frame.q.length / 4; ++k) assert.equal(frame.q[4 * k + 3], 0);
    } catch (error) {
      assert.ok(error instanceof FrameError, String(error));
      ++refused;
    }
  }
  // The codec data carries no checksum: most flips inside it decode to other offsets, which is
  // safe (the gesture settles exactly). Flips in the header, the table and padding are refused.
  assert.ok(refused > 50, `${refused} of 2000 corruptions refused`);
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

const TOKEN = 'Ab0-._~+xyz123456789'; // 20 characters, every kind the syntax allows

test('token syntax: 16 to 512 characters of A-Za-z0-9-._~+', () => {
  assert.ok(isValidToken(TOKEN));
  assert.ok(isValidToken('a'.repeat(16)) && isValidToken('a'.repeat(512)));
  for (const bad of ['a'.repeat(15), 'a'.repeat(513), `${'a'.repeat(16)} `, `${'a'.repeat(16)}/`,
    `${'a'.repeat(16)}=`, `${'a'.repeat(16)}%`, `${'a'.repeat(16)}é`, '', null, undefined, 12345678901234567]) {
    assert.equal(isValidToken(bad), false, String(bad));
  }
});

test('takes the token out of the URL fragment and keeps the rest', () => {
  assert.deepEqual(takeTokenFromHash(`#token=${TOKEN}`), { token: TOKEN, hash: '' });
  assert.deepEqual(takeTokenFromHash(`token=${TOKEN}`), { token: TOKEN, hash: '' });
  assert.deepEqual(takeTokenFromHash(`#view=top&token=${TOKEN}&x=1`), { token: TOKEN, hash: '#view=top&x=1' });
  assert.deepEqual(takeTokenFromHash(`#token=${TOKEN}&a`), { token: TOKEN, hash: '#a' });
  assert.deepEqual(takeTokenFromHash('#token='), { token: '', hash: '' });
  assert.deepEqual(takeTokenFromHash('#token'), { token: '', hash: '' });
  assert.deepEqual(takeTokenFromHash('#tokens=1&x'), { token: null, hash: '#tokens=1&x' });
  assert.deepEqual(takeTokenFromHash('#section'), { token: null, hash: '#section' });
  assert.deepEqual(takeTokenFromHash(''), { token: null, hash: '' });
  assert.deepEqual(takeTokenFromHash(undefined), { token: null, hash: '' });
  // '+' is a token character, not a space (unlike in a query string); %-escapes are decoded.
  assert.equal(takeTokenFromHash('#token=a+b%2Bc%7E0123456789').token, 'a+b+c~0123456789');
  assert.equal(takeTokenFromHash('#token=%E0%A4%A').token, '%E0%A4%A', 'a broken escape is kept as written');
  // Two token parameters: the last one stands, both go.
  assert.deepEqual(takeTokenFromHash(`#token=first-aaaaaaaaaaaaaa&token=${TOKEN}`), { token: TOKEN, hash: '' });
});

test('takes the token out of a whole URL: path and query stay', () => {
  const base = 'http://127.0.0.1:8080/';
  assert.deepEqual(takeTokenFromUrl(`${base}#token=${TOKEN}`), { token: TOKEN, url: base });
  assert.deepEqual(takeTokenFromUrl(`${base}?mesh=bunny#token=${TOKEN}`), { token: TOKEN, url: `${base}?mesh=bunny` });
  assert.deepEqual(takeTokenFromUrl(`${base}sub/?mesh=a#k=v&token=${TOKEN}`), { token: TOKEN, url: `${base}sub/?mesh=a#k=v` });
  assert.deepEqual(takeTokenFromUrl(`${base}?mesh=bunny`), { token: null, url: `${base}?mesh=bunny` });
  assert.deepEqual(takeTokenFromUrl(`${base}?token=${TOKEN}`), { token: null, url: `${base}?token=${TOKEN}` },
    'a query token is not taken (the client never sends one)');
  assert.deepEqual(takeTokenFromUrl(`${base}#other`), { token: null, url: `${base}#other` });
});

test('the token travels as a subprotocol and a Bearer header, never in a URL', async () => {
  assert.deepEqual(webSocketProtocols(TOKEN), ['deformd', `deformd.bearer.${TOKEN}`]);
  assert.deepEqual(webSocketProtocols(null), []);
  assert.deepEqual(webSocketProtocols(''), []);
  assert.deepEqual(authorizationHeaders(TOKEN), { Authorization: `Bearer ${TOKEN}` });
  assert.deepEqual(authorizationHeaders(null), {});
  assert.equal(redactToken(`bad protocol deformd.bearer.${TOKEN}!`, TOKEN), 'bad protocol deformd.bearer.[token]!');
  assert.equal(redactToken('nothing', null), 'nothing');

  // HttpApi: every request carries the current token; JSON bodies are application/json, uploads
  // application/octet-stream with ?format=; download URLs hold no token.
  const seen = [];
  const realFetch = globalThis.fetch;
  globalThis.fetch = async (url, init) => {
    seen.push({ url, method: init.method, headers: init.headers ?? {} });
    return new Response(JSON.stringify({ role: 'read', auth: 'token', meshes: [] }), { status: 200 });
  };
  try {
    let current = TOKEN;
    const api = new HttpApi('http://h:1/', { token: () => current });
    assert.deepEqual(await api.access(), { role: 'read', auth: 'token', meshes: [] });
    await api.listMeshes();
    await api.commands('m', { op: 'undo' });
    await api.upload(new Blob(['v 0 0 0\n']), { format: 'obj', id: 'm' });
    await api.access('other-token-aaaaaaaa');
    current = null;
    await api.listMeshes();
    assert.deepEqual(seen.map((r) => `${r.method} ${r.url}`), ['GET http://h:1/api/access', 'GET http://h:1/api/meshes',
      'POST http://h:1/api/meshes/m/commands', 'PUT http://h:1/api/meshes/m?format=obj', 'GET http://h:1/api/access',
      'GET http://h:1/api/meshes']);
    assert.deepEqual(seen.map((r) => r.headers.Authorization ?? null), [`Bearer ${TOKEN}`, `Bearer ${TOKEN}`,
      `Bearer ${TOKEN}`, `Bearer ${TOKEN}`, 'Bearer other-token-aaaaaaaa', null]);
    assert.equal(seen[2].headers['Content-Type'], 'application/json');
    assert.equal(seen[3].headers['Content-Type'], 'application/octet-stream');
    assert.ok(seen.every((r) => !r.url.includes(TOKEN)));
    assert.ok(!api.meshFileUrl('m', 'ply').includes('token'));
  } finally {
    globalThis.fetch = realFetch;
  }
});

test('the token store keeps one key in the given storage', () => {
  const map = new Map();
  const storage = { getItem: (k) => map.get(k) ?? null, setItem: (k, v) => map.set(k, v), removeItem: (k) => map.delete(k) };
  const store = new TokenStore(storage);
  assert.equal(store.get(), null);
  store.set(TOKEN);
  assert.deepEqual([...map], [[TOKEN_STORAGE_KEY, TOKEN]]);
  assert.equal(new TokenStore(storage).get(), TOKEN, 'another page of the tab finds it');
  store.clear();
  assert.equal(map.size, 0);
  const refusing = { getItem: () => { throw new Error('denied'); }, setItem: () => { throw new Error('denied'); }, removeItem() {} };
  const fallback = new TokenStore(refusing);
  fallback.set(TOKEN);
  assert.equal(fallback.get(), TOKEN, 'in memory when storage refuses');
  const none = new TokenStore(null);
  none.set(TOKEN);
  assert.equal(none.get(), TOKEN);
});
