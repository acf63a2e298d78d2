// The JSON Schemas of the WebSocket messages (protocol/schema/*.schema.json) against the
// documentation and the real parser (ctest protocol_schema):
// - every schema compiles with ajv (draft 2020-12, strict mode);
// - every complete JSON example of protocol/PROTOCOL.md (```json blocks of sections 0 and 1,
//   code spans of section 1, and both in any section headed "version 2") validates: requests
//   against client-vN, server messages against server-vN (N = 2 under a "version 2" heading or
//   after a line saying "version 2"); their number may not drop below what the document held
//   when this test was written;
// - protocol/schema/examples.json: each valid client message passes its schema and is accepted
//   by a real `deformd serve` (over WebSocket, after hello version 2 for version 2 ones); each
//   invalid one fails its schema and is refused with a parse error (its code when it names one);
// - every complete JSON request literal of the C++ tests (raw strings R"(...)" in tests/server/
//   and tests/protocol/) gets the same verdict from the schema as from the server;
// - every request example of PROTOCOL.md is accepted by the server;
// - every request the integration tests sent in this ctest run (the C++ server harness, the
//   Node client test and the Python client test record them in the file
//   DEFORMD_RECORDED_REQUESTS names: WebSocket texts with their connection's version, HTTP
//   command bodies) gets the same verdict from the schema as from the server;
// - every text message the server sent meanwhile validates against server-vN.
// "Accepted by the server" means: answered without a parse error (bad_json, unknown_op,
// bad_argument, too_large, unsupported_version); an error the mesh gives to a well-formed
// request (unknown_control_point, nothing_to_undo, mesh_mismatch, a twist's too_large "give a
// larger distance", a result beyond the float range, ...) counts as accepted.
// Run: node --experimental-websocket --test tests/protocol/schema.test.js (DEFORMD_BINARY names
// the binary; default build/app/deformd). ajv comes from web_client/node_modules (`npm ci`).

import assert from 'node:assert/strict';
import fs from 'node:fs';
import { createRequire } from 'node:module';
import path from 'node:path';
import { after, before, describe, test } from 'node:test';
import { fileURLToPath } from 'node:url';

import { startServer } from '../e2e/harness.js';

const repoDir = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const schemaDir = path.join(repoDir, 'protocol', 'schema');
const requireFromClient = createRequire(path.join(repoDir, 'web_client', 'package.json'));
const Ajv2020 = (() => {
  try {
    return requireFromClient('ajv/dist/2020.js');
  } catch {
    throw new Error('ajv is missing: run `npm ci` in web_client/ (scripts/setup.sh does)');
  }
})();

// What PROTOCOL.md held when this test was written (complete JSON messages found): the test
// fails when fewer are found, so that examples cannot silently stop being checked.
const MIN_DOC_REQUESTS = 15;
const MIN_DOC_SERVER_MESSAGES = 15;
// The C++ tests' request literals when this test was written.
const MIN_LITERALS = 100;

const MESH = 'pillar'; // a demo mesh (129 control points: 0..128; axis along z from 0 to 4)
const SESSION_OPS = ['hello', 'list', 'open', 'close', 'ack'];
const COMMAND_OPS = ['move', 'rotate', 'scale', 'twist', 'undo', 'redo', 'reset'];
const CLIENT_OPS = new Set([...SESSION_OPS, ...COMMAND_OPS]);
const PUSH_OPS = new Set(['metadata', 'update', 'state', 'mesh_state', 'presence']);
const PARSE_CODES = new Set(['bad_json', 'unknown_op', 'bad_argument', 'too_large', 'unsupported_version']);
// Errors with a parse code that a well-formed request gets from the mesh or the session, not
// from the parser: core/editor.cpp's checks of a command's result and core/twist.cpp's (their
// messages start with the op), an ack beyond the frames sent, an open without a mesh on a
// connection the URL does not bind.
const SEMANTIC_MESSAGE = /non-finite position|not finite in float|^(move|rotate|scale|twist): |beyond the last frame sent|^mesh: missing$/;

// ---------------------------------------------------------------------------------------------
// The schemas.

/** Ajv with every schema of protocol/schema/ added, and the two extension keywords. */
function makeAjv() {
  const ajv = new Ajv2020({ strict: true, allErrors: true });
  // common.schema.json's two rules that standard JSON Schema cannot state.
  ajv.addKeyword({
    keyword: 'x-deformd-distinct',
    type: 'object',
    schemaType: 'array',
    errors: false,
    validate: ([a, b], data) => !(a in data && b in data) || JSON.stringify(data[a]) !== JSON.stringify(data[b]),
  });
  ajv.addKeyword({
    keyword: 'x-deformd-increasing',
    type: 'array',
    schemaType: 'boolean',
    errors: false,
    validate: (on, data) => !on || data.every((x, i) => i === 0 || typeof x !== 'number' ||
      typeof data[i - 1] !== 'number' || data[i - 1] < x),
  });
  for (const file of schemaFiles()) ajv.addSchema(readJson(path.join(schemaDir, file)));
  return ajv;
}

/** The JSON Schemas of protocol/schema/ (*.schema.json: not examples.json, not openapi.json). */
function schemaFiles() {
  return fs.readdirSync(schemaDir).filter((file) => file.endsWith('.schema.json')).sort();
}

function readJson(file) {
  return JSON.parse(fs.readFileSync(file, 'utf8'));
}

const ajv = makeAjv();
const schemaId = (name) => `https://deformd.invalid/schema/${name}.schema.json`;
const validators = {
  client: { 1: ajv.getSchema(schemaId('client-v1')), 2: ajv.getSchema(schemaId('client-v2')) },
  server: { 1: ajv.getSchema(schemaId('server-v1')), 2: ajv.getSchema(schemaId('server-v2')) },
};

/** null when `value` is valid for the schema, else its errors as text. */
function schemaErrors(kind, version, value) {
  const validate = validators[kind][version];
  if (validate(value)) return null;
  return ajv.errorsText(validate.errors, { separator: '; ' });
}

const show = (text) => (text.length > 160 ? `${text.slice(0, 157)}...` : text);

// ---------------------------------------------------------------------------------------------
// PROTOCOL.md's examples.

/** The complete JSON objects of `text` (top-level {...} balanced outside strings). */
function jsonObjectsIn(text) {
  const found = [];
  let depth = 0;
  let start = -1;
  let inString = false;
  for (let i = 0; i < text.length; ++i) {
    const c = text[i];
    if (inString) {
      if (c === '\\') ++i;
      else if (c === '"') inString = false;
    } else if (c === '"') {
      inString = depth > 0;
    } else if (c === '{') {
      if (depth++ === 0) start = i;
    } else if (c === '}' && depth > 0) {
      if (--depth === 0) found.push(text.slice(start, i + 1));
    }
  }
  return found.map((candidate) => {
    try {
      return { text: candidate, value: JSON.parse(candidate) };
    } catch {
      return { text: candidate, value: undefined }; // not complete JSON: "...", SUMMARY, ID
    }
  });
}

function isServerMessage(value) {
  return 'ok' in value || 'error' in value || 'type' in value || PUSH_OPS.has(value.op);
}

function isMessage(value) {
  return value !== null && typeof value === 'object' && !Array.isArray(value) &&
    ('op' in value || 'error' in value || 'type' in value);
}

/**
 * The examples of PROTOCOL.md. ```json blocks of sections 0 (versions) and 1 (WebSocket), each
 * complete JSON object (a server message when it has ok, error, type or a push's op); code
 * spans of section 1 (in a table: the first column's are requests, the others' server
 * messages). Version 2 for those under a heading that says "version 2", and for a block whose
 * introducing line (the last non-blank one before it) says "version 2"; else version 1.
 * @returns {{examples: {line: number, text: string, value: object, kind: string, version: number}[], skipped: number}}
 */
function protocolExamples(markdown) {
  const lines = markdown.split('\n');
  const headings = [];
  const examples = [];
  let skipped = 0;
  let fence = null;
  let lastText = '';
  const add = (found, line, version, kindOf) => {
    for (const { text, value } of found) {
      if (value === undefined || !isMessage(value)) {
        ++skipped;
        continue;
      }
      examples.push({ line, text, value, kind: kindOf(value), version });
    }
  };
  const where = () => {
    const section = headings.find((h) => h.level === 2);
    return {
      section: section ? /^(\d+)\./.exec(section.text)?.[1] : undefined,
      v2: headings.some((h) => /version 2\b/i.test(h.text)),
    };
  };
  lines.forEach((line, index) => {
    if (fence) {
      if (/^```\s*$/.test(line)) {
        const { section, v2 } = where();
        if (fence.lang === 'json' && (section === '0' || section === '1' || v2)) {
          add(jsonObjectsIn(fence.body.join('\n')), fence.line, v2 || fence.v2Intro ? 2 : 1,
            (value) => (isServerMessage(value) ? 'server' : 'client'));
        }
        fence = null;
      } else {
        fence.body.push(line);
      }
      return;
    }
    const opening = /^```(\w*)/.exec(line);
    if (opening) {
      fence = { lang: opening[1], body: [], line: index + 1, v2Intro: /version 2\b/i.test(lastText) };
      return;
    }
    if (line.trim()) lastText = line;
    const heading = /^(#{1,6})\s+(.*)$/.exec(line);
    if (heading) {
      const level = heading[1].length;
      while (headings.length && headings[headings.length - 1].level >= level) headings.pop();
      headings.push({ level, text: heading[2] });
      return;
    }
    const { section, v2 } = where();
    if (section !== '1' && !v2) return;
    const table = line.startsWith('|');
    const cells = table ? line.split('|').slice(1) : [line];
    cells.forEach((cell, column) => {
      const spans = [...cell.matchAll(/`([^`]*)`/g)].map((m) => m[1]).filter((text) => text.trimStart().startsWith('{'));
      for (const span of spans) {
        add(jsonObjectsIn(span), index + 1, v2 ? 2 : 1, (value) => {
          if (table) return column === 0 ? 'client' : 'server';
          return isServerMessage(value) ? 'server' : 'client';
        });
      }
    });
  });
  return { examples, skipped };
}

// ---------------------------------------------------------------------------------------------
// The C++ tests' literals.

/** Whether `value` has a key `key` at any depth. */
function hasKey(value, key) {
  if (value === null || typeof value !== 'object') return false;
  if (!Array.isArray(value) && key in value) return true;
  return Object.values(value).some((v) => hasKey(v, key));
}

/**
 * Every raw string literal R"(...)" of the C++ tests under tests/server/ and tests/protocol/ that
 * is a complete JSON object with a string op and is not a server message (no ok, error, type;
 * not a push): what those tests send as requests (also bad ones, and HTTP command bodies, which
 * are WebSocket commands without mesh). Version 2 when it has a "point" anywhere (version 1
 * reads that form too, but it is version 2's). Each distinct text once.
 */
function cppRequestLiterals() {
  const seen = new Map();
  for (const dir of ['tests/server', 'tests/protocol']) {
    for (const file of fs.readdirSync(path.join(repoDir, dir)).filter((f) => /\.(cpp|hpp)$/.test(f)).sort()) {
      const source = fs.readFileSync(path.join(repoDir, dir, file), 'utf8');
      for (const match of source.matchAll(/R"\(([\s\S]*?)\)"/g)) {
        let value;
        try {
          value = JSON.parse(match[1]);
        } catch {
          continue; // a fragment (concatenated in C++) or not JSON
        }
        if (!isMessage(value) || typeof value.op !== 'string' || isServerMessage(value)) continue;
        if (seen.has(match[1])) continue;
        const version = hasKey(value, 'point') ? 2 : 1;
        seen.set(match[1], { text: match[1], value, version, file: `${dir}/${file}` });
      }
    }
  }
  return [...seen.values()];
}

// ---------------------------------------------------------------------------------------------
// A WebSocket connection that sends one message at a time and collects what it is answered.

class Connection {
  constructor(url) {
    this.url = url;
    this.version = 1; // the version the server speaks on it (from its hello replies)
    this.inbox = [];
    this.waiter = null;
    this.received = []; // every text message: {version, text, value}
    this.syncCount = 0;
  }

  open() {
    return new Promise((resolve, reject) => {
      this.ws = new WebSocket(this.url);
      this.ws.binaryType = 'arraybuffer';
      this.ws.onopen = () => resolve();
      this.ws.onerror = (event) => reject(new Error(`WebSocket ${this.url}: ${event.message ?? 'error'}`));
      this.ws.onmessage = (event) => {
        if (typeof event.data !== 'string') return; // binary frames: not JSON
        const value = JSON.parse(event.data);
        if (value && value.op === 'hello' && !('error' in value) && typeof value.version === 'number') {
          this.version = value.version; // its reply is in the version it switched to
        }
        this.received.push({ version: this.version, text: event.data, value });
        this.inbox.push(value);
        if (this.waiter) this.waiter();
      };
    });
  }

  async next(timeoutMs = 20_000) {
    const deadline = Date.now() + timeoutMs;
    while (this.inbox.length === 0) {
      const left = deadline - Date.now();
      if (left <= 0) throw new Error('no message from the server within 20 s');
      await new Promise((resolve) => {
        const timer = setTimeout(resolve, left);
        this.waiter = () => {
          clearTimeout(timer);
          resolve();
        };
      });
      this.waiter = null;
    }
    return this.inbox.shift();
  }

  /**
   * Sends `text` and then a list request with a fresh id; resolves with the responses (replies
   * and errors, not pushes) that came before the list's reply: the answers to `text`, in order
   * (none for an ack).
   */
  async exchange(text) {
    const sync = `sync-${++this.syncCount}`;
    this.ws.send(text);
    this.ws.send(JSON.stringify({ op: 'list', id: sync }));
    const responses = [];
    for (;;) {
      const message = await this.next();
      if (message.id === sync && message.op === 'list' && !('error' in message)) return responses;
      const response = 'error' in message || message.type === 'reply' || message.type === 'error' ||
        (message.type === undefined && CLIENT_OPS.has(message.op));
      if (response) responses.push(message);
    }
  }

  /** Sends `value` (as JSON) and resolves with its one response. */
  async request(value) {
    const responses = await this.exchange(JSON.stringify(value));
    assert.equal(responses.length, 1, `one answer to ${JSON.stringify(value)}: ${JSON.stringify(responses)}`);
    return responses[0];
  }

  close() {
    this.ws?.close();
  }
}

/** {accepted, code, message, responses}: the server's verdict on one message's text. */
function verdictOf(responses) {
  const refusal = responses.find((r) => 'error' in r && PARSE_CODES.has(r.error?.code) &&
    !SEMANTIC_MESSAGE.test(r.error?.message ?? ''));
  if (refusal) return { accepted: false, code: refusal.error.code, message: refusal.error.message, responses };
  return { accepted: true, responses };
}

// ---------------------------------------------------------------------------------------------

describe('protocol/schema against PROTOCOL.md and the server', { timeout: 540_000 }, () => {
  test('every schema compiles (ajv, draft 2020-12, strict)', () => {
    const files = schemaFiles();
    for (const name of ['common', 'client-v1', 'client-v2', 'server-v1', 'server-v2']) {
      assert.ok(files.includes(`${name}.schema.json`), `protocol/schema/${name}.schema.json exists`);
    }
    for (const file of files) {
      const schema = readJson(path.join(schemaDir, file));
      assert.equal(schema.$schema, 'https://json-schema.org/draft/2020-12/schema', file);
      assert.match(schema.$id, /^https:\/\/deformd\.invalid\/schema\/[a-z0-9-]+\.schema\.json$/, file);
      assert.equal(schema.$id.endsWith(`/${file}`), true, `${file}: $id ends with its file name`);
      assert.equal(typeof ajv.getSchema(schema.$id), 'function', `${file} compiles`);
    }
    // And from scratch: a second Ajv instance compiles them all again (no state carried over).
    const fresh = makeAjv();
    for (const file of files) fresh.getSchema(readJson(path.join(schemaDir, file)).$id);
  });

  test('every complete JSON example of PROTOCOL.md validates', (t) => {
    const markdown = fs.readFileSync(path.join(repoDir, 'protocol', 'PROTOCOL.md'), 'utf8');
    const { examples, skipped } = protocolExamples(markdown);
    const failures = [];
    const counts = { client: { 1: 0, 2: 0 }, server: { 1: 0, 2: 0 } };
    for (const example of examples) {
      ++counts[example.kind][example.version];
      const errors = schemaErrors(example.kind, example.version, example.value);
      if (errors) failures.push(`PROTOCOL.md:${example.line} ${show(example.text)} (${example.kind}-v${example.version}): ${errors}`);
    }
    t.diagnostic(`PROTOCOL.md: ${counts.client[1]} v1 requests, ${counts.server[1]} v1 server messages, ` +
      `${counts.client[2]} v2 requests, ${counts.server[2]} v2 server messages checked; ` +
      `${skipped} code spans or objects skipped (not complete JSON, or not a message)`);
    assert.deepEqual(failures, []);
    assert.ok(counts.client[1] + counts.client[2] >= MIN_DOC_REQUESTS,
      `at least ${MIN_DOC_REQUESTS} requests found in PROTOCOL.md (found ${counts.client[1] + counts.client[2]})`);
    assert.ok(counts.server[1] + counts.server[2] >= MIN_DOC_SERVER_MESSAGES,
      `at least ${MIN_DOC_SERVER_MESSAGES} server messages found in PROTOCOL.md (found ${counts.server[1] + counts.server[2]})`);
  });

  test('the server schemas refuse what the server never sends', () => {
    const pose1 = { id: 1, position: [0, 0, 0], frame: [1, 0, 0, 0, 1, 0, 0, 0, 1] };
    const pose2 = { point: 1, position: [0, 0, 0], frame: [1, 0, 0, 0, 1, 0, 0, 0, 1] };
    const update1 = { op: 'update', mesh: 'm', revision: 2, base_revision: 1, commands: 1, command: 'move', by: 's1', changed: 3, points: [pose1] };
    const update2 = { type: 'update', mesh: 'm', revision: 2, base_revision: 1, by: 's1', changed: 3, points: [pose2], commands: [{ op: 'undo' }] };
    assert.equal(schemaErrors('server', 1, update1), null);
    assert.equal(schemaErrors('server', 2, update2), null);
    const refused = [
      [1, { ...update1, commands: undefined }, 'v1 update without commands'],
      [1, { ...update1, points: [pose2] }, 'v1 pose without id'],
      [1, { op: 'fly' }, 'unknown op'],
      [1, { id: 1, error: { code: 'oops', message: 'x' } }, 'unknown error code'],
      [1, { op: 'move', ok: true, mesh: 'm', revision: -1, changed: 0, points: [] }, 'negative revision'],
      [1, { op: 'mesh_state', mesh: 'm', state: 'sleeping' }, 'unknown mesh state'],
      [2, { ...update1, type: 'update' }, 'v1 update shape (op, command, a count) in v2'],
      [2, { ...update2, commands: [{ op: 'move', points: [{ id: 1, by: [0, 0, 1] }] }] }, 'v2 update with a v1 command'],
      [2, { ...update2, commands: [{ op: 'undo', id: 7 }] }, 'v2 update command with a request id'],
      [2, { op: 'move', ok: true, mesh: 'm', revision: 1, changed: 0, points: [] }, 'v2 reply without type'],
      [2, { type: 'reply', op: 'move', ok: true, mesh: 'm', revision: 1, changed: 0, points: [pose1] }, 'v2 pose without point'],
      [2, { type: 'state', op: 'state', mesh: 'm', revision: 1, points: [] }, 'v2 push with op'],
    ].map(([version, message, why]) => [version, JSON.parse(JSON.stringify(message)), why]);
    for (const [version, message, why] of refused) {
      assert.notEqual(schemaErrors('server', version, message), null, `server-v${version} refuses: ${why}`);
    }
  });

  const table = readJson(path.join(schemaDir, 'examples.json'));

  test('examples.json: valid ones pass their schema, invalid ones fail it', (t) => {
    const count = (list, version) => list.filter((e) => e.version === version).length;
    t.diagnostic(`examples.json: v1 ${count(table.valid, 1)} valid, ${count(table.invalid, 1)} invalid; ` +
      `v2 ${count(table.valid, 2)} valid, ${count(table.invalid, 2)} invalid`);
    assert.ok(count(table.valid, 1) >= 30 && count(table.invalid, 1) >= 30, 'at least 30 valid and 30 invalid version 1 messages');
    const failures = [];
    for (const entry of table.valid) {
      const errors = schemaErrors('client', entry.version, entry.message);
      if (errors) failures.push(`valid v${entry.version} ${show(JSON.stringify(entry.message))}: ${errors}`);
    }
    for (const entry of table.invalid) {
      assert.equal(typeof entry.why, 'string', `${JSON.stringify(entry.message)} says why it is invalid`);
      if (!schemaErrors('client', entry.version, entry.message)) {
        failures.push(`invalid v${entry.version} ${show(JSON.stringify(entry.message))} (${entry.why}) passes client-v${entry.version}`);
      }
    }
    assert.deepEqual(failures, []);
    // Every op appears among the valid and among the invalid messages of version 1.
    for (const op of CLIENT_OPS) {
      assert.ok(table.valid.some((e) => e.version === 1 && e.message.op === op), `a valid v1 ${op}`);
      assert.ok(table.invalid.some((e) => e.version === 1 && e.message?.op === op), `an invalid v1 ${op}`);
    }
  });

  const literals = cppRequestLiterals();

  test('the C++ tests\' request literals are found', (t) => {
    t.diagnostic(`${literals.length} request literals in tests/server/ and tests/protocol/ ` +
      `(${literals.filter((l) => l.version === 1).length} v1, ${literals.filter((l) => l.version === 2).length} v2)`);
    assert.ok(literals.length >= MIN_LITERALS, `at least ${MIN_LITERALS} literals (found ${literals.length})`);
  });

  describe('against deformd serve', () => {
    let server;
    const connections = { 1: null, 2: null };

    /** A connection bound to MESH (so that open may omit mesh) speaking `version`, MESH open. */
    async function connect(version) {
      const connection = new Connection(`${server.url.replace('http', 'ws')}/ws?mesh=${MESH}`);
      await connection.open();
      if (version !== 1) {
        const hello = await connection.request({ op: 'hello', version });
        if ('error' in hello) connection.close();
        assert.ok(!('error' in hello), `the server speaks version ${version}: ${JSON.stringify(hello)}`);
      }
      const deadline = Date.now() + 60_000;
      for (;;) {
        const opened = await connection.request({ op: 'open', mesh: MESH });
        assert.ok(!('error' in opened), JSON.stringify(opened));
        if (opened.state === 'ready') return connection;
        assert.ok(Date.now() < deadline, `${MESH} ready within 60 s`);
        await new Promise((resolve) => setTimeout(resolve, 200));
      }
    }

    /** Back to a known state after a message that may have changed the session. */
    async function restore(connection, version, value) {
      if (!value || typeof value !== 'object' || !['hello', 'open', 'close'].includes(value.op)) return;
      const hello = await connection.request({ op: 'hello', version });
      assert.ok(!('error' in hello), JSON.stringify(hello));
      const opened = await connection.request({ op: 'open', mesh: MESH });
      assert.ok(!('error' in opened), JSON.stringify(opened));
    }

    /** The server's verdict on `text` sent on the connection of `version`. */
    async function serverVerdict(version, text, value) {
      connections[version] ??= await connect(version);
      const connection = connections[version];
      const verdict = verdictOf(await connection.exchange(text));
      await restore(connection, version, value);
      return verdict;
    }

    before(async () => {
      assert.equal(typeof WebSocket, 'function', 'a global WebSocket (Node 20: --experimental-websocket)');
      server = await startServer({ args: ['--ephemeral'] });
      // Both connections watch the mesh from the start, so that each receives the other's
      // updates (a connection never gets an update for its own commands). Version 2 may be
      // missing: its tests then fail on their own.
      connections[1] = await connect(1);
      connections[2] = await connect(2).catch(() => null);
    });

    after(async () => {
      for (const connection of Object.values(connections)) connection?.close();
      await server?.stop();
    });

    for (const version of [1, 2]) {
      test(`examples.json, version ${version}: the server accepts the valid ones and refuses the invalid ones`, async (t) => {
        if (version === 2) {
          connections[2] ??= await connect(2); // fails at once when the server does not speak 2
        }
        const failures = [];
        let accepted = 0;
        let refused = 0;
        for (const entry of table.valid.filter((e) => e.version === version)) {
          const text = JSON.stringify(entry.message);
          const verdict = await serverVerdict(version, text, entry.message);
          if (verdict.accepted) ++accepted;
          else failures.push(`valid ${show(text)} refused: ${verdict.code} ${verdict.message}`);
        }
        for (const entry of table.invalid.filter((e) => e.version === version)) {
          const text = JSON.stringify(entry.message);
          const verdict = await serverVerdict(version, text, entry.message);
          if (verdict.accepted) {
            failures.push(`invalid ${show(text)} (${entry.why}) accepted: ${JSON.stringify(verdict.responses).slice(0, 200)}`);
          } else if (entry.code && verdict.code !== entry.code) {
            failures.push(`invalid ${show(text)} (${entry.why}) refused with ${verdict.code} (${verdict.message}), expected ${entry.code}`);
          } else {
            ++refused;
          }
        }
        t.diagnostic(`version ${version}: ${accepted} valid messages accepted, ${refused} invalid ones refused`);
        assert.deepEqual(failures, []);
      });

      test(`C++ test literals, version ${version}: the schema's verdict is the server's`, async (t) => {
        const mine = literals.filter((l) => l.version === version);
        if (version === 2 && mine.length === 0) {
          t.diagnostic('no version 2 literals in the C++ tests');
          return;
        }
        const failures = [];
        let valid = 0;
        for (const literal of mine) {
          const errors = schemaErrors('client', version, literal.value);
          const verdict = await serverVerdict(version, literal.text, literal.value);
          if (!errors !== verdict.accepted) {
            failures.push(`${literal.file}: ${show(literal.text)}: schema says ${errors ? `invalid (${errors})` : 'valid'}, ` +
              `the server ${verdict.accepted ? `accepts it (${JSON.stringify(verdict.responses).slice(0, 160)})` : `refuses it (${verdict.code} ${verdict.message})`}`);
          }
          if (!errors) ++valid;
        }
        t.diagnostic(`version ${version}: ${mine.length} literals, ${valid} valid and ${mine.length - valid} invalid by the schema; ` +
          `${mine.length - failures.length} with the server's verdict`);
        assert.deepEqual(failures, []);
      });
    }

    test('every request example of PROTOCOL.md is accepted by the server', async (t) => {
      const markdown = fs.readFileSync(path.join(repoDir, 'protocol', 'PROTOCOL.md'), 'utf8');
      const requests = protocolExamples(markdown).examples.filter((e) => e.kind === 'client');
      const failures = [];
      for (const example of requests) {
        const verdict = await serverVerdict(example.version, JSON.stringify(example.value), example.value);
        if (!verdict.accepted) {
          failures.push(`PROTOCOL.md:${example.line} ${show(example.text)} (v${example.version}): ${verdict.code} ${verdict.message}`);
        }
      }
      t.diagnostic(`${requests.length} request examples sent`);
      assert.ok(requests.length >= MIN_DOC_REQUESTS, `at least ${MIN_DOC_REQUESTS} request examples`);
      assert.deepEqual(failures, []);
    });

    test('every request the integration tests sent: the schema\'s verdict is the server\'s', async (t) => {
      const file = process.env.DEFORMD_RECORDED_REQUESTS;
      if (!file) {
        // ctest always names the file (tests/CMakeLists.txt); a run by hand has none.
        t.skip('DEFORMD_RECORDED_REQUESTS not set: run through ctest');
        return;
      }
      assert.ok(fs.existsSync(file), `${file} exists (the server tests ran before this one)`);
      const seen = new Set();
      const checks = [];
      let lines = 0;
      let oversized = 0;
      let notJson = 0;
      for (const line of fs.readFileSync(file, 'utf8').split('\n')) {
        if (!line) continue;
        ++lines;
        const record = JSON.parse(line);
        if (typeof record.text !== 'string') {
          ++oversized; // a test of a size limit: the schemas do not count bytes
          continue;
        }
        const key = `${record.via} ${record.version} ${record.text}`;
        if (seen.has(key)) continue;
        seen.add(key);
        if (record.via === 'ws') {
          checks.push({ version: record.version, text: record.text });
          continue;
        }
        // An HTTP command body: one command or an array of them, each read as version 1 reads
        // a WebSocket command (without "mesh").
        let body;
        try {
          body = JSON.parse(record.text);
        } catch {
          ++notJson; // refused as bad_json by both
          continue;
        }
        for (const element of Array.isArray(body) ? body : [body]) {
          checks.push({ version: 1, text: JSON.stringify(element) });
        }
      }
      const failures = [];
      const counted = { 1: 0, 2: 0 };
      let valid = 0;
      for (const { version, text } of checks) {
        let value;
        try {
          value = JSON.parse(text);
        } catch {
          value = undefined;
        }
        if (value !== undefined && typeof value === 'object' && value !== null && !Array.isArray(value) &&
            isServerMessage(value)) {
          continue; // not a request
        }
        ++counted[version];
        const errors = value === undefined ? 'not JSON' : schemaErrors('client', version, value);
        if (!errors) ++valid;
        const verdict = await serverVerdict(version, text, value);
        if (!errors !== verdict.accepted) {
          failures.push(`v${version} ${show(text)}: schema says ${errors ? `invalid (${errors})` : 'valid'}, ` +
            `the server ${verdict.accepted ? `accepts it (${JSON.stringify(verdict.responses).slice(0, 160)})` : `refuses it (${verdict.code} ${verdict.message})`}`);
        }
      }
      t.diagnostic(`${lines} requests recorded, ${seen.size} distinct: ${counted[1]} v1 and ${counted[2]} v2 messages ` +
        `checked (${valid} valid by the schema), ${oversized} over 64 KiB and ${notJson} non-JSON HTTP bodies not checked`);
      assert.ok(counted[1] >= 100, 'the version 1 requests of the C++ server tests were recorded');
      assert.ok(counted[2] >= 50, 'the version 2 requests of the clients\' tests were recorded');
      assert.deepEqual(failures.slice(0, 30), []);
    });

    test('every text message the server sent validates against server-vN', (t) => {
      const received = Object.values(connections).flatMap((c) => c?.received ?? []);
      const failures = [];
      const byVersion = { 1: 0, 2: 0 };
      const updates = { 1: 0, 2: 0 };
      for (const { version, text, value } of received) {
        ++byVersion[version];
        const errors = schemaErrors('server', version, value);
        if (errors) failures.push(`v${version} ${show(text)}: ${errors}`);
        if (value.op === 'update' || value.type === 'update') {
          ++updates[version];
          // What the schemas cannot say: an update covers revision - base_revision commands.
          const count = version === 1 ? value.commands : value.commands?.length;
          if (count !== value.revision - value.base_revision) failures.push(`v${version} ${show(text)}: ${count} commands`);
        }
      }
      t.diagnostic(`${byVersion[1]} v1 and ${byVersion[2]} v2 server messages validated ` +
        `(${updates[1]} v1 and ${updates[2]} v2 updates among them)`);
      assert.ok(byVersion[1] > 100, 'the version 1 connection received messages');
      assert.deepEqual(failures.slice(0, 20), []);
    });
  });
});
