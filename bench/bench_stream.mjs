// Streaming side by side: `deformd serve` against a plain Node.js `ws` server that sends the
// same binary frames (PROTOCOL.md 2) to the same clients. The clients are `deformd load`'s: one
// client scrubs a twist as fast as it is answered (every frame a full POSITIONS frame of the
// mesh: 12 bytes a vertex), the watchers only receive. The Node server speaks just enough of the
// protocol for them: `open` (reply, METADATA, TRIANGLES, POSITIONS), a reply to each command
// with the next revision and one POSITIONS frame of the same size, built once and sent to every
// client, and the two HTTP answers of the consistency check (summary, binary PLY). It computes
// nothing: the figure is what a server that only forwards frames reaches.
//   node bench/bench_stream.mjs BUILD/app/deformd MESH [MESH ...] [--watchers N] [--seconds S]
// Prints frames/s and MB/s received for each server and mesh.
import { startServe, loadJson } from './deformd_process.mjs';
import { readFileSync } from 'node:fs';
import http from 'node:http';
import { WebSocketServer } from 'ws';

const args = process.argv.slice(2);
const option = (name, fallback) => {
  const at = args.indexOf(name);
  if (at < 0) return fallback;
  const value = args[at + 1];
  args.splice(at, 2);
  return value;
};
const watchers = Number(option('--watchers', '15'));
const seconds = Number(option('--seconds', '10'));
const [binary, ...meshes] = args;
if (!binary || meshes.length === 0) {
  console.error('usage: node bench/bench_stream.mjs DEFORMD MESH [MESH ...] [--watchers N] [--seconds S]');
  process.exit(2);
}

/** The mesh as deformd serves it: METADATA, TRIANGLES and POSITIONS of revision 0. */
async function fetchOpened(port, id) {
  const { WebSocket } = await import('ws');
  const ws = new WebSocket(`ws://127.0.0.1:${port}/ws`);
  const got = { binary: [] };
  await new Promise((resolve, reject) => {
    ws.on('open', () => {
      // Version 2, as `deformd load` speaks it: the METADATA message the Node server forwards.
      ws.send(JSON.stringify({ op: 'hello', version: 2 }));
      ws.send(JSON.stringify({ op: 'open', mesh: id }));
    });
    ws.on('message', (data, isBinary) => {
      if (isBinary) {
        got.binary.push(Buffer.from(data));
        if (got.binary.length === 2) resolve();
      } else {
        const message = JSON.parse(data.toString());
        if (message.type === 'metadata') got.metadata = message;
      }
    });
    ws.on('error', reject);
  });
  ws.close();
  return { metadata: got.metadata, triangles: got.binary[0], positions: got.binary[1] };
}

/** A POSITIONS frame (PROTOCOL.md 2) of `positions` (a Float32Array view) at `revision`. */
function positionsFrame(mesh, revision, positions) {
  const L = Buffer.byteLength(mesh);
  const P = (L + 3) & ~3;
  const H = 12 + P + 24;
  const V = positions.length / 3;
  const out = Buffer.alloc(H + 12 * V);
  out.write('DFMD', 0, 'ascii');
  out.writeUInt8(1, 4);
  out.writeUInt8(2, 5);
  out.writeUInt16LE(0, 6);
  out.writeUInt32LE(L, 8);
  out.write(mesh, 12, 'ascii');
  out.writeBigUInt64LE(BigInt(revision), 12 + P);
  out.writeBigUInt64LE(BigInt(revision), 20 + P);
  out.writeUInt32LE(V, 28 + P);
  out.writeUInt32LE(V, 32 + P);
  Buffer.from(positions.buffer, positions.byteOffset, positions.byteLength).copy(out, H);
  return out;
}

/** Binary little-endian PLY of the positions and triangles (what GET .../mesh?format=ply gives). */
function plyOf(positions, triangles) {
  const V = positions.length / 3;
  const F = triangles.length / 3;
  const header = `ply\nformat binary_little_endian 1.0\nelement vertex ${V}\nproperty float x\nproperty float y\n` +
    `property float z\nelement face ${F}\nproperty list uchar uint vertex_indices\nend_header\n`;
  const out = Buffer.alloc(Buffer.byteLength(header) + 12 * V + 13 * F);
  let at = out.write(header, 0, 'ascii');
  Buffer.from(positions.buffer, positions.byteOffset, positions.byteLength).copy(out, at);
  at += 12 * V;
  for (let f = 0; f < F; ++f) {
    out.writeUInt8(3, at);
    for (let k = 0; k < 3; ++k) out.writeUInt32LE(triangles[3 * f + k], at + 1 + 4 * k);
    at += 13;
  }
  return out;
}

/** The plain Node.js server: resolves with {server, port}. */
function startNode(id, opened) {
  const dv = new DataView(opened.positions.buffer, opened.positions.byteOffset, opened.positions.byteLength);
  const L = dv.getUint32(8, true);
  const P = (L + 3) & ~3;
  const V = dv.getUint32(28 + P, true);
  const positions = new Float32Array(opened.positions.buffer.slice(opened.positions.byteOffset + 36 + P,
    opened.positions.byteOffset + 36 + P + 12 * V));
  const tv = new DataView(opened.triangles.buffer, opened.triangles.byteOffset, opened.triangles.byteLength);
  const F = tv.getUint32(32 + P, true);
  const triangles = new Uint32Array(opened.triangles.buffer.slice(opened.triangles.byteOffset + 36 + P,
    opened.triangles.byteOffset + 36 + P + 12 * F));
  const ply = plyOf(positions, triangles);
  let revision = 0;
  const subscribers = new Set();
  const server = http.createServer((req, res) => {
    const url = new URL(req.url, 'http://x');
    if (url.pathname === `/api/meshes/${id}`) {
      res.setHeader('Content-Type', 'application/json');
      res.end(JSON.stringify({ id, state: 'ready', progress: 1, revision, vertices: V, faces: F }));
    } else if (url.pathname === `/api/meshes/${id}/mesh`) {
      res.setHeader('Content-Type', 'application/octet-stream');
      res.end(ply);
    } else {
      res.statusCode = 404;
      res.end('{"error":{"code":"not_found","message":"no"}}');
    }
  });
  const wss = new WebSocketServer({ server, path: '/ws', perMessageDeflate: false });
  wss.on('connection', (ws) => {
    ws.on('close', () => subscribers.delete(ws));
    ws.on('message', (data) => {
      const message = JSON.parse(data.toString());
      const reply = (body) => ws.send(JSON.stringify(message.id === undefined ? body : { ...body, id: message.id }));
      if (message.op === 'hello') {
        reply({ op: 'hello', version: 2, server: 'node-ws', session: 'n' });
      } else if (message.op === 'open') {
        reply({ op: 'open', ok: true, mesh: id, state: 'ready' });
        ws.send(JSON.stringify({ ...opened.metadata, revision }));
        ws.send(opened.triangles);
        ws.send(positionsFrame(id, revision, positions));
        subscribers.add(ws);
      } else if (message.op === 'ack') {
        // deformd's flow control (PROTOCOL.md 1.2); this server sends without bound.
      } else {
        revision += 1;
        reply({ ok: true, op: message.op, mesh: id, revision, changed: V, points: [] });
        const frame = positionsFrame(id, revision, positions);  // built once, sent to all
        for (const s of subscribers) s.send(frame, { binary: true });
      }
    });
  });
  return new Promise((resolve) => server.listen(0, '127.0.0.1', () => resolve({ server, wss, port: server.address().port })));
}

/** The load run of both servers: 1 client twisting at up to 1000 Hz, the watchers. */
function runLoad(port, id) {
  return loadJson(binary, ['--url', `ws://127.0.0.1:${port}/ws`, '--mesh', id, '--mode', 'twist', '--clients', '1',
    '--watchers', String(watchers), '--duration', String(seconds), '--rate', '1000']);
}

console.log(`streaming: 1 client twisting at up to 1000 Hz + ${watchers} watchers, ${seconds} s a run; ` +
  'frames/s = binary frames received per second by all clients together');
for (const mesh of meshes) {
  const deformd = await startServe(binary, mesh, ['--precompute-threads', '2']);
  const opened = await fetchOpened(deformd.port, deformd.id);
  const frameMb = opened.positions.length / 1e6;
  const ours = await runLoad(deformd.port, deformd.id);
  deformd.child.kill('SIGTERM');
  const node = await startNode(deformd.id, opened);
  const theirs = await runLoad(node.port, deformd.id);
  node.wss.close();
  node.server.close();
  const line = (name, r) => `  ${name.padEnd(8)} ${r.updates_per_s.toFixed(1).padStart(8)} frames/s  ` +
    `${r.mb_per_s.toFixed(1).padStart(7)} MB/s  commands ${r.commands}  p50 ${r.latency_ms.p50.toFixed(2)} ms  ` +
    `p99 ${r.latency_ms.p99.toFixed(2)} ms  errors ${r.errors}  consistent ${r.consistent}`;
  console.log(`${mesh}: ${opened.metadata.vertices} vertices, POSITIONS frame ${frameMb.toFixed(2)} MB`);
  console.log(line('deformd', ours));
  console.log(line('node ws', theirs));
  console.log(`  ratio    ${(ours.updates_per_s / theirs.updates_per_s).toFixed(2)}x frames/s`);
}
process.exit(0);
