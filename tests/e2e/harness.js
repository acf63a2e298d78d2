// Shared pieces of the browser tests: building the web client, a real `deformd serve` on
// 127.0.0.1 (optionally with access tokens; its data in a fresh temporary directory unless the
// test names one), headless Chromium (Debian's, through playwright-core), a page on another
// origin, reading meshes back over the HTTP API (with the server's edit token when it has
// one), and driving the editor with the mouse. Every wait is bounded.
//
// The test files take describe, test and the hooks from here (node:test's, wrapped) so that
// one test can run alone or all in another order; each test sets up what it needs itself:
//   DEFORMD_E2E_ONLY=TEXT      runs only the tests whose full name ("suite > test") contains
//                              TEXT (a suite with none of them does not start at all); none
//                              matching fails the run
//   DEFORMD_E2E_SHUFFLE=SEED   runs each suite's tests in an order drawn from SEED (printed)

import assert from 'node:assert/strict';
import { execFileSync, spawn } from 'node:child_process';
import crypto from 'node:crypto';
import fs from 'node:fs';
import http from 'node:http';
import { createRequire } from 'node:module';
import os from 'node:os';
import path from 'node:path';
import * as nodeTest from 'node:test';
import { fileURLToPath } from 'node:url';

export const repoDir = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
export const webClientDir = path.join(repoDir, 'web_client');
export const webRoot = process.env.DEFORMD_WEB_ROOT ?? path.join(webClientDir, 'dist');
export const artifactsDir = process.env.DEFORMD_TEST_ARTIFACTS ?? path.join(repoDir, 'test-artifacts');

// With DEFORMD_RECORD_REQUESTS naming a file (ctest sets it for e2e_client), every text this
// process sends over a WebSocket (with its connection's protocol version, from its last hello)
// and every HTTP command body it POSTs is appended to the file, one JSON line each, as the C++
// server harness records its requests: protocol_schema checks them against the schemas.
if (process.env.DEFORMD_RECORD_REQUESTS) recordRequests(process.env.DEFORMD_RECORD_REQUESTS);

function recordRequests(file) {
  const record = (via, version, text) => {
    const line = text.length <= 65536 ? { via, version, text } : { via, version, bytes: text.length };
    fs.appendFileSync(file, `${JSON.stringify(line)}\n`);
  };
  if (typeof globalThis.WebSocket === 'function') {
    const send = globalThis.WebSocket.prototype.send;
    globalThis.WebSocket.prototype.send = function sendRecorded(data) {
      if (typeof data === 'string') {
        record('ws', this.deformdVersion_ ?? 1, data);
        let sent = null;
        try {
          sent = JSON.parse(data);
        } catch {
          // not JSON: recorded as it is
        }
        if (sent?.op === 'hello' && (sent.version === 1 || sent.version === 2)) this.deformdVersion_ = sent.version;
      }
      return send.call(this, data);
    };
  }
  const fetchOriginal = globalThis.fetch;
  globalThis.fetch = function fetchRecorded(input, init) {
    const url = typeof input === 'string' ? input : String(input?.url ?? input);
    if (init?.method === 'POST' && /\/commands(\?|$)/.test(url) && typeof init.body === 'string') {
      record('http', 1, init.body);
    }
    return fetchOriginal.call(this, input, init);
  };
}

// ---- selecting and ordering tests ----------------------------------------------------------------

const ONLY = process.env.DEFORMD_E2E_ONLY ?? '';
const SHUFFLE_SEED = process.env.DEFORMD_E2E_SHUFFLE ?? '';
let collecting = null; // the suite whose body is being read: {name, hooks, items}
let selectedCount = 0;
if (ONLY) {
  process.on('exit', () => {
    if (selectedCount > 0) return;
    process.stderr.write(`DEFORMD_E2E_ONLY=${JSON.stringify(ONLY)} matches no test\n`);
    process.exitCode = 1;
  });
}

/** A generator of numbers in [0, 1) drawn from a text seed (mulberry32 of its FNV-1a hash). */
export function seededRandom(seed) {
  let state = 2166136261;
  for (const char of String(seed)) state = Math.imul(state ^ char.codePointAt(0), 16777619) >>> 0;
  return () => {
    state = (state + 0x6d2b79f5) >>> 0;
    let t = state;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

/** `items` in an order drawn from `seed` (Fisher-Yates): a new array. */
export function shuffled(items, seed) {
  const random = seededRandom(seed);
  const out = items.slice();
  for (let k = out.length - 1; k > 0; --k) {
    const j = Math.floor(random() * (k + 1));
    [out[k], out[j]] = [out[j], out[k]];
  }
  return out;
}

function fullName(name) {
  return collecting ? `${collecting.name} > ${name}` : name;
}

/**
 * node:test's describe: its body is read at once, then the suite is registered with its hooks
 * and the tests DEFORMD_E2E_ONLY selects, in the order DEFORMD_E2E_SHUFFLE draws (or as
 * written); a suite with no selected test is not registered, so its hooks do not run.
 */
export function describe(name, options, fn) {
  if (typeof options === 'function') [options, fn] = [{}, options];
  const suite = { name: fullName(name), hooks: [], items: [] };
  const outer = collecting;
  collecting = suite;
  try {
    fn();
  } finally {
    collecting = outer;
  }
  if (suite.items.length === 0) return;
  let items = suite.items;
  if (SHUFFLE_SEED) {
    items = shuffled(items, `${SHUFFLE_SEED}/${suite.name}`);
    process.stdout.write(`DEFORMD_E2E_SHUFFLE=${SHUFFLE_SEED}: ${suite.name}: ${items.map((item) => item.name).join(' | ')}\n`);
  }
  register({ name, register: () => nodeTest.describe(name, options, () => {
    for (const { kind, args } of suite.hooks) nodeTest[kind](...args);
    for (const item of items) item.register();
  }) });
}

/** node:test's test, registered only when DEFORMD_E2E_ONLY selects it (in its suite's order). */
export function test(name, ...rest) {
  const whole = fullName(name);
  if (ONLY && !whole.includes(ONLY)) return;
  selectedCount++;
  if (ONLY) process.stdout.write(`DEFORMD_E2E_ONLY selects: ${whole}\n`);
  register({ name, register: () => nodeTest.test(name, ...rest) });
}

function register(item) {
  if (collecting) collecting.items.push(item);
  else item.register();
}

const hook = (kind) => (...args) => {
  if (collecting) collecting.hooks.push({ kind, args });
  else nodeTest[kind](...args);
};
export const before = hook('before');
export const after = hook('after');
export const beforeEach = hook('beforeEach');
export const afterEach = hook('afterEach');

const requireFromClient = createRequire(path.join(webClientDir, 'package.json'));
const { chromium } = (() => {
  try {
    return requireFromClient('playwright-core');
  } catch {
    throw new Error('playwright-core is missing: run `npm ci` in web_client/ (scripts/setup.sh does)');
  }
})();

const CHROMIUM = process.env.DEFORMD_CHROMIUM || '/usr/bin/chromium';
const CHROMIUM_ARGS = [
  '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync',
  '--use-gl=swiftshader', '--enable-unsafe-swiftshader',
];

/** Builds web_client/dist when it is missing or older than a source file. */
export function ensureClientBuilt() {
  if (process.env.DEFORMD_WEB_ROOT) return; // the caller brings its own build
  const built = path.join(webRoot, 'index.html');
  const sources = [path.join(webClientDir, 'index.html'), path.join(webClientDir, 'vite.config.js'),
    path.join(webClientDir, 'package.json'), ...listFiles(path.join(webClientDir, 'src'))];
  const builtAt = fs.existsSync(built) ? fs.statSync(built).mtimeMs : 0;
  if (sources.every((file) => fs.statSync(file).mtimeMs <= builtAt)) return;
  execFileSync('npm', ['run', '--silent', 'build'], { cwd: webClientDir, stdio: ['ignore', 'ignore', 'inherit'], timeout: 180_000 });
}

function listFiles(dir) {
  return fs.readdirSync(dir, { withFileTypes: true }).flatMap((entry) =>
    entry.isDirectory() ? listFiles(path.join(dir, entry.name)) : [path.join(dir, entry.name)]);
}

/** A random access token (32 characters of A-Za-z0-9-_). */
export function randomToken() {
  return crypto.randomBytes(24).toString('base64url');
}

/** Writes a --token-file (`edit TOKEN` / `read TOKEN` lines, a comment) and returns its path. */
export function writeTokenFile({ edit, read }) {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'deformd-e2e-tokens-'));
  const file = path.join(dir, 'tokens');
  const lines = ['# deformd access tokens for the e2e tests'];
  if (edit) lines.push(`edit ${edit}`);
  if (read) lines.push(`read ${read}`);
  fs.writeFileSync(file, `${lines.join('\n')}\n`, { mode: 0o600 });
  return file;
}

// How long to wait for the `editor:` line once `listening on` is there (a server that prints none).
const EDITOR_LINE_GRACE_MS = 3000;

/** The `deformd` binary the tests run ($DEFORMD_BINARY, or build/app/deformd). */
export function deformdBinary() {
  const binary = process.env.DEFORMD_BINARY ?? path.join(repoDir, 'build', 'app', 'deformd');
  if (!fs.existsSync(binary)) throw new Error(`no deformd at ${binary}: build it, or set DEFORMD_BINARY`);
  return binary;
}

let dataDirSupported = null;
/** Whether this `deformd serve` keeps its meshes in a data directory (`--data-dir`). */
export function serverHasDataDir() {
  dataDirSupported ??= execFileSync(deformdBinary(), ['help', 'serve'], { encoding: 'utf8', timeout: 10_000 }).includes('--data-dir');
  return dataDirSupported;
}

/** A fresh, empty temporary directory for a server's data. */
export function freshDataDir() {
  return fs.mkdtempSync(path.join(os.tmpdir(), 'deformd-e2e-data-'));
}

/**
 * Starts `deformd serve` on 127.0.0.1 (port 0: a free one) and resolves once it logs its URL
 * and the editor's (`editor: http://HOST:PORT/#token=TOKEN`; `editorUrl` null when it prints none).
 * A server that keeps a data directory gets `dataDir`, or (unless `args` has --ephemeral) a
 * fresh temporary one that stop() removes: never the default `deformd-data/` of the working
 * directory, so runs do not share state.
 * @param {object} [options]
 * @param {{edit?: string, read?: string}} [options.tokens] set as DEFORMD_TOKEN / DEFORMD_READ_TOKEN
 * @param {object} [options.env] more environment variables
 * @param {string} [options.token] the token the harness's HTTP helpers send (default tokens.edit)
 * @param {string} [options.dataDir] the server's --data-dir (kept by stop(): the caller's)
 * @returns {Promise<{url: string, port: number, editorUrl: string|null, token: string|null,
 *   dataDir: string|null, log: () => string, stop: () => Promise<void>, kill: () => Promise<void>}>}
 *   stop(): SIGTERM (SIGKILL after 5 s); kill(): SIGKILL at once, as a crash
 */
export function startServer({ port = 0, args = [], tokens = {}, env = {}, token, dataDir, timeoutMs = 30_000 } = {}) {
  const binary = deformdBinary();
  const ownDataDir = !dataDir && !args.includes('--ephemeral') && serverHasDataDir() ? freshDataDir() : null;
  const dataDirUsed = dataDir ?? ownDataDir;
  const removeOwnDataDir = () => { if (ownDataDir) fs.rmSync(ownDataDir, { recursive: true, force: true }); };
  const childEnv = { ...process.env };
  delete childEnv.DEFORMD_TOKEN; // only what the test asks for
  delete childEnv.DEFORMD_READ_TOKEN;
  if (tokens.edit) childEnv.DEFORMD_TOKEN = tokens.edit;
  if (tokens.read) childEnv.DEFORMD_READ_TOKEN = tokens.read;
  Object.assign(childEnv, env);
  const storage = dataDirUsed ? ['--data-dir', dataDirUsed] : [];
  const child = spawn(binary, ['serve', '--host', '127.0.0.1', '--port', String(port), '--web-root', webRoot, ...storage, ...args],
    { stdio: ['ignore', 'pipe', 'pipe'], env: childEnv });
  let output = '';
  let listeningSeen = false;
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => {
      child.kill('SIGKILL');
      removeOwnDataDir();
      reject(new Error(`deformd serve did not report its port within ${timeoutMs} ms:\n${output}`));
    }, timeoutMs);
    let graceTimer = null;
    let finished = false;
    const finish = () => {
      if (finished) return;
      finished = true;
      clearTimeout(timer);
      clearTimeout(graceTimer);
      child.stdout.off('data', onData);
      child.stderr.off('data', onData);
      child.stdout.on('data', (chunk) => { output += chunk; });
      child.stderr.on('data', (chunk) => { output += chunk; });
      const boundPort = Number(/listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(output)[1]);
      const editor = /^.*editor: (http:\/\/\S+)/m.exec(output);
      resolve({
        url: `http://127.0.0.1:${boundPort}`,
        port: boundPort,
        editorUrl: editor ? editor[1] : null,
        token: token ?? tokens.edit ?? null,
        dataDir: dataDirUsed,
        log: () => output,
        stop: () => stopProcess(child).then(removeOwnDataDir),
        kill: () => stopProcess(child, 0, 'SIGKILL').then(removeOwnDataDir),
      });
    };
    const onData = (chunk) => {
      output += chunk;
      if (!listeningSeen && /listening on http:\/\/127\.0\.0\.1:(\d+)\//.test(output)) {
        listeningSeen = true;
        graceTimer = setTimeout(finish, EDITOR_LINE_GRACE_MS);
      }
      if (listeningSeen && /editor: http:\/\/\S+\n/.test(output)) finish();
    };
    child.stdout.setEncoding('utf8').on('data', onData);
    child.stderr.setEncoding('utf8').on('data', onData);
    child.on('exit', (code, signal) => {
      clearTimeout(timer);
      if (!finished) removeOwnDataDir();
      reject(new Error(`deformd serve exited (${code ?? signal}) before listening:\n${output}`));
    });
  });
}

/** Sends `signal` and resolves once the process is gone (SIGKILL after `graceMs`). */
function stopProcess(child, graceMs = 5000, signal = 'SIGTERM') {
  if (child.exitCode !== null || child.signalCode !== null) return Promise.resolve();
  return new Promise((resolve) => {
    const timer = setTimeout(() => child.kill('SIGKILL'), graceMs);
    child.once('exit', () => {
      clearTimeout(timer);
      resolve();
    });
    child.kill(signal);
  });
}

/** Headless Chromium with a fresh profile. close() removes the profile. */
export async function launchBrowser() {
  if (!fs.existsSync(CHROMIUM)) throw new Error(`no Chromium at ${CHROMIUM}: install it (scripts/setup.sh --browser) or set DEFORMD_CHROMIUM`);
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'deformd-e2e-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    args: CHROMIUM_ARGS,
    viewport: { width: 1100, height: 720 },
    timeout: 30_000,
  });
  return {
    context,
    async close() {
      await context.close();
      fs.rmSync(profile, { recursive: true, force: true });
    },
  };
}

/**
 * A new tab that records console errors and uncaught exceptions in `errors`, every console
 * message in `consoleTexts` and every request's URL in `requestUrls` (where a token must not be).
 */
export async function newPage(context) {
  const page = await context.newPage();
  page.errors = [];
  page.consoleTexts = [];
  page.requestUrls = [];
  page.on('request', (request) => page.requestUrls.push(request.url()));
  page.on('console', (message) => {
    page.consoleTexts.push(message.text());
    if (message.type() === 'error') page.errors.push(`console: ${message.text()}`);
  });
  page.on('pageerror', (error) => page.errors.push(`pageerror: ${error.message}`));
  page.setDefaultTimeout(15_000);
  return page;
}

/** Opens /?mesh=ID and waits until the mesh is drawn. */
export async function openEditor(page, server, mesh) {
  await page.goto(`${server.url}/?mesh=${encodeURIComponent(mesh)}`);
  await waitForEditorReady(page);
}

export async function waitForEditorReady(page) {
  await page.waitForFunction(() => window.deformd?.page === 'editor' && window.deformd.status() === 'open' &&
    window.deformd.meshState() === 'ready' && window.deformd.revision() !== null && !document.querySelector('#overlay:not([hidden])'));
}

/** Waits until the page answered all it sent and holds the revision the server reports. */
export async function settle(page, server, mesh) {
  if (!(await page.evaluate(() => window.deformd.idle()))) throw new Error('the page still waits for replies after 10 s');
  const deadline = Date.now() + 10_000;
  for (;;) {
    const serverRevision = (await getJson(server, `/api/meshes/${mesh}`)).revision;
    const pageRevision = await page.evaluate(() => window.deformd.revision());
    if (pageRevision === serverRevision) return serverRevision;
    if (Date.now() > deadline) throw new Error(`page at revision ${pageRevision}, server at ${serverRevision}`);
    await new Promise((resolve) => setTimeout(resolve, 50));
  }
}

/** Resolves once the server reports `mesh` ready (a demo mesh is still precomputing just after the start). */
export async function waitForMeshReady(server, mesh, timeoutMs = 30_000) {
  const deadline = Date.now() + timeoutMs;
  for (;;) {
    const { state } = await getJson(server, `/api/meshes/${mesh}`);
    if (state === 'ready') return;
    if (Date.now() > deadline) throw new Error(`${mesh} still ${state} after ${timeoutMs} ms`);
    await new Promise((resolve) => setTimeout(resolve, 50));
  }
}

/** Request headers with the server's (edit) token, if it has one, and `headers`. */
export function withToken(server, headers = {}) {
  return server.token ? { Authorization: `Bearer ${server.token}`, ...headers } : { ...headers };
}

export async function getJson(server, urlPath, init = {}) {
  const response = await fetch(`${server.url}${urlPath}`, { ...init, headers: withToken(server, init.headers) });
  const text = await response.text();
  if (!response.ok) throw new Error(`${init?.method ?? 'GET'} ${urlPath}: ${response.status} ${text}`);
  return text ? JSON.parse(text) : null;
}

/** POST /api/meshes/{mesh}/commands with the server's token; resolves with the reply. */
export function postCommands(server, mesh, commands) {
  return getJson(server, `/api/meshes/${mesh}/commands`, {
    method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(commands),
  });
}

/** The server's current vertex positions of a mesh, from its binary PLY download. */
export async function serverPositions(server, mesh) {
  const response = await fetch(`${server.url}/api/meshes/${mesh}/mesh?format=ply`, { headers: withToken(server) });
  if (!response.ok) throw new Error(`mesh download: ${response.status}`);
  return parseBinaryPlyPositions(Buffer.from(await response.arrayBuffer()));
}

const PLY_SIZES = { char: 1, uchar: 1, int8: 1, uint8: 1, short: 2, ushort: 2, int16: 2, uint16: 2,
  int: 4, uint: 4, int32: 4, uint32: 4, float: 4, float32: 4, double: 8, float64: 8 };

/** x, y, z of every vertex of a binary little-endian PLY (vertex element first). */
export function parseBinaryPlyPositions(bytes) {
  const end = bytes.indexOf('end_header\n');
  if (end < 0) throw new Error('PLY: no end_header');
  const header = bytes.subarray(0, end).toString('latin1').split('\n').map((l) => l.trim());
  if (!header.includes('format binary_little_endian 1.0')) throw new Error('PLY: not binary little-endian');
  let vertexCount = -1;
  const properties = [];
  let inVertex = false;
  for (const line of header) {
    const words = line.split(/\s+/);
    if (words[0] === 'element') {
      inVertex = words[1] === 'vertex';
      if (inVertex) vertexCount = Number(words[2]);
      else if (vertexCount < 0) throw new Error('PLY: the vertex element must come first');
    } else if (words[0] === 'property' && inVertex) {
      if (words[1] === 'list') throw new Error('PLY: list property in vertices');
      properties.push({ type: words[1], name: words[2] });
    }
  }
  let stride = 0;
  const offsets = {};
  for (const p of properties) {
    offsets[p.name] = { offset: stride, type: p.type };
    stride += PLY_SIZES[p.type];
  }
  const body = end + 'end_header\n'.length;
  const positions = new Float32Array(3 * vertexCount);
  const read = ({ offset, type }, base) => (type === 'double' || type === 'float64'
    ? bytes.readDoubleLE(base + offset) : bytes.readFloatLE(base + offset));
  for (let i = 0; i < vertexCount; ++i) {
    const base = body + i * stride;
    positions[3 * i] = read(offsets.x, base);
    positions[3 * i + 1] = read(offsets.y, base);
    positions[3 * i + 2] = read(offsets.z, base);
  }
  return positions;
}

/**
 * A tiny HTTP server on 127.0.0.1 (a free port: another origin than deformd's) that serves
 * `pages` ({'/path': html}) and 404 otherwise, and records the requests it gets.
 * @returns {Promise<{url: string, requests: string[], close: () => Promise<void>}>}
 */
export function startOriginServer(pages) {
  const requests = [];
  const server = http.createServer((request, response) => {
    requests.push(`${request.method} ${request.url}`);
    const body = pages[new URL(request.url, 'http://x').pathname];
    if (request.method === 'POST') request.resume(); // a form the page posts to itself
    response.writeHead(body === undefined ? 404 : 200, { 'Content-Type': 'text/html; charset=utf-8', 'Cache-Control': 'no-store' });
    response.end(body ?? 'not found');
  });
  return new Promise((resolve, reject) => {
    server.once('error', reject);
    server.listen(0, '127.0.0.1', () => {
      const { port } = server.address();
      resolve({
        url: `http://127.0.0.1:${port}`,
        requests,
        close: () => new Promise((done) => {
          server.closeAllConnections?.();
          server.close(() => done());
        }),
      });
    });
  });
}

/** Sums a Prometheus counter's samples whose labels match `filter` (from GET /metrics, with the token). */
export async function metricSum(server, name, filter = () => true) {
  const response = await fetch(`${server.url}/metrics`, { headers: withToken(server) });
  if (!response.ok) throw new Error(`GET /metrics: ${response.status}`);
  let sum = 0;
  for (const line of (await response.text()).split('\n')) {
    const match = /^([a-z_]+)(?:\{([^}]*)\})?\s+(\S+)$/.exec(line);
    if (!match || match[1] !== name) continue;
    const labels = Object.fromEntries((match[2] ?? '').split(',').filter(Boolean).map((kv) => {
      const [k, v] = kv.split('=');
      return [k, v.replace(/^"|"$/g, '')];
    }));
    if (filter(labels)) sum += Number(match[3]);
  }
  return sum;
}

/** Largest |a[i] - b[i]| (Infinity when the lengths differ). */
export function maxDifference(a, b) {
  if (a.length !== b.length) return Infinity;
  let max = 0;
  for (let i = 0; i < a.length; ++i) max = Math.max(max, Math.abs(a[i] - b[i]));
  return max;
}

/**
 * Waits until the page answered all it sent and holds the server's revision, then checks that
 * it holds exactly the server's positions. Resolves with {revision, positions}.
 */
export async function pageMatchesServer(page, server, mesh) {
  const revision = await settle(page, server, mesh);
  const [held, served] = [await pagePositions(page), await serverPositions(server, mesh)];
  assert.equal(held.length, served.length, 'vertex counts');
  assert.equal(maxDifference(held, served), 0, `positions at revision ${revision} differ from the server's`);
  return { revision, positions: held };
}

/** A control point of `kinds` whose marker is on screen and the one the pointer would grab. */
export async function grabbablePoint(page, kinds = ['outer', 'inner']) {
  return page.evaluate((kinds) => {
    const d = window.deformd;
    const rect = d.viewport.canvas.getBoundingClientRect();
    const margin = 120;
    // Highest on the screen first (the bunny's ears): the drag is easy to see in the screenshots.
    const candidates = d.controlPoints().filter((p) => kinds.includes(p.kind))
      .map((p) => ({ id: p.id, position: p.position, ...d.pagePositionOf(p.id) }))
      .filter((p) => p.x > rect.left + margin && p.x < rect.right - margin && p.y > rect.top + margin && p.y < rect.bottom - margin)
      .sort((a, b) => a.y - b.y);
    return candidates.find((p) => d.viewport.pickControlPoint(p.x, p.y) === p.id) ?? null;
  }, kinds);
}

/**
 * The gizmo's x handle of the selected control point `point` ({x, y, position}: on the page and
 * in the mesh): walks from the point along the screen direction of +x until the gizmo says its
 * pointer is over 'X'. Returns {direction (unit, page px), handle ({x, y}, or null)}.
 */
export async function findGizmoXHandle(page, point) {
  const direction = await page.evaluate((p) => {
    const d = window.deformd;
    const a = d.pagePositionOfPoint(p);
    const b = d.pagePositionOfPoint([p[0] + 0.01, p[1], p[2]]);
    const length = Math.hypot(b.x - a.x, b.y - a.y);
    return { x: (b.x - a.x) / length, y: (b.y - a.y) / length };
  }, point.position);
  let handle = null;
  for (let step = 12; step < 240 && !handle; step += 4) {
    const at = { x: point.x + step * direction.x, y: point.y + step * direction.y };
    await page.mouse.move(at.x, at.y);
    if (await page.evaluate(() => window.deformd.viewport.gizmo.axis) === 'X') handle = at;
  }
  return { direction, handle };
}

/** Drags with the mouse from (x, y) by (dx, dy) pixels in `steps` moves, one animation frame each. */
export async function mouseDrag(page, { x, y }, dx, dy, steps = 12) {
  await page.mouse.move(x, y);
  await page.mouse.down();
  for (let k = 1; k <= steps; ++k) {
    await page.mouse.move(x + (dx * k) / steps, y + (dy * k) / steps);
    // The page sends the latest drag position once per frame: a frame for every move.
    await page.evaluate(() => new Promise((resolve) => requestAnimationFrame(() => resolve())));
  }
  await page.mouse.up();
}

/**
 * Clicks the editor's "Edit log" download and reads the file the browser saves: its name and
 * its lines, each parsed as JSON (a line that is not JSON fails the test).
 * @returns {Promise<{fileName: string, href: string|null, text: string, records: object[]}>}
 */
export async function downloadEditLog(page) {
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#download-history')]);
  const text = fs.readFileSync(await download.path(), 'utf8');
  const records = text.split('\n').filter((line) => line.trim() !== '').map((line, k) => {
    try {
      return JSON.parse(line);
    } catch {
      throw new Error(`edit log line ${k + 1} is not JSON: ${line.slice(0, 200)}`);
    }
  });
  return { fileName: download.suggestedFilename(), href: await page.getAttribute('#download-history', 'href'), text, records };
}

/**
 * Checks that an edit log's records are commands with a revision, an author and a checksum, the revisions
 * strictly increasing and, as the log holds every acknowledged command, exactly 1, 2, 3, ...
 * Returns the revisions.
 */
export function assertEditLog(records) {
  const revisions = records.map((record) => record.revision);
  for (const [k, record] of records.entries()) {
    assert.equal(typeof record.op, 'string', `line ${k + 1} is a command: ${JSON.stringify(record)}`);
    assert.ok(Number.isSafeInteger(record.revision), `line ${k + 1} has a revision: ${JSON.stringify(record)}`);
    assert.match(String(record.crc32c), /^[0-9a-f]{8}$/, `line ${k + 1} has a CRC-32C`);
    assert.equal(typeof record.by, 'string', `line ${k + 1} names who sent it: ${JSON.stringify(record)}`);
    if (k > 0) assert.ok(record.revision > revisions[k - 1], `revisions increase: ${revisions.join(' ')}`);
  }
  assert.deepEqual(revisions, revisions.map((_, k) => k + 1), 'one line for every revision from 1 on');
  return revisions;
}

/** A page's positions (a Float32Array copy, through evaluate). */
export async function pagePositions(page) {
  const values = await page.evaluate(() => Array.from(window.deformd.positions()));
  return Float32Array.from(values);
}

/**
 * The page's editor timings (User Timing measures the editor leaves, editor_page.js
 * onPositions_): {openToFirstFrame: {ms, vertices} or null, deltas: [{ms, changed}]}.
 */
export async function editorTimings(page) {
  return page.evaluate(() => {
    const measures = (name) => performance.getEntriesByName(name, 'measure');
    const open = measures('deformd:open-to-first-frame').at(-1);
    return {
      openToFirstFrame: open ? { ms: open.duration, vertices: open.detail?.vertices } : null,
      deltas: measures('deformd:delta').map((m) => ({ ms: m.duration, changed: m.detail?.changed })),
    };
  });
}

/** Adds `figures` under `key` to test-artifacts/editor-timings.json (the recorded figures). */
export function recordTimings(key, figures) {
  fs.mkdirSync(artifactsDir, { recursive: true });
  const file = path.join(artifactsDir, 'editor-timings.json');
  const all = fs.existsSync(file) ? JSON.parse(fs.readFileSync(file, 'utf8')) : {};
  all[key] = figures;
  fs.writeFileSync(file, `${JSON.stringify(all, null, 2)}\n`);
  console.log(`editor timings, ${key}: ${JSON.stringify(figures)}`);
}

export async function screenshot(page, name) {
  fs.mkdirSync(artifactsDir, { recursive: true });
  await page.screenshot({ path: path.join(artifactsDir, name) });
}

/** A UV sphere as OBJ text (rings x segments vertices plus the poles). */
export function sphereObj(rings, segments, radius = 1) {
  const lines = ['# sphere for the deformd upload test', `v 0 ${radius} 0`];
  for (let r = 1; r < rings; ++r) {
    const phi = (Math.PI * r) / rings;
    for (let s = 0; s < segments; ++s) {
      const theta = (2 * Math.PI * s) / segments;
      lines.push(`v ${radius * Math.sin(phi) * Math.cos(theta)} ${radius * Math.cos(phi)} ${radius * Math.sin(phi) * Math.sin(theta)}`);
    }
  }
  lines.push(`v 0 ${-radius} 0`);
  const ring = (r, s) => 2 + (r - 1) * segments + (s % segments);
  const last = 2 + (rings - 1) * segments;
  for (let s = 0; s < segments; ++s) lines.push(`f 1 ${ring(1, s + 1)} ${ring(1, s)}`);
  for (let r = 1; r < rings - 1; ++r) {
    for (let s = 0; s < segments; ++s) {
      lines.push(`f ${ring(r, s)} ${ring(r, s + 1)} ${ring(r + 1, s + 1)}`, `f ${ring(r, s)} ${ring(r + 1, s + 1)} ${ring(r + 1, s)}`);
    }
  }
  for (let s = 0; s < segments; ++s) lines.push(`f ${last} ${ring(rings - 1, s)} ${ring(rings - 1, s + 1)}`);
  return `${lines.join('\n')}\n`;
}

/** The same mesh as OFF text, from OBJ text of `v x y z` lines and triangles `f a b c` (or `f a//a ...`; `vn` lines are left out). */
export function objToOff(obj) {
  const lines = obj.split('\n');
  const vertices = lines.filter((l) => l.startsWith('v ')).map((l) => l.slice(2));
  const faces = lines.filter((l) => l.startsWith('f ')).map((l) => `3 ${l.slice(2).split(' ').map((i) => Number(i.split('/')[0]) - 1).join(' ')}`);
  return `OFF\n${vertices.length} ${faces.length} 0\n${vertices.join('\n')}\n${faces.join('\n')}\n`;
}
