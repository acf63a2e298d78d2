// End-to-end tests of the browser editor (web_client/) against a real `deformd serve`, in
// headless Chromium. Run: DEFORMD_BINARY=build/app/deformd node --test tests/e2e/
// Screenshots go to test-artifacts/ (or $DEFORMD_TEST_ARTIFACTS).

import assert from 'node:assert/strict';
import { after, before, describe, test } from 'node:test';
import {
  ensureClientBuilt, getJson, launchBrowser, maxDifference, newPage, openEditor, pagePositions,
  objToOff, screenshot, serverPositions, settle, sphereObj, startServer, waitForEditorReady,
} from './harness.js';

const BUNNY = 'bunny';
const PILLAR = 'pillar';
// Messages Chromium itself logs as console errors for what a test does on purpose.
const FAILED_WEBSOCKET = /WebSocket connection to .* failed/;
const FAILED_REQUEST = /Failed to load resource: the server responded with a status of (409|415|422)/;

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

/** A control point of `kinds` whose marker is on screen and the one the pointer would grab. */
async function grabbablePoint(page, kinds = ['outer', 'inner']) {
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

/** Drags with the mouse from (x, y) by (dx, dy) pixels in `steps` moves. */
async function mouseDrag(page, { x, y }, dx, dy, steps = 12) {
  await page.mouse.move(x, y);
  await page.mouse.down();
  for (let k = 1; k <= steps; ++k) {
    await page.mouse.move(x + (dx * k) / steps, y + (dy * k) / steps);
    await page.waitForTimeout(16);
  }
  await page.mouse.up();
}

async function assertPageMatchesServer(page, mesh) {
  const revision = await settle(page, server, mesh);
  const [held, served] = [await pagePositions(page), await serverPositions(server, mesh)];
  assert.equal(held.length, served.length, 'vertex counts');
  assert.equal(maxDifference(held, served), 0, `positions at revision ${revision} differ from the server's`);
  return { revision, positions: held };
}

async function pressKeys(page, keys) {
  await page.evaluate(() => document.activeElement?.blur());
  await page.keyboard.press(keys);
}

describe('browser editor', { timeout: 170_000 }, () => {
  let editor;
  let rest;
  let afterDrag;
  let dragged;
  let restarted;

  before(async () => {
    ensureClientBuilt();
    [server, browser] = await Promise.all([startServer(), launchBrowser()]);
  });

  after(async () => {
    await browser?.close();
    await server?.stop();
  });

  test('the mesh list loads without console errors', async () => {
    const page = await openPage();
    await page.goto(`${server.url}/`);
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${BUNNY}"]`);
    await page.waitForSelector(`#mesh-rows tr[data-mesh="${PILLAR}"]`);
    assert.deepEqual(unexpectedErrors(page), []);
    await page.close();
  });

  test('the editor opens from a deep link, draws the mesh and frames it', async () => {
    editor = await openPage();
    await openEditor(editor, server, BUNNY);
    const stats = await editor.evaluate(() => window.deformd.pixelStats());
    assert.ok(stats.fraction > 0.05 && stats.fraction < 0.9, `mesh covers ${(100 * stats.fraction).toFixed(1)}% of the canvas`);
    assert.ok(stats.distinctColours > 20, `shaded: ${stats.distinctColours} colours`);
    ({ positions: rest } = await assertPageMatchesServer(editor, BUNNY));
    await screenshot(editor, 'editor-before-edit.png');
    assert.deepEqual(unexpectedErrors(editor), []);
  });

  test('dragging a control point with the mouse deforms the mesh as the server does', async () => {
    dragged = await grabbablePoint(editor);
    assert.ok(dragged, 'a control point on screen to grab');
    const before = await editor.evaluate(() => window.deformd.revision());
    await mouseDrag(editor, dragged, 70, -50);
    const { revision, positions } = await assertPageMatchesServer(editor, BUNNY);
    assert.ok(revision > before, 'the drag was applied');
    assert.ok(maxDifference(positions, rest) > 0.05, 'the mesh changed');
    const moved = await editor.evaluate((id) => window.deformd.controlPoints()[id].position, dragged.id);
    assert.ok(Math.hypot(...moved.map((c, k) => c - dragged.position[k])) > 0.05, 'the control point moved');
    afterDrag = positions;
    await screenshot(editor, 'editor-after-drag.png');

    const hover = await editor.textContent('#hover-info');
    assert.match(hover, new RegExp(`point #${dragged.id} at`), 'the point under the pointer is named');
    const href = await editor.getAttribute('#download-obj', 'href');
    const obj = await (await fetch(new URL(href, server.url))).text();
    assert.equal(obj.split('\n').filter((line) => line.startsWith('v ')).length, rest.length / 3, 'the OBJ download has every vertex');
  });

  test('the twist slider twists live, as one undoable step', async () => {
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
    const revisions = new Set();
    for (let k = 0; k < 40; ++k) {
      await slider.press('ArrowRight');
      if (k % 8 === 7) {
        await editor.waitForTimeout(40);
        revisions.add(await editor.evaluate(() => window.deformd.revision()));
      }
    }
    assert.equal(await editor.inputValue('#twist-angle'), '40');
    assert.ok(revisions.size >= 2, 'the mesh updated while the slider moved');
    const { positions } = await assertPageMatchesServer(editor, BUNNY);
    assert.ok(maxDifference(positions, afterDrag) > 0.05, 'the twist changed the mesh');
    await screenshot(editor, 'editor-after-twist.png');

    await editor.click('#undo');
    const undone = await assertPageMatchesServer(editor, BUNNY);
    assert.equal(maxDifference(undone.positions, afterDrag), 0, 'one undo removes the whole twist');
    assert.equal(await editor.inputValue('#twist-angle'), '0', 'the slider starts again');
  });

  test('undo and redo from the keyboard restore the states', async () => {
    await pressKeys(editor, 'Control+z');
    const undone = await assertPageMatchesServer(editor, BUNNY);
    assert.equal(maxDifference(undone.positions, rest), 0, 'undoing the drag restores the rest shape');
    await pressKeys(editor, 'Control+Shift+z');
    const redone = await assertPageMatchesServer(editor, BUNNY);
    assert.equal(maxDifference(redone.positions, afterDrag), 0, 'redo brings the drag back');
    await editor.click('#reset');
    const reset = await assertPageMatchesServer(editor, BUNNY);
    assert.equal(maxDifference(reset.positions, rest), 0, 'reset goes back to the rest shape');
    await editor.click('#undo');
    const back = await assertPageMatchesServer(editor, BUNNY);
    assert.equal(maxDifference(back.positions, afterDrag), 0, 'reset is undoable');
  });

  test('a second page sees the first page\'s edits live', async () => {
    const second = await openPage();
    await openEditor(second, server, BUNNY);
    const start = await assertPageMatchesServer(second, BUNNY);
    await editor.bringToFront(); // a tab in the background gets no animation frames
    const point = await grabbablePoint(editor);
    await mouseDrag(editor, point, -60, 40);
    const first = await assertPageMatchesServer(editor, BUNNY);
    const seen = await assertPageMatchesServer(second, BUNNY);
    assert.ok(maxDifference(seen.positions, start.positions) > 0.05, 'the second page changed');
    assert.equal(maxDifference(seen.positions, first.positions), 0);
    const poses = await Promise.all([editor, second].map((p) =>
      p.evaluate((id) => window.deformd.controlPoints()[id].position, point.id)));
    assert.deepEqual(poses[1], poses[0], 'the second page shows the moved control point');
    await screenshot(second, 'second-page-after-edit.png');
    assert.deepEqual(unexpectedErrors(second), []);
    await second.close();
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

  test('a server restart is survived: the page reconnects and restores its edits', async () => {
    const page = await openPage();
    await openEditor(page, server, PILLAR);
    assert.equal(await page.evaluate(() => window.deformd.revision()), 0);
    const point = await grabbablePoint(page);
    await mouseDrag(page, point, 50, -40);
    const edited = await assertPageMatchesServer(page, PILLAR);

    const port = server.port;
    await server.stop();
    await page.waitForFunction(() => window.deformd.status() === 'reconnecting');
    server = await startServer({ port });
    await page.waitForFunction(() => window.deformd.status() === 'open' && window.deformd.revision() > 0, null, { timeout: 30_000 });
    // The page can still show its old revision while it replays: wait for the replay to reach
    // the restarted server before comparing.
    const deadline = Date.now() + 30_000;
    while ((await getJson(server, `/api/meshes/${PILLAR}`)).revision === 0) {
      assert.ok(Date.now() < deadline, 'the page replayed its edits on the restarted server');
      await new Promise((resolve) => setTimeout(resolve, 50));
    }
    const restored = await assertPageMatchesServer(page, PILLAR);
    assert.ok(maxDifference(restored.positions, edited.positions) < 1e-4, 'the edit is back on the restarted server');
    await screenshot(page, 'editor-after-restart.png');
    assert.deepEqual(unexpectedErrors(page, [FAILED_WEBSOCKET]), []);
    // The first editor reconnected too: it shows the server's state.
    await waitForEditorReady(editor);
    await assertPageMatchesServer(editor, BUNNY);
    restarted = page;
  });

  test('the axis gizmo moves a control point along one axis', async () => {
    const page = restarted;
    await page.check('input[name="drag-mode"][value="gizmo"]');
    const point = await grabbablePoint(page);
    await page.mouse.click(point.x, point.y);
    assert.equal(await page.evaluate(() => window.deformd.viewport.selected), point.id);
    // Find the gizmo's x handle along the screen direction of +x.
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
    assert.ok(handle, 'the gizmo\'s x handle is on screen');
    const before = await assertPageMatchesServer(page, PILLAR);
    await mouseDrag(page, handle, 40 * direction.x, 40 * direction.y, 8);
    const moved = await assertPageMatchesServer(page, PILLAR);
    assert.ok(maxDifference(moved.positions, before.positions) > 0.01, 'the mesh changed');
    const pose = await page.evaluate((id) => window.deformd.controlPoints()[id].position, point.id);
    assert.ok(pose[0] - point.position[0] > 0.01, 'moved along +x');
    assert.ok(Math.abs(pose[1] - point.position[1]) < 1e-6 && Math.abs(pose[2] - point.position[2]) < 1e-6, 'and only along x');
    await page.click('#undo');
    const undone = await assertPageMatchesServer(page, PILLAR);
    assert.equal(maxDifference(undone.positions, before.positions), 0, 'the gizmo drag is one undoable step');
    assert.deepEqual(unexpectedErrors(page, [FAILED_WEBSOCKET]), []);
  });

  test('no console errors on the editor page', () => {
    assert.deepEqual(unexpectedErrors(editor, [FAILED_WEBSOCKET]), []);
  });
});
