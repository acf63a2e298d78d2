// The JavaScript protocol client (web_client/src/client.js, http_api.js) used from Node against
// a real `deformd serve`: what other tools importing it get. Needs a global WebSocket
// (Node 20: node --experimental-websocket --test tests/e2e/client.test.js).

import assert from 'node:assert/strict';
import { after, before, describe, test } from 'node:test';
import { DeformdClient, ProtocolError } from '../../web_client/src/client.js';
import { HttpApi } from '../../web_client/src/http_api.js';
import { maxDifference, serverPositions, sphereObj, startServer } from './harness.js';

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
    assert.deepEqual(updates.map((u) => u.command), ['move', 'rotate', 'scale', 'twist']);
    assert.ok(updates.every((u) => u.by === a.session));
    assert.deepEqual(b.mesh.controlPoints[0].position, a.mesh.controlPoints[0].position);
    assert.ok(a.latencyMs() > 0);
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
