// The JavaScript protocol client (web_client/src/client.js, http_api.js) used from Node against
// a real `deformd serve`: what other tools importing it get, without and with access tokens,
// and across a server crash (what it sends again).
// Needs a global WebSocket (Node 20: node --experimental-websocket --test tests/e2e/client.test.js).

import assert from 'node:assert/strict';
import fs from 'node:fs';
import { after, before, describe, test } from 'node:test';
import { DeformdClient, ProtocolError } from '../../web_client/src/client.js';
import { HttpApi } from '../../web_client/src/http_api.js';
import { GLTFLoader } from '../../web_client/node_modules/three/examples/jsm/loaders/GLTFLoader.js';
import {
  freshDataDir, getJson, maxDifference, postCommands, randomToken, serverPositions, sphereObj, startServer, writeTokenFile,
} from './harness.js';

const MESH = 'pillar';

describe('protocol client in Node', { timeout: 60_000 }, () => {
  let server;
  const clients = [];
  const connect = (mesh = MESH) => {
    const client = new DeformdClient({ url: `${server.url.replace('http', 'ws')}/ws`, mesh });
    clients.push(client);
    return client;
  };

  before(async () => {
    assert.equal(typeof WebSocket, 'function', 'a global WebSocket (Node 20: --experimental-websocket)');
    server = await startServer();
  });

  after(async () => {
    for (const client of clients) client.close();
    await server?.stop();
  });

  test('two clients edit one mesh and both end with the server\'s positions', async () => {
    const [a, b] = [connect(), connect()];
    await Promise.all([a.connect(), b.connect()]);
    assert.equal(a.mesh.revision, b.mesh.revision);
    const rest = a.mesh.positions.slice();
    const updates = [];
    b.addEventListener('update', (event) => updates.push(event.detail.message));

    const moved = await a.move([{ id: 0, by: [0, 0, 0.3] }], { gesture: 'g' });
    assert.equal(moved.ok, true);
    assert.deepEqual(moved.points.map((p) => p.id), [0]);
    // rotate and scale replies carry no request id: they are matched by order.
    const [rotated, scaled] = await Promise.all([a.rotate(1, [0, 0, 1], 0.4), a.scale(2, 1.5)]);
    assert.equal(rotated.op, 'rotate');
    assert.equal(scaled.op, 'scale');
    const twisted = await a.twist([0, 0, 0.5], [0, 0, 3.5], Math.PI / 2);
    assert.equal(twisted.revision, moved.revision + 3, 'every accepted command is one revision');

    const served = await serverPositions(server, MESH);
    const deadline = Date.now() + 5000;
    while ((a.mesh.revision !== twisted.revision || b.mesh.revision !== twisted.revision) && Date.now() < deadline) {
      await new Promise((resolve) => setTimeout(resolve, 20));
    }
    assert.equal(a.mesh.revision, twisted.revision);
    assert.equal(b.mesh.revision, twisted.revision);
    assert.equal(maxDifference(a.mesh.positions, served), 0);
    assert.equal(maxDifference(b.mesh.positions, served), 0);
    assert.ok(maxDifference(served, rest) > 0.1, 'the commands changed the mesh');
    // One update per applied batch (rotate and scale, sent together, may share one): they chain
    // from revision to revision, cover the four commands, and each names its batch's last.
    assert.equal(updates.reduce((sum, u) => sum + u.commands, 0), 4);
    updates.forEach((u, i) => {
      assert.equal(u.revision - u.base_revision, u.commands);
      if (i > 0) assert.equal(u.base_revision, updates[i - 1].revision);
    });
    assert.equal(updates[updates.length - 1].revision, twisted.revision);
    const named = updates.map((u) => u.command);
    assert.ok(['move,rotate,scale,twist', 'move,scale,twist'].includes(named.join()), named.join());
    assert.ok(updates.every((u) => u.by === a.session));
    assert.deepEqual(b.mesh.controlPoints[0].position, a.mesh.controlPoints[0].position);
    assert.ok(a.latencyMs() > 0);
  });

  test('the GLB download reads in three.js GLTFLoader with the PLY\'s positions', async () => {
    const response = await fetch(`${server.url}/api/meshes/${MESH}/mesh?format=glb`);
    assert.equal(response.status, 200);
    assert.equal(response.headers.get('content-type'), 'model/gltf-binary');
    const bytes = await response.arrayBuffer();
    const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(bytes, '', resolve, reject));
    const meshes = [];
    gltf.scene.traverse((object) => { if (object.isMesh) meshes.push(object); });
    assert.equal(meshes.length, 1);
    const { geometry } = meshes[0];
    const ply = await serverPositions(server, MESH);
    assert.deepEqual(Array.from(geometry.attributes.position.array), Array.from(ply));
    assert.equal(geometry.attributes.normal.count, geometry.attributes.position.count);
    assert.ok(geometry.index.count > 0 && geometry.index.count % 3 === 0);
  });

  test('rejected requests reject with the protocol\'s codes', async () => {
    const client = connect();
    await client.connect();
    await assert.rejects(client.move([{ id: 1e6, to: [0, 0, 0] }]), (error) =>
      error instanceof ProtocolError && error.code === 'unknown_control_point');
    await assert.rejects(client.redo(), { code: 'nothing_to_redo' });
    await assert.rejects(client.request({ op: 'twirl' }), { code: 'unknown_op' });
    const missing = connect('no-such-mesh');
    await assert.rejects(missing.connect(), { code: 'unknown_mesh' });
    assert.equal(missing.meshState, 'missing');
  });

  test('uploads through the HTTP API and opens the new mesh', async () => {
    const api = new HttpApi(server.url);
    const summary = await api.upload(new Blob([sphereObj(12, 16)]), { format: 'obj', id: 'node-ball', modelOptions: { inner: 16, outer: 16 } });
    assert.equal(summary.id, 'node-ball');
    const client = connect('node-ball');
    const mesh = await client.connect();
    assert.equal(mesh.vertexCount, 2 + 11 * 16);
    assert.equal(mesh.triangles.length, 3 * 2 * 16 * 11);
    await assert.rejects(api.upload(new Blob(['not a mesh']), { format: 'obj' }), { code: 'bad_mesh', status: 422 });
    assert.ok((await api.listMeshes()).some((m) => m.id === 'node-ball'));
  });
});

describe('protocol client across a server crash', { timeout: 60_000 }, () => {
  let dataDir;
  let server;
  let client;

  before(() => { dataDir = freshDataDir(); });

  after(async () => {
    client?.close();
    await server?.stop();
    fs.rmSync(dataDir, { recursive: true, force: true });
  });

  test('an edit the server never answered is sent again once, an acknowledged one never', async () => {
    // Every command waits 1.5 s before it applies: the kill lands while the second one waits.
    server = await startServer({ dataDir, env: { DEFORMD_TEST_COMMAND_DELAY_MS: '1500' } });
    client = new DeformdClient({ url: `${server.url.replace('http', 'ws')}/ws`, mesh: MESH });
    const notices = [];
    client.addEventListener('notice', (event) => notices.push(event.detail.message));
    const mesh = await client.connect();
    const rest = mesh.controlPoints[0].position.slice();
    const first = await client.move([{ id: 0, by: [0, 0, 0.3] }]);
    const second = client.move([{ id: 0, by: [0, 0, 0.2] }]).then(() => 'answered', (error) => error.code);
    await new Promise((resolve) => setTimeout(resolve, 300));
    await server.kill();
    assert.equal(await second, 'disconnected', 'the second move got no answer');
    server = await startServer({ port: server.port, dataDir });
    const deadline = Date.now() + 20_000;
    while (client.mesh.revision !== first.revision + 1 && Date.now() < deadline) await new Promise((resolve) => setTimeout(resolve, 20));
    assert.equal(client.mesh.revision, first.revision + 1, 'back at the acknowledged revision, then the second move applied');
    await new Promise((resolve) => setTimeout(resolve, 300));
    assert.equal((await getJson(server, `/api/meshes/${MESH}`)).revision, first.revision + 1, 'each move applied once');
    const moved = client.mesh.controlPoints[0].position;
    assert.ok(Math.abs(moved[2] - rest[2] - 0.5) < 1e-5, `the point moved by 0.3 + 0.2: ${moved[2] - rest[2]}`);
    assert.equal(maxDifference(client.mesh.positions, await serverPositions(server, MESH)), 0);
    const log = (await (await fetch(`${server.url}/api/meshes/${MESH}/history`)).text()).trim().split('\n').map((line) => JSON.parse(line));
    assert.deepEqual(log.map((record) => [record.revision, record.points[0].by[2]]), [[first.revision, 0.3], [first.revision + 1, 0.2]]);
    assert.ok(notices.some((text) => /sending again 1 edit/.test(text)), notices.join(' | '));
  });
});

describe('protocol client with access tokens', { timeout: 90_000 }, () => {
  const EDIT = randomToken();
  const READ = randomToken();
  let server;
  const clients = [];
  const connect = (token, options = {}) => {
    const client = new DeformdClient({ url: `${server.url.replace('http', 'ws')}/ws`, mesh: MESH, token, ...options });
    clients.push(client);
    return client;
  };
  const revision = async () => (await getJson(server, `/api/meshes/${MESH}`)).revision;

  before(async () => {
    // The token file (lines `edit TOKEN` / `read TOKEN`, a comment); the harness's own HTTP
    // requests use the edit token.
    server = await startServer({ args: ['--token-file', writeTokenFile({ edit: EDIT, read: READ })], token: EDIT });
  });

  after(async () => {
    for (const client of clients) client.close();
    await server?.stop();
  });

  test('the edit token: hello says edit, commands change the mesh', async () => {
    const client = connect(EDIT);
    const mesh = await client.connect();
    assert.equal(client.role, 'edit');
    const rest = mesh.positions.slice();
    const before = await revision();
    const reply = await client.move([{ id: 0, by: [0, 0, 0.3] }]);
    assert.equal(reply.revision, before + 1);
    assert.equal(await revision(), before + 1, 'the server applied it');
    assert.ok(maxDifference(await serverPositions(server, MESH), rest) > 0.01, 'the server\'s mesh changed');
    const api = new HttpApi(server.url, { token: EDIT });
    assert.deepEqual(await api.access(), { role: 'edit', auth: 'token' });
    const summary = await api.upload(new Blob([sphereObj(8, 10)]), { format: 'obj', id: 'token-ball', modelOptions: { inner: 8, outer: 8 } });
    assert.equal(summary.id, 'token-ball', 'an upload (application/octet-stream, ?format=obj) with the edit token');
    const undone = await api.commands(MESH, { op: 'undo' });
    assert.equal(undone.revision, before + 2);
  });

  test('the read token: it watches, its commands are forbidden', async () => {
    const client = connect(READ);
    await client.connect();
    assert.equal(client.role, 'read');
    const before = await revision();
    const served = await serverPositions(server, MESH);
    assert.equal(maxDifference(client.mesh.positions, served), 0, 'it got the mesh');
    await assert.rejects(client.move([{ id: 0, by: [0, 0, 0.3] }]), (error) => error instanceof ProtocolError && error.code === 'forbidden');
    await assert.rejects(client.undo(), { code: 'forbidden' });
    assert.equal(await revision(), before, 'nothing applied');
    assert.equal(maxDifference(await serverPositions(server, MESH), served), 0);

    // An edit by the edit token reaches the read client.
    const reply = await postCommands(server, MESH, { op: 'move', points: [{ id: 1, by: [0.2, 0, 0] }] });
    const deadline = Date.now() + 5000;
    while (client.mesh.revision !== reply.revision && Date.now() < deadline) await new Promise((resolve) => setTimeout(resolve, 20));
    assert.equal(client.mesh.revision, reply.revision);
    assert.equal(maxDifference(client.mesh.positions, await serverPositions(server, MESH)), 0);

    const api = new HttpApi(server.url, { token: READ });
    assert.deepEqual(await api.access(), { role: 'read', auth: 'token' });
    assert.ok((await api.listMeshes()).some((m) => m.id === MESH), 'it lists');
    const file = await api.download(MESH, 'obj');
    assert.ok((await file.text()).includes('\nv '), 'it downloads');
    await assert.rejects(api.commands(MESH, { op: 'undo' }), { code: 'forbidden', status: 403 });
    await assert.rejects(api.upload(new Blob([sphereObj(6, 8)]), { format: 'obj', id: 'read-ball' }), { code: 'forbidden', status: 403 });
    await assert.rejects(api.deleteMesh(MESH), { code: 'forbidden', status: 403 });
    assert.equal(await revision(), reply.revision, 'still nothing applied by the read token');
    assert.ok(!(await api.listMeshes()).some((m) => m.id === 'read-ball'), 'nor uploaded');
  });

  test('no token or a wrong one: the WebSocket does not connect, HTTP answers 401', async () => {
    for (const token of [null, randomToken()]) {
      const client = connect(token, { reconnect: false });
      const statuses = [];
      const failures = [];
      client.addEventListener('status', (event) => statuses.push(event.detail.status));
      client.addEventListener('connectfailed', (event) => failures.push(event.detail));
      await assert.rejects(client.connect(), { code: 'disconnected' });
      assert.ok(!statuses.includes('open'), `never open: ${statuses}`);
      assert.equal(client.status, 'closed');
      assert.equal(failures.length, 1, 'connectfailed once');
      assert.equal(failures[0].everConnected, false);
      const api = new HttpApi(server.url, { token });
      await assert.rejects(api.access(), { code: 'unauthorized', status: 401 });
      await assert.rejects(api.listMeshes(), { code: 'unauthorized', status: 401 });
    }
    const response = await fetch(`${server.url}/api/meshes`);
    assert.equal(response.status, 401);
    assert.match(response.headers.get('www-authenticate') ?? '', /^Bearer/);
    assert.equal((await response.json()).error.code, 'unauthorized');
    assert.equal((await fetch(`${server.url}/healthz`)).status, 200, '/healthz needs no token');
    assert.equal((await fetch(`${server.url}/`)).status, 200, 'nor the editor\'s files');
    // A token in the URL is not taken.
    const query = await fetch(`${server.url}/api/meshes?token=${EDIT}`);
    assert.ok(query.status === 401 || query.status === 400, `?token= is refused: ${query.status}`);
  });
});

describe('deformd serve prints the editor\'s URL', { timeout: 60_000 }, () => {
  test('with the edit token, else the read token, else none', async () => {
    const [edit, read] = [randomToken(), randomToken()];
    for (const [tokens, expected] of [[{ edit, read }, edit], [{ read }, read], [{}, null]]) {
      const server = await startServer({ tokens });
      try {
        assert.ok(server.log().includes(`listening on ${server.url}/`), server.log());
        assert.equal(server.editorUrl, expected ? `${server.url}/#token=${expected}` : `${server.url}/`, server.log());
      } finally {
        await server.stop();
      }
    }
  });
});
