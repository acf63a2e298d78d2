// Unit tests of what the client sends again after a reconnect (src/edit_journal.js), on its own
// and inside DeformdClient against a scripted in-memory server: acknowledged edits are never
// sent again; unanswered ones are, only when the server reopens the mesh at the revision the
// client last knew. Run: node --test web_client/test/

import assert from 'node:assert/strict';
import { test } from 'node:test';
import { DeformdClient } from '../src/client.js';
import { EditJournal, withoutRequestId } from '../src/edit_journal.js';

// ---- the journal alone ----------------------------------------------------------------------

test('the first open sends nothing again', () => {
  const journal = new EditJournal();
  const plan = journal.reopened(7);
  assert.equal(plan.outcome, 'first');
  assert.deepEqual(plan.resend, []);
  assert.equal(journal.revision, 7);
});

test('unanswered edits are sent again, in order and without request ids, when the server is where the client left it', () => {
  const journal = new EditJournal();
  journal.reopened(3);
  journal.saw(4); // a reply
  journal.saw(5); // another editor's update
  journal.dropped([
    { op: 'move', id: 9, points: [{ point: 1, to: [0, 1, 2] }], gesture: 'drag-1' },
    { op: 'rotate', point: 4, axis: [0, 1, 0], angle: 0.5, id: 'r1' },
    { op: 'undo', id: 10 },
  ]);
  const plan = journal.reopened(5);
  assert.equal(plan.outcome, 'same');
  assert.deepEqual(plan.resend, [
    { op: 'move', points: [{ point: 1, to: [0, 1, 2] }], gesture: 'drag-1' },
    { op: 'rotate', point: 4, axis: [0, 1, 0], angle: 0.5 }, // version 2: its id is a request id too
    { op: 'undo' },
  ]);
  assert.deepEqual(plan.dropped, []);
  assert.deepEqual(journal.unacknowledged, [], 'handed over once');
  assert.equal(journal.reopened(5).resend.length, 0);
});

test('a server ahead of the client or behind it gets nothing sent again', () => {
  const ahead = new EditJournal();
  ahead.reopened(2);
  ahead.dropped([{ op: 'move', id: 1, points: [{ point: 0, by: [0, 0, 1] }] }]);
  const planAhead = ahead.reopened(3); // it stored the edit before the connection dropped, or someone else edited
  assert.equal(planAhead.outcome, 'ahead');
  assert.deepEqual(planAhead.resend, []);
  assert.equal(planAhead.dropped.length, 1);
  assert.equal(ahead.revision, 3);

  const behind = new EditJournal();
  behind.reopened(0);
  behind.saw(6);
  behind.dropped([{ op: 'undo', id: 2 }]);
  const planBehind = behind.reopened(0);
  assert.equal(planBehind.outcome, 'behind');
  assert.equal(planBehind.knownRevision, 6);
  assert.deepEqual(planBehind.resend, []);
  assert.equal(behind.revision, 0, 'the server\'s revision is taken');
});

test('the known revision only grows, and ignores what is not a revision', () => {
  const journal = new EditJournal();
  journal.saw(4);
  journal.saw(2);
  journal.saw(undefined);
  journal.saw(-0.5);
  assert.equal(journal.revision, 4);
  assert.deepEqual(withoutRequestId({ op: 'scale', point: 3, factor: 2, id: 7 }), { op: 'scale', point: 3, factor: 2 });
  assert.deepEqual(withoutRequestId({ op: 'redo', id: 'r1' }), { op: 'redo' });
});

// ---- inside DeformdClient, against a scripted server ------------------------------------------

const MESH = 'tri';
const VERTICES = 3;

/** A POSITIONS (type 2) or TRIANGLES (type 1) frame as PROTOCOL.md section 2 lays it out. */
function frame(type, revision, values) {
  const padded = (MESH.length + 3) & ~3;
  const header = 12 + padded + 24;
  const buffer = new ArrayBuffer(header + 4 * values.length);
  const dv = new DataView(buffer);
  dv.setUint32(0, 0x444d4644, true);
  dv.setUint8(4, 1);
  dv.setUint8(5, type);
  dv.setUint32(8, MESH.length, true);
  for (let i = 0; i < MESH.length; ++i) dv.setUint8(12 + i, MESH.charCodeAt(i));
  dv.setBigUint64(12 + padded, BigInt(revision), true);
  dv.setBigUint64(20 + padded, BigInt(revision), true);
  dv.setUint32(28 + padded, VERTICES, true);
  dv.setUint32(32 + padded, type === 1 ? values.length / 3 : VERTICES, true);
  values.forEach((v, k) => (type === 1 ? dv.setUint32 : dv.setFloat32).call(dv, header + 4 * k, v, true));
  return buffer;
}

/**
 * One mesh's server, in memory, speaking protocol version 2 (every text message has a "type";
 * control points are `point`): answers hello and open (METADATA, TRIANGLES, POSITIONS) and
 * applies edits (revision + 1, vertex 0's x + 1, control point 0 moved to x = revision),
 * unless `hold` keeps them unanswered. `restart(revision)` drops every connection; the next
 * ones see the mesh at `revision`. `push(message)` sends a text message to every connection.
 */
class ScriptedServer {
  constructor() {
    this.revision = 0;
    this.hold = false;
    this.received = []; // every edit command, as sent
    this.requests = []; // every request, as sent
    this.sockets = [];
    const server = this;
    this.WebSocket = class {
      constructor(url) {
        this.url = url;
        this.readyState = 0;
        server.sockets.push(this);
        setTimeout(() => { this.readyState = 1; this.onopen?.(); });
      }
      send(text) { server.onRequest_(this, JSON.parse(text)); }
      close() { this.readyState = 3; }
    };
  }

  restart(revision) {
    this.revision = revision;
    for (const socket of this.sockets.splice(0)) {
      socket.readyState = 3;
      socket.onclose?.({ code: 1006 });
    }
  }

  push(message) {
    for (const socket of this.sockets) socket.onmessage?.({ data: JSON.stringify(message) });
  }

  onRequest_(socket, request) {
    this.requests.push(request);
    const reply = (message) => socket.onmessage?.({ data: JSON.stringify({ type: 'reply', op: request.op, ...message, id: request.id }) });
    const positions = () => socket.onmessage?.({ data: frame(2, this.revision, [this.revision, 0, 0, 0, 1, 0, 1, 0, 0]) });
    if (request.op === 'hello') return reply({ version: request.version, session: 's1', role: 'edit', limits: {} });
    if (request.op === 'open') {
      reply({ ok: true, mesh: MESH, state: 'ready' });
      socket.onmessage?.({ data: JSON.stringify({ type: 'metadata', mesh: MESH, revision: this.revision, vertices: VERTICES,
        faces: 1, bbox: { min: [0, 0, 0], max: [1, 1, 0] }, control_point_counts: { inner: 0, outer: 0, master: 1 },
        control_points: [{ point: 0, kind: 'master', rest_position: [0, 0, 0], position: [this.revision, 0, 0], frame: [1, 0, 0, 0, 1, 0, 0, 0, 1], radius: 1 }] }) });
      socket.onmessage?.({ data: frame(1, this.revision, [0, 1, 2]) });
      return positions();
    }
    this.received.push(request);
    if (this.hold) return undefined;
    if (request.op === 'twirl') return socket.onmessage?.({ data: JSON.stringify({ type: 'error', id: request.id, error: { code: 'unknown_op', message: 'twirl' } }) });
    this.revision += 1;
    reply({ ok: true, mesh: MESH, revision: this.revision, changed: VERTICES,
      points: [{ point: 0, position: [this.revision, 0, 0], frame: [1, 0, 0, 0, 1, 0, 0, 0, 1] }] });
    return positions();
  }
}

function connectedClient(server) {
  const client = new DeformdClient({ url: 'ws://test/ws', mesh: MESH, WebSocket: server.WebSocket, minRetryMs: 1, maxRetryMs: 2 });
  client.notices = [];
  client.addEventListener('notice', (event) => client.notices.push(event.detail));
  return client;
}

async function until(condition, what) {
  for (let i = 0; i < 500 && !condition(); ++i) await new Promise((resolve) => setTimeout(resolve, 2));
  assert.ok(condition(), what);
}

test('after a restart at the same revision: acknowledged edits stay, the unanswered one is sent once more', async () => {
  const server = new ScriptedServer();
  const client = connectedClient(server);
  await client.connect();
  await client.move([{ point: 0, by: [1, 0, 0] }]);
  await client.undo();
  server.hold = true; // stored by nobody: the server dies before it answers
  const lost = client.redo();
  await until(() => server.received.length === 3, 'the redo reached the server');
  server.hold = false;
  server.restart(2);
  await assert.rejects(lost, { code: 'disconnected' });
  await until(() => client.mesh.revision === 3, 'the redo applied after the reconnect');
  assert.deepEqual(server.received.map((c) => c.op), ['move', 'undo', 'redo', 'redo'], 'only the redo went again');
  assert.equal(client.mesh.positions[0], 3, 'positions are the server\'s');
  assert.ok(client.notices.some((n) => /sending again 1 edit/.test(n.message)));
  client.close();
});

test('after a restart with every edit acknowledged, nothing is sent again', async () => {
  const server = new ScriptedServer();
  const client = connectedClient(server);
  await client.connect();
  for (let k = 0; k < 3; ++k) await client.move([{ point: 0, to: [k, 0, 0] }], { gesture: 'drag-1' });
  server.restart(3);
  await until(() => client.status === 'open' && server.sockets.length === 1 && client.mesh.revision === 3 && client.pendingCount === 0, 'reconnected');
  await new Promise((resolve) => setTimeout(resolve, 20));
  assert.equal(server.received.length, 3, 'no edit went twice');
  assert.deepEqual(client.notices, []);
  client.close();
});

test('a server that came back ahead or behind gets nothing sent again, and the page is told', async () => {
  for (const [revision, pattern] of [[2, /may have been applied/], [0, /behind revision 1/]]) {
    const server = new ScriptedServer();
    const client = connectedClient(server);
    await client.connect();
    await client.move([{ point: 0, by: [1, 0, 0] }]);
    server.hold = true;
    client.move([{ point: 0, by: [1, 0, 0] }]).catch(() => {});
    await until(() => server.received.length === 2, 'the second move reached the server');
    server.hold = false;
    server.restart(revision); // 2: it had stored the second move; 0: it lost the first
    await until(() => client.notices.length > 0, 'a notice');
    assert.match(client.notices[0].message, pattern);
    assert.equal(client.mesh.revision, revision, 'the server\'s revision is taken');
    assert.equal(server.received.length, 2, 'the unanswered move was not sent again');
    client.close();
  }
});

test('edits wait while the mesh opens again, so the unanswered ones go first', async () => {
  const server = new ScriptedServer();
  const client = connectedClient(server);
  await client.connect();
  server.hold = true;
  client.twist([0, 0, 0], [0, 0, 1], 0.5, { gesture: 'twist-1' }).catch(() => {});
  await until(() => server.received.length === 1, 'the twist reached the server');
  server.hold = false;
  server.restart(0);
  let early = null;
  client.addEventListener('status', (event) => {
    if (event.detail.status === 'open') early = client.undo().then(() => 'sent', (error) => error.code);
  });
  await until(() => client.mesh.revision === 1, 'the twist applied again');
  assert.equal(await early, 'disconnected', 'an edit before the mesh is open again is refused');
  assert.deepEqual(server.received.map((c) => c.op), ['twist', 'twist']);
  assert.deepEqual(withoutRequestId(server.received[1]), { op: 'twist', from: [0, 0, 0], to: [0, 0, 1], angle: 0.5, gesture: 'twist-1' });
  client.close();
});

// ---- protocol version 2 on the wire ---------------------------------------------------------

test('the client says hello version 2 and names control points `point`; every request has an id', async () => {
  const server = new ScriptedServer();
  const client = connectedClient(server);
  await client.connect();
  assert.equal(client.protocolVersion, 2);
  // COMPACT frames are asked for by default where they can be decoded (Node has WebAssembly).
  assert.deepEqual(server.requests[0], { op: 'hello', version: 2, compact: true, id: server.requests[0].id });
  const moved = await client.move([{ point: 0, to: [1, 2, 3] }, { id: 0, by: [0, 0, 1] }], { gesture: 'drag-1' });
  const [rotated, scaled] = await Promise.all([client.rotate(0, [0, 1, 0], 0.5), client.scale(0, [1, 2, 1])]);
  await client.twist([0, 0, 0], [0, 0, 1], 0.25, { gesture: 'twist-1' });
  await client.undo();
  const sent = server.received.map(({ id, ...command }) => command);
  assert.deepEqual(sent, [
    { op: 'move', points: [{ point: 0, to: [1, 2, 3] }, { point: 0, by: [0, 0, 1] }], gesture: 'drag-1' }, // `id` goes out as `point`
    { op: 'rotate', point: 0, axis: [0, 1, 0], angle: 0.5 },
    { op: 'scale', point: 0, factor: [1, 2, 1] },
    { op: 'twist', from: [0, 0, 0], to: [0, 0, 1], angle: 0.25, gesture: 'twist-1' },
    { op: 'undo' },
  ]);
  const ids = server.requests.map((request) => request.id);
  assert.ok(ids.every((id) => id !== undefined), 'rotate and scale get a request id like every other op');
  assert.equal(new Set(ids).size, ids.length, 'request ids are unique');
  assert.deepEqual([moved.id, rotated.id, scaled.id], [server.received[0].id, server.received[1].id, server.received[2].id]);
  assert.equal(rotated.op, 'rotate');
  assert.deepEqual(client.mesh.controlPoints[0].position, [5, 0, 0], 'the reply\'s pose (`point` 0) applied');
  client.close();
});

test('replies and pushes are told apart by "type"; updates expose their commands', async () => {
  const server = new ScriptedServer();
  const client = connectedClient(server);
  const updates = [];
  const poses = [];
  const errors = [];
  client.addEventListener('update', (event) => updates.push(event.detail));
  client.addEventListener('points', (event) => poses.push(event.detail));
  client.addEventListener('protocolerror', (event) => errors.push(event.detail.error.message));
  await client.connect();
  assert.equal(client.mesh.controlPoints[0].id, 0, 'the page\'s control points keep `id` (the wire\'s `point`)');
  const commands = [{ op: 'move', points: [{ point: 0, to: [7, 0, 0] }], gesture: 'g' }, { op: 'rotate', point: 0, axis: [0, 0, 1], angle: 1 }];
  server.push({ type: 'update', mesh: MESH, revision: 2, base_revision: 0, by: 's9', changed: 3, commands,
    points: [{ point: 0, position: [7, 0, 0], frame: [1, 0, 0, 0, 1, 0, 0, 0, 1] }] });
  // A push while a request waits is not its answer.
  server.hold = true;
  const undo = client.undo();
  server.push({ type: 'state', mesh: MESH, revision: 2, points: [{ point: 0, position: [8, 0, 0], frame: [1, 0, 0, 0, 1, 0, 0, 0, 1] }] });
  server.push({ type: 'mesh_state', mesh: MESH, state: 'ready', progress: 1 });
  server.push({ type: 'something_new', mesh: MESH });
  server.hold = false;
  server.push({ type: 'reply', op: 'undo', id: server.received.at(-1).id, ok: true, mesh: MESH, revision: 3, changed: 3,
    points: [{ point: 0, position: [3, 0, 0], frame: [1, 0, 0, 0, 1, 0, 0, 0, 1] }] });
  assert.equal((await undo).revision, 3);
  await assert.rejects(client.request({ op: 'twirl' }), { code: 'unknown_op' });
  assert.equal(updates.length, 1);
  assert.deepEqual(updates[0].commands, commands);
  assert.equal(updates[0].commands.at(-1).op, 'rotate');
  assert.deepEqual([updates[0].revision, updates[0].baseRevision, updates[0].by], [2, 0, 's9']);
  assert.equal(updates[0].message.type, 'update');
  assert.deepEqual(poses.map((p) => [p.by, p.points[0].point, p.points[0].position[0]]), [['s9', 0, 7], ['state', 0, 8], ['self', 0, 3]]);
  assert.deepEqual(errors, [], 'pushes and replies were all expected');
  // A message without "type" is not version 2: reported (an error still answers the request).
  server.hold = true;
  const redo = client.redo();
  server.push({ op: 'update', mesh: MESH, revision: 9, base_revision: 8, commands: 1, command: 'move' });
  assert.equal(updates.length, 1, 'a version 1 update is not taken for one');
  assert.equal(client.pendingCount, 1, 'nor for the answer');
  server.push({ error: { code: 'bad_argument', message: 'version 1 only' } });
  await assert.rejects(redo, { code: 'bad_argument' });
  assert.equal(errors.length, 2);
  assert.ok(errors.every((text) => /without "type"/.test(text)), errors.join(' | '));
  client.close();
});
