// A slow client beside dragging clients (issue: "a slow client raises the others' p99 by less
// than 20% and server memory by less than its lag bound"). One `deformd serve` on MESH; pairs of
// `deformd load` runs (N clients dragging at 60 Hz), one run of each pair without and one with a
// slow client: a WebSocket (npm `ws`, bench/package.json) that opens the mesh, takes its first
// frame and then reads nothing (its socket paused) until the run ends. The order within a pair
// alternates, so that a drift of the machine falls on both sides alike. For each run: the load
// tool's p99 and errors, and the server's largest resident memory while it ran (VmRSS, sampled
// every 50 ms); then the median of the paired p99 ratios (with / without), the ratio of the
// medians, and the largest memory growth against the lag bound.
//   node bench/bench_slow_client.mjs DEFORMD MESH [--pairs N] [--seconds S] [--clients N]
//     [-- SERVE_FLAG ...]
import { execFile } from 'node:child_process';
import { startServe, loadJson } from './deformd_process.mjs';
import { promisify } from 'node:util';
import { readFileSync } from 'node:fs';
import { WebSocket } from 'ws';

const args = process.argv.slice(2);
const dashes = args.indexOf('--');
const serveFlags = dashes < 0 ? [] : args.splice(dashes).slice(1);
const option = (name, fallback) => {
  const at = args.indexOf(name);
  if (at < 0) return fallback;
  const value = args[at + 1];
  args.splice(at, 2);
  return value;
};
const pairs = Number(option('--pairs', '10'));
const seconds = Number(option('--seconds', '10'));
const clients = Number(option('--clients', '16'));
const [binary, mesh] = args;
if (!binary || !mesh || !(pairs >= 1) || !(seconds > 0) || !(clients >= 1)) {
  console.error('usage: node bench/bench_slow_client.mjs DEFORMD MESH [--pairs N] [--seconds S] [--clients N] [-- SERVE_FLAG ...]');
  process.exit(2);
}

/** The resident memory of process `pid` in bytes (VmRSS). */
function rssOf(pid) {
  const status = readFileSync(`/proc/${pid}/status`, 'utf8');
  return Number(/VmRSS:\s+(\d+) kB/.exec(status)[1]) * 1024;
}

/** Opens mesh `id` and stops reading once its first binary frame is in: resolves with a close(). */
function slowClient(port, id) {
  const ws = new WebSocket(`ws://127.0.0.1:${port}/ws`);
  return new Promise((resolve, reject) => {
    ws.on('open', () => ws.send(JSON.stringify({ op: 'open', mesh: id })));
    ws.on('message', (_data, isBinary) => {
      if (!isBinary) return;
      ws.removeAllListeners('message');
      ws._socket.pause(); // reads nothing more: the kernel's buffers fill, then the server's queue
      resolve(() => ws.terminate());
    });
    ws.on('error', reject);
  });
}

/** One `deformd load` run; resolves with its --json summary and the server's largest RSS. */
async function runLoad(server) {
  let peak = rssOf(server.child.pid);
  const sampler = setInterval(() => { peak = Math.max(peak, rssOf(server.child.pid)); }, 50);
  try {
    const summary = await loadJson(binary, ['--url', `ws://127.0.0.1:${server.port}/ws`, '--mesh', server.id,
      '--mode', 'drag', '--clients', String(clients), '--rate', '60', '--duration', String(seconds)]);
    return { summary, peak };
  } finally {
    clearInterval(sampler);
  }
}

const median = (values) => {
  const sorted = [...values].sort((a, b) => a - b);
  const mid = sorted.length >> 1;
  return sorted.length % 2 ? sorted[mid] : (sorted[mid - 1] + sorted[mid]) / 2;
};

// The bound of a connection's queue: --max-send-queue-bytes as given, else its default (help).
const queueFlag = serveFlags.indexOf('--max-send-queue-bytes');
const queueBound = queueFlag >= 0 ? Number(serveFlags[queueFlag + 1])
  : Number(/--max-send-queue-bytes N.*\((\d+)\)/.exec((await promisify(execFile)(binary, ['help', 'serve'])).stdout)[1]);
const server = await startServe(binary, mesh, serveFlags);
console.log(`slow client: ${clients} clients dragging at 60 Hz on ${server.id}, ${seconds} s a run, ${pairs} pairs; ` +
  'p99 in ms, RSS = the server\'s largest resident memory during the run');
await runLoad(server); // warm-up, not counted
const rows = [];
for (let pair = 0; pair < pairs; ++pair) {
  const row = {};
  for (const withSlow of pair % 2 === 0 ? [false, true] : [true, false]) {
    const close = withSlow ? await slowClient(server.port, server.id) : null;
    const run = await runLoad(server);
    if (close) close();
    row[withSlow ? 'slow' : 'plain'] = run;
    await new Promise((resolve) => setTimeout(resolve, 500)); // the slow socket's queue goes
  }
  rows.push(row);
  const { plain, slow } = row;
  console.log(`pair ${String(pair + 1).padStart(2)}: without p99 ${plain.summary.latency_ms.p99.toFixed(1).padStart(6)}` +
    ` (errors ${plain.summary.errors}, busy ${plain.summary.busy}, RSS ${(plain.peak / 1e6).toFixed(1)} MB)` +
    `  with p99 ${slow.summary.latency_ms.p99.toFixed(1).padStart(6)}` +
    ` (errors ${slow.summary.errors}, busy ${slow.summary.busy}, RSS ${(slow.peak / 1e6).toFixed(1)} MB)` +
    `  ratio ${(slow.summary.latency_ms.p99 / plain.summary.latency_ms.p99).toFixed(2)}`);
}
server.child.kill('SIGTERM');
const ratios = rows.map((r) => r.slow.summary.latency_ms.p99 / r.plain.summary.latency_ms.p99);
const plainP99 = rows.map((r) => r.plain.summary.latency_ms.p99);
const slowP99 = rows.map((r) => r.slow.summary.latency_ms.p99);
const growth = Math.max(...rows.map((r) => r.slow.peak - r.plain.peak));
const above = ratios.filter((x) => x > 1.2).length;
console.log(`median p99 without ${median(plainP99).toFixed(1)} ms, with ${median(slowP99).toFixed(1)} ms; ` +
  `ratio of the medians ${(median(slowP99) / median(plainP99)).toFixed(2)}, median of the paired ratios ` +
  `${median(ratios).toFixed(2)} (sorted: ${[...ratios].sort((a, b) => a - b).map((x) => x.toFixed(2)).join(' ')}; ` +
  `${above} of ${ratios.length} above 1.2)`);
console.log(`largest RSS growth with the slow client: ${(growth / 1e6).toFixed(2)} MB ` +
  `(a connection's queue is bounded by --max-send-queue-bytes ${(queueBound / 1e6).toFixed(2)} MB and --max-lag-ms)`);
process.exit(0);
