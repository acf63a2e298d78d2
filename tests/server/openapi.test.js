// The OpenAPI document of the HTTP API, protocol/schema/openapi.json, against a validator, the
// code and a real `deformd serve` (ctest openapi_document):
// - it is a valid OpenAPI 3.1 document (@apidevtools/swagger-parser's validate);
// - info.version is the server's version (CMakeLists.txt's project VERSION, `deformd --version`,
//   the Server header);
// - GET /api/openapi.json serves the file byte for byte (and HEAD its headers);
// - its paths are the routes of server/http_api.cpp's route_http_request (read from the source)
//   and, for every path, the methods of the server's 405 Allow header;
// - every documented path and method is answered, neither 404 not_found nor 405;
// - real responses (lists, details, uploads, command replies, errors, /healthz, /api/access)
//   validate against the document's schema for their path, method and status (ajv, draft
//   2020-12), with no field the document does not name;
// - each operation's security: on a server with tokens, no token is 401 where the document asks
//   for a role, a read token 403 exactly where it asks for edit.

import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import { createRequire } from 'node:module';
import path from 'node:path';
import { after, before, test } from 'node:test';

import { deformdBinary, randomToken, repoDir, startServer, webClientDir } from '../e2e/harness.js';

const requireFromClient = createRequire(path.join(webClientDir, 'package.json'));
const SwaggerParser = requireFromClient('@apidevtools/swagger-parser');
const Ajv2020 = requireFromClient('ajv/dist/2020.js');

const documentPath = path.join(repoDir, 'protocol', 'schema', 'openapi.json');
const documentText = fs.readFileSync(documentPath, 'utf8');
const doc = JSON.parse(documentText);
const METHODS = ['get', 'put', 'post', 'delete', 'options', 'head', 'patch', 'trace'];
const MESH = 'bunny'; // a demo mesh: every server has it

const TETRAHEDRON_OBJ = 'v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n';

/** Every [path, method, operation] of the document. */
function operations() {
  return Object.entries(doc.paths).flatMap(([p, item]) =>
    METHODS.filter((m) => item[m]).map((m) => [p, m, item[m]]));
}

/** The object a local $ref ("#/a/b") points to. */
function resolvePointer(pointer) {
  assert.ok(pointer.startsWith('#/'), `local $ref: ${pointer}`);
  return pointer.slice(2).split('/').map((t) => t.replace(/~1/g, '/').replace(/~0/g, '~'))
    .reduce((node, key) => {
      assert.ok(node && key in node, `$ref ${pointer} resolves`);
      return node[key];
    }, doc);
}

/** The JSON pointer of the application/json schema of a path's method's response `status`. */
function responseSchemaPointer(urlPath, method, status) {
  const escape = (s) => s.replace(/~/g, '~0').replace(/\//g, '~1');
  let pointer = `#/paths/${escape(urlPath)}/${method}/responses/${status}`;
  let response = resolvePointer(pointer);
  assert.ok(response, `the document has ${method.toUpperCase()} ${urlPath} ${status}`);
  while (response.$ref) {
    pointer = response.$ref;
    response = resolvePointer(pointer);
  }
  assert.ok(response.content?.['application/json']?.schema, `${method.toUpperCase()} ${urlPath} ${status} has a JSON schema`);
  return `${pointer}/content/application~1json/schema`;
}

// The document's schemas for ajv: the whole document under an $id, each schema by its pointer.
const DOCUMENT_ID = 'https://deformd.invalid/openapi.json';
const ajv = new Ajv2020({ strict: false, allErrors: true, validateSchema: false });
ajv.addSchema(doc, DOCUMENT_ID);
const validators = new Map();
function validatorFor(pointer) {
  if (!validators.has(pointer)) validators.set(pointer, ajv.compile({ $ref: `${DOCUMENT_ID}${pointer}` }));
  return validators.get(pointer);
}

/** Every property name some schema of the document declares. */
const documentedNames = (() => {
  const names = new Set();
  const walk = (node) => {
    if (Array.isArray(node)) return node.forEach(walk);
    if (node === null || typeof node !== 'object') return;
    if (node.properties && typeof node.properties === 'object' && !Array.isArray(node.properties)) {
      for (const name of Object.keys(node.properties)) names.add(name);
    }
    Object.values(node).forEach(walk);
  };
  walk(doc.components.schemas);
  return names;
})();

/** Object keys (at any depth) of `value` that no schema of the document names. */
function undocumentedNames(value, where = '', out = []) {
  if (Array.isArray(value)) value.forEach((v, k) => undocumentedNames(v, `${where}[${k}]`, out));
  else if (value !== null && typeof value === 'object') {
    for (const [key, v] of Object.entries(value)) {
      if (!documentedNames.has(key)) out.push(`${where}.${key}`);
      undocumentedNames(v, `${where}.${key}`, out);
    }
  }
  return out;
}

let validated = 0;
/** Checks that `body` is what the document says `METHOD path` answers with `status`. */
function assertDocumented(urlPath, method, status, body) {
  const validate = validatorFor(responseSchemaPointer(urlPath, method, status));
  const ok = validate(body);
  assert.ok(ok, `${method.toUpperCase()} ${urlPath} ${status}: ${JSON.stringify(validate.errors?.slice(0, 5))}\n${JSON.stringify(body).slice(0, 600)}`);
  // The document itself is OpenAPI's shape, not this API's.
  if (urlPath !== '/api/openapi.json' || status !== 200) {
    assert.deepEqual(undocumentedNames(body), [], `${method.toUpperCase()} ${urlPath} ${status}: fields the document does not name`);
  }
  ++validated;
}

/** A request to `server` (node:http: any method, raw headers, no redirects); resolves {status, headers, text}. */
function request(server, method, urlPath, { headers = {}, body } = {}) {
  return new Promise((resolve, reject) => {
    const req = http.request(`${server.url}${urlPath}`, { method, headers }, (res) => {
      const chunks = [];
      res.on('data', (c) => chunks.push(c));
      res.on('end', () => resolve({ status: res.statusCode, headers: res.headers, bytes: Buffer.concat(chunks), text: Buffer.concat(chunks).toString('utf8') }));
    });
    req.setTimeout(30_000, () => req.destroy(new Error(`${method} ${urlPath}: timed out`)));
    req.on('error', reject);
    if (body !== undefined) req.write(body);
    req.end();
  });
}

const json = (response) => JSON.parse(response.text);

/** A WebSocket upgrade of /ws; resolves with the status (101 when upgraded) and closes. */
function upgradeWebSocket(server, urlPath, headers = {}) {
  return new Promise((resolve, reject) => {
    const req = http.request(`${server.url}${urlPath}`, {
      headers: { Connection: 'Upgrade', Upgrade: 'websocket', 'Sec-WebSocket-Version': '13', 'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ==', ...headers },
    });
    req.setTimeout(30_000, () => req.destroy(new Error('upgrade timed out')));
    req.on('upgrade', (res, socket) => {
      socket.destroy();
      resolve({ status: res.statusCode, headers: res.headers });
    });
    req.on('response', (res) => {
      const chunks = [];
      res.on('data', (c) => chunks.push(c));
      res.on('end', () => resolve({ status: res.statusCode, headers: res.headers, text: Buffer.concat(chunks).toString('utf8') }));
    });
    req.on('error', reject);
    req.end();
  });
}

/** A request for a documented operation: path parameters filled, a valid body where one is needed. */
function requestFor(urlPath, method, operation) {
  const concrete = urlPath.replace('{id}', MESH).replace('{file}', 'index.html');
  const headers = {};
  let body;
  const content = operation.requestBody && (operation.requestBody.$ref ? resolvePointer(operation.requestBody.$ref) : operation.requestBody).content;
  if (content?.['application/json']) {
    const examples = content['application/json'].examples ?? {};
    const example = Object.values(examples)[0];
    assert.ok(example, `${method.toUpperCase()} ${urlPath}: a JSON body example`);
    headers['Content-Type'] = 'application/json';
    body = JSON.stringify(example.value);
  } else if (content?.['model/obj']) {
    headers['Content-Type'] = 'model/obj';
    body = TETRAHEDRON_OBJ;
  } else if (content) {
    assert.fail(`${method.toUpperCase()} ${urlPath}: no body this test can send`);
  }
  return { concrete, headers, body };
}

let server;
let tokenServer;
const tokens = { edit: randomToken(), read: randomToken() };

before(async () => {
  server = await startServer();
  tokenServer = await startServer({ tokens });
  // The demo meshes precompute at start: wait until bunny is ready.
  for (const s of [server, tokenServer]) {
    const deadline = Date.now() + 60_000;
    for (;;) {
      const res = await request(s, 'GET', `/api/meshes/${MESH}`, { headers: s.token ? { Authorization: `Bearer ${s.token}` } : {} });
      if (res.status === 200 && json(res).state === 'ready') break;
      if (Date.now() > deadline) throw new Error(`${MESH} not ready: ${res.status} ${res.text}`);
      await new Promise((resolve) => setTimeout(resolve, 100));
    }
  }
});

after(async () => {
  await server?.stop();
  await tokenServer?.stop();
});

test('the document is valid OpenAPI 3.1 (swagger-parser)', async () => {
  assert.equal(doc.openapi, '3.1.0');
  const api = await SwaggerParser.validate(structuredClone(doc));
  assert.equal(api.info.title, doc.info.title);
  assert.ok(operations().length >= 15, `${operations().length} operations`);
  // Every error code of PROTOCOL.md 1.4's table, and no other.
  const protocol = fs.readFileSync(path.join(repoDir, 'protocol', 'PROTOCOL.md'), 'utf8');
  const table = protocol.slice(protocol.indexOf('### 1.4 Errors'), protocol.indexOf('## 2. Binary frames'));
  const codes = [...table.matchAll(/^\| ((?:`[a-z_]+`(?:, )?)+) \|/gm)].flatMap((m) => [...m[1].matchAll(/`([a-z_]+)`/g)].map((c) => c[1]));
  assert.ok(codes.length >= 25, `codes in PROTOCOL.md 1.4: ${codes.length}`);
  assert.deepEqual([...doc.components.schemas.ErrorCode.enum].sort(), [...new Set(codes)].sort());
});

test('info.version is the server\'s version', async () => {
  const cmake = fs.readFileSync(path.join(repoDir, 'CMakeLists.txt'), 'utf8');
  const project = /project\(deformd VERSION ([0-9.]+)/.exec(cmake);
  assert.ok(project, 'CMakeLists.txt names the project version');
  assert.equal(doc.info.version, project[1], 'CMakeLists.txt project(deformd VERSION ...)');
  const printed = execFileSync(deformdBinary(), ['--version'], { encoding: 'utf8', timeout: 10_000 }).trim();
  assert.equal(printed, `deformd ${doc.info.version}`, 'deformd --version');
  const res = await request(server, 'GET', '/healthz');
  assert.equal(res.headers.server, `deformd ${doc.info.version}`, 'the Server header');
});

test('GET /api/openapi.json is the file, byte for byte; HEAD its headers', async () => {
  const res = await request(server, 'GET', '/api/openapi.json', { headers: { 'X-Request-Id': 'openapi-1' } });
  assert.equal(res.status, 200);
  assert.equal(res.headers['content-type'], 'application/json');
  assert.equal(res.headers['x-request-id'], 'openapi-1');
  assert.ok(res.bytes.equals(fs.readFileSync(documentPath)), 'the served bytes are the file\'s (rebuild deformd after editing it)');
  assert.deepEqual(json(res), doc);
  assertDocumented('/api/openapi.json', 'get', 200, json(res));
  const head = await request(server, 'HEAD', '/api/openapi.json');
  assert.equal(head.status, 200);
  assert.equal(head.bytes.length, 0);
  assert.equal(Number(head.headers['content-length']), res.bytes.length);
  // The read role may read it; on a server with tokens, no token may not.
  const withRead = await request(tokenServer, 'GET', '/api/openapi.json', { headers: { Authorization: `Bearer ${tokens.read}` } });
  assert.equal(withRead.status, 200);
  assert.ok(withRead.bytes.equals(res.bytes));
  assert.equal((await request(tokenServer, 'GET', '/api/openapi.json')).status, 401);
});

test('the document\'s paths are the routes of server/http_api.cpp, with the methods the server allows', async () => {
  // The route table is routes() in server/http_api.cpp: rows {"PATH", {{verb::METHOD, &handler}, ...}};
  // what is not /api falls through to the static files.
  const source = fs.readFileSync(path.join(repoDir, 'server', 'http_api.cpp'), 'utf8');
  const start = source.indexOf('const std::vector<Route>& routes()');
  assert.ok(start >= 0, 'routes() in server/http_api.cpp');
  const body = source.slice(start, source.indexOf('\n}\n', start));
  const codeRoutes = new Map();
  for (const row of body.matchAll(/\{"(\/[^"]*)",\s*\{((?:\{verb::[a-z_]+, &[a-z_]+\},?\s*)+)\}/g)) {
    const verbs = [...row[2].matchAll(/verb::([a-z]+)_?/g)].map((m) => m[1]);
    codeRoutes.set(row[1], verbs);
  }
  assert.ok(codeRoutes.size >= 10, [...codeRoutes.keys()].join(' '));
  // The document's methods are the table's (/ws: its GET takes the upgrade).
  for (const [route, verbs] of codeRoutes) {
    assert.ok(doc.paths[route], `${route} is in the document`);
    assert.deepEqual(METHODS.filter((m) => doc.paths[route][m]), verbs.filter((m) => METHODS.includes(m)).sort((a, b) => METHODS.indexOf(a) - METHODS.indexOf(b)), `${route}: the table's methods`);
  }
  assert.match(source.slice(source.indexOf('void route_http_request(')), /serve_static\(/);
  const codePaths = new Set([...codeRoutes.keys(), '/', '/{file}']);
  assert.ok(codePaths.size >= 12, [...codePaths].join(' '));
  assert.deepEqual(Object.keys(doc.paths).sort(), [...codePaths].sort(), 'document paths = code routes');

  // The methods: a method no route has (PATCH) is 405 with the path's Allow header, which must
  // list the document's methods (and HEAD with GET). /ws answers 426 to any non-upgrade.
  let checked = 0;
  for (const [urlPath, item] of Object.entries(doc.paths)) {
    if (urlPath === '/ws') continue;
    const concrete = urlPath.replace('{id}', MESH).replace('{file}', 'index.html');
    const res = await request(server, 'PATCH', concrete);
    assert.equal(res.status, 405, `PATCH ${concrete}: ${res.text}`);
    assert.equal(json(res).error.code, 'method_not_allowed');
    const allowed = res.headers.allow.split(',').map((m) => m.trim().toLowerCase()).sort();
    const documented = METHODS.filter((m) => item[m]);
    if (documented.includes('get')) documented.push('head');
    assert.deepEqual(allowed, documented.sort(), `${urlPath}: Allow ${res.headers.allow}`);
    ++checked;
  }
  assert.ok(checked >= 11);
});

test('real responses validate against the document', async () => {
  const list = await request(server, 'GET', '/api/meshes');
  assert.equal(list.status, 200);
  assertDocumented('/api/meshes', 'get', 200, json(list));
  assert.ok(json(list).meshes.some((m) => m.id === MESH));

  const details = await request(server, 'GET', `/api/meshes/${MESH}`);
  assert.equal(details.status, 200);
  assert.ok(Array.isArray(json(details).control_points), 'a ready mesh lists its control points');
  assertDocumented('/api/meshes/{id}', 'get', 200, json(details));

  const health = await request(server, 'GET', '/healthz');
  assert.equal(health.status, 200);
  assertDocumented('/healthz', 'get', 200, json(health));
  const access = await request(server, 'GET', '/api/access');
  assertDocumented('/api/access', 'get', 200, json(access));
  const readAccess = await request(tokenServer, 'GET', '/api/access', { headers: { Authorization: `Bearer ${tokens.read}` } });
  assert.deepEqual(json(readAccess), { role: 'read', auth: 'token' });
  assertDocumented('/api/access', 'get', 200, json(readAccess));

  // Commands: one (both ways of naming the point), an array with a rejected element, errors.
  const post = (body, headers = { 'Content-Type': 'application/json' }) =>
    request(server, 'POST', `/api/meshes/${MESH}/commands`, { headers, body: typeof body === 'string' ? body : JSON.stringify(body) });
  const commandsPath = '/api/meshes/{id}/commands';
  for (const command of [
    { op: 'move', points: [{ point: 3, by: [0, 0.1, 0] }], gesture: 'g1', id: 'm1' },
    { op: 'move', points: [{ id: 3, to: [0, 0.1, 0] }], id: 2 },
    { op: 'rotate', point: 3, axis: [0, 1, 0], angle: 0.25, id: 'r1' },
    { op: 'scale', id: 3, factor: [1, 1.1, 1] },
    { op: 'rotate', points: [3, 4], axis: [0, 1, 0], angle: 0.25, pivot: [0, 5, 0], id: 'r2' },
    { op: 'scale', points: [4], factor: 1.1, gesture: 'g2' },
    { op: 'twist', from: [0, 0, 0], to: [0, 5, 0], angle: 0.2, ramp: 'smooth' },
    { op: 'undo' },
  ]) {
    const res = await post(command);
    assert.equal(res.status, 200, `${JSON.stringify(command)}: ${res.text}`);
    assertDocumented(commandsPath, 'post', 200, json(res));
    // The command is one the document's request schema accepts.
    assert.ok(validatorFor('#/components/schemas/CommandBody')(command), JSON.stringify(command));
  }
  const batch = await post([{ op: 'redo' }, { op: 'move', points: [{ point: 9999, by: [0, 1, 0] }] }, { op: 'reset', id: null }]);
  assert.equal(batch.status, 200, batch.text);
  assert.equal(json(batch).length, 3);
  assert.equal(json(batch)[1].error.code, 'unknown_control_point');
  assertDocumented(commandsPath, 'post', 200, json(batch));

  const errors = [
    [await post([{ op: 'undo' }, { op: 'bogus' }]), 400, 'unknown_op', commandsPath, 'post'],
    [await post('{"op":'), 400, 'bad_json', commandsPath, 'post'],
    [await post({ op: 'move', points: [{ point: 1, by: [0, 1, 0], extra: 1 }] }), 400, 'bad_argument', commandsPath, 'post'],
    [await post({ op: 'undo' }, { 'Content-Type': 'text/plain' }), 415, 'bad_format', commandsPath, 'post'],
    [await post(JSON.stringify(Array.from({ length: 1001 }, () => ({ op: 'undo' })))), 413, 'too_large', commandsPath, 'post'],
    [await request(server, 'GET', '/api/meshes/no-such-mesh'), 404, 'unknown_mesh', '/api/meshes/{id}', 'get'],
    [await request(server, 'GET', '/api/meshes/.bad'), 400, 'bad_request', '/api/meshes/{id}', 'get'],
    [await request(server, 'GET', `/api/meshes/${MESH}/mesh?format=stl`), 400, 'bad_argument', '/api/meshes/{id}/mesh', 'get'],
    [await request(server, 'PUT', `/api/meshes/${MESH}`, { headers: { 'Content-Type': 'model/obj' }, body: TETRAHEDRON_OBJ }), 409, 'mesh_exists', '/api/meshes/{id}', 'put'],
    [await request(server, 'POST', '/api/meshes', { headers: { 'Content-Type': 'text/plain' }, body: TETRAHEDRON_OBJ }), 415, 'bad_format', '/api/meshes', 'post'],
    [await request(server, 'POST', '/api/meshes?inner=0&outer=0', { headers: { 'Content-Type': 'model/obj' }, body: TETRAHEDRON_OBJ }), 400, 'bad_argument', '/api/meshes', 'post'],
    [await request(server, 'POST', '/api/meshes?radius-factor=11', { headers: { 'Content-Type': 'model/obj' }, body: TETRAHEDRON_OBJ }), 400, 'bad_argument', '/api/meshes', 'post'],
    [await request(server, 'POST', '/api/meshes', { headers: { 'Content-Type': 'model/obj' }, body: 'not a mesh\n' }), 422, 'bad_mesh', '/api/meshes', 'post'],
    [await request(tokenServer, 'GET', '/api/meshes'), 401, 'unauthorized', '/api/meshes', 'get'],
    [await request(tokenServer, 'DELETE', `/api/meshes/${MESH}`, { headers: { Authorization: `Bearer ${tokens.read}` } }), 403, 'forbidden', '/api/meshes/{id}', 'delete'],
    [await request(server, 'GET', '/healthz', { headers: { Host: 'evil.example' } }), 403, 'forbidden', '/healthz', 'get'],
  ];
  for (const [res, status, code, urlPath, method] of errors) {
    assert.equal(res.status, status, `${method.toUpperCase()} ${urlPath}: ${res.text}`);
    assert.equal(json(res).error.code, code, res.text);
    assertDocumented(urlPath, method, status, json(res));
  }
  const indexed = json(errors[0][0]);
  assert.equal(indexed.error.index, 1, 'the failing element\'s index');
  // An answer of no route (404 not_found, 405) is an ErrorReply too.
  const unknownPath = await request(server, 'GET', '/api/nothing-here');
  assert.equal(unknownPath.status, 404);
  assert.ok(validatorFor('#/components/schemas/ErrorReply')(json(unknownPath)));
  assert.equal(json(unknownPath).error.code, 'not_found');

  // An upload: 201 with a precomputing (or, already, ready) SUMMARY and its Location.
  const upload = await request(server, 'POST', '/api/meshes?inner=4&outer=4&radius-factor=1.5&sigma-factor=0.5&offset=0.1&inside=robust&falloff=smooth',
    { headers: { 'Content-Type': 'application/octet-stream' }, body: TETRAHEDRON_OBJ });
  assert.equal(upload.status, 415, 'octet-stream without ?format= is bad_format');
  const uploaded = await request(server, 'POST', '/api/meshes?format=obj&inner=4&outer=4&radius-factor=1.5&sigma-factor=0.5&offset=0.1&inside=robust&falloff=smooth',
    { headers: { 'Content-Type': 'application/octet-stream' }, body: TETRAHEDRON_OBJ });
  assert.equal(uploaded.status, 201, uploaded.text);
  assert.equal(uploaded.headers.location, `/api/meshes/${json(uploaded).id}`);
  assertDocumented('/api/meshes', 'post', 201, json(uploaded));
  const again = await request(server, 'GET', `/api/meshes/${json(uploaded).id}`);
  assertDocumented('/api/meshes/{id}', 'get', 200, json(again));

  // Downloads: the headers the document names, with their patterns; 304; gzip; ?revision=.
  const etagPattern = new RegExp(doc.components.headers.ETag.schema.pattern);
  const download = await request(server, 'GET', `/api/meshes/${MESH}/mesh?format=glb`);
  assert.equal(download.status, 200);
  assert.equal(download.headers['content-type'], 'model/gltf-binary');
  assert.ok('model/gltf-binary' in doc.paths['/api/meshes/{id}/mesh'].get.responses['200'].content);
  assert.match(download.headers.etag, etagPattern);
  assert.match(download.headers['x-deformd-revision'], /^[0-9]+$/);
  assert.match(download.headers['content-disposition'], /^attachment; filename="bunny-r[0-9]+\.glb"$/);
  assert.equal(download.headers['cache-control'], doc.components.headers.CacheControl.schema.const);
  for (const name of Object.keys(doc.paths['/api/meshes/{id}/mesh'].get.responses['200'].headers)) {
    if (name !== 'Content-Encoding') assert.ok(name.toLowerCase() in download.headers, `the download has ${name}`);
  }
  const notModified = await request(server, 'GET', `/api/meshes/${MESH}/mesh?format=glb`, { headers: { 'If-None-Match': download.headers.etag } });
  assert.equal(notModified.status, 304);
  const gzipped = await request(server, 'GET', `/api/meshes/${MESH}/mesh?format=ply`, { headers: { 'Accept-Encoding': 'gzip' } });
  assert.equal(gzipped.headers['content-encoding'], doc.components.headers.ContentEncoding.schema.const);
  assert.match(gzipped.headers.etag, etagPattern);
  assert.match(gzipped.headers.etag, /\+gzip"$/);
  const current = json(await request(server, 'GET', `/api/meshes/${MESH}`)).revision;
  const atRevision = await request(server, 'GET', `/api/meshes/${MESH}/mesh?format=off&revision=${current}`);
  assert.equal(atRevision.status, 200, atRevision.text);
  assert.equal(atRevision.headers['x-deformd-revision'], String(current));
  for (const [query, status, code] of [['revision=999999', 409, 'nothing_to_redo'], ['revision=-1', 400, 'bad_argument'], ['revision=x', 400, 'bad_argument']]) {
    const res = await request(server, 'GET', `/api/meshes/${MESH}/mesh?${query}`);
    assert.equal(res.status, status, `?${query}: ${res.text}`);
    assert.equal(json(res).error.code, code);
    assertDocumented('/api/meshes/{id}/mesh', 'get', status, json(res));
  }

  // One control point's column of W: the binary buffer of the document's 200; its errors.
  const weights = await request(server, 'GET', `/api/meshes/${MESH}/weights?point=0`);
  assert.equal(weights.status, 200, weights.text);
  assert.equal(weights.headers['content-type'], 'application/octet-stream');
  assert.ok('application/octet-stream' in doc.paths['/api/meshes/{id}/weights'].get.responses['200'].content);
  assert.equal(weights.bytes.subarray(0, 4).toString('latin1'), 'DWGT');
  assert.equal(weights.bytes.length, 12 + 8 * weights.bytes.readUInt32LE(8));
  for (const [query, status, code] of [['', 400, 'bad_argument'], ['?point=x', 400, 'bad_argument'], ['?point=4294967295', 400, 'unknown_control_point']]) {
    const res = await request(server, 'GET', `/api/meshes/${MESH}/weights${query}`);
    assert.equal(res.status, status, `weights${query}: ${res.text}`);
    assert.equal(json(res).error.code, code);
    assertDocumented('/api/meshes/{id}/weights', 'get', status, json(res));
  }

  // A twist's region: the "DTWR" buffer of the document's 200 with the revision; its errors.
  const twistBody = doc.paths['/api/meshes/{id}/twist-region'].post.requestBody.content['application/json'].examples.auto.value;
  const region = await request(server, 'POST', `/api/meshes/${MESH}/twist-region`, { headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(twistBody) });
  assert.equal(region.status, 200, region.text);
  assert.equal(region.headers['content-type'], 'application/octet-stream');
  assert.match(region.headers['x-deformd-revision'], /^\d+$/);
  assert.equal(region.bytes.subarray(0, 4).toString('latin1'), 'DTWR');
  assert.equal(region.bytes.length, 12 + 8 * region.bytes.readUInt32LE(8));
  for (const [body, type, status, code] of [
    [{ op: 'undo' }, 'application/json', 400, 'bad_argument'],
    [{ ...twistBody, to: twistBody.from }, 'application/json', 400, 'bad_argument'],
    [{ op: 'twist' }, 'application/json', 400, 'bad_argument'],
    [{ op: 'twist', from: twistBody.from, to: twistBody.to, angle: 0, region: { mode: 'paper', distance: 1e-9 } }, 'application/json', 413, 'too_large'],
    ['{"op":', 'application/json', 400, 'bad_json'],
    [twistBody, 'text/plain', 415, 'bad_format'],
  ]) {
    const res = await request(server, 'POST', `/api/meshes/${MESH}/twist-region`, { headers: { 'Content-Type': type }, body: typeof body === 'string' ? body : JSON.stringify(body) });
    assert.equal(res.status, status, `twist-region ${JSON.stringify(body)}: ${res.text}`);
    assert.equal(json(res).error.code, code);
    assertDocumented('/api/meshes/{id}/twist-region', 'post', status, json(res));
  }

  // The history: JSON lines, each a HistoryRecord.
  const history = await request(server, 'GET', `/api/meshes/${MESH}/history`);
  assert.equal(history.status, 200, history.text);
  assert.equal(history.headers['content-type'], 'application/x-ndjson');
  const recordValid = validatorFor('#/components/schemas/HistoryRecord');
  const lines = history.text.split('\n').filter(Boolean);
  assert.ok(lines.length >= 6, `${lines.length} records`);
  for (const line of lines) assert.ok(recordValid(JSON.parse(line)), line);

  // The validator is not vacuous: broken bodies fail.
  const summaryValid = validatorFor(responseSchemaPointer('/api/meshes', 'get', 200));
  const broken = structuredClone(json(list));
  delete broken.meshes[0].id;
  assert.equal(summaryValid(broken), false, 'a summary without id');
  assert.equal(summaryValid({ meshes: [{ ...json(list).meshes[0], state: 'sleeping' }] }), false, 'an unknown state');
  assert.equal(validatorFor('#/components/schemas/ErrorReply')({ error: { code: 'no_such_code', message: '' } }), false);
  assert.equal(validatorFor('#/components/schemas/CommandBody')({ op: 'move', points: [{ point: 1, to: [0, 0, 0], by: [0, 0, 0] }] }), false, 'to and by');
  assert.equal(validatorFor('#/components/schemas/CommandBody')({ op: 'undo', mesh: MESH }), false, 'mesh is not a field over HTTP');
  assert.ok(validated >= 30, `${validated} responses validated`);
});

test('each operation\'s security: 401 without a token where a role is needed, 403 for a read token where edit is', async () => {
  const roleOf = (operation) => {
    const security = operation.security ?? doc.security;
    if (security.length === 0) return 'nothing';
    const roles = security.filter((s) => s.bearerAuth).map((s) => s.bearerAuth).flat();
    assert.equal(roles.length, 1, JSON.stringify(security));
    return roles[0];
  };
  const counts = { nothing: 0, read: 0, edit: 0 };
  for (const [urlPath, method, operation] of operations()) {
    const role = roleOf(operation);
    ++counts[role];
    const { concrete, headers, body } = requestFor(urlPath, method, operation);
    const name = `${method.toUpperCase()} ${concrete}`;
    const anonymous = await request(tokenServer, method.toUpperCase(), concrete, { headers, body });
    if (role === 'nothing') assert.ok(anonymous.status < 400, `${name} without a token: ${anonymous.status}`);
    else {
      assert.equal(anonymous.status, 401, `${name} without a token`);
      assert.match(anonymous.headers['www-authenticate'], /^Bearer realm="deformd"/);
    }
    const read = await request(tokenServer, method.toUpperCase(), concrete, { headers: { ...headers, Authorization: `Bearer ${tokens.read}` }, body });
    if (role === 'edit') assert.equal(read.status, 403, `${name} with a read token`);
    else assert.ok(read.status !== 401 && read.status !== 403, `${name} with a read token: ${read.status} ${read.text.slice(0, 200)}`);
  }
  assert.ok(counts.nothing >= 3 && counts.read >= 8 && counts.edit >= 4, JSON.stringify(counts));
});

// Last: it deletes the demo mesh.
test('every documented path and method is answered (no 404 not_found, no 405)', async (t) => {
  const ordered = operations().sort(([, a], [, b]) => (a === 'delete') - (b === 'delete'));
  let answered = 0;
  for (const [urlPath, method, operation] of ordered) {
    const { concrete, headers, body } = requestFor(urlPath, method, operation);
    const name = `${method.toUpperCase()} ${concrete}`;
    if (urlPath === '/ws') {
      const upgraded = await upgradeWebSocket(server, `/ws?mesh=${MESH}`, { 'Sec-WebSocket-Protocol': 'deformd' });
      assert.equal(upgraded.status, 101, `${name}: ${upgraded.text ?? ''}`);
      assert.equal(upgraded.headers['sec-websocket-protocol'], 'deformd');
      const plain = await request(server, 'GET', '/ws');
      assert.equal(plain.status, 426);
      assertDocumented('/ws', 'get', 426, json(plain));
      ++answered;
      continue;
    }
    const res = await request(server, method.toUpperCase(), concrete, { headers: { ...headers, 'X-Request-Id': `op-${answered}` }, body });
    assert.notEqual(res.status, 405, `${name}: ${res.text.slice(0, 200)}`);
    if (res.status === 404) assert.notEqual(json(res).error.code, 'not_found', `${name}: ${res.text}`);
    assert.ok(res.status < 500, `${name}: ${res.status} ${res.text.slice(0, 200)}`);
    assert.ok(String(res.status) in operation.responses, `${name}: ${res.status} is a documented status`);
    assert.equal(res.headers['x-request-id'], `op-${answered}`, `${name} echoes X-Request-Id`);
    if (res.headers['content-type'] === 'application/json' && res.text) {
      assertDocumented(urlPath, method, res.status, json(res));
    }
    if (method === 'get') {
      const head = await request(server, 'HEAD', concrete);
      assert.equal(head.status, res.status, `HEAD ${concrete}`);
      assert.equal(head.bytes.length, 0, `HEAD ${concrete} has no body`);
    }
    ++answered;
  }
  assert.equal(answered, operations().length);
  const gone = await request(server, 'GET', `/api/meshes/${MESH}`);
  assert.equal(gone.status, 404, 'the DELETE ran last');
  t.diagnostic(`${answered} operations answered; ${validated} JSON responses validated against the document`);
});
