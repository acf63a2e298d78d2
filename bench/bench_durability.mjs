// What durability costs on the paths users wait on, against real `deformd serve` processes:
// - a command's round trip (WebSocket move of one control point: send to reply) with
//   --ephemeral and with a data directory (fdatasync before the reply), interleaved;
// - acknowledged commands per second on one mesh: 8 WebSocket clients (one process, commands
//   naming the mesh, so replies only) each sending its next command when the last is
//   answered, and HTTP batches of 100;
// - a restart with LOGGED commands in the log (moves, rotates, scales, undos and twists in
//   gestures): from the process's start to the mesh ready again, against the time the server
//   takes to read the same mesh file alone (its "load" on an --ephemeral start).
//   node --experimental-websocket bench/bench_durability.mjs DEFORMD MESH [LOGGED] [ROUNDS]
// BENCH_WS_CLIENTS=N in the environment: N WebSocket clients instead of 8.
// Prints figures. Uses a temporary directory on the disk of the system's temporary folder.
import { spawn } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const [binary, mesh, loggedText = '10000', roundsText = '400'] = process.argv.slice(2);
if (!binary || !mesh) {
  console.error('usage: node --experimental-websocket bench/bench_durability.mjs DEFORMD MESH [LOGGED] [ROUNDS]');
  process.exit(2);
}
const logged = Number(loggedText);
const rounds = Number(roundsText);
const wsClients = Number(process.env.BENCH_WS_CLIENTS ?? 8);
const work = mkdtempSync(join(tmpdir(), 'deformd-bench-durability-'));

const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
const p99 = (xs) => [...xs].sort((a, b) => a - b)[Math.min(xs.length - 1, Math.floor(xs.length * 0.99))];

/** Starts a server; resolves once the mesh is ready, with the time that took and its log. */
function start(args) {
  const t0 = performance.now();
  const child = spawn(binary, ['serve', '--host', '127.0.0.1', '--port', '0', '--mesh', mesh, ...args],
    { stdio: ['ignore', 'ignore', 'pipe'] });
  return new Promise((resolve, reject) => {
    let log = '';
    let port = 0;
    child.stderr.on('data', (chunk) => {
      log += chunk;
      const m = /listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(log);
      if (m) port = Number(m[1]);
      const ready = /mesh (\S+) ready/.exec(log);
      if (port && ready) resolve({ child, port, id: ready[1], log, ms: performance.now() - t0 });
      if (/failed/.test(log)) reject(new Error(log));
    });
    child.on('exit', () => reject(new Error(`server exited:\n${log}`)));
  });
}

function stop(server, signal = 'SIGTERM') {
  return new Promise((resolve) => {
    server.child.on('exit', resolve);
    server.child.kill(signal);
  });
}

/**
 * A WebSocket whose replies (JSON messages with "ok" or "error") are awaited. open: the mesh is
 * opened (the client then also receives every other client's changes); else every command
 * names the mesh and only its reply comes back.
 */
async function connect(server, open = true) {
  const ws = new WebSocket(`ws://127.0.0.1:${server.port}/ws?mesh=${server.id}`);
  ws.binaryType = 'arraybuffer';
  const replies = [];
  let waiting = null;
  ws.onmessage = (event) => {
    if (typeof event.data !== 'string') return;
    const message = JSON.parse(event.data);
    if (!('ok' in message) && !('error' in message)) return;
    if (waiting) { const w = waiting; waiting = null; w(message); } else replies.push(message);
  };
  await new Promise((resolve, reject) => { ws.onopen = resolve; ws.onerror = reject; });
  const reply = () => new Promise((resolve) => { if (replies.length) resolve(replies.shift()); else waiting = resolve; });
  if (open) {
    ws.send(JSON.stringify({ op: 'open', mesh: server.id }));
    const opened = await reply();
    if (!opened.ok) throw new Error(JSON.stringify(opened));
  }
  return {
    async request(command) {
      ws.send(JSON.stringify(open ? command : { ...command, mesh: server.id }));
      const r = await reply();
      if (!r.ok) throw new Error(JSON.stringify(r));
      return r;
    },
    close() { ws.close(); },
  };
}

const move = (point, i) => ({ op: 'move', points: [{ id: point, by: [i % 2 ? 1e-4 : -1e-4, 0, 0] }] });

async function roundTrips(server) {
  const client = await connect(server);
  for (let i = 0; i < 20; ++i) await client.request(move(1, i));  // warm up
  const times = [];
  for (let i = 0; i < rounds; ++i) {
    const t0 = performance.now();
    await client.request(move(1, i));
    times.push(performance.now() - t0);
  }
  client.close();
  return times;
}

async function throughput(server, seconds = 3) {
  const clients = await Promise.all(Array.from({ length: wsClients }, () => connect(server, false)));
  const until = performance.now() + seconds * 1000;
  let done = 0;
  await Promise.all(clients.map(async (client, k) => {
    for (let i = 0; performance.now() < until; ++i) {
      await client.request(move(2 + k, i));
      ++done;
    }
  }));
  clients.forEach((c) => c.close());
  const batches = [];
  let batched = 0;
  const t0 = performance.now();
  while (performance.now() - t0 < seconds * 1000) {
    const body = JSON.stringify(Array.from({ length: 100 }, (_, i) => move(20, i)));
    const res = await fetch(`http://127.0.0.1:${server.port}/api/meshes/${server.id}/commands`,
      { method: 'POST', headers: { 'Content-Type': 'application/json' }, body });
    batches.push(await res.json());
    batched += 100;
  }
  return { ws: done / seconds, http: batched / ((performance.now() - t0) / 1000) };
}

/** LOGGED commands over HTTP in batches of 100: a mix of what editing produces. */
async function fill(server) {
  let sent = 0;
  const twist = (gesture, angle) => ({ op: 'twist', from: [0, 0, 0], to: [0, 1, 0], angle, gesture });
  while (sent < logged) {
    const batch = [];
    for (let i = 0; i < 100 && sent < logged; ++i, ++sent) {
      const k = sent % 50;
      if (k < 40) batch.push({ ...move(3 + (sent % 7), sent), gesture: `drag-${Math.floor(sent / 40)}` });
      else if (k < 43) batch.push({ op: 'rotate', id: 4, axis: [0, 0, 1], angle: 0.01 });
      else if (k < 45) batch.push({ op: 'scale', id: 5, factor: 1.001 });
      else if (k < 48) batch.push(twist(`scrub-${Math.floor(sent / 50)}`, 0.01 * (k - 44)));
      else batch.push({ op: k === 48 ? 'undo' : 'redo' });
    }
    const res = await fetch(`http://127.0.0.1:${server.port}/api/meshes/${server.id}/commands`,
      { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(batch) });
    const replies = await res.json();
    if (!Array.isArray(replies)) throw new Error(JSON.stringify(replies));
    const bad = replies.find((r) => !r.ok);
    if (bad) throw new Error(JSON.stringify(bad));
  }
}

const loadMs = (log) => Number(/ load ([\d.]+) ms/.exec(log)[1]);

try {
  const results = { ephemeral: [], durable: [], tput: { ephemeral: [], durable: [] }, readMs: [] };
  for (let run = 0; run < 3; ++run) {
    for (const mode of ['ephemeral', 'durable']) {
      const dir = join(work, `run-${run}-${mode}`);
      const server = await start(mode === 'ephemeral' ? ['--ephemeral'] : ['--data-dir', dir]);
      if (mode === 'ephemeral') results.readMs.push(loadMs(server.log));
      results[mode].push(...(await roundTrips(server)));
      results.tput[mode].push(await throughput(server));
      await stop(server);
      rmSync(dir, { recursive: true, force: true });
    }
  }
  const e = median(results.ephemeral), d = median(results.durable);
  console.log(`mesh ${mesh}`);
  console.log(`move round trip, ${3 * rounds} each: ephemeral p50 ${e.toFixed(3)} ms p99 ${p99(results.ephemeral).toFixed(3)} ms; ` +
    `durable p50 ${d.toFixed(3)} ms p99 ${p99(results.durable).toFixed(3)} ms; added p50 ${(d - e).toFixed(3)} ms`);
  for (const mode of ['ephemeral', 'durable']) {
    const t = results.tput[mode];
    console.log(`${mode}: acknowledged commands/s, ${wsClients} WebSocket clients ${t.map((x) => x.ws.toFixed(0)).join(' / ')}; ` +
      `HTTP batches of 100 ${t.map((x) => x.http.toFixed(0)).join(' / ')}`);
  }

  // Restart with LOGGED commands.
  const dir = join(work, 'restart');
  let server = await start(['--data-dir', dir]);
  const t0 = performance.now();
  await fill(server);
  console.log(`${logged} commands logged in ${((performance.now() - t0) / 1000).toFixed(1)} s`);
  await stop(server, 'SIGKILL');
  const restarts = [];
  for (let run = 0; run < 3; ++run) {
    server = await start(['--data-dir', dir]);
    restarts.push(server.ms);
    const line = /mesh \S+ ready \(restored[^)]*\)\)/.exec(server.log);
    if (run === 0) console.log(line ? line[0] : server.log);
    await stop(server, 'SIGKILL');
  }
  const read = median(results.readMs);
  console.log(`restart to ready: ${restarts.map((x) => x.toFixed(0)).join(' / ')} ms; reading the mesh file alone ` +
    `${results.readMs.map((x) => x.toFixed(0)).join(' / ')} ms; ratio ${(median(restarts) / read).toFixed(2)}`);
} finally {
  rmSync(work, { recursive: true, force: true });
}
