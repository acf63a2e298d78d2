// Replays the example session of protocol/PROTOCOL.md (its section "Example session") against a
// real `deformd serve`: starts the server with the command line written there (a free port for
// 8080, a fresh --data-dir), runs every `curl` line with the real curl, replays every WebSocket
// exchange, and compares each answer with the documented one (the notation is that section's
// first paragraph). Any difference fails, naming the block and its line in PROTOCOL.md; the steps
// checked are counted against the steps the section has.
// Needs a global WebSocket (Node 20: node --experimental-websocket --test
// tests/e2e/example_session.test.js) and curl; DEFORMD_BINARY names the deformd to run.

import assert from 'node:assert/strict';
import { execFile, spawn } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { after, before, describe, test } from 'node:test';

const repoDir = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
// DEFORMD_PROTOCOL_MD: another copy of the document (to check that the test fails on a changed one).
const protocolFile = process.env.DEFORMD_PROTOCOL_MD ?? path.join(repoDir, 'protocol', 'PROTOCOL.md');
const DOC_HOST = '127.0.0.1:8080';
// At least this many steps: a section that lost most of its blocks fails too.
const MIN_STEPS = 40;
const WAIT_MS = 30_000; // for the server's log lines, a poll, one WebSocket message
const QUIET_MS = 300; // after a connection's last message: nothing more arrives

function deformdBinary() {
  const binary = process.env.DEFORMD_BINARY ?? path.join(repoDir, 'build', 'app', 'deformd');
  if (!fs.existsSync(binary)) throw new Error(`no deformd at ${binary}: build it, or set DEFORMD_BINARY`);
  return binary;
}

// ---------------------------------------------------------------------------------------------
// The section and its blocks.

/** The example section's fenced `session-*` blocks: {kind, arg, line (1-based), lines: [{text, line}]}. */
function readSession() {
  const lines = fs.readFileSync(protocolFile, 'utf8').split('\n');
  const start = lines.findIndex((l) => /^## \d+\. Example session\s*$/.test(l));
  if (start < 0) throw new Error('PROTOCOL.md has no "## N. Example session" section');
  let end = lines.findIndex((l, k) => k > start && /^## /.test(l));
  if (end < 0) end = lines.length;
  const blocks = [];
  for (let k = start + 1; k < end; ++k) {
    const open = /^```(session-[a-z]+)(?:\s+(\S+))?\s*$/.exec(lines[k]);
    if (!open) continue;
    const block = { kind: open[1], arg: open[2] ?? null, line: k + 1, lines: [] };
    for (++k; k < end && !/^```\s*$/.test(lines[k]); ++k) block.lines.push({ text: lines[k], line: k + 1 });
    if (k >= end) throw new Error(`PROTOCOL.md line ${block.line}: block not closed`);
    block.name = `${block.kind}${block.arg ? ` ${block.arg}` : ''} block at PROTOCOL.md line ${block.line}`;
    blocks.push(block);
  }
  return { blocks, raw: lines.slice(start, end) };
}

/** How many steps the section has, counted from its text alone (not through the parser). */
function countSteps(raw) {
  let steps = 0;
  let kind = null;
  let commandSeen = false;
  for (const line of raw) {
    const fence = /^```(\S*)/.exec(line);
    if (fence) {
      kind = kind === null ? fence[1] : null;
      commandSeen = false;
      continue;
    }
    if (kind === 'session-server') {
      if (line.startsWith('$ ')) commandSeen = true;
      else if (commandSeen && /^\S/.test(line)) ++steps; // a log line (not a continuation)
    } else if (kind === 'session-http') {
      if (line.startsWith('$ curl ')) ++steps;
    } else if (kind === 'session-ws') {
      if (line.startsWith('> ') || line.startsWith('< ')) ++steps;
    }
  }
  return steps;
}

/** Joins continuation lines (starting with blanks) to the line before, after one blank. Blank lines stay. */
function logicalLines(lines) {
  const out = [];
  for (const { text, line } of lines) {
    if (/^[ \t]/.test(text) && text.trim() !== '' && out.length && out.at(-1).text !== '') {
      out.at(-1).text += ` ${text.trim()}`;
    } else {
      out.push({ text: text.trimEnd(), line });
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Placeholders and comparisons.

const TEXT_PLACEHOLDERS = {
  number: '-?(?:\\d+\\.?\\d*|\\.\\d+)(?:[eE][-+]?\\d+)?',
  integer: '-?\\d+',
  string: '[^"]*',
  hex: '[0-9a-f]+',
  any: '.*',
};
const PLACEHOLDER = /<(number|integer|string|hex|any)>/g;
const HAS_PLACEHOLDER = /<(number|integer|string|hex|any)>/;

function withPort(text, port) {
  return text.split(DOC_HOST).join(`127.0.0.1:${port}`);
}

/** Whether `actual` (a string) matches the documented text `pattern` with its placeholders. */
function textMatches(pattern, actual) {
  let source = '';
  let last = 0;
  for (const m of pattern.matchAll(PLACEHOLDER)) {
    source += escapeRegExp(pattern.slice(last, m.index)) + `(?:${TEXT_PLACEHOLDERS[m[1]]})`;
    last = m.index + m[0].length;
  }
  source += escapeRegExp(pattern.slice(last));
  return new RegExp(`^${source}$`, 's').test(actual);
}

function escapeRegExp(s) {
  return s.replace(/[.*+?^${}()|[\]\\]/g, '\\$&');
}

const isPlainObject = (v) => v !== null && typeof v === 'object' && !Array.isArray(v);

/**
 * Compares a real JSON value with the documented one: every documented member present and
 * equal, no others unless the documented object ends with "...":"..."; arrays element by
 * element; placeholders by kind. Returns null, or what differs (with its JSON path).
 */
function jsonDifference(doc, real, where = '$') {
  const shown = (v) => (v === undefined ? 'nothing' : JSON.stringify(v));
  if (typeof doc === 'string') {
    const whole = /^<(number|integer|string|hex|any)>$/.exec(doc);
    if (whole) {
      const ok = {
        number: typeof real === 'number',
        integer: Number.isInteger(real),
        string: typeof real === 'string',
        hex: typeof real === 'string' && /^[0-9a-f]+$/.test(real),
        any: real !== undefined,
      }[whole[1]];
      return ok ? null : `${where}: expected ${doc}, got ${shown(real)}`;
    }
    if (typeof real !== 'string') return `${where}: expected a string ${JSON.stringify(doc)}, got ${shown(real)}`;
    const ok = HAS_PLACEHOLDER.test(doc) ? textMatches(doc, real) : doc === real;
    return ok ? null : `${where}: expected ${JSON.stringify(doc)}, got ${JSON.stringify(real)}`;
  }
  if (Array.isArray(doc)) {
    if (!Array.isArray(real)) return `${where}: expected an array, got ${shown(real)}`;
    if (real.length !== doc.length) return `${where}: expected ${doc.length} elements, got ${real.length}: ${shown(real)}`;
    for (let k = 0; k < doc.length; ++k) {
      const d = jsonDifference(doc[k], real[k], `${where}[${k}]`);
      if (d) return d;
    }
    return null;
  }
  if (isPlainObject(doc)) {
    if (!isPlainObject(real)) return `${where}: expected an object, got ${shown(real)}`;
    const keys = Object.keys(doc);
    const open = keys.at(-1) === '...' && doc['...'] === '...';
    for (const key of keys) {
      if (open && key === '...') continue;
      if (!(key in real)) return `${where}: no member "${key}" in ${shown(real)}`;
      const d = jsonDifference(doc[key], real[key], `${where}.${key}`);
      if (d) return d;
    }
    if (!open) {
      const extra = Object.keys(real).filter((key) => !(key in doc));
      if (extra.length) return `${where}: members not documented: ${extra.map((k) => `"${k}":${shown(real[k])}`).join(', ')}`;
    }
    return null;
  }
  return doc === real ? null : `${where}: expected ${shown(doc)}, got ${shown(real)}`;
}

function parseJson(text, what) {
  try {
    return JSON.parse(text);
  } catch (error) {
    throw new Error(`${what} is not JSON (${error.message}): ${text.slice(0, 300)}`);
  }
}

const looksLikeJson = (text) => /^[[{]/.test(text);

/** Compares one documented line (JSON or text with placeholders) with a real one. */
function lineDifference(doc, real) {
  if (looksLikeJson(doc)) {
    let value;
    try {
      value = JSON.parse(real);
    } catch {
      return `expected JSON, got ${JSON.stringify(real.slice(0, 300))}`;
    }
    return jsonDifference(parseJson(doc, 'the documented line'), value);
  }
  return textMatches(doc, real) ? null : `expected ${JSON.stringify(doc)}, got ${JSON.stringify(real)}`;
}

// ---------------------------------------------------------------------------------------------
// Shell words (the subset the section uses: quotes, backslashes, $NAME, a trailing # comment).

function shellWords(line, vars) {
  const words = [];
  let word = null;
  let comment = null;
  const expand = (i, text) => {
    const m = /^\$([A-Z_][A-Z0-9_]*)/.exec(text.slice(i));
    if (!m) return null;
    if (!(m[1] in vars)) throw new Error(`$${m[1]}: no header of that name was shown before`);
    return { value: vars[m[1]], length: m[0].length };
  };
  for (let i = 0; i < line.length;) {
    const c = line[i];
    if (/\s/.test(c)) {
      if (word !== null) words.push(word);
      word = null;
      ++i;
    } else if (c === '#' && word === null) {
      comment = line.slice(i + 1).trim();
      break;
    } else if (c === "'") {
      const close = line.indexOf("'", i + 1);
      if (close < 0) throw new Error('unterminated single quote');
      word = (word ?? '') + line.slice(i + 1, close);
      i = close + 1;
    } else if (c === '"') {
      word ??= '';
      for (++i; i < line.length && line[i] !== '"';) {
        if (line[i] === '\\' && '"\\$`'.includes(line[i + 1])) {
          word += line[i + 1];
          i += 2;
        } else if (line[i] === '$' && expand(i, line)) {
          const e = expand(i, line);
          word += e.value;
          i += e.length;
        } else {
          word += line[i++];
        }
      }
      if (i >= line.length) throw new Error('unterminated double quote');
      ++i;
    } else if (c === '\\') {
      word = (word ?? '') + (line[i + 1] ?? '');
      i += 2;
    } else if (c === '$' && expand(i, line)) {
      const e = expand(i, line);
      word = (word ?? '') + e.value;
      i += e.length;
    } else {
      word = (word ?? '') + c;
      ++i;
    }
  }
  if (word !== null) words.push(word);
  return { words, comment };
}

// ---------------------------------------------------------------------------------------------
// Steps.

let steps = 0;

/** Runs fn, prefixing what it throws with the block and the line. */
async function at(block, line, fn) {
  try {
    return await fn();
  } catch (error) {
    error.message = `${block.name}, line ${line}: ${error.message}`;
    throw error;
  }
}

/** Starts the server of a session-server block; resolves {port, log, stop}. */
async function startDocumentedServer(block) {
  const lines = logicalLines(block.lines).filter((l) => l.text !== '');
  const command = lines[0];
  return at(block, command.line, async () => {
    assert.ok(command.text.startsWith('$ '), 'a session-server block starts with its command line');
    const { words } = shellWords(command.text.slice(2), {});
    assert.deepEqual(words.slice(0, 2), ['deformd', 'serve'], 'the command is deformd serve');
    const args = words.slice(2);
    const dataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'deformd-example-data-'));
    for (let k = 0; k < args.length; ++k) {
      if (args[k] === '--port') args[k + 1] = '0';
      if (args[k] === '--data-dir') args[k + 1] = dataDir;
    }
    assert.ok(args.includes('--port'), 'the command line names its --port (8080: the test picks a free one)');
    const env = { ...process.env };
    delete env.DEFORMD_TOKEN; // a server without tokens, as the section's
    delete env.DEFORMD_READ_TOKEN;
    const child = spawn(deformdBinary(), ['serve', ...args], { stdio: ['ignore', 'pipe', 'pipe'], env });
    let output = '';
    child.stdout.setEncoding('utf8').on('data', (chunk) => { output += chunk; });
    child.stderr.setEncoding('utf8').on('data', (chunk) => { output += chunk; });
    const stop = () => new Promise((resolve) => {
      const done = () => {
        fs.rmSync(dataDir, { recursive: true, force: true });
        resolve();
      };
      if (child.exitCode !== null || child.signalCode !== null) return done();
      const timer = setTimeout(() => child.kill('SIGKILL'), 5000);
      child.once('exit', () => {
        clearTimeout(timer);
        done();
      });
      child.kill('SIGTERM');
    });
    const deadline = Date.now() + WAIT_MS;
    let port = null;
    let pending = lines.slice(1);
    try {
      while (pending.length) {
        if (child.exitCode !== null || child.signalCode !== null) throw new Error(`deformd serve exited (${child.exitCode ?? child.signalCode}):\n${output}`);
        port ??= Number(/listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(output)?.[1]) || null;
        if (port) {
          const logged = output.split('\n');
          pending = pending.filter((expected) => {
            const pattern = withPort(expected.text, port);
            if (!logged.some((real) => textMatches(pattern, real))) return true;
            ++steps;
            return false;
          });
        }
        if (!pending.length) break;
        if (Date.now() > deadline) {
          throw new Error(`log lines not printed within ${WAIT_MS} ms (line ${pending.map((l) => l.line).join(', ')}):\n` +
            `${pending.map((l) => `  ${l.text}`).join('\n')}\nthe server printed:\n${output}`);
        }
        await new Promise((resolve) => setTimeout(resolve, 50));
      }
    } catch (error) {
      await stop();
      throw error;
    }
    return { port, log: () => output, stop };
  });
}

/** The steps of a session-http block: files to write and curl commands with their answers. */
function httpSteps(block) {
  const out = [];
  const raw = block.lines;
  for (let k = 0; k < raw.length;) {
    const { text, line } = raw[k];
    if (text.trim() === '') {
      ++k;
      continue;
    }
    const heredoc = /^\$ cat > (\S+) <<'(\w+)'$/.exec(text);
    if (heredoc) {
      const body = [];
      for (++k; k < raw.length && raw[k].text !== heredoc[2]; ++k) body.push(raw[k].text);
      if (k >= raw.length) throw new Error(`${block.name}, line ${line}: no ${heredoc[2]} line`);
      ++k;
      out.push({ kind: 'file', line, name: heredoc[1], text: `${body.join('\n')}\n` });
      continue;
    }
    if (!text.startsWith('$ curl ')) throw new Error(`${block.name}, line ${line}: expected "$ curl ..." or "$ cat > FILE <<'EOF'", got ${JSON.stringify(text)}`);
    let command = text.slice(2);
    while (command.endsWith('\\') && k + 1 < raw.length) command = `${command.slice(0, -1).trimEnd()} ${raw[++k].text.trim()}`;
    const answer = [];
    for (++k; k < raw.length && raw[k].text.trim() !== '' && !raw[k].text.startsWith('$ '); ++k) answer.push(raw[k]);
    const lines = logicalLines(answer);
    if (!lines.length || !/^HTTP\/\S+ \d{3}( |$)/.test(lines[0].text)) {
      throw new Error(`${block.name}, line ${line}: the command is not followed by a status line`);
    }
    let h = 1;
    while (h < lines.length && /^[A-Za-z][A-Za-z0-9-]*: /.test(lines[h].text)) ++h;
    out.push({ kind: 'curl', line, command, status: lines[0], headers: lines.slice(1, h), body: lines.slice(h) });
  }
  return out;
}

function runCurl(args, cwd) {
  const headerFile = path.join(cwd, '.headers');
  return new Promise((resolve, reject) => {
    execFile('curl', [...args, '--dump-header', headerFile, '--max-time', '20'],
      { cwd, encoding: 'buffer', maxBuffer: 64 << 20 }, (error, stdout, stderr) => {
        if (error) return reject(new Error(`curl failed (${error.code}): ${stderr.toString()}`));
        // The last answer in the dump (a 100 Continue may come first).
        const blocks = fs.readFileSync(headerFile, 'latin1').split(/\r?\n\r?\n/).filter((b) => b.startsWith('HTTP/'));
        const [statusLine, ...headerLines] = blocks.at(-1).split(/\r?\n/);
        const headers = new Map();
        for (const h of headerLines) {
          const colon = h.indexOf(':');
          if (colon > 0) headers.set(h.slice(0, colon).trim().toLowerCase(), h.slice(colon + 1).trim());
        }
        resolve({ statusLine: statusLine.trim(), headers, body: stdout.toString('utf8') });
      });
  });
}

/** Runs one curl step (repeating it while its `# until` condition does not hold) and compares. */
async function checkCurl(step, port, vars, cwd) {
  const { words, comment } = shellWords(withPort(step.command, port), vars);
  let until = null;
  if (comment !== null) {
    const m = /^until (.+)$/.exec(comment);
    if (!m) throw new Error(`unknown comment "# ${comment}" (only "# until "FIELD":VALUE")`);
    until = parseJson(`{${m[1]}}`, 'the until condition');
  }
  const deadline = Date.now() + WAIT_MS;
  let real;
  for (;;) {
    real = await runCurl(words.slice(1), cwd);
    if (!until) break;
    let value = null;
    try {
      value = JSON.parse(real.body);
    } catch { /* not yet: try again */ }
    if (isPlainObject(value) && Object.entries(until).every(([k, v]) => JSON.stringify(value[k]) === JSON.stringify(v))) break;
    if (Date.now() > deadline) throw new Error(`no answer with ${JSON.stringify(until)} within ${WAIT_MS} ms; the last: ${real.statusLine} ${real.body}`);
    await new Promise((resolve) => setTimeout(resolve, 100));
  }
  const fail = (line, what) => { throw new Error(`answer line ${line}: ${what}\n  the answer: ${real.statusLine}\n  ${real.body.slice(0, 2000)}`); };
  if (real.statusLine !== step.status.text) fail(step.status.line, `status: expected "${step.status.text}", got "${real.statusLine}"`);
  for (const { text, line } of step.headers) {
    const colon = text.indexOf(': ');
    const name = text.slice(0, colon);
    const value = real.headers.get(name.toLowerCase());
    if (value === undefined) fail(line, `no ${name} header`);
    if (!textMatches(withPort(text.slice(colon + 2), port), value)) fail(line, `${name}: expected "${text.slice(colon + 2)}", got "${value}"`);
    vars[name.toUpperCase().replace(/-/g, '_')] = value;
  }
  const body = step.body.map((l) => ({ ...l, text: withPort(l.text, port) }));
  if (!body.length) {
    if (real.body !== '') fail(step.status.line, `expected no body, got ${JSON.stringify(real.body.slice(0, 300))}`);
    return;
  }
  if (body.length === 1 && looksLikeJson(body[0].text)) {
    const d = jsonDifference(parseJson(body[0].text, 'the documented body'), parseJson(real.body, 'the answer'));
    if (d) fail(body[0].line, d);
    return;
  }
  const realLines = real.body.split('\n');
  if (realLines.at(-1) === '') realLines.pop();
  for (let k = 0; k < Math.max(body.length, realLines.length); ++k) {
    if (k >= body.length) fail(body.at(-1).line, `the answer has more lines than documented: ${JSON.stringify(realLines[k])}`);
    if (k >= realLines.length) fail(body[k].line, `the answer ends before this line (${realLines.length} lines)`);
    const d = lineDifference(body[k].text, realLines[k]);
    if (d) fail(body[k].line, `body line ${k + 1}: ${d}`);
  }
}

async function runHttpBlock(block, server, vars, cwd) {
  for (const step of httpSteps(block)) {
    await at(block, step.line, async () => {
      if (step.kind === 'file') {
        fs.writeFileSync(path.join(cwd, step.name), step.text);
      } else {
        await checkCurl(step, server.port, vars, cwd);
        ++steps;
      }
    });
  }
}

const FRAME_TYPES = { 1: 'TRIANGLES', 2: 'POSITIONS', 3: 'DELTA' };

/** A binary frame's header fields (section 2), checking its layout and size. */
function decodeFrame(buffer) {
  const dv = new DataView(buffer);
  assert.ok(buffer.byteLength >= 12, `a frame of ${buffer.byteLength} bytes`);
  assert.equal(String.fromCharCode(...new Uint8Array(buffer, 0, 4)), 'DFMD', 'frame magic');
  assert.equal(dv.getUint8(4), 1, 'frame layout version');
  assert.equal(dv.getUint16(6, true), 0, 'frame flags');
  const L = dv.getUint32(8, true);
  const P = (L + 3) & ~3;
  const H = 12 + P + 24;
  const type = FRAME_TYPES[dv.getUint8(5)];
  assert.ok(type, `frame type ${dv.getUint8(5)}`);
  const V = dv.getUint32(28 + P, true);
  const N = dv.getUint32(32 + P, true);
  const fields = {
    mesh: Buffer.from(buffer, 12, L).toString('latin1'),
    revision: dv.getBigUint64(12 + P, true).toString(),
    base_revision: dv.getBigUint64(20 + P, true).toString(),
    vertices: String(V),
  };
  if (type === 'TRIANGLES') fields.triangles = String(N);
  if (type === 'POSITIONS') assert.equal(N, V, 'a POSITIONS frame has N = V');
  if (type === 'DELTA') fields.changed = String(N);
  const size = { TRIANGLES: H + 12 * N, POSITIONS: H + 12 * V, DELTA: H + 16 * N }[type];
  assert.equal(buffer.byteLength, size, `${type} frame size`);
  return { type, fields };
}

function frameDifference(doc, data) {
  const m = /^\[binary (\w+)((?: [a-z_]+=\S+)*)\]$/.exec(doc);
  if (!m) throw new Error(`malformed frame description ${doc}`);
  if (typeof data === 'string') return `expected a binary ${m[1]} frame, got text ${data.slice(0, 300)}`;
  const { type, fields } = decodeFrame(data);
  const real = `[binary ${type} ${Object.entries(fields).map(([k, v]) => `${k}=${v}`).join(' ')}]`;
  if (type !== m[1]) return `expected a ${m[1]} frame, got ${real}`;
  const documented = m[2].trim().split(' ').map((kv) => kv.split('='));
  for (const key of ['mesh', 'revision', 'vertices']) {
    if (!documented.some(([k]) => k === key)) throw new Error(`the frame description must give ${key}`);
  }
  for (const [key, value] of documented) {
    if (!(key in fields)) return `a ${type} frame has no ${key} (it has ${Object.keys(fields).join(', ')})`;
    if (!textMatches(value, fields[key])) return `${key}: expected ${value}, got ${fields[key]} in ${real}`;
  }
  return null;
}

/** A WebSocket whose messages queue up; next() takes the oldest (waiting at most WAIT_MS). */
function openSocket(url) {
  const queue = [];
  const waiters = [];
  let closed = null;
  const ws = new WebSocket(url);
  ws.binaryType = 'arraybuffer';
  const push = (item) => (waiters.length ? waiters.shift()(item) : queue.push(item));
  ws.addEventListener('message', (event) => push({ data: event.data }));
  ws.addEventListener('close', (event) => {
    closed = `closed (code ${event.code} ${event.reason})`;
    push({ closed });
  });
  return new Promise((resolve, reject) => {
    ws.addEventListener('error', () => reject(new Error(`WebSocket ${url} failed`)), { once: true });
    ws.addEventListener('open', () => resolve({
      send: (text) => ws.send(text),
      pending: () => queue.length,
      next: () => {
        if (queue.length) return Promise.resolve(queue.shift());
        if (closed) return Promise.resolve({ closed });
        return new Promise((done, fail) => {
          const timer = setTimeout(() => {
            waiters.splice(waiters.indexOf(settle), 1);
            fail(new Error(`no message within ${WAIT_MS} ms`));
          }, WAIT_MS);
          const settle = (item) => {
            clearTimeout(timer);
            done(item);
          };
          waiters.push(settle);
        });
      },
      close: () => new Promise((done) => {
        if (closed) return done();
        ws.addEventListener('close', () => done(), { once: true });
        ws.close();
      }),
    }), { once: true });
  });
}

const describeMessage = (data) => (typeof data === 'string' ? data.slice(0, 2000)
  : (() => {
    try {
      const { type, fields } = decodeFrame(data);
      return `[binary ${type} ${Object.entries(fields).map(([k, v]) => `${k}=${v}`).join(' ')}]`;
    } catch (error) {
      return `[binary, malformed: ${error.message}]`;
    }
  })());

async function runWsBlock(block, server) {
  assert.ok(block.arg?.startsWith('/'), `${block.name}: session-ws needs the URL path (session-ws /ws)`);
  const socket = await at(block, block.line, () => openSocket(`ws://127.0.0.1:${server.port}${block.arg}`));
  try {
    for (const { text, line } of logicalLines(block.lines)) {
      if (text === '') continue;
      await at(block, line, async () => {
        const content = withPort(text.slice(2), server.port);
        if (text.startsWith('> ')) {
          parseJson(content, 'the message sent');
          socket.send(content);
        } else if (text.startsWith('< ')) {
          const message = await socket.next();
          if (message.closed) throw new Error(`expected ${content.slice(0, 200)}, but the connection ${message.closed}`);
          const d = content.startsWith('[binary ') ? frameDifference(content, message.data)
            : typeof message.data !== 'string' ? `expected a text message, got ${describeMessage(message.data)}`
              : jsonDifference(parseJson(content, 'the documented message'), parseJson(message.data, 'the message received'));
          if (d) throw new Error(`${d}\n  received: ${describeMessage(message.data)}`);
        } else {
          throw new Error(`expected "> " or "< ", got ${JSON.stringify(text)}`);
        }
        ++steps;
      });
    }
    const lastLine = block.lines.at(-1)?.line ?? block.line;
    await new Promise((resolve) => setTimeout(resolve, QUIET_MS));
    if (socket.pending()) {
      const extra = await socket.next();
      throw new Error(`${block.name}, line ${lastLine}: a message not documented arrived after the last one: ` +
        `${extra.closed ?? describeMessage(extra.data)}`);
    }
  } finally {
    await socket.close();
  }
}

// ---------------------------------------------------------------------------------------------

describe('PROTOCOL.md example session against a real deformd serve', { timeout: 120_000 }, () => {
  const { blocks, raw } = readSession();
  const expectedSteps = countSteps(raw);
  const cwd = fs.mkdtempSync(path.join(os.tmpdir(), 'deformd-example-'));
  const vars = {};
  let server = null;

  before(() => {
    assert.equal(typeof WebSocket, 'function', 'a global WebSocket (Node 20: --experimental-websocket)');
  });

  after(async () => {
    await server?.stop();
    fs.rmSync(cwd, { recursive: true, force: true });
  });

  test('the section has a server, HTTP and WebSocket blocks', () => {
    const kinds = blocks.map((b) => b.kind);
    assert.equal(kinds[0], 'session-server', 'the first block starts the server');
    assert.equal(kinds.filter((k) => k === 'session-server').length, 1, 'one server');
    assert.ok(kinds.includes('session-http') && kinds.includes('session-ws'), `blocks: ${kinds.join(', ')}`);
    const unknown = kinds.filter((k) => !['session-server', 'session-http', 'session-ws'].includes(k));
    assert.deepEqual(unknown, [], 'only session-server, session-http and session-ws blocks');
  });

  for (const block of blocks) {
    test(block.name, async () => {
      if (block.kind === 'session-server') {
        server = await startDocumentedServer(block);
        return;
      }
      assert.ok(server, 'the session\'s server started (its block comes first)');
      if (block.kind === 'session-http') await runHttpBlock(block, server, vars, cwd);
      else if (block.kind === 'session-ws') await runWsBlock(block, server);
    });
  }

  test('every step of the section was checked', (t) => {
    assert.ok(expectedSteps >= MIN_STEPS, `the section has ${expectedSteps} steps, fewer than ${MIN_STEPS}`);
    assert.equal(steps, expectedSteps, `checked ${steps} of the section's ${expectedSteps} steps`);
    t.diagnostic(`example session: ${steps} steps checked`);
  });
});
