// What TLS costs on the paths users wait on: opening a mesh (METADATA, TRIANGLES and a full
// POSITIONS frame), a control-point move's round trip (reply and DELTA), and an HTTP download
// of the mesh, over plain HTTP/WebSocket and over HTTPS/WSS (--tls-cert), against one real
// `deformd serve` each, with a token (so every request is also checked).
//   node --experimental-websocket bench/bench_transport.mjs BUILD/app/deformd MESH [ROUNDS]
// Needs openssl (a self-signed certificate is made in a temporary folder). Prints figures.
import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import https from 'node:https';
import http from 'node:http';

const [binary, mesh, roundsText = '200'] = process.argv.slice(2);
if (!binary || !mesh) {
  console.error('usage: node --experimental-websocket bench/bench_transport.mjs DEFORMD MESH [ROUNDS]');
  process.exit(2);
}
const rounds = Number(roundsText);
const token = 'bench-transport-token-0123456789';
const dir = mkdtempSync(join(tmpdir(), 'deformd-bench-'));
const cert = join(dir, 'cert.pem');
const key = join(dir, 'key.pem');
execFileSync('openssl', ['req', '-x509', '-newkey', 'rsa:2048', '-nodes', '-days', '1', '-subj', '/CN=127.0.0.1',
  '-addext', 'subjectAltName=IP:127.0.0.1', '-keyout', key, '-out', cert], { stdio: 'ignore' });

function start(tls) {
  const args = ['serve', '--host', '127.0.0.1', '--port', '0', '--ephemeral', '--mesh', mesh];
  if (tls) args.push('--tls-cert', cert, '--tls-key', key);
  const child = spawn(binary, args, { env: { ...process.env, DEFORMD_TOKEN: token }, stdio: ['ignore', 'ignore', 'pipe'] });
  return new Promise((resolve, reject) => {
    let log = '';
    let port = 0;
    child.stderr.on('data', (chunk) => {
      log += chunk;
      const m = /listening on https?:\/\/127\.0\.0\.1:(\d+)\//.exec(log);
      if (m) port = Number(m[1]);
      if (port && / ready: /.test(log)) resolve({ child, port, id: /mesh (\S+) ready/.exec(log)[1] });
      if (/ failed/.test(log)) reject(new Error(log));
    });
    child.on('exit', () => reject(new Error(`server exited:\n${log}`)));
  });
}

const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
const p99 = (xs) => [...xs].sort((a, b) => a - b)[Math.min(xs.length - 1, Math.floor(xs.length * 0.99))];

function download(tls, port, path) {
  const agent = tls ? new https.Agent({ keepAlive: true, rejectUnauthorized: false }) : new http.Agent({ keepAlive: true });
  const lib = tls ? https : http;
  return (async () => {
    const times = [];
    let bytes = 0;
    for (let i = 0; i < 20; ++i) {
      const t0 = performance.now();
      bytes = await new Promise((resolve, reject) => {
        lib.get({ host: '127.0.0.1', port, path, agent, headers: { Authorization: `Bearer ${token}` } }, (res) => {
          let n = 0;
          res.on('data', (c) => { n += c.length; });
          res.on('end', () => resolve(n));
        }).on('error', reject);
      });
      times.push(performance.now() - t0);
    }
    agent.destroy();
    return { ms: median(times), bytes };
  })();
}

async function measure(tls) {
  const { child, port, id } = await start(tls);
  try {
    const url = `${tls ? 'wss' : 'ws'}://127.0.0.1:${port}/ws?mesh=${id}`;
    const queue = [];
    let waiting = null;
    const next = () => new Promise((resolve) => {
      if (queue.length) resolve(queue.shift()); else waiting = resolve;
    });
    const t0 = performance.now();
    const ws = new WebSocket(url, ['deformd', `deformd.bearer.${token}`]);
    ws.binaryType = 'arraybuffer';
    ws.onmessage = (event) => { if (waiting) { const w = waiting; waiting = null; w(event.data); } else queue.push(event.data); };
    await new Promise((resolve, reject) => { ws.onopen = resolve; ws.onerror = reject; });
    ws.send(JSON.stringify({ op: 'open' }));
    const reply = JSON.parse(await next());
    await next(); // METADATA
    const triangles = await next();
    const positions = await next();
    const openMs = performance.now() - t0;
    const times = [];
    let deltaBytes = 0;
    for (let i = 0; i < rounds; ++i) {
      const by = i % 2 ? -0.01 : 0.01;
      const s = performance.now();
      ws.send(JSON.stringify({ op: 'move', points: [{ id: 0, by: [0, by, 0] }] }));
      await next(); // reply
      deltaBytes = (await next()).byteLength;
      times.push(performance.now() - s);
    }
    ws.close();
    const get = await download(tls, port, `/api/meshes/${id}/mesh?format=ply`);
    return { reply, openMs, openBytes: triangles.byteLength + positions.byteLength, moveMs: median(times), moveP99: p99(times), deltaBytes, get };
  } finally {
    child.kill('SIGTERM');
  }
}

// The certificate is the one just made; Node's WebSocket takes no CA option, so verification
// is off for this process (it measures the transport, not the trust).
process.env.NODE_TLS_REJECT_UNAUTHORIZED = '0';
// Alternating, three times each: the first runs also warm Node up, so compare the later ones.
for (const tls of [false, true, false, true, false, true]) {
  const r = await measure(tls);
  console.log(`${tls ? 'TLS  ' : 'plain'}: open ${r.openMs.toFixed(1)} ms (${(r.openBytes / 1e6).toFixed(2)} MB of frames); `
    + `move round trip p50 ${r.moveMs.toFixed(3)} ms, p99 ${r.moveP99.toFixed(3)} ms (DELTA ${r.deltaBytes} B, ${rounds} moves); `
    + `GET mesh.ply ${r.get.ms.toFixed(1)} ms (${(r.get.bytes / 1e6).toFixed(2)} MB)`);
}
rmSync(dir, { recursive: true, force: true });
