// End-to-end tests of the browser editor (web_client/) against a real `deformd serve`, in
// headless Chromium: the editor itself; pages of another origin that try to edit (with and
// without tokens on the server); the editor with access tokens (edit, read, none).
// Run: DEFORMD_BINARY=build/app/deformd node --test tests/e2e/
// Screenshots go to test-artifacts/ (or $DEFORMD_TEST_ARTIFACTS).

import assert from 'node:assert/strict';
import fs from 'node:fs';
import http from 'node:http';
import {
  after, assertEditLog, before, describe, downloadEditLog, ensureClientBuilt, findGizmoXHandle, getJson, grabbablePoint, launchBrowser, maxDifference, metricSum,
  mouseDrag, newPage, openEditor, objToOff, pageMatchesServer, postCommands, randomToken, recordTimings, screenshot,
  serverPositions, sphereObj, startOriginServer, startServer, test, waitForEditorReady, waitForMeshReady, withToken,
  editorTimings,
} from './harness.js';

const BUNNY = 'bunny';
const PILLAR = 'pillar';
// Messages Chromium itself logs as console errors for what a test does on purpose.
const FAILED_WEBSOCKET = /WebSocket connection to .* failed/;
const FAILED_REQUEST = /Failed to load resource: the server responded with a status of (409|415|422)/;
const REFUSED_REQUEST = /Failed to load resource: the server responded with a status of (401|403)/;
// While the server is down, the page asks GET /api/access why its WebSocket cannot connect
// (a refused token looks the same in a browser): Chromium logs each failed attempt.
const SERVER_DOWN = /Failed to load resource: net::ERR_CONNECTION_REFUSED/;

let server;
let browser;
const pages = [];

async function openPage() {
  const page = await newPage(browser.context);
  pages.push(page);
  return page;
}

function unexpectedErrors(page, allowed = []) {
  return page.errors.filter((text) => !allowed.some((pattern) => pattern.test(text)));
}

function assertPageMatchesServer(page, mesh, on = server) {
  return pageMatchesServer(page, on, mesh);
}

async function pressKeys(page, keys) {
  await page.evaluate(() => document.activeElement?.blur());
  await page.keyboard.press(keys);
}

describe('browser editor', { timeout: 240_000 }, () => {
  // The demo meshes' rest shapes as OBJ, read before any test edits them: each test that edits
  // uploads its own copy (ownCopy), so no test sees another's edits or history.
  const restObj = {};

  before(async () => {
    ensureClientBuilt();
    [server, browser] = await Promise.all([startServer(), launchBrowser()]);
    for (const mesh of [BUNNY, PILLAR]) {
      const response = await fetch(`${server.url}/api/meshes/${mesh}/mesh?format=obj`);
      assert.equal(response.status, 200, `the ${mesh} OBJ`);
      restObj[mesh] = await response.text();
    }
  });

  after(async () => {
    await browser?.close();
    await server?.stop();
  });

  /** Uploads the rest shape of demo mesh `of` as the new mesh `id` (at revision 0, no history). */
  async function ownCopy(of, id) {
    const put = await fetch(`${server.url}/api/meshes/${id}?format=obj`, {
      method: 'PUT', headers: withToken(server, { 'Content-Type': 'application/octet-stream' }), body: restObj[of],
    });
    assert.equal(put.status, 201, await put.text());
    return id;
  }

  /** A new page with the editor open on `mesh` (drawn and at the server's revision). */
  async function editorOn(mesh) {
    const page = await openPage();
    await openEditor(page, server, mesh);
    return page;
  }

  test('the mesh list loads without console errors', async () => {
    const page = await openPage();
    await page.goto(`${server.url}/`);
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${BUNNY}"]`);
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${PILLAR}"]`);
    assert.deepEqual(unexpectedErrors(page), []);
    await page.close();
  });

  test('the editor opens from a deep link, draws the mesh and frames it', async () => {
    const editor = await editorOn(BUNNY);
    const stats = await editor.evaluate(() => window.deformd.pixelStats());
    assert.ok(stats.fraction > 0.05 && stats.fraction < 0.9, `mesh covers ${(100 * stats.fraction).toFixed(1)}% of the canvas`);
    assert.ok(stats.distinctColours > 20, `shaded: ${stats.distinctColours} colours`);
    await assertPageMatchesServer(editor, BUNNY);
    await screenshot(editor, 'editor-before-edit.png');
    assert.deepEqual(unexpectedErrors(editor), []);
    await editor.close();
  });

  // The figures of the editor's User Timing measures (editor_page.js onPositions_) go to
  // test-artifacts/editor-timings.json; a benchmark run opens a big mesh the same way.
  test('the editor measures open to the first frame and each update it applies, and the figures are recorded', async () => {
    const mesh = 'timed-sphere';
    const rings = 161, segments = 160; // 25,602 vertices
    const put = await fetch(`${server.url}/api/meshes/${mesh}?format=obj`, {
      method: 'PUT', headers: withToken(server, { 'Content-Type': 'application/octet-stream' }), body: sphereObj(rings, segments),
    });
    assert.equal(put.status, 201, await put.text());
    await waitForMeshReady(server, mesh, 120_000);
    const editor = await editorOn(mesh);
    const opened = (await editorTimings(editor)).openToFirstFrame;
    assert.ok(opened, 'open to the first frame is measured');
    assert.equal(opened.vertices, 2 + (rings - 1) * segments);
    assert.ok(opened.ms > 0 && Number.isFinite(opened.ms), `open took ${opened.ms} ms`);

    // A twist about the poles from another client moves every vertex: one update of them all.
    const before = await editor.evaluate(() => window.deformd.revision());
    const [reply] = await postCommands(server, mesh, [{ op: 'twist', from: [0, -1.2, 0], to: [0, 1.2, 0], angle: 0.4 }]);
    assert.ok(reply.ok && reply.changed >= 20000, JSON.stringify(reply));
    await editor.waitForFunction((r) => window.deformd.revision() > r, before);
    await assertPageMatchesServer(editor, mesh);
    const { deltas } = await editorTimings(editor);
    const big = deltas.filter((d) => d.changed >= 20000);
    assert.equal(big.length, 1, `one update of the twist's ${reply.changed} vertices: ${JSON.stringify(deltas)}`);
    assert.ok(big[0].ms > 0 && Number.isFinite(big[0].ms));
    recordTimings(`${mesh} (${opened.vertices} vertices)`, { openToFirstFrameMs: opened.ms, updateMs: big[0].ms, updateVertices: big[0].changed });
    assert.deepEqual(unexpectedErrors(editor), []);
    await editor.close();
  });

  test('dragging a control point with the mouse deforms the mesh as the server does', async () => {
    const mesh = await ownCopy(BUNNY, 'drag-bunny');
    const editor = await editorOn(mesh);
    const { positions: rest } = await assertPageMatchesServer(editor, mesh);
    const dragged = await grabbablePoint(editor);
    assert.ok(dragged, 'a control point on screen to grab');
    const before = await editor.evaluate(() => window.deformd.revision());
    await mouseDrag(editor, dragged, 70, -50);
    const { revision, positions } = await assertPageMatchesServer(editor, mesh);
    assert.ok(revision > before, 'the drag was applied');
    assert.ok(maxDifference(positions, rest) > 0.05, 'the mesh changed');
    const moved = await editor.evaluate((id) => window.deformd.controlPoints()[id].position, dragged.id);
    assert.ok(Math.hypot(...moved.map((c, k) => c - dragged.position[k])) > 0.05, 'the control point moved');
    await screenshot(editor, 'editor-after-drag.png');

    const hover = await editor.textContent('#hover-info');
    assert.match(hover, new RegExp(`point #${dragged.id} at`), 'the point under the pointer is named');
    const href = await editor.getAttribute('#download-obj', 'href');
    const obj = await (await fetch(new URL(href, server.url))).text();
    assert.equal(obj.split('\n').filter((line) => line.startsWith('v ')).length, rest.length / 3, 'the OBJ download has every vertex');
    // The edit log, through a plain link (the server has no tokens): the drag's commands.
    const log = await downloadEditLog(editor);
    assert.equal(log.fileName, `${mesh}-edits.jsonl`);
    assert.equal(new URL(log.href, server.url).pathname, `/api/meshes/${mesh}/history`);
    const revisions = assertEditLog(log.records);
    assert.ok(log.records.length > 0 && revisions.at(-1) === revision, `the log ends at revision ${revision}: ${revisions.join(' ')}`);
    assert.ok(log.records.every((record) => record.op === 'move'), 'a drag is moves');
    assert.deepEqual(unexpectedErrors(editor), []);
    await editor.close();
  });

  test('the twist slider twists live, as one undoable step', async () => {
    const mesh = await ownCopy(BUNNY, 'twist-bunny');
    const editor = await editorOn(mesh);
    const { positions: start } = await assertPageMatchesServer(editor, mesh);
    const bbox = await editor.evaluate(() => window.deformd.client.mesh.bbox);
    const centre = [0, 1, 2].map((k) => (bbox.min[k] + bbox.max[k]) / 2);
    const height = bbox.max[1] - bbox.min[1];
    const from = [centre[0], bbox.min[1] + 0.2 * height, centre[2]];
    const to = [centre[0], bbox.max[1] - 0.2 * height, centre[2]];
    // Picking the ends on the mesh: two clicks after "Pick" (start, then end), over the lowest
    // and the highest inner control point on screen (inside the mesh, so the mesh is there).
    const overMesh = await editor.evaluate(() => {
      const d = window.deformd;
      const onScreen = d.controlPoints().filter((p) => p.kind === 'inner').map((p) => d.pagePositionOf(p.id)).sort((a, b) => a.y - b.y);
      return [onScreen.at(-1), onScreen[0]];
    });
    await editor.click('#pick-from');
    for (const at of overMesh) await editor.mouse.click(at.x, at.y);
    const typed = await editor.$$eval('.axis-end input', (inputs) => inputs.map((i) => i.value));
    assert.equal(typed.length, 6, 'three coordinates for each end');
    assert.ok(typed.every((v) => v !== ''), `both ends picked: ${typed}`);
    const picked = typed.map(Number);
    for (let k = 0; k < 6; ++k) {
      const axis = k % 3;
      assert.ok(picked[k] >= bbox.min[axis] - 1e-3 && picked[k] <= bbox.max[axis] + 1e-3, `picked end inside the mesh box: ${picked}`);
    }
    assert.equal(await editor.getAttribute('#pick-from', 'aria-pressed'), 'false');
    await editor.click('#twist-clear');
    assert.equal(await editor.inputValue('#twist-from-x'), '');
    // Typed ends.
    for (const [end, point] of [['from', from], ['to', to]]) {
      for (const [k, axis] of ['x', 'y', 'z'].entries()) await editor.fill(`#twist-${end}-${axis}`, String(point[k]));
      await editor.locator(`#twist-${end}-z`).dispatchEvent('change');
    }
    await editor.waitForFunction(() => !document.getElementById('twist-angle').disabled);
    const axisShown = await editor.evaluate(() => window.deformd.viewport.axis.visible);
    assert.ok(axisShown, 'the axis is drawn');
    const slider = editor.locator('#twist-angle');
    await slider.focus();
    // Live: after every 8 steps of the slider (still moving) the mesh reaches a new revision.
    let seen = await editor.evaluate(() => window.deformd.revision());
    const revisions = [];
    for (let k = 0; k < 40; ++k) {
      await slider.press('ArrowRight');
      if (k % 8 === 7) {
        await editor.waitForFunction((revision) => window.deformd.revision() > revision, seen, { timeout: 10_000 });
        seen = await editor.evaluate(() => window.deformd.revision());
        revisions.push(seen);
      }
    }
    assert.equal(await editor.inputValue('#twist-angle'), '40');
    assert.equal(revisions.length, 5, `the mesh updated while the slider moved: revisions ${revisions.join(' ')}`);
    const { positions } = await assertPageMatchesServer(editor, mesh);
    assert.ok(maxDifference(positions, start) > 0.05, 'the twist changed the mesh');
    await screenshot(editor, 'editor-after-twist.png');

    await editor.click('#undo');
    const undone = await assertPageMatchesServer(editor, mesh);
    assert.equal(maxDifference(undone.positions, start), 0, 'one undo removes the whole twist');
    assert.equal(await editor.inputValue('#twist-angle'), '0', 'the slider starts again');
    assert.deepEqual(unexpectedErrors(editor), []);
    await editor.close();
  });

  test('undo and redo from the keyboard restore the states', async () => {
    const mesh = await ownCopy(BUNNY, 'undo-bunny');
    const editor = await editorOn(mesh);
    const { positions: rest } = await assertPageMatchesServer(editor, mesh);
    const point = await grabbablePoint(editor);
    assert.ok(point, 'a control point on screen to grab');
    await mouseDrag(editor, point, 70, -50);
    const { positions: afterDrag } = await assertPageMatchesServer(editor, mesh);
    assert.ok(maxDifference(afterDrag, rest) > 0.05, 'the drag changed the mesh');
    await pressKeys(editor, 'Control+z');
    const undone = await assertPageMatchesServer(editor, mesh);
    assert.equal(maxDifference(undone.positions, rest), 0, 'undoing the drag restores the rest shape');
    await pressKeys(editor, 'Control+Shift+z');
    const redone = await assertPageMatchesServer(editor, mesh);
    assert.equal(maxDifference(redone.positions, afterDrag), 0, 'redo brings the drag back');
    await editor.click('#reset');
    const reset = await assertPageMatchesServer(editor, mesh);
    assert.equal(maxDifference(reset.positions, rest), 0, 'reset goes back to the rest shape');
    await editor.click('#undo');
    const back = await assertPageMatchesServer(editor, mesh);
    assert.equal(maxDifference(back.positions, afterDrag), 0, 'reset is undoable');
    assert.deepEqual(unexpectedErrors(editor), []);
    await editor.close();
  });

  test('a second page sees the first page\'s edits live', async () => {
    const mesh = await ownCopy(BUNNY, 'shared-bunny');
    const editor = await editorOn(mesh);
    const second = await editorOn(mesh);
    const start = await assertPageMatchesServer(second, mesh);
    await editor.bringToFront(); // a tab in the background gets no animation frames
    const point = await grabbablePoint(editor);
    assert.ok(point, 'a control point on screen to grab');
    await mouseDrag(editor, point, -60, 40);
    const first = await assertPageMatchesServer(editor, mesh);
    const seen = await assertPageMatchesServer(second, mesh);
    assert.ok(maxDifference(seen.positions, start.positions) > 0.05, 'the second page changed');
    assert.equal(maxDifference(seen.positions, first.positions), 0);
    const poses = await Promise.all([editor, second].map((p) =>
      p.evaluate((id) => window.deformd.controlPoints()[id].position, point.id)));
    assert.deepEqual(poses[1], poses[0], 'the second page shows the moved control point');
    await screenshot(second, 'second-page-after-edit.png');
    assert.deepEqual(unexpectedErrors(second), []);
    assert.deepEqual(unexpectedErrors(editor), []);
    await second.close();
    await editor.close();
  });

  test('after edits the changed ranges uploaded to the GPU draw what a full upload of the same positions draws', async (t) => {
    const mesh = await ownCopy(BUNNY, 'pixels-bunny');
    const edited = await editorOn(mesh);
    const before = await meshPixels(edited);
    // Two control points apart on screen (the highest and the lowest marker in view).
    const [high, low] = await edited.evaluate(() => {
      const d = window.deformd;
      const rect = d.viewport.canvas.getBoundingClientRect();
      const inView = d.controlPoints().filter((p) => p.kind !== 'master').map((p) => ({ id: p.id, ...d.pagePositionOf(p.id) }))
        .filter((p) => p.x > rect.left + 100 && p.x < rect.right - 100 && p.y > rect.top + 100 && p.y < rect.bottom - 100)
        .sort((a, b) => a.y - b.y);
      return [inView[0], inView.at(-1)].map((p) => p?.id ?? null);
    });
    assert.ok(high !== null && low !== null && high !== low, `two control points in view: ${high} ${low}`);
    // Two edits, each its own DELTA, with no frame drawn between them (the page's render loop
    // is held): both deltas' ranges must reach the GPU at the next render.
    const framesBefore = await edited.evaluate(() => {
      const v = window.deformd.viewport;
      cancelAnimationFrame(v.animationFrame);
      return v.renderer.info.render.frame;
    });
    const updates = [];
    for (const [point, by] of [[high, [0.9, 0.5, 0.6]], [low, [-0.8, 0.4, 0.7]]]) {
      const reply = await postCommands(server, mesh, { op: 'move', points: [{ point, by }] });
      await edited.waitForFunction((revision) => window.deformd.revision() === revision, reply.revision, { polling: 20 });
      updates.push(await edited.evaluate(() => window.deformd.lastPositionUpdate()));
    }
    const framesBetween = await edited.evaluate(() => {
      const v = window.deformd.viewport;
      v.animationFrame = requestAnimationFrame(v.loop_);
      return v.renderer.info.render.frame;
    });
    assert.equal(framesBetween, framesBefore, 'no frame was drawn between the two edits');
    const vertices = await edited.evaluate(() => window.deformd.client.mesh.vertexCount);
    for (const update of updates) {
      assert.ok(update && update.changed > 0 && update.position.length > 0, `a partial update: ${JSON.stringify(update)}`);
      const uploaded = update.position.reduce((sum, range) => sum + range.count, 0);
      assert.ok(uploaded < 3 * vertices, `only part of the buffer goes to the GPU (${uploaded / 3} of ${vertices} vertices)`);
    }
    const { positions } = await assertPageMatchesServer(edited, mesh);
    const after = await meshPixels(edited);
    // The reference: a page opened now gets the same positions in one POSITIONS frame, uploaded
    // whole; the same canvas size and the same camera (framed on the same box).
    const reference = await editorOn(mesh);
    assert.equal(maxDifference((await assertPageMatchesServer(reference, mesh)).positions, positions), 0, 'the same positions');
    const camera = (page) => page.evaluate(() => {
      const c = window.deformd.viewport.camera;
      c.updateMatrixWorld();
      return [...c.matrixWorld.elements, ...c.projectionMatrix.elements];
    });
    const bbox = await edited.evaluate(() => window.deformd.viewport.bbox);
    await reference.evaluate((box) => window.deformd.viewport.frame(box), bbox);
    assert.deepEqual(await camera(reference), await camera(edited), 'the same camera');
    const full = await meshPixels(reference);
    assert.deepEqual([full.width, full.height], [after.width, after.height], 'the same canvas size');

    const changed = pixelDifference(before, full);
    const difference = pixelDifference(after, full);
    t.diagnostic(`${changed.pixels} pixels changed by the edits; against the full upload ${difference.pixels} differ (by at most ${difference.largest})`);
    // SwiftShader renders the same inputs to the same pixels; the normals differ only by float
    // rounding (recomputed around the changed vertices, not for the whole mesh), which may turn
    // a channel by one step on a few pixels. A range the GPU did not get moves whole triangles.
    assert.ok(difference.largest <= 1 && difference.pixels <= 50,
      `the partially updated page draws what the fully uploaded one does: ${difference.pixels} pixels differ, by up to ${difference.largest}`);
    assert.ok(changed.pixels > 1000, `the edits show (else the comparison proves nothing): ${changed.pixels} pixels changed`);
    assert.deepEqual(unexpectedErrors(edited), []);
    assert.deepEqual(unexpectedErrors(reference), []);
    await reference.close();
    await edited.close();
  });

  test('an upload shows its progress, then the new mesh; bad files get errors in words', async () => {
    const page = await openPage();
    await page.goto(`${server.url}/`);
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${BUNNY}"]`);
    await page.setInputFiles('#file-input', { name: 'ball.obj', mimeType: 'model/obj', buffer: Buffer.from(sphereObj(48, 64, 2)) });
    await page.waitForFunction(() => ['ready', 'failed'].includes(window.deformd.uploads[0]?.state), null, { timeout: 60_000 });
    const record = await page.evaluate(() => window.deformd.uploads[0]);
    assert.equal(record.state, 'ready', `upload: ${record.error}`);
    const states = record.phases.map((p) => p.state);
    assert.ok(states.includes('uploading') && states.includes('precomputing'), `progress shown: ${states.join(' ')}`);
    assert.ok(record.phases.every((p, k) => k === 0 || p.state !== record.phases[k - 1].state || p.progress === null ||
      p.progress >= record.phases[k - 1].progress), 'progress only grows within a phase');
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${record.id}"][data-state="ready"]`);
    await screenshot(page, 'mesh-list-after-upload.png');

    // Dropping a file on the page uploads it too.
    const dropped = await page.evaluateHandle((text) => {
      const transfer = new DataTransfer();
      transfer.items.add(new File([text], 'dropped ball.off'));
      return transfer;
    }, objToOff(sphereObj(10, 12)));
    await page.dispatchEvent('#drop-zone', 'drop', { dataTransfer: dropped });
    await page.setInputFiles('#file-input', { name: 'broken.obj', mimeType: 'model/obj', buffer: Buffer.from('this is not a mesh\n') });
    await page.setInputFiles('#file-input', { name: 'notes.txt', mimeType: 'text/plain', buffer: Buffer.from('v 0 0 0\n') });
    await page.waitForFunction(() => window.deformd.uploads.length === 4 && window.deformd.uploads.every((u) => ['ready', 'failed'].includes(u.state)), null, { timeout: 60_000 });
    const droppedRecord = await page.evaluate(() => window.deformd.uploads.find((u) => u.name === 'dropped ball.off'));
    assert.equal(droppedRecord.state, 'ready', `dropped upload: ${droppedRecord.error}`);
    assert.equal(droppedRecord.id, 'dropped_ball');
    const messages = await page.$$eval('#uploads li.failed .message', (items) => items.map((i) => i.textContent));
    assert.equal(messages.length, 2);
    assert.ok(messages.some((m) => /broken\.obj.*not a mesh the server can read/.test(m)), messages.join(' | '));
    assert.ok(messages.some((m) => /notes\.txt.*not an OBJ, OFF, PLY or STL file/.test(m)), messages.join(' | '));

    await page.click(`#uploads a.button[href="?mesh=${record.id}"]`);
    await waitForEditorReady(page);
    assert.equal(await page.evaluate(() => window.deformd.meshId()), record.id);
    const stats = await page.evaluate(() => window.deformd.pixelStats());
    assert.ok(stats.fraction > 0.05, 'the uploaded mesh is drawn');
    await assertPageMatchesServer(page, record.id);
    assert.deepEqual(unexpectedErrors(page, [FAILED_REQUEST]), []);
    await page.close();
  });

  test('a server that comes back without the page\'s edits: the page shows its state and says so, sending nothing again', async () => {
    // Its own server, which it restarts: the other tests' server stays as it is.
    let own = await startServer();
    try {
      const page = await openPage();
      await openEditor(page, own, PILLAR);
      const rest = await assertPageMatchesServer(page, PILLAR, own);
      assert.equal(rest.revision, 0);
      const watcher = await openPage(); // a page on another mesh, not edited
      await openEditor(watcher, own, BUNNY);
      await page.bringToFront();
      const point = await grabbablePoint(page);
      assert.ok(point, 'a control point on screen to grab');
      await mouseDrag(page, point, 50, -40);
      const edited = await assertPageMatchesServer(page, PILLAR, own);
      assert.ok(edited.revision > 0);

      // The same port, a new empty data directory (or none): the server forgot every edit.
      const port = own.port;
      await own.stop();
      await page.waitForFunction(() => window.deformd.status() === 'reconnecting');
      own = await startServer({ port });
      await page.waitForFunction(() => window.deformd.status() === 'open' && window.deformd.revision() === 0, null, { timeout: 30_000 });
      await waitForEditorReady(page);
      const warning = await page.waitForSelector('#toasts .toast.warning');
      assert.match(await warning.textContent(), new RegExp(`at revision 0, behind revision ${edited.revision}`));
      const shown = await assertPageMatchesServer(page, PILLAR, own);
      assert.equal(shown.revision, 0, 'no acknowledged edit was sent again');
      assert.equal(maxDifference(shown.positions, rest.positions), 0, 'the page shows the server\'s (rest) state');
      await screenshot(page, 'editor-after-restart.png');
      assert.deepEqual(unexpectedErrors(page, [FAILED_WEBSOCKET, SERVER_DOWN]), []);
      // The other page reconnected too: it shows the server's state.
      await waitForEditorReady(watcher);
      await assertPageMatchesServer(watcher, BUNNY, own);
      assert.deepEqual(unexpectedErrors(watcher, [FAILED_WEBSOCKET, SERVER_DOWN]), []);
      await watcher.close();
      await page.close();
    } finally {
      await own.stop();
    }
  });

  test('the axis gizmo moves a control point along one axis', async () => {
    const mesh = await ownCopy(PILLAR, 'gizmo-pillar');
    const page = await editorOn(mesh);
    assert.equal(await page.isChecked('#show-gizmo'), true, 'the gizmo is on by default');
    assert.equal(await page.getAttribute('#mode-move', 'aria-pressed'), 'true', 'in move mode');
    const point = await grabbablePoint(page);
    assert.ok(point, 'a control point on screen to select');
    await page.mouse.click(point.x, point.y);
    assert.equal(await page.evaluate(() => window.deformd.viewport.selected), point.id);
    // Find the gizmo's x handle along the screen direction of +x.
    const { direction, handle } = await findGizmoXHandle(page, point);
    assert.ok(handle, 'the gizmo\'s x handle is on screen');
    const before = await assertPageMatchesServer(page, mesh);
    await mouseDrag(page, handle, 40 * direction.x, 40 * direction.y, 8);
    const moved = await assertPageMatchesServer(page, mesh);
    assert.ok(maxDifference(moved.positions, before.positions) > 0.01, 'the mesh changed');
    const pose = await page.evaluate((id) => window.deformd.controlPoints()[id].position, point.id);
    assert.ok(pose[0] - point.position[0] > 0.01, 'moved along +x');
    assert.ok(Math.abs(pose[1] - point.position[1]) < 1e-6 && Math.abs(pose[2] - point.position[2]) < 1e-6, 'and only along x');
    await page.click('#undo');
    const undone = await assertPageMatchesServer(page, mesh);
    assert.equal(maxDifference(undone.positions, before.positions), 0, 'the gizmo drag is one undoable step');
    assert.deepEqual(unexpectedErrors(page), []);
    await page.close();
  });
});

/** The mesh alone as the page renders it now: {width, height, rgba: Buffer}. */
async function meshPixels(page) {
  const { width, height, rgba } = await page.evaluate(() => window.deformd.meshPixels());
  return { width, height, rgba: Buffer.from(rgba, 'base64') };
}

/** How many pixels of two renderings of one size differ, and the largest channel difference. */
function pixelDifference(a, b) {
  assert.equal(a.rgba.length, b.rgba.length, 'renderings of one size');
  let pixels = 0;
  let largest = 0;
  for (let i = 0; i < a.rgba.length; i += 4) {
    let d = 0;
    for (let c = 0; c < 4; ++c) d = Math.max(d, Math.abs(a.rgba[i + c] - b.rgba[i + c]));
    if (d > 0) ++pixels;
    largest = Math.max(largest, d);
  }
  return { pixels, largest };
}

// ---- pages of another origin -------------------------------------------------------------------

const ATTACK_COMMAND = { op: 'move', points: [{ point: 0, by: [0, 0, 0.5] }] };
// A text/plain form posts `name=value\r\n`: split a JSON command so that it stays JSON.
const FORM_NAME = '{"op":"move","points":[{"point":0,"by":[0,0,0.5]}],"gesture":"';
const FORM_VALUE = 'x"}';

/**
 * A page that tries, from its own origin, to edit `mesh` on the deformd server at `target`:
 * WebSocket upgrades (no subprotocol, `deformd`, and with `token` when given), a no-cors
 * fetch with text/plain, and form posts (text/plain and urlencoded) into an iframe. It puts
 * what happened in `window.attack` (a promise).
 */
function attackPage(target, mesh, token) {
  return `<!doctype html><meta charset="utf-8"><title>elsewhere</title>
<iframe name="sink" id="sink"></iframe>
<script>
const target = ${JSON.stringify(target)};
const mesh = ${JSON.stringify(mesh)};
const token = ${JSON.stringify(token ?? null)};
const command = ${JSON.stringify(ATTACK_COMMAND)};
function socket(protocols) {
  return new Promise((resolve) => {
    const result = { opened: false, code: null, messages: [] };
    let ws;
    try {
      const url = target.replace(/^http/, 'ws') + '/ws?mesh=' + mesh;
      ws = protocols ? new WebSocket(url, protocols) : new WebSocket(url);
    } catch (error) {
      resolve({ ...result, thrown: String(error) });
      return;
    }
    const timer = setTimeout(() => { ws.close(); resolve({ ...result, timedOut: true }); }, 5000);
    ws.onopen = () => {
      result.opened = true;
      ws.send(JSON.stringify({ op: 'hello', version: 2 }));
      ws.send(JSON.stringify({ op: 'open', mesh }));
      ws.send(JSON.stringify({ ...command, id: 1 }));
      ws.send(JSON.stringify({ op: 'reset', id: 2 }));
      setTimeout(() => ws.close(), 1000);
    };
    ws.onmessage = (event) => { if (typeof event.data === 'string') result.messages.push(event.data.slice(0, 300)); };
    ws.onclose = (event) => { clearTimeout(timer); result.code = event.code; resolve(result); };
  });
}
async function noCorsFetch() {
  try {
    const response = await fetch(target + '/api/meshes/' + mesh + '/commands', {
      method: 'POST', mode: 'no-cors', headers: { 'Content-Type': 'text/plain' }, body: JSON.stringify(command) });
    return 'sent:' + response.type;
  } catch (error) {
    return 'failed:' + error.message;
  }
}
function formPost(enctype) {
  return new Promise((resolve) => {
    const sink = document.getElementById('sink');
    const timer = setTimeout(() => resolve('timed out'), 5000);
    sink.onload = () => { clearTimeout(timer); resolve('loaded'); };
    const form = document.createElement('form');
    form.method = 'POST';
    form.enctype = enctype;
    form.target = 'sink';
    form.action = target + '/api/meshes/' + mesh + '/commands';
    const input = document.createElement('input');
    input.type = 'hidden';
    input.name = ${JSON.stringify(FORM_NAME)};
    input.value = ${JSON.stringify(FORM_VALUE)};
    form.append(input);
    document.body.append(form);
    form.submit();
    form.remove();
  });
}
window.attack = (async () => ({
  socketPlain: await socket(null),
  socketDeformd: await socket(['deformd']),
  socketToken: token ? await socket(['deformd', 'deformd.bearer.' + token]) : null,
  fetch: await noCorsFetch(),
  formText: await formPost('text/plain'),
  formUrlencoded: await formPost('application/x-www-form-urlencoded'),
}))();
</script>`;
}

/** Sends an HTTP request from Node with exactly these headers (Host and Origin included). */
function rawRequest(url, { method = 'GET', headers = {}, body } = {}) {
  return new Promise((resolve, reject) => {
    const request = http.request(url, { method, headers, timeout: 10_000 }, (response) => {
      let text = '';
      response.setEncoding('utf8').on('data', (chunk) => { text += chunk; }).on('end', () => resolve({ status: response.statusCode, text }));
    });
    request.on('timeout', () => request.destroy(new Error(`${method} ${url}: no answer in 10 s`)));
    request.on('error', reject);
    request.end(body);
  });
}

for (const withTokens of [false, true]) {
  describe(`a page of another origin cannot edit (server ${withTokens ? 'with' : 'without'} tokens)`, { timeout: 90_000 }, () => {
    const tokens = withTokens ? { edit: randomToken(), read: randomToken() } : {};
    let target;
    let elsewhere;
    let attacker;

    before(async () => {
      ensureClientBuilt();
      [target, attacker] = await Promise.all([startServer({ tokens }), launchBrowser()]);
      // The edit token is on the attacking page too (as if it had leaked): the origin rule alone
      // must stop its WebSocket.
      elsewhere = await startOriginServer({ '/': attackPage(target.url, PILLAR, tokens.edit) });
    });

    after(async () => {
      await attacker?.close();
      await elsewhere?.close();
      await target?.stop();
    });

    test('its WebSocket is refused and its posts change nothing on the server', async () => {
      const waitReady = async () => {
        const deadline = Date.now() + 20_000;
        while ((await getJson(target, `/api/meshes/${PILLAR}`)).state !== 'ready') {
          assert.ok(Date.now() < deadline, 'the pillar gets ready');
          await new Promise((resolve) => setTimeout(resolve, 50));
        }
      };
      await waitReady();
      const before = await getJson(target, `/api/meshes/${PILLAR}`);
      const beforePositions = await serverPositions(target, PILLAR);
      const refusedBefore = await metricSum(target, 'deformd_http_requests_total', ({ code }) => code >= '400' && code < '500');

      const page = await newPage(attacker.context);
      await page.goto(`${elsewhere.url}/`);
      const attack = await page.evaluate(() => window.attack);
      const sockets = [attack.socketPlain, attack.socketDeformd, ...(withTokens ? [attack.socketToken] : [])];
      for (const socket of sockets) {
        assert.equal(socket.opened, false, `the upgrade from another origin is refused: ${JSON.stringify(socket)}`);
        assert.equal(socket.code, 1006, 'the browser sees a failed connection');
      }
      assert.equal(attack.fetch, 'sent:opaque', 'the no-cors fetch went out');
      assert.equal(attack.formText, 'loaded', 'the text/plain form was posted');
      assert.equal(attack.formUrlencoded, 'loaded', 'the urlencoded form was posted');
      assert.ok(elsewhere.requests.includes('GET /'), 'the attacking page was served from its own origin');

      const after = await getJson(target, `/api/meshes/${PILLAR}`);
      assert.equal(after.revision, before.revision, 'no command was applied');
      assert.equal(maxDifference(await serverPositions(target, PILLAR), beforePositions), 0, 'the mesh is unchanged');
      const refusedAfter = await metricSum(target, 'deformd_http_requests_total', ({ code }) => code >= '400' && code < '500');
      assert.ok(refusedAfter - refusedBefore >= 3, `the three posts reached the server and were refused (${refusedAfter - refusedBefore} 4xx answers)`);
      await page.close();

      // Without a browser: the content-type rule alone (no Origin header) refuses the same
      // bodies as text/plain; a foreign Host (DNS rebinding) is refused too.
      const commandsUrl = `${target.url}/api/meshes/${PILLAR}/commands`;
      const formBody = `${FORM_NAME}=${FORM_VALUE}\r\n`;
      for (const body of [JSON.stringify(ATTACK_COMMAND), formBody]) {
        const answer = await rawRequest(commandsUrl, { method: 'POST', headers: withToken(target, { 'Content-Type': 'text/plain' }), body });
        assert.equal(answer.status, 415, `text/plain: ${answer.text}`);
        assert.equal(JSON.parse(answer.text).error.code, 'bad_format');
      }
      const foreignOrigin = await rawRequest(commandsUrl, { method: 'POST',
        headers: withToken(target, { 'Content-Type': 'application/json', Origin: elsewhere.url }), body: JSON.stringify(ATTACK_COMMAND) });
      assert.equal(foreignOrigin.status, 403, `a foreign Origin: ${foreignOrigin.text}`);
      assert.equal(JSON.parse(foreignOrigin.text).error.code, 'forbidden');
      const rebound = await rawRequest(commandsUrl, { method: 'POST',
        headers: withToken(target, { 'Content-Type': 'application/json', Host: 'attacker.example:80' }), body: JSON.stringify(ATTACK_COMMAND) });
      assert.equal(rebound.status, 403, `a foreign Host: ${rebound.text}`);
      assert.equal((await getJson(target, `/api/meshes/${PILLAR}`)).revision, before.revision, 'still nothing applied');

      // The control: the same bodies as application/json from the server's own origin apply,
      // so it was the rules that stopped them.
      for (const body of [JSON.stringify(ATTACK_COMMAND), formBody]) {
        const answer = await rawRequest(commandsUrl, { method: 'POST',
          headers: withToken(target, { 'Content-Type': 'application/json', Origin: target.url }), body });
        assert.equal(answer.status, 200, `the same command, allowed: ${answer.text}`);
      }
      const applied = await getJson(target, `/api/meshes/${PILLAR}`);
      assert.equal(applied.revision, before.revision + 2, 'both control commands applied');
      assert.ok(maxDifference(await serverPositions(target, PILLAR), beforePositions) > 0.01, 'and moved the mesh');
    });
  });
}

// ---- the editor with access tokens -------------------------------------------------------------

describe('the editor with access tokens', { timeout: 150_000 }, () => {
  const EDIT = randomToken();
  const READ = randomToken();
  let secured;
  let tabs;

  before(async () => {
    ensureClientBuilt();
    [secured, tabs] = await Promise.all([startServer({ tokens: { edit: EDIT, read: READ } }), launchBrowser()]);
  });

  after(async () => {
    await tabs?.close();
    await secured?.stop();
  });

  const tab = async () => newPage(tabs.context);
  const storedToken = (page) => page.evaluate(() => sessionStorage.getItem('deformd.token'));

  /** No request's path or query (the fragment never leaves the browser) and no console line holds a token. */
  function assertTokenNotLeaked(page) {
    for (const token of [EDIT, READ]) {
      const inUrls = page.requestUrls.filter((url) => url.split('#')[0].includes(token));
      assert.deepEqual(inUrls, [], 'no request URL holds a token');
      assert.deepEqual(page.consoleTexts.filter((text) => text.includes(token)), [], 'no console message holds a token');
    }
    assert.ok(page.requestUrls.some((url) => url.includes('/api/')), 'the page made API requests');
  }

  /** Drags a control point on `page` and returns the revision before it. */
  async function dragSomePoint(page, dx = 60, dy = -45) {
    const point = await grabbablePoint(page);
    assert.ok(point, 'a control point on screen to grab');
    await mouseDrag(page, point, dx, dy);
    return point;
  }

  test('the printed editor URL (#token=EDIT) opens the editor, the token leaves the address bar, edits apply', async () => {
    assert.equal(secured.editorUrl, `${secured.url}/#token=${EDIT}`, `the editor: line (log:\n${secured.log()})`);
    assert.ok(secured.log().includes(`listening on ${secured.url}/`));
    const page = await tab();
    await page.goto(secured.editorUrl);
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${BUNNY}"]`);
    assert.equal(page.url(), `${secured.url}/`, 'no token in the address bar');
    assert.equal(await page.evaluate(() => location.hash), '');
    assert.equal(await storedToken(page), EDIT, 'the token is in sessionStorage');
    assert.equal(await page.evaluate(() => window.deformd.role()), 'edit');
    assert.equal(await page.isHidden('#view-only'), true);
    assert.equal(await page.isVisible('#drop-zone'), true, 'uploads are offered');
    assert.ok(await page.locator(`#mesh-rows tr[data-mesh="${BUNNY}"] button`).count() === 1, 'Delete is offered');

    await page.click(`#mesh-rows tr[data-mesh="${BUNNY}"] a`);
    await waitForEditorReady(page);
    assert.equal(page.url(), `${secured.url}/?mesh=${BUNNY}`);
    const start = await assertPageMatchesServer(page, BUNNY, secured);
    await dragSomePoint(page);
    const edited = await assertPageMatchesServer(page, BUNNY, secured);
    assert.ok(edited.revision > start.revision, 'the drag was applied on the server');
    assert.ok(maxDifference(edited.positions, start.positions) > 0.05, 'the server\'s mesh changed');
    await page.click('#undo');
    const undone = await assertPageMatchesServer(page, BUNNY, secured);
    assert.equal(maxDifference(undone.positions, start.positions), 0, 'undo works with the token');

    // The download link cannot carry the token: the page fetches the file with it.
    const [download] = await Promise.all([page.waitForEvent('download'), page.click('#download-obj')]);
    const obj = fs.readFileSync(await download.path(), 'utf8');
    assert.equal(obj.split('\n').filter((line) => line.startsWith('v ')).length, start.positions.length / 3, 'the OBJ download has every vertex');
    assert.ok(!page.url().includes(EDIT) && !(await page.getAttribute('#download-obj', 'href')).includes(EDIT), 'no URL holds the token');
    await screenshot(page, 'editor-edit-token.png');
    assert.deepEqual(unexpectedErrors(page), []);
    assertTokenNotLeaked(page);
    await page.close();
  });

  test('a read token opens the editor view only: controls off, edits refused, others\' edits shown live', async () => {
    const page = await tab();
    await page.goto(`${secured.url}/?mesh=${PILLAR}#token=${READ}`);
    await waitForEditorReady(page);
    assert.equal(page.url(), `${secured.url}/?mesh=${PILLAR}`, 'the token left the address bar, the mesh stayed');
    assert.equal(await storedToken(page), READ);
    await page.waitForSelector('#view-only:not([hidden])');
    assert.match(await page.textContent('#view-only'), /View only: this token can read but not edit/);
    assert.equal(await page.evaluate(() => window.deformd.readOnly()), true);
    assert.equal(await page.evaluate(() => window.deformd.client.role), 'read', 'hello says read');
    for (const selector of ['#undo', '#redo', '#reset', '#twist-angle', '#pick-from', '#pick-to', '#twist-done',
      '#twist-clear', '#twist-from-x', '#mode-move', '#mode-rotate', '#mode-scale', '#show-gizmo', '#numeric-apply', '#numeric-move-x']) {
      assert.equal(await page.isDisabled(selector), true, `${selector} is disabled`);
    }
    const stats = await page.evaluate(() => window.deformd.pixelStats());
    assert.ok(stats.fraction > 0.02, 'the mesh is drawn');

    const before = await assertPageMatchesServer(page, PILLAR, secured);
    await dragSomePoint(page);
    await pressKeys(page, 'Control+z');
    // Past the UI: the server itself refuses the read token's command.
    const direct = await page.evaluate(() => window.deformd.client.move([{ point: 0, by: [0, 0, 0.5] }]).then(() => 'applied', (e) => e.code));
    assert.equal(direct, 'forbidden');
    const still = await assertPageMatchesServer(page, PILLAR, secured);
    assert.equal(still.revision, before.revision, 'nothing was applied');
    assert.equal(maxDifference(still.positions, before.positions), 0, 'the mesh is unchanged');

    // Someone with the edit token edits over HTTP: the view-only page follows.
    const reply = await postCommands(secured, PILLAR, { op: 'move', points: [{ point: 0, by: [0, 0, 0.4] }] });
    assert.equal(reply.revision, before.revision + 1);
    await page.waitForFunction((revision) => window.deformd.revision() === revision, reply.revision, { timeout: 10_000 });
    const followed = await assertPageMatchesServer(page, PILLAR, secured);
    assert.ok(maxDifference(followed.positions, before.positions) > 0.01, 'the page shows the other edit');
    const pose = await page.evaluate(() => window.deformd.controlPoints()[0].position);
    assert.deepEqual(pose, reply.points[0].position, 'and the moved control point');
    await screenshot(page, 'editor-view-only.png');
    assertTokenNotLeaked(page);

    // The list, same tab (the token stays in sessionStorage): no uploads, no deletes.
    await page.click('#home-link');
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${PILLAR}"]`);
    assert.equal(await page.isHidden('#drop-zone'), true, 'no upload zone');
    assert.equal(await page.locator('#mesh-rows button').count(), 0, 'no Delete buttons');
    assert.equal(await page.isVisible('#view-only'), true);
    assert.deepEqual(unexpectedErrors(page), []);
    await page.close();
  });

  test('without a token the dialog asks for one; a wrong one is refused, the edit token works', async () => {
    const page = await tab();
    await page.goto(`${secured.url}/?mesh=${BUNNY}`);
    await page.waitForSelector('#token-dialog[open]');
    assert.equal(await page.evaluate(() => document.activeElement?.id), 'token-input', 'the input has the focus');
    const input = page.getByLabel('Token', { exact: true });
    assert.equal(await input.count(), 1, 'the input is labelled');
    assert.equal(await page.evaluate(() => window.deformd.page), null, 'no page behind the dialog yet');

    await input.fill('too-short');
    await input.press('Enter');
    await page.waitForSelector('#token-dialog-error:not([hidden])');
    assert.match(await page.textContent('#token-dialog-error'), /16 to 512 characters/);
    await input.fill(randomToken());
    await input.press('Enter');
    await page.waitForFunction(() => /did not accept/.test(document.getElementById('token-dialog-error').textContent));
    assert.equal(await page.isVisible('#token-dialog'), true, 'a refused token keeps the dialog open');
    assert.equal(await storedToken(page), null, 'and is not stored');

    await input.fill(EDIT);
    await input.press('Enter'); // Enter submits
    await page.waitForSelector('#token-dialog', { state: 'hidden' });
    await waitForEditorReady(page);
    assert.equal(await storedToken(page), EDIT);
    assert.equal(await page.evaluate(() => window.deformd.readOnly()), false);
    const start = await assertPageMatchesServer(page, BUNNY, secured);
    await dragSomePoint(page, -50, 40);
    const edited = await assertPageMatchesServer(page, BUNNY, secured);
    assert.ok(edited.revision > start.revision && maxDifference(edited.positions, start.positions) > 0.05, 'the edit applied on the server');
    assertTokenNotLeaked(page);
    assert.deepEqual(unexpectedErrors(page, [REFUSED_REQUEST]), []);
    await page.close();
  });

  test('a stored token the server no longer takes: the editor asks again and reconnects', async () => {
    // Its own server, restarted with another edit token: the other tests' server keeps its tokens.
    let own = await startServer({ tokens: { edit: EDIT, read: READ } });
    try {
      const page = await tab();
      await page.goto(`${own.url}/?mesh=${PILLAR}#token=${EDIT}`);
      await waitForEditorReady(page);
      // The server restarts with other tokens: the page's WebSocket is refused from now on.
      const port = own.port;
      await own.stop();
      const NEW_EDIT = randomToken();
      own = await startServer({ port, tokens: { edit: NEW_EDIT, read: READ } });
      await page.waitForSelector('#token-dialog[open]', { timeout: 20_000 });
      assert.match(await page.textContent('#token-dialog-message'), /did not accept/);
      await page.getByLabel('Token', { exact: true }).fill(NEW_EDIT);
      await page.click('#token-ok');
      await waitForEditorReady(page);
      assert.equal(await storedToken(page), NEW_EDIT);
      const start = await assertPageMatchesServer(page, PILLAR, own);
      await dragSomePoint(page);
      const edited = await assertPageMatchesServer(page, PILLAR, own);
      assert.ok(edited.revision > start.revision, 'the edit applied on the restarted server');
      assert.deepEqual(unexpectedErrors(page, [REFUSED_REQUEST, FAILED_WEBSOCKET, SERVER_DOWN]), []);
      await page.close();
    } finally {
      await own.stop();
    }
  });
});
