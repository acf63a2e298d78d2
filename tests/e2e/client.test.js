// The JavaScript protocol client (web_client/src/client.js, http_api.js) used from Node against
// a real `deformd serve`: what other tools importing it get, without and with access tokens,
// and across a server crash (what it sends again). The client speaks protocol version 2; the
// commands a watcher's updates carry replay to the edited mesh bit for bit; connections that
// speak version 1 (no hello, or hello version 1) still get version 1's shapes.
// Needs a global WebSocket (Node 20: node --experimental-websocket --test tests/e2e/client.test.js).

import assert from 'node:assert/strict';
import fs from 'node:fs';
import { DeformdClient, ProtocolError } from '../../web_client/src/client.js';
import { HttpApi } from '../../web_client/src/http_api.js';
import { GLTFLoader } from '../../web_client/node_modules/three/examples/jsm/loaders/GLTFLoader.js';
import {
  after, before, describe, freshDataDir, getJson, maxDifference, postCommands, randomToken, serverPositions, sphereObj,
  startServer, test, waitForMeshReady, writeTokenFile,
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

    assert.equal(a.protocolVersion, 2, 'hello version 2');
    const moved = await a.move([{ point: 0, by: [0, 0, 0.3] }], { gesture: 'g' });
    assert.equal(moved.ok, true);
    assert.equal(moved.type, 'reply');
    assert.deepEqual(moved.points.map((p) => p.point), [0]);
    // Version 2: rotate and scale name their point `point` and get a request id like every op.
    const [rotated, scaled] = await Promise.all([a.rotate(1, [0, 0, 1], 0.4), a.scale(2, 1.5)]);
    assert.equal(rotated.op, 'rotate');
    assert.equal(scaled.op, 'scale');
    assert.ok(Number.isSafeInteger(rotated.id) && scaled.id === rotated.id + 1, `request ids ${rotated.id} ${scaled.id}`);
    assert.deepEqual([rotated.points[0].point, scaled.points[0].point], [1, 2]);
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
    // from revision to revision and carry the four commands, in order.
    assert.equal(updates.reduce((sum, u) => sum + u.commands.length, 0), 4);
    updates.forEach((u, i) => {
      assert.equal(u.type, 'update');
      assert.equal(u.op, undefined, 'a version 2 push has no op');
      assert.equal(u.revision - u.base_revision, u.commands.length);
      if (i > 0) assert.equal(u.base_revision, updates[i - 1].revision);
    });
    assert.equal(updates[updates.length - 1].revision, twisted.revision);
    assert.equal(updates.flatMap((u) => u.commands.map((c) => c.op)).join(), 'move,rotate,scale,twist');
    assert.deepEqual(updates[0].commands[0], { op: 'move', points: [{ point: 0, by: [0, 0, 0.3] }], gesture: 'g' });
    assert.ok(updates.every((u) => u.by === a.session));
    assert.deepEqual(b.mesh.controlPoints[0].position, a.mesh.controlPoints[0].position);
    assert.ok(a.latencyMs() > 0);
  });

  test('COMPACT frames: a twist scrub shows within half a step, then settles on the server\'s positions', async () => {
    // Every gesture step of the pillar goes out COMPACT (--compact-from-vertices 1): the server's
    // meshoptimizer encoder, this client's decoder.
    const own = await startServer({ args: ['--ephemeral', '--compact-from-vertices', '1'] });
    const url = `${own.url.replace('http', 'ws')}/ws`;
    const compact = new DeformdClient({ url, mesh: MESH });
    const exact = new DeformdClient({ url, mesh: MESH, compact: false });
    try {
      await Promise.all([compact.connect(), exact.connect()]);
      const kinds = [];
      compact.addEventListener('positions', () => kinds.push(compact.mesh.exact ? 'compact' : 'exact'));
      let reply;
      for (const angle of [0.2, 0.4, 0.6, 0.8]) {
        reply = await compact.twist([0, 0, 0.5], [0, 0, 3.5], angle, { gesture: 'scrub' });
      }
      const waitFor = async (condition) => {
        const deadline = Date.now() + 5000;
        while (!condition() && Date.now() < deadline) await new Promise((resolve) => setTimeout(resolve, 10));
        assert.ok(condition());
      };
      await waitFor(() => compact.mesh.revision === reply.revision && exact.mesh.revision === reply.revision);
      assert.ok(compact.mesh.exact, 'the last step is shown approximately');
      assert.ok(exact.mesh.exact == null, 'a client that did not ask gets exact frames');
      const error = maxDifference(compact.mesh.positions, exact.mesh.positions);
      assert.ok(error > 0 && error < 1e-3, `COMPACT within half a step of the positions (${error})`);
      // The gesture settles: exact, bit for bit.
      await waitFor(() => !compact.mesh.exact);
      assert.deepEqual(kinds, ['exact', 'compact', 'compact', 'compact', 'exact']);
      const served = await serverPositions(own, MESH);
      assert.equal(maxDifference(compact.mesh.positions, served), 0);
      assert.equal(maxDifference(exact.mesh.positions, served), 0);
    } finally {
      compact.close();
      exact.close();
      await own.stop();
    }
  });

  test('the GLB download reads in three.js GLTFLoader with the PLY\'s positions', async () => {
    await waitForMeshReady(server, MESH);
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
    await assert.rejects(client.move([{ point: 1e6, to: [0, 0, 0] }]), (error) =>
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

  test('a watcher\'s update commands are a log: replayed on the same mesh they give its positions bit for bit', async (t) => {
    // Two meshes made alike from one file: one is edited over the WebSocket while a watcher
    // records the commands of every update; the other gets those commands over HTTP.
    const api = new HttpApi(server.url);
    const obj = sphereObj(16, 24);
    const modelOptions = { inner: 24, outer: 24 };
    for (const id of ['log-edited', 'log-replayed']) await api.upload(new Blob([obj]), { format: 'obj', id, modelOptions });
    const [editor, watcher] = [connect('log-edited'), connect('log-edited')];
    await Promise.all([editor.connect(), watcher.connect()]);
    const recorded = [];
    const chain = [];
    const byState = [];
    watcher.addEventListener('update', ({ detail }) => {
      chain.push([detail.baseRevision, detail.revision, detail.commands.length, detail.by]);
      recorded.push(...detail.commands);
    });
    watcher.addEventListener('points', ({ detail }) => { if (detail.by === 'state') byState.push(detail.revision); });
    const start = watcher.mesh.revision;
    const p0 = editor.mesh.controlPoints[0].position;

    // A drag: absolute moves of one gesture, sent without waiting (the server may coalesce them).
    await Promise.all([1, 2, 3, 4, 5].map((k) =>
      editor.move([{ point: 0, to: [p0[0], p0[1] + 0.04 * k, p0[2] + 0.03 * k] }], { gesture: 'rec-drag' })));
    await editor.move([{ point: 1, by: [0.1, 0, 0] }, { point: 2, by: [0, 0.1, -0.05] }]);
    await editor.rotate(3, [0, 1, 0], 0.6);
    await editor.scale(4, [1.3, 1, 0.8]);
    // A twist gesture, its angle scrubbed: within the gesture each twist restarts from the same positions.
    await Promise.all([0.2, 0.5, 0.9].map((angle) =>
      editor.twist([0, -0.9, 0], [0, 0.9, 0], angle, { gesture: 'rec-twist', region: { mode: 'paper', distance: 0.6 } })));
    await editor.scale(5, 1.2);
    const last = await editor.undo(); // takes back the scale of point 5
    const deadline = Date.now() + 10_000;
    while (watcher.mesh.revision !== last.revision && Date.now() < deadline) await new Promise((resolve) => setTimeout(resolve, 20));
    assert.equal(watcher.mesh.revision, last.revision, 'the watcher saw every edit');

    assert.deepEqual(byState, [], 'no STATE stood in for updates');
    chain.forEach(([base, revision, count, by], i) => {
      assert.equal(revision - base, count, `update ${i}: one command per revision`);
      assert.equal(base, i === 0 ? start : chain[i - 1][1], `update ${i} follows the previous one`);
      assert.equal(by, editor.session);
    });
    assert.equal(recorded.length, last.revision - start, 'a command for every revision');
    t.diagnostic(`13 commands sent, ${recorded.length} applied (the rest coalesced), in ${chain.length} updates`);
    const ops = recorded.map((command) => command.op);
    assert.deepEqual([...new Set(ops)], ['move', 'rotate', 'scale', 'twist', 'undo'], ops.join());
    assert.ok(recorded.every((command) => command.id === undefined && command.mesh === undefined), 'no request id, no mesh');
    assert.deepEqual(recorded.find((c) => c.op === 'rotate'), { op: 'rotate', point: 3, axis: [0, 1, 0], angle: 0.6 });

    // They are the command log's records, without the log's revision, author and checksum.
    const history = (await (await fetch(`${server.url}/api/meshes/log-edited/history`)).text()).trim().split('\n')
      .map((line) => JSON.parse(line));
    assert.deepEqual(history.map((record) => record.revision), recorded.map((_, k) => start + k + 1));
    assert.deepEqual(history.map(({ revision, crc32c, by, ...command }) => command), recorded);
    assert.ok(history.every((record) => record.by === editor.session), `each record names the session that sent it (${editor.session}): ${history.map((r) => r.by)}`);

    // Replayed one by one on the twin mesh (as applied: no coalescing on the way), bit for bit.
    let replayed;
    for (const command of recorded) {
      replayed = await api.commands('log-replayed', command);
      assert.equal(replayed.ok, true, JSON.stringify(replayed));
    }
    assert.equal(replayed.revision, last.revision);
    const [edited, again] = await Promise.all([serverPositions(server, 'log-edited'), serverPositions(server, 'log-replayed')]);
    assert.ok(Buffer.from(edited.buffer).equals(Buffer.from(again.buffer)), `replayed positions differ by up to ${maxDifference(edited, again)}`);
    assert.equal(maxDifference(watcher.mesh.positions, edited), 0, 'the watcher holds them too');
    const rest = sphereObj(16, 24).split('\n').filter((line) => line.startsWith('v ')).flatMap((line) => line.slice(2).split(' ').map(Number));
    assert.ok(maxDifference(Float32Array.from(rest), edited) > 0.05, 'the edits changed the mesh');
  });

  test('version 2 on the wire: a "type" on every message, `point` for control points', async () => {
    await waitForMeshReady(server, MESH); // else open answers mesh_state (precomputing) first
    const ws = await rawSocket(server);
    try {
      ws.send({ op: 'hello', version: 2, id: 'h' });
      const hello = await ws.nextText();
      assert.equal(hello.type, 'reply');
      assert.deepEqual([hello.op, hello.version, hello.id], ['hello', 2, 'h']);
      ws.send({ op: 'open', mesh: MESH, id: 'o' });
      assert.deepEqual(pick(await ws.nextText(), ['type', 'op', 'ok', 'id']), { type: 'reply', op: 'open', ok: true, id: 'o' });
      const metadata = await ws.nextText();
      assert.equal(metadata.type, 'metadata');
      assert.equal(metadata.op, undefined);
      assert.equal(metadata.control_points[3].point, 3);
      assert.equal(metadata.control_points[3].id, undefined);
      ws.send({ op: 'rotate', point: 3, axis: [0, 0, 1], angle: 0.05, id: 'r1' });
      const rotated = await ws.nextText();
      assert.deepEqual(pick(rotated, ['type', 'op', 'ok', 'id']), { type: 'reply', op: 'rotate', ok: true, id: 'r1' });
      assert.deepEqual(rotated.points.map((p) => [p.point, p.id]), [[3, undefined]]);
      ws.send({ op: 'move', points: [{ id: 2, by: [0, 0, 0.01] }], id: 5 });
      const refused = await ws.nextText();
      assert.deepEqual(pick(refused, ['type', 'id']), { type: 'error', id: 5 });
      assert.equal(refused.error.code, 'bad_argument', 'a move point named `id` is refused in version 2');
      ws.send({ op: 'scale', id: 2, factor: 1.1 });
      const noPoint = await ws.nextText();
      assert.equal(noPoint.type, 'error');
      assert.equal(noPoint.error.code, 'bad_argument');
      assert.match(noPoint.error.message, /point/);
      // Another client's edit over HTTP (the v1 form is still read there) arrives as an update.
      const http = await postCommands(server, MESH, { op: 'scale', id: 4, factor: 1.05 });
      assert.equal(http.type, 'reply');
      assert.deepEqual(http.points.map((p) => [p.point, p.id]), [[4, 4]], 'HTTP poses carry `point` and `id`');
      const update = await ws.nextText((m) => m.type === 'update');
      assert.equal(update.op, undefined);
      assert.equal(update.revision, http.revision);
      // As the command log writes it: a scalar factor as the same factor on each axis.
      assert.deepEqual(update.commands, [{ op: 'scale', point: 4, factor: [1.05, 1.05, 1.05] }]);
      assert.deepEqual(update.points.map((p) => [p.point, p.id]), [[4, undefined]]);
    } finally {
      ws.close();
    }
  });

  test('version 1 still works: no hello, or hello version 1, gets version 1\'s shapes', async () => {
    await waitForMeshReady(server, MESH); // else open answers mesh_state (precomputing) first
    for (const hello of [null, 1]) {
      const ws = await rawSocket(server);
      try {
        if (hello !== null) {
          ws.send({ op: 'hello', version: hello, id: 'h' });
          const reply = await ws.nextText();
          assert.equal(reply.type, undefined, 'version 1 has no "type"');
          assert.deepEqual([reply.op, reply.version, reply.id], ['hello', 1, 'h']);
        }
        ws.send({ op: 'open', mesh: MESH, id: 'o' });
        const opened = await ws.nextText();
        assert.deepEqual(pick(opened, ['type', 'op', 'ok', 'id']), { op: 'open', ok: true, id: 'o' });
        const metadata = await ws.nextText();
        assert.equal(metadata.op, 'metadata');
        assert.equal(metadata.type, undefined);
        assert.equal(metadata.control_points[1].id, 1);
        assert.equal(metadata.control_points[1].point, undefined);
        // rotate's `id` names its control point: the reply has no request id.
        ws.send({ op: 'rotate', id: 1, axis: [0, 0, 1], angle: 0.05 });
        const rotated = await ws.nextText();
        assert.deepEqual(pick(rotated, ['type', 'op', 'ok', 'id']), { op: 'rotate', ok: true });
        assert.deepEqual(rotated.points.map((p) => [p.id, p.point]), [[1, undefined]]);
        ws.send({ op: 'move', points: [{ id: 2, by: [0, 0, 0.01] }], id: 7 });
        const moved = await ws.nextText();
        assert.deepEqual(pick(moved, ['type', 'op', 'ok', 'id']), { op: 'move', ok: true, id: 7 });
        assert.deepEqual(moved.points.map((p) => [p.id, p.point]), [[2, undefined]]);
        ws.send({ op: 'undo', id: 8 });
        assert.deepEqual(pick(await ws.nextText(), ['op', 'ok', 'id']), { op: 'undo', ok: true, id: 8 });
        ws.send({ op: 'twirl', id: 9 });
        const error = await ws.nextText();
        assert.deepEqual([error.type, error.id, error.error.code], [undefined, 9, 'unknown_op']);
        // Another client's edit: an update with `op`, a count of commands and the last one's op.
        const http = await postCommands(server, MESH, [{ op: 'move', points: [{ point: 5, by: [0, 0.01, 0] }] }, { op: 'scale', point: 6, factor: 1.05 }]);
        const update = await ws.nextText((m) => m.op === 'update');
        assert.equal(update.type, undefined);
        assert.equal(update.revision, http[1].revision);
        assert.equal(update.revision - update.base_revision, update.commands);
        assert.equal(update.command, 'scale');
        assert.ok(update.points.some((p) => p.id === 6) && update.points.every((p) => p.point === undefined));
      } finally {
        ws.close();
      }
    }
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
    const first = await client.move([{ point: 0, by: [0, 0, 0.3] }]);
    const second = client.move([{ point: 0, by: [0, 0, 0.2] }]).then(() => 'answered', (error) => error.code);
    await new Promise((resolve) => setTimeout(resolve, 300));
    await server.kill();
    assert.equal(await second, 'disconnected', 'the second move got no answer');
    server = await startServer({ port: server.port, dataDir });
    const deadline = Date.now() + 20_000;
    while (client.mesh.revision !== first.revision + 1 && Date.now() < deadline) await new Promise((resolve) => setTimeout(resolve, 20));
    assert.equal(client.mesh.revision, first.revision + 1, 'back at the acknowledged revision, then the second move applied');
    // Nothing left unanswered, so nothing more to send again: the server's revision is final.
    for (let i = 0; i < 500 && client.pendingCount > 0; ++i) await new Promise((resolve) => setTimeout(resolve, 20));
    assert.equal(client.pendingCount, 0, 'every command answered');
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
    const reply = await client.move([{ point: 0, by: [0, 0, 0.3] }]);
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
    await assert.rejects(client.move([{ point: 0, by: [0, 0, 0.3] }]), (error) => error instanceof ProtocolError && error.code === 'forbidden');
    await assert.rejects(client.undo(), { code: 'forbidden' });
    assert.equal(await revision(), before, 'nothing applied');
    assert.equal(maxDifference(await serverPositions(server, MESH), served), 0);

    // An edit by the edit token reaches the read client.
    const reply = await postCommands(server, MESH, { op: 'move', points: [{ point: 1, by: [0.2, 0, 0] }] });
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

/** `object` with only `keys` (those it has). */
function pick(object, keys) {
  return Object.fromEntries(keys.filter((key) => object[key] !== undefined).map((key) => [key, object[key]]));
}

/**
 * A bare WebSocket to the server's /ws (no client, no hello unless the test sends one): send()
 * takes an object, nextText(predicate) resolves with the next text message (parsed) that
 * matches, binary frames are skipped. Every wait is bounded.
 */
function rawSocket(server) {
  const socket = new WebSocket(`${server.url.replace('http', 'ws')}/ws`);
  socket.binaryType = 'arraybuffer';
  const texts = [];
  let wake = null;
  socket.onmessage = (event) => {
    if (typeof event.data !== 'string') return;
    texts.push(JSON.parse(event.data));
    wake?.();
  };
  return new Promise((resolve, reject) => {
    socket.onerror = () => reject(new Error('the WebSocket did not open'));
    socket.onopen = () => resolve({
      send: (message) => socket.send(JSON.stringify(message)),
      async nextText(predicate = () => true, timeoutMs = 10_000) {
        const deadline = Date.now() + timeoutMs;
        for (;;) {
          while (texts.length) {
            const message = texts.shift();
            if (predicate(message)) return message;
          }
          const left = deadline - Date.now();
          if (left <= 0) throw new Error('no such text message within the time');
          await new Promise((done) => { wake = done; setTimeout(done, Math.min(left, 100)); });
          wake = null;
        }
      },
      close: () => socket.close(),
    });
  });
}
