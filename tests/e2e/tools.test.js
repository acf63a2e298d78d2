// End-to-end tests of the editor's tools (web_client/) in headless Chromium against a real
// `deformd serve`: transform modes and their keys, selection (Shift/Ctrl+click, box, all),
// typed and gizmo transforms of several points (one command or one gesture, as the API gives
// them bit for bit), Esc, the master point's rigid transform, the influence view, markers after
// rotates and twists, the camera (front, framing, presets, orthographic, zoom to the cursor),
// the layout at 800x600 and 1280x720, notices, and the GLB download.
// Run: DEFORMD_BINARY=build/app/deformd node --test tests/e2e/tools.test.js
// Screenshots go to test-artifacts/ (or $DEFORMD_TEST_ARTIFACTS).

import assert from 'node:assert/strict';
import fs from 'node:fs';
import { GLTFLoader } from '../../web_client/node_modules/three/examples/jsm/loaders/GLTFLoader.js';
import {
  after, before, beforeEach, describe, downloadEditLog, ensureClientBuilt, findGizmoXHandle, getJson, launchBrowser, maxDifference, mouseDrag, newPage,
  openEditor, pageMatchesServer, postCommands, screenshot, serverPositions, sphereObj, startServer, test, waitForMeshReady,
  withToken,
} from './harness.js';

const BUNNY = 'bunny';
const FAILED_REQUEST = /Failed to load resource: the server responded with a status of 409/;

let server;
let browser;

function unexpectedErrors(page, allowed = []) {
  return page.errors.filter((text) => !allowed.some((pattern) => pattern.test(text)));
}

async function press(page, keys) {
  await page.evaluate(() => document.activeElement?.blur());
  await page.keyboard.press(keys);
}

/** Waits for the next two animation frames (the page sends and draws once per frame). */
function frames(page) {
  return page.evaluate(() => new Promise((resolve) => requestAnimationFrame(() => requestAnimationFrame(() => resolve()))));
}

/** The weights column of control point `point` from the server, decoded here (PROTOCOL.md 3). */
async function serverColumn(mesh, point) {
  const response = await fetch(`${server.url}/api/meshes/${mesh}/weights?point=${point}`, { headers: withToken(server) });
  assert.equal(response.status, 200, `weights of point ${point}`);
  const bytes = Buffer.from(await response.arrayBuffer());
  assert.equal(bytes.subarray(0, 4).toString('latin1'), 'DWGT');
  assert.equal(bytes.readUInt32LE(4), point);
  const n = bytes.readUInt32LE(8);
  assert.equal(bytes.length, 12 + 8 * n);
  const ids = [];
  const weights = [];
  for (let k = 0; k < n; ++k) {
    ids.push(bytes.readUInt32LE(12 + 4 * k));
    weights.push(bytes.readFloatLE(12 + 4 * n + 4 * k));
  }
  return { ids, weights };
}

/** Control points of `kinds` whose markers are on screen and pickable where they are drawn. */
function pickablePoints(page, kinds = ['outer', 'inner'], margin = 60) {
  return page.evaluate(({ kinds, margin }) => {
    const d = window.deformd;
    const rect = d.viewport.canvas.getBoundingClientRect();
    return d.controlPoints().filter((p) => kinds.includes(p.kind))
      .map((p) => ({ id: p.id, kind: p.kind, position: p.position, ...d.pagePositionOf(p.id) }))
      .filter((p) => p.x > rect.left + margin && p.x < rect.right - margin && p.y > rect.top + margin && p.y < rect.bottom - margin)
      .filter((p) => d.viewport.pickControlPoint(p.x, p.y) === p.id)
      .sort((a, b) => a.y - b.y);
  }, { kinds, margin });
}

/** Types the twist axis' ends ({from: [x,y,z], to: [x,y,z]}) into the twist tool's fields. */
async function typeTwistAxis(page, ends) {
  for (const [end, point] of Object.entries(ends)) {
    for (const [k, axis] of ['x', 'y', 'z'].entries()) await page.fill(`#twist-${end}-${axis}`, String(point[k]));
    await page.locator(`#twist-${end}-z`).dispatchEvent('change');
  }
}

/** pivot + R(axis, angle) (p - pivot), in double (Rodrigues). */
function rotatedAbout(p, pivot, axis, angle) {
  const n = Math.hypot(...axis);
  const u = axis.map((c) => c / n);
  const v = p.map((c, k) => c - pivot[k]);
  const cos = Math.cos(angle);
  const sin = Math.sin(angle);
  const d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
  const cross = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
  return [0, 1, 2].map((k) => pivot[k] + v[k] * cos + cross[k] * sin + u[k] * d * (1 - cos));
}

function centroidOf(positions) {
  return [0, 1, 2].map((k) => positions.reduce((sum, p) => sum + p[k], 0) / positions.length);
}

function boxOf(positions) {
  const min = [Infinity, Infinity, Infinity];
  const max = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < positions.length; i += 3) {
    for (let k = 0; k < 3; ++k) {
      min[k] = Math.min(min[k], positions[i + k]);
      max[k] = Math.max(max[k], positions[i + k]);
    }
  }
  return { min, max, diagonal: Math.hypot(...max.map((c, k) => c - min[k])) };
}

describe('editor tools', { timeout: 300_000 }, () => {
  let restObj;
  const pages = [];

  before(async () => {
    ensureClientBuilt();
    [server, browser] = await Promise.all([startServer(), launchBrowser()]);
    const response = await fetch(`${server.url}/api/meshes/${BUNNY}/mesh?format=obj`);
    assert.equal(response.status, 200);
    restObj = await response.text();
  });

  // Each test's pages close before the next test: open tabs drawing with a software GL slow the
  // others down.
  beforeEach(async () => {
    for (const page of pages.splice(0)) await page.close().catch(() => {});
  });

  after(async () => {
    for (const page of pages) await page.close().catch(() => {});
    await browser?.close();
    await server?.stop();
  });

  /** A copy of the bunny's rest shape as mesh `id` (revision 0, its own history). */
  async function ownCopy(id) {
    const put = await fetch(`${server.url}/api/meshes/${id}?format=obj`, {
      method: 'PUT', headers: withToken(server, { 'Content-Type': 'application/octet-stream' }), body: restObj,
    });
    assert.equal(put.status, 201, await put.text());
    return id;
  }

  async function editorOn(mesh, size = { width: 1280, height: 720 }) {
    const page = await newPage(browser.context);
    pages.push(page);
    await page.setViewportSize(size);
    await openEditor(page, server, mesh);
    await page.evaluate(() => localStorage.removeItem('deformd.keys')); // Blender's keys
    return page;
  }

  /** The poses the server holds now: [{id, position, frame}] (its mesh details). */
  async function serverPoses(mesh) {
    const details = await getJson(server, `/api/meshes/${mesh}`);
    return details.control_points.map((p) => ({ id: p.point ?? p.id, position: p.position, frame: p.frame, kind: p.kind }));
  }

  test('the mode keys (G/R/S, or W/E/R) pick the gizmo\'s mode; view and page keys do what the help says', async () => {
    const page = await editorOn(await ownCopy('keys-bunny'));
    const state = () => page.evaluate(() => ({
      pressed: ['move', 'rotate', 'scale'].filter((m) => document.getElementById(`mode-${m}`).getAttribute('aria-pressed') === 'true'),
      gizmo: window.deformd.viewport.gizmo.mode,
    }));
    for (const [key, mode, gizmo] of [['r', 'rotate', 'rotate'], ['s', 'scale', 'scale'], ['g', 'move', 'translate']]) {
      await press(page, key);
      assert.deepEqual(await state(), { pressed: [mode], gizmo }, `key ${key}`);
    }
    // The help lists every shortcut of the table, and switches to the three.js layout.
    await press(page, 'Shift+?');
    await page.waitForSelector('#help-dialog[open]');
    const listed = await page.$$eval('#help-groups dd', (items) => items.map((item) => item.dataset.action));
    assert.ok(listed.includes('mode-move') && listed.includes('view-top') && listed.includes('cancel'), listed.join(' '));
    assert.match(await page.textContent('#help-groups'), /G.*Move mode/s);
    await screenshot(page, 'editor-help.png');
    await page.selectOption('#key-layout', 'threejs');
    assert.match(await page.textContent('#help-groups'), /W\s*Move mode/);
    await page.keyboard.press('Escape');
    await page.waitForFunction(() => !document.getElementById('help-dialog').open);
    for (const [key, mode] of [['e', 'rotate'], ['r', 'scale'], ['w', 'move']]) {
      await press(page, key);
      assert.deepEqual((await state()).pressed, [mode], `three.js key ${key}`);
    }
    assert.match(await page.getAttribute('#mode-rotate', 'title'), /\(E\)/, 'the button names its key');
    await page.evaluate(() => localStorage.removeItem('deformd.keys'));

    const view = () => page.evaluate(() => window.deformd.viewport.viewDirection());
    const near = (a, b) => a.every((c, k) => Math.abs(c - b[k]) < 1e-6);
    for (const [key, direction] of [['1', [0, 0, 1]], ['3', [1, 0, 0]], ['7', [0, 1, 0]], ['Control+1', [0, 0, -1]], ['Control+3', [-1, 0, 0]]]) {
      await press(page, key);
      assert.ok(near(await view(), direction), `${key}: ${await view()}`);
    }
    await press(page, '1');
    await press(page, '5');
    assert.equal(await page.evaluate(() => window.deformd.viewport.camera.isOrthographicCamera === true), true, '5: orthographic');
    assert.equal(await page.getAttribute('#view-ortho', 'aria-pressed'), 'true');
    const ortho = await page.evaluate(() => window.deformd.pixelStats());
    assert.ok(ortho.fraction > 0.05, `the orthographic view shows the mesh (${ortho.fraction})`);
    await screenshot(page, 'editor-orthographic-front.png');
    await press(page, '5');
    assert.equal(await page.evaluate(() => window.deformd.viewport.camera.isPerspectiveCamera === true), true, '5 again: perspective');
    await press(page, 'z');
    assert.equal(await page.evaluate(() => window.deformd.viewport.mesh.material.wireframe), true, 'Z: wireframe');
    await screenshot(page, 'editor-wireframe.png');
    await press(page, 'z');
    await press(page, 'Shift+Z');
    assert.deepEqual(await page.evaluate(() => [window.deformd.viewport.mesh.material.wireframe, window.deformd.viewport.mesh.material.flatShading]), [false, true]);
    await press(page, 't');
    assert.equal(await page.isVisible('#panel'), false, 'T hides the panel');
    assert.equal(await page.getAttribute('#panel-toggle', 'aria-expanded'), 'false');
    await page.click('#panel-toggle');
    assert.equal(await page.isVisible('#panel'), true, 'the Tools button shows it again');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('the first view is the front (+Z); F frames the current shape, period the selection; the wheel zooms to the cursor', async () => {
    const mesh = await ownCopy('camera-bunny');
    const page = await editorOn(mesh);
    const first = await page.evaluate(() => window.deformd.viewport.viewDirection());
    const front = [0, 0.25, 1].map((c) => c / Math.hypot(0, 0.25, 1));
    assert.ok(first.every((c, k) => Math.abs(c - front[k]) < 1e-6), `first view from ${first}`);
    // Move the whole mesh away (the master carries every point): F frames where it is now.
    const poses = await serverPoses(mesh);
    const master = poses.find((p) => p.kind === 'master');
    const rest = await serverPositions(server, mesh);
    const { diagonal } = boxOf(rest);
    await postCommands(server, mesh, { op: 'move', points: poses.map((p) => ({ point: p.id, by: [2 * diagonal, 0, 0] })) });
    const { positions } = await pageMatchesServer(page, server, mesh);
    await press(page, 'f');
    const box = boxOf(positions);
    const target = await page.evaluate(() => window.deformd.viewport.controls.target.toArray());
    for (let k = 0; k < 3; ++k) assert.ok(Math.abs(target[k] - (box.min[k] + box.max[k]) / 2) < 1e-6 * diagonal, `F: target ${target} at the moved box's centre`);
    const stats = await page.evaluate(() => window.deformd.pixelStats());
    assert.ok(stats.fraction > 0.05, 'the moved mesh is in view');
    await page.evaluate((id) => window.deformd.select([id]), master.id);
    await press(page, '.');
    const masterNow = (await serverPoses(mesh)).find((p) => p.kind === 'master').position;
    const onSelection = await page.evaluate(() => window.deformd.viewport.controls.target.toArray());
    for (let k = 0; k < 3; ++k) assert.ok(Math.abs(onSelection[k] - masterNow[k]) < 1e-6 * diagonal, `period: target ${onSelection} at the selected point`);

    // Zoom to the cursor: the point under the cursor stays under it.
    await press(page, 'f');
    const canvas = await page.evaluate(() => {
      const r = window.deformd.viewport.canvas.getBoundingClientRect();
      return { x: r.left + 0.3 * r.width, y: r.top + 0.35 * r.height };
    });
    const under = await page.evaluate(({ x, y }) => {
      const v = window.deformd.viewport;
      return v.pointOnViewPlane(x, y, v.controls.target).toArray();
    }, canvas);
    await page.mouse.move(canvas.x, canvas.y);
    for (let k = 0; k < 3; ++k) {
      await page.mouse.wheel(0, -120);
      await frames(page);
    }
    const after = await page.evaluate((p) => window.deformd.pagePositionOfPoint(p), under);
    const distance = await page.evaluate(() => window.deformd.viewport.camera.position.distanceTo(window.deformd.viewport.controls.target));
    assert.ok(Math.hypot(after.x - canvas.x, after.y - canvas.y) < 3, `the point under the cursor moved to ${JSON.stringify(after)} from ${JSON.stringify(canvas)}`);
    assert.ok(distance > 0, 'zoomed');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('click selects, Shift/Ctrl+click add and remove, Shift+drag selects the points in a box, A all, Alt+A none', async () => {
    const mesh = await ownCopy('select-bunny');
    const page = await editorOn(mesh);
    const selection = () => page.evaluate(() => window.deformd.selection());
    const points = await pickablePoints(page);
    assert.ok(points.length >= 3, 'three points on screen');
    const [a, b, c] = points;
    await page.mouse.click(a.x, a.y);
    assert.deepEqual(await selection(), [a.id]);
    await page.keyboard.down('Shift');
    await page.mouse.click(b.x, b.y);
    await page.keyboard.up('Shift');
    assert.deepEqual(await selection(), [a.id, b.id].sort((x, y) => x - y), 'Shift+click adds');
    await page.keyboard.down('Control');
    await page.mouse.click(c.x, c.y);
    await page.mouse.click(a.x, a.y);
    await page.keyboard.up('Control');
    assert.deepEqual(await selection(), [b.id, c.id].sort((x, y) => x - y), 'Ctrl+click adds and removes');
    assert.match(await page.textContent('#selection-info'), /2 points selected/);
    // An empty click clears; a box adds every shown marker inside it.
    const empty = await page.evaluate(() => {
      const r = window.deformd.viewport.canvas.getBoundingClientRect();
      return { x: r.left + 12, y: r.bottom - 12 };
    });
    await page.mouse.click(empty.x, empty.y);
    assert.deepEqual(await selection(), []);
    const rect = await page.evaluate(() => {
      const r = window.deformd.viewport.canvas.getBoundingClientRect();
      return { left: r.left + 0.3 * r.width, top: r.top + 0.2 * r.height, right: r.left + 0.6 * r.width, bottom: r.top + 0.6 * r.height };
    });
    const inside = await page.evaluate((rect) => {
      const d = window.deformd;
      return d.controlPoints().filter((p) => {
        const at = d.pagePositionOf(p.id);
        return at.x >= rect.left && at.x <= rect.right && at.y >= rect.top && at.y <= rect.bottom;
      }).map((p) => p.id).sort((x, y) => x - y);
    }, rect);
    assert.ok(inside.length >= 3, `the box holds markers (${inside.length})`);
    await page.mouse.move(rect.left - 1, rect.top - 1); // off any marker: a box, not a toggle
    const startsOnMarker = await page.evaluate(({ x, y }) => window.deformd.viewport.pickControlPoint(x, y), { x: rect.left, y: rect.top });
    assert.equal(startsOnMarker, null, 'the box starts on empty space');
    await page.keyboard.down('Shift');
    await mouseDrag(page, { x: rect.left, y: rect.top }, rect.right - rect.left, rect.bottom - rect.top, 6);
    await page.keyboard.up('Shift');
    assert.deepEqual(await selection(), inside, 'the box selects exactly the markers inside it');
    assert.equal(await page.evaluate(() => window.deformd.viewport.controls.enabled), true, 'orbiting works again');
    await screenshot(page, 'editor-box-selection.png');
    await press(page, 'a');
    const all = await page.evaluate(() => window.deformd.controlPoints().map((p) => p.id));
    assert.deepEqual(await selection(), all, 'A: every shown point');
    await page.uncheck('#show-outer');
    const shown = await page.evaluate(() => window.deformd.controlPoints().filter((p) => p.kind !== 'outer').map((p) => p.id));
    assert.deepEqual(await selection(), shown, 'hiding a kind drops its points from the selection');
    await press(page, 'Alt+a');
    assert.deepEqual(await selection(), []);
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('a typed rotate of three points is one command and one history entry, bit for bit what the API gives', async () => {
    const mesh = await ownCopy('typed-bunny');
    const twin = await ownCopy('typed-twin');
    const page = await editorOn(mesh);
    const { positions: rest, revision: startRevision } = await pageMatchesServer(page, server, mesh);
    const poses = await serverPoses(mesh);
    const ids = poses.filter((p) => p.kind === 'inner').slice(0, 3).map((p) => p.id);
    await page.evaluate((ids) => window.deformd.select(ids), ids);
    await press(page, 'r');
    for (const [field, value] of [['x', '0.2'], ['y', '1'], ['z', '0.1']]) await page.fill(`#numeric-rotate-${field}`, value);
    await page.fill('#numeric-rotate-angle', '35°');
    await page.click('#numeric-apply');
    const { positions, revision } = await pageMatchesServer(page, server, mesh);
    assert.equal(revision, startRevision + 1, 'one command');
    const pivot = centroidOf(ids.map((id) => poses[id].position));
    const expected = { op: 'rotate', points: [...ids].sort((a, b) => a - b), axis: [0.2, 1, 0.1], angle: (35 * Math.PI) / 180, pivot };
    const log = await downloadEditLog(page);
    assert.equal(log.records.length, 1);
    const { revision: _r, crc32c: _c, by, ...logged } = log.records[0];
    assert.deepEqual(logged, expected, 'the log holds the command the test expects');
    assert.equal(by, await page.evaluate(() => window.deformd.client.session), 'the log names the page\'s session as its author');
    // The same command through the API on a copy: the same shape, bit for bit.
    await postCommands(server, twin, expected);
    assert.equal(maxDifference(positions, await serverPositions(server, twin)), 0, 'page = API, bit for bit');
    // Markers where the page says: the server's poses, where the turn takes the points.
    const after = await serverPoses(mesh);
    const markers = await page.evaluate((ids) => ids.map((id) => window.deformd.viewport.markerPosition(id).toArray()), ids);
    for (const [k, id] of ids.entries()) {
      assert.deepEqual(markers[k].map(Math.fround), after[id].position, `marker ${id} at the server's pose`);
      const turned = rotatedAbout(poses[id].position, pivot, expected.axis, expected.angle);
      assert.ok(Math.hypot(...turned.map((c, j) => c - after[id].position[j])) < 1e-5, `point ${id} turned about the pivot`);
    }
    await screenshot(page, 'editor-rotate-three-points.png');
    await press(page, 'Control+z');
    const undone = await pageMatchesServer(page, server, mesh);
    assert.equal(maxDifference(undone.positions, rest), 0, 'one undo restores the rest shape bit for bit');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('a gizmo turn of two points is one gesture: one undo restores the rest, its logged commands replay bit for bit', async () => {
    const mesh = await ownCopy('gizmo-rotate-bunny');
    const twin = await ownCopy('gizmo-rotate-twin');
    const page = await editorOn(mesh);
    const { positions: rest } = await pageMatchesServer(page, server, mesh);
    const points = await pickablePoints(page);
    await page.evaluate((ids) => window.deformd.select(ids), [points[0].id, points[1].id]);
    await press(page, 'r');
    // Find a ring of the rotate gizmo: walk out from its centre until a handle is under the pointer.
    const centre = await page.evaluate(() => window.deformd.pagePositionOfPoint(window.deformd.viewport.gizmoTarget.position.toArray()));
    let handle = null;
    for (let r = 20; r < 260 && !handle; r += 3) {
      for (const angle of [0.3, 1.9, 3.5, 5.0]) {
        const at = { x: centre.x + r * Math.cos(angle), y: centre.y + r * Math.sin(angle) };
        await page.mouse.move(at.x, at.y);
        const axis = await page.evaluate(() => window.deformd.viewport.gizmo.axis);
        if (axis === 'X' || axis === 'Y' || axis === 'Z') {
          handle = { ...at, axis, angle };
          break;
        }
      }
    }
    assert.ok(handle, 'a rotate ring is on screen');
    // Along the ring's tangent on screen.
    await mouseDrag(page, handle, -40 * Math.sin(handle.angle), 40 * Math.cos(handle.angle), 10);
    const turned = await pageMatchesServer(page, server, mesh);
    assert.ok(maxDifference(turned.positions, rest) > 1e-4, 'the mesh turned');
    const gesture = await page.evaluate(() => window.deformd.lastTransform());
    assert.equal(gesture.kind, 'rotate');
    assert.ok(gesture.commands.length >= 1 && gesture.commands.every((c) => c.op === 'rotate' && c.points?.length === 2 && c.pivot));
    const log = await downloadEditLog(page);
    assert.equal(log.records.length, gesture.commands.length, 'every command of the gesture is logged');
    const replay = log.records.map(({ revision: _r, crc32c: _c, by: _b, ...command }) => command);
    await postCommands(server, twin, replay);
    assert.equal(maxDifference(turned.positions, await serverPositions(server, twin)), 0, 'replayed through the API: bit for bit');
    await screenshot(page, 'editor-gizmo-rotate.png');
    await page.click('#undo');
    const undone = await pageMatchesServer(page, server, mesh);
    assert.equal(maxDifference(undone.positions, rest), 0, 'the gizmo turn is one history entry');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('Esc during a drag puts the points back and leaves no history entry', async () => {
    const mesh = await ownCopy('escape-bunny');
    const page = await editorOn(mesh);
    const { positions: rest } = await pageMatchesServer(page, server, mesh);
    const [point] = await pickablePoints(page);
    await page.mouse.move(point.x, point.y);
    await page.mouse.down();
    for (let k = 1; k <= 8; ++k) {
      await page.mouse.move(point.x + 8 * k, point.y - 6 * k);
      await frames(page);
    }
    await page.evaluate(() => window.deformd.idle());
    const moved = await serverPositions(server, mesh);
    assert.ok(maxDifference(moved, rest) > 1e-3, 'the drag changed the mesh before Esc');
    await page.keyboard.press('Escape');
    await page.mouse.move(point.x + 80, point.y - 60);
    await page.mouse.up();
    await page.waitForFunction(() => window.deformd.lastTransform()?.restoredBy !== undefined);
    const back = await pageMatchesServer(page, server, mesh);
    assert.equal(maxDifference(back.positions, rest), 0, 'the rest shape, bit for bit');
    assert.equal(await page.evaluate(() => window.deformd.lastTransform().restoredBy), 'undo');
    const pose = (await serverPoses(mesh))[point.id].position;
    assert.deepEqual(pose, point.position, 'the point is back');
    const marker = await page.evaluate((id) => window.deformd.viewport.markerPosition(id).toArray(), point.id);
    assert.deepEqual(marker.map(Math.fround), point.position, 'and so is its marker');
    await press(page, 'Control+z');
    await page.waitForSelector('.toast:has-text("Nothing to undo")');

    // The same for a drag of the gizmo (scale mode: its x handle).
    await page.evaluate((id) => window.deformd.select([id]), point.id);
    await press(page, 's');
    const { direction, handle } = await findGizmoXHandle(page, point);
    assert.ok(handle, 'the scale gizmo\'s x handle is on screen');
    await page.mouse.down();
    for (let k = 1; k <= 6; ++k) {
      await page.mouse.move(handle.x + 10 * k * direction.x, handle.y + 10 * k * direction.y);
      await frames(page);
    }
    await page.evaluate(() => window.deformd.idle());
    assert.ok(maxDifference(await serverPositions(server, mesh), rest) > 0, 'the scale changed the mesh before Esc');
    await page.keyboard.press('Escape');
    await page.mouse.up();
    await page.waitForFunction(() => window.deformd.lastTransform()?.kind === 'scale' && window.deformd.lastTransform()?.restoredBy !== undefined);
    const unscaled = await pageMatchesServer(page, server, mesh);
    assert.equal(maxDifference(unscaled.positions, rest), 0, 'Esc put the frame back: the rest shape, bit for bit');
    assert.deepEqual((await serverPoses(mesh))[point.id].frame, [1, 0, 0, 0, 1, 0, 0, 0, 1]);
    assert.equal(await page.evaluate(() => window.deformd.viewport.gizmoTarget.scale.toArray().join()), '1,1,1', 'the gizmo is back too');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('the master point moves, and turns, the whole mesh rigidly', async () => {
    const mesh = await ownCopy('master-bunny');
    const page = await editorOn(mesh);
    const { positions: rest } = await pageMatchesServer(page, server, mesh);
    const { diagonal } = boxOf(rest);
    const [master] = await pickablePoints(page, ['master'], 20);
    assert.ok(master, 'the master marker is on screen and pickable');
    await page.mouse.click(master.x, master.y);
    assert.match(await page.textContent('#selection-info'), /whole mesh, rigidly/);
    await mouseDrag(page, master, 50, -30, 8);
    const { positions } = await pageMatchesServer(page, server, mesh);
    const d = [0, 1, 2].map((k) => positions[k] - rest[k]);
    assert.ok(Math.hypot(...d) > 0.02 * diagonal, 'the mesh moved');
    let worst = 0;
    for (let i = 0; i < rest.length; i += 3) {
      for (let k = 0; k < 3; ++k) worst = Math.max(worst, Math.abs(positions[i + k] - rest[i + k] - d[k]));
    }
    assert.ok(worst <= 1e-6 * Math.max(1, diagonal), `every vertex moved by the same vector (worst ${worst})`);
    // A typed turn of the master: v' = c + R (v - c) about the master.
    const c = (await serverPoses(mesh)).find((p) => p.kind === 'master').position;
    await press(page, 'r');
    for (const [field, value] of [['x', '0'], ['y', '0'], ['z', '1']]) await page.fill(`#numeric-rotate-${field}`, value);
    await page.fill('#numeric-rotate-angle', '0.5 rad');
    await page.click('#numeric-apply');
    const turned = (await pageMatchesServer(page, server, mesh)).positions;
    worst = 0;
    for (let i = 0; i < rest.length; i += 3) {
      const want = rotatedAbout([positions[i], positions[i + 1], positions[i + 2]], c, [0, 0, 1], 0.5);
      for (let k = 0; k < 3; ++k) worst = Math.max(worst, Math.abs(turned[i + k] - want[k]));
    }
    assert.ok(worst <= 1e-5 * Math.max(1, diagonal), `the mesh turned rigidly about the master (worst ${worst})`);
    await screenshot(page, 'editor-master-turned.png');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('the influence view colours exactly the vertices of the point\'s column and shows its radius', async () => {
    const mesh = await ownCopy('influence-bunny');
    const page = await editorOn(mesh);
    const [a, b] = await pickablePoints(page);
    assert.equal(await page.isChecked('#influence'), false, 'off by default');
    await page.mouse.click(a.x, a.y);
    assert.deepEqual(await page.evaluate(() => window.deformd.influencedVertices()), [], 'nothing coloured while off');
    await press(page, 'i');
    const column = await serverColumn(mesh, a.id);
    await page.waitForFunction((n) => window.deformd.influencedVertices().length === n, column.ids.length);
    assert.deepEqual(await page.evaluate(() => window.deformd.influencedVertices()), column.ids, 'the selected point\'s column');
    const sphere = await page.evaluate(() => {
      const s = window.deformd.viewport.influenceSphere;
      return { visible: s.visible, radius: s.scale.x, centre: s.position.toArray() };
    });
    const radius = (await page.evaluate((id) => window.deformd.client.mesh.controlPoints[id].radius, a.id));
    assert.equal(sphere.visible, true);
    assert.equal(sphere.radius, radius, 'the sphere has the point\'s radius');
    assert.deepEqual(sphere.centre.map(Math.fround), a.position);
    await screenshot(page, 'editor-influence.png');
    // Hovering another point shows its column instead.
    await page.mouse.move(b.x, b.y);
    const other = await serverColumn(mesh, b.id);
    await page.waitForFunction((ids) => JSON.stringify(window.deformd.influencedVertices()) === JSON.stringify(ids), other.ids);
    await page.uncheck('#influence');
    assert.deepEqual(await page.evaluate(() => window.deformd.influencedVertices()), []);
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('after a twist the markers stay at the poses, grey, and a drag moves a point\'s vertices by weight times the drag', async () => {
    const mesh = await ownCopy('twisted-bunny');
    const page = await editorOn(mesh);
    const before = await serverPoses(mesh);
    const { min, max } = boxOf(await serverPositions(server, mesh));
    const from = [(min[0] + max[0]) / 2, min[1], (min[2] + max[2]) / 2];
    const to = [(min[0] + max[0]) / 2, max[1], (min[2] + max[2]) / 2];
    await postCommands(server, mesh, { op: 'twist', from, to, angle: 1.2 });
    const { positions: twisted } = await pageMatchesServer(page, server, mesh);
    await page.waitForSelector('#markers-note:not([hidden])');
    assert.equal(await page.evaluate(() => window.deformd.markersDimmed()), true, 'markers are grey');
    const markers = await page.evaluate(() => window.deformd.controlPoints().map((p) => window.deformd.viewport.markerPosition(p.id).toArray()));
    assert.deepEqual(markers.map((m) => m.map(Math.fround)), before.map((p) => p.position), 'a twist leaves the points where they were');
    await screenshot(page, 'editor-after-twist-markers.png');
    const [point] = await pickablePoints(page);
    await mouseDrag(page, point, 40, -30, 6);
    const { positions } = await pageMatchesServer(page, server, mesh);
    const moved = (await serverPoses(mesh))[point.id].position;
    const d = moved.map((c, k) => c - point.position[k]);
    assert.ok(Math.hypot(...d) > 0, 'the point moved');
    const { ids, weights } = await serverColumn(mesh, point.id);
    const inColumn = new Set(ids);
    let worst = 0;
    ids.forEach((v, j) => {
      for (let k = 0; k < 3; ++k) worst = Math.max(worst, Math.abs(positions[3 * v + k] - twisted[3 * v + k] - weights[j] * d[k]));
    });
    assert.ok(worst < 1e-5, `each vertex of the column moved by its weight times the drag (worst ${worst})`);
    for (let v = 0; v < twisted.length / 3; ++v) {
      if (inColumn.has(v)) continue;
      for (let k = 0; k < 3; ++k) assert.equal(positions[3 * v + k], twisted[3 * v + k], `vertex ${v} outside the column stays`);
    }
    await page.click('#reset');
    await page.waitForFunction(() => !window.deformd.markersDimmed());
    assert.equal(await page.isHidden('#markers-note'), true);
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('the twist tool: a typed angle with units, Shift for 0.1° steps, limits, and the paper region\'s warning with its measured stretch', async () => {
    const mesh = await ownCopy('twist-tool-bunny');
    const page = await editorOn(mesh);
    const { min, max } = boxOf(await serverPositions(server, mesh));
    const centre = [0, 1, 2].map((k) => (min[k] + max[k]) / 2);
    const height = max[1] - min[1];
    const ends = { from: [centre[0], min[1] + 0.2 * height, centre[2]], to: [centre[0], max[1] - 0.2 * height, centre[2]] };
    await typeTwistAxis(page, ends);
    await page.waitForFunction(() => !document.getElementById('twist-angle-text').disabled);
    const lastTwist = async () => {
      await pageMatchesServer(page, server, mesh);
      const log = await downloadEditLog(page);
      return log.records.at(-1);
    };
    await page.fill('#twist-angle-text', '1.5 rad');
    await page.press('#twist-angle-text', 'Enter');
    let twist = await lastTwist();
    assert.equal(twist.op, 'twist');
    assert.equal(twist.end_angle - twist.start_angle, 1.5, 'the typed angle, exactly');
    assert.equal(await page.inputValue('#twist-angle-text'), `${Number((1.5 * 180 / Math.PI).toFixed(6))}°`);
    await page.focus('#twist-angle');
    for (let k = 0; k < 3; ++k) await page.keyboard.press('Shift+ArrowRight');
    twist = await lastTwist();
    const degrees = (1.5 * 180) / Math.PI + 0.3;
    assert.ok(Math.abs((twist.end_angle - twist.start_angle) - (degrees * Math.PI) / 180) < 1e-9, `Shift+arrows: 0.1° steps (${twist.end_angle})`);
    await page.fill('#twist-limit-lo', '0.2');
    await page.locator('#twist-limit-lo').dispatchEvent('change');
    await page.fill('#twist-limit-hi', '0.8');
    await page.locator('#twist-limit-hi').dispatchEvent('change');
    twist = await lastTwist();
    assert.deepEqual(twist.limits, [0.2, 0.8], 'the limits go with the twist');
    await page.fill('#twist-limit-hi', '0.1');
    await page.locator('#twist-limit-hi').dispatchEvent('change');
    await page.fill('#twist-angle-text', '30');
    await page.press('#twist-angle-text', 'Enter');
    assert.match(await page.textContent('#twist-hint'), /limits must be two numbers, the first smaller/);
    await page.fill('#twist-limit-hi', '1');
    await page.locator('#twist-limit-hi').dispatchEvent('change');

    // The paper's region: a warning before the first angle, then the stretch it measured.
    await page.click('#twist-done');
    await page.selectOption('#twist-region', 'paper');
    assert.match(await page.textContent('#twist-warning'), /May tear at the region's edge/);
    await page.fill('#twist-distance', String(0.15 * height));
    await page.locator('#twist-distance').dispatchEvent('change');
    const { positions: before } = await pageMatchesServer(page, server, mesh);
    await page.fill('#twist-angle-text', '120');
    await page.press('#twist-angle-text', 'Enter');
    const { positions: after } = await pageMatchesServer(page, server, mesh);
    assert.ok(maxDifference(after, before) > 0, 'the paper twist changed the mesh');
    const triangles = await page.evaluate(() => Array.from(window.deformd.client.mesh.triangles));
    let stretch = 1;
    for (let f = 0; f < triangles.length; f += 3) {
      for (let e = 0; e < 3; ++e) {
        const [a, b] = [triangles[f + e], triangles[f + ((e + 1) % 3)]];
        const d = (p) => Math.hypot(p[3 * a] - p[3 * b], p[3 * a + 1] - p[3 * b + 1], p[3 * a + 2] - p[3 * b + 2]);
        if (d(before) > 0) stretch = Math.max(stretch, d(after) / d(before));
      }
    }
    assert.ok(stretch > 1.01, `the paper twist stretched edges (${stretch})`);
    await page.waitForFunction((s) => Math.abs((window.deformd.twist.stretch?.value ?? 0) - s) < 1e-9, stretch);
    assert.match(await page.textContent('#twist-warning'), new RegExp(`Largest edge stretch: ${stretch.toFixed(2)}×`));
    await screenshot(page, 'editor-twist-paper-warning.png');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('the twist tool shows the region before the first angle: the vertices the server names, coloured; the twist then moves no other', async () => {
    const mesh = await ownCopy('twist-preview-bunny');
    const page = await editorOn(mesh);
    const { min, max } = boxOf(await serverPositions(server, mesh));
    const centre = [0, 1, 2].map((k) => (min[k] + max[k]) / 2);
    const height = max[1] - min[1];
    const ends = { from: [centre[0], min[1] + 0.1 * height, centre[2]], to: [centre[0], max[1] - 0.3 * height, centre[2]] };
    await typeTwistAxis(page, ends);
    const shown = async () => {
      await page.waitForFunction(() => window.deformd.twist.preview !== null && document.getElementById('twist-hint').textContent.includes('would turn'));
      return page.evaluate(() => ({ region: Array.from(window.deformd.twist.preview.ids), coloured: window.deformd.viewport.influencedVertices(), hint: document.getElementById('twist-hint').textContent }));
    };
    // What the page shows is what the server answers for the same twist, and what it colours.
    const regionOf = async (options) => {
      const response = await fetch(`${server.url}/api/meshes/${mesh}/twist-region`, {
        method: 'POST', headers: withToken(server, { 'Content-Type': 'application/json' }),
        body: JSON.stringify({ op: 'twist', from: ends.from, to: ends.to, angle: 0, ...options }),
      });
      if (response.status !== 200) assert.fail(`twist-region: ${response.status} ${await response.text()}`);
      const bytes = new DataView(await response.arrayBuffer());
      const n = bytes.getUint32(8, true);
      return Array.from({ length: n }, (_, k) => bytes.getUint32(12 + 4 * k, true));
    };
    let seen = await shown();
    const auto = await regionOf({ region: { mode: 'auto' }, limits: [0, 1], ramp: 'linear' });
    assert.ok(auto.length > 0);
    assert.deepEqual(seen.region, auto, 'the page\'s preview is the server\'s region');
    assert.deepEqual(seen.coloured, auto, 'exactly the region is coloured');
    assert.match(seen.hint, new RegExp(`^${auto.length} vertices would turn`));
    await screenshot(page, 'editor-twist-preview.png');

    // Other options: the preview follows them.
    await page.selectOption('#twist-region', 'paper');
    await page.fill('#twist-distance', String(0.1 * height));
    await page.locator('#twist-distance').dispatchEvent('change');
    const paper = await regionOf({ region: { mode: 'paper', distance: 0.1 * height } });
    await page.waitForFunction((n) => window.deformd.twist.preview?.ids.length === n, paper.length);
    seen = await shown();
    assert.deepEqual(seen.region, paper);
    assert.deepEqual(seen.coloured, paper);
    assert.notDeepEqual(paper, auto);

    // The first angle: the preview goes, and the twist moves region vertices only.
    const { positions: before } = await pageMatchesServer(page, server, mesh);
    await page.fill('#twist-angle-text', '40');
    await page.press('#twist-angle-text', 'Enter');
    await page.waitForFunction(() => window.deformd.twist.preview === null);
    const { positions: after } = await pageMatchesServer(page, server, mesh);
    const inRegion = new Set(paper);
    let moved = 0;
    for (let v = 0; v < before.length / 3; ++v) {
      const changed = [0, 1, 2].some((k) => before[3 * v + k] !== after[3 * v + k]);
      if (changed) ++moved;
      assert.ok(!changed || inRegion.has(v), `vertex ${v} moved outside the previewed region`);
    }
    assert.ok(moved > 0);
    assert.deepEqual(await page.evaluate(() => window.deformd.viewport.influencedVertices()), [], 'no colours once the twist is applied');
    // "New twist": the next twist's region on the twisted mesh is shown again.
    await page.click('#twist-done');
    seen = await shown();
    assert.deepEqual(seen.region, await regionOf({ region: { mode: 'paper', distance: 0.1 * height } }));
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('two editors: each sees who else is here by name, the history names who made each entry, the other\'s undo says what it undid', async () => {
    const mesh = await ownCopy('shared-bunny');
    const ann = await editorOn(mesh);
    const bob = await newPage(browser.context);
    pages.push(bob);
    await bob.setViewportSize({ width: 1280, height: 720 });
    await openEditor(bob, server, mesh);
    const annSession = await ann.evaluate(() => window.deformd.client.session);
    const bobSession = await bob.evaluate(() => window.deformd.client.session);
    // Each names itself in the History dialog's field (the two tabs share localStorage, so one
    // after the other); the presence pushes carry the names to the other tab.
    for (const [page, name] of [[ann, 'Ann'], [bob, 'Bob']]) {
      await press(page, 'h');
      await page.waitForSelector('#history-dialog[open]');
      await page.fill('#session-name', name);
      await page.press('#session-name', 'Enter');
      await page.click('#history-close');
      await page.waitForFunction(() => !document.querySelector('#history-dialog').open);
    }
    for (const [page, other] of [[ann, 'Bob'], [bob, 'Ann']]) {
      await page.waitForFunction((o) => document.querySelector('#presence-button').textContent === '2 here' &&
        document.querySelector('#presence-button').title.includes(o), other);
    }
    assert.deepEqual(await ann.evaluate(() => window.deformd.client.presence.map((s) => s.name).sort()), ['Ann', 'Bob']);

    // Ann moves a point, Bob twists: two entries, each with its author.
    const poses = await serverPoses(mesh);
    await ann.evaluate((id) => window.deformd.client.move([{ point: id, by: [0, 0.05, 0] }]), poses[0].id);
    const { min, max } = boxOf(await serverPositions(server, mesh));
    const axis = [[(min[0] + max[0]) / 2, min[1], (min[2] + max[2]) / 2], [(min[0] + max[0]) / 2, max[1], (min[2] + max[2]) / 2]];
    await bob.evaluate(([from, to]) => window.deformd.client.twist(from, to, 0.8), axis);
    await pageMatchesServer(ann, server, mesh);
    await press(ann, 'h');
    await ann.waitForSelector('#history-dialog[open]');
    await ann.waitForFunction(() => document.querySelectorAll('#history-undo li').length === 2);
    const listed = await ann.$$eval('#history-undo li', (items) => items.map((i) => ({ op: i.dataset.op, by: i.dataset.by, text: i.textContent })));
    assert.deepEqual(listed.map(({ op, by }) => ({ op, by })), [{ op: 'twist', by: bobSession }, { op: 'move', by: annSession }], 'newest first, with authors');
    assert.match(listed[0].text, /Bob/);
    assert.match(listed[1].text, /you/);
    assert.deepEqual(await ann.$$eval('#presence-list li', (items) => items.map((i) => i.textContent)), ['Ann (you)', 'Bob']);
    const entries = await getJson(server, `/api/meshes/${mesh}/entries`);
    assert.deepEqual(entries.undo.map((e) => [e.op, e.by]), [['move', annSession], ['twist', bobSession]]);
    await screenshot(ann, 'editor-history.png');

    // Ann undoes: it is Bob's twist (the history is shared), and Bob is told so.
    await press(ann, 'Control+z');
    await bob.waitForSelector('.toast:has-text("Ann undid your twist")');
    await ann.waitForSelector('.toast:has-text("Undid Bob\'s twist")');
    await ann.waitForFunction(() => document.querySelectorAll('#history-redo li').length === 1);
    assert.equal(await ann.getAttribute('#history-redo li', 'data-op'), 'twist');
    assert.equal(await ann.$$eval('#history-undo li', (items) => items.length), 1);
    await screenshot(bob, 'editor-undo-notice.png');
    assert.deepEqual(unexpectedErrors(ann), []);
    assert.deepEqual(unexpectedErrors(bob), []);

    // Bob leaves: Ann is alone again.
    await bob.close();
    await ann.waitForFunction(() => document.querySelector('#presence-button').textContent === 'Only you');
    assert.deepEqual(await ann.$$eval('#presence-list li', (items) => items.map((i) => i.textContent)), ['Ann (you)']);
  });

  test('markers stay readable from 100 to 5,000 control points: big enough to see, small enough to see the mesh', async () => {
    const radii = {};
    for (const [count, rings, segments] of [[100, 30, 40], [5000, 60, 100]]) {
      const id = `markers-${count}`;
      const put = await fetch(`${server.url}/api/meshes/${id}?format=obj&inner=${count / 2}&outer=${count / 2}`, {
        method: 'PUT', headers: withToken(server, { 'Content-Type': 'application/octet-stream' }), body: sphereObj(rings, segments),
      });
      assert.equal(put.status, 201, await put.text());
      await waitForMeshReady(server, id, 120_000);
      const page = await editorOn(id);
      const seen = await page.evaluate(() => {
        const d = window.deformd;
        const v = d.viewport;
        const points = d.controlPoints();
        // A marker's radius on screen at each point's distance, and how much of the mesh's
        // drawing the markers change.
        let smallest = Infinity;
        for (const p of points) {
          const at = v.markerPosition(p.id);
          const a = v.toPage(at);
          const b = v.toPage(at.clone().add(v.camera.up.clone().normalize().multiplyScalar(v.markerRadius)));
          smallest = Math.min(smallest, Math.hypot(a.x - b.x, a.y - b.y));
        }
        return { count: points.length, smallest, covered: v.meshCoveredFraction() };
      });
      assert.ok(seen.count > count, `${seen.count} control points`);
      assert.ok(seen.smallest >= 1.2, `${count} points: the smallest marker is ${seen.smallest.toFixed(2)} px in radius`);
      console.log(`# ${count} points: smallest marker ${seen.smallest.toFixed(2)} px, markers change ${(100 * seen.covered).toFixed(1)}% of the mesh's pixels`);
      assert.ok(seen.covered <= 0.25, `${count} points: markers change ${(100 * seen.covered).toFixed(1)}% of the mesh's pixels`);
      radii[count] = seen.smallest;
      await screenshot(page, `editor-${count}-points.png`);
      assert.deepEqual(unexpectedErrors(page), []);
    }
    assert.ok(radii[100] > 1.5 * radii[5000], 'markers shrink as the points grow');
  });

  test('the layout: nothing overflows its box at 800x600 and 1280x720, the panel needs no scrolling at 1280x720', async () => {
    const mesh = await ownCopy('layout-bunny');
    const page = await editorOn(mesh, { width: 1280, height: 720 });
    const overflow = () => page.evaluate(() => {
      const problems = [];
      const text = document.createElement('span');
      text.style.position = 'absolute';
      text.style.visibility = 'hidden';
      document.body.appendChild(text);
      for (const el of document.querySelectorAll('.topbar *, #panel *, .view-tools *')) {
        const rect = el.getBoundingClientRect();
        if (rect.width === 0 && rect.height === 0) continue;
        const name = el.id ? `#${el.id}` : `${el.tagName.toLowerCase()}.${el.className}`;
        // Sideways nothing may leave the window; downwards only the panel's content (it scrolls).
        const below = rect.bottom > innerHeight + 0.5 && !el.closest('#panel');
        if (rect.left < -0.5 || rect.top < -0.5 || rect.right > innerWidth + 0.5 || below) problems.push(`${name} leaves the window`);
        const parent = el.parentElement;
        const box = parent.getBoundingClientRect();
        const clipped = !['visible'].includes(getComputedStyle(parent).overflowX) || parent.id === 'panel';
        if (clipped && (rect.left < box.left - 0.5 || rect.right > box.right + 0.5)) problems.push(`${name} overflows ${parent.id || parent.tagName} sideways`);
        // A long mesh id may end in an ellipsis: its title holds it whole.
        const ellipsis = getComputedStyle(el).textOverflow === 'ellipsis' && el.title === el.textContent;
        if (el.scrollWidth > el.clientWidth + 1 && getComputedStyle(el).overflowX !== 'visible' && !ellipsis) problems.push(`${name} cuts its content`);
        if (el.tagName === 'SELECT' || (el.tagName === 'INPUT' && (el.type === 'text' || el.type === 'number')) || el.tagName === 'BUTTON') {
          const style = getComputedStyle(el);
          text.style.font = style.font;
          text.style.whiteSpace = 'pre';
          text.textContent = el.tagName === 'SELECT' ? el.selectedOptions[0]?.textContent ?? '' : el.tagName === 'BUTTON' ? el.textContent.trim() : el.value;
          const room = el.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight) - (el.tagName === 'SELECT' ? 20 : 0);
          if (text.getBoundingClientRect().width > room + 0.5) problems.push(`${name} cuts its text "${text.textContent}"`);
        }
      }
      text.remove();
      const panel = document.getElementById('panel');
      return { problems, panelScrolls: panel.offsetParent !== null && panel.scrollHeight > panel.clientHeight };
    });
    // A selection: the position fields hold the selection's centre.
    const poses = await serverPoses(mesh);
    await page.evaluate((ids) => window.deformd.select(ids), poses.slice(0, 3).map((p) => p.id));
    assert.notEqual(await page.inputValue('#numeric-move-x'), '');
    const at1280 = await overflow();
    assert.deepEqual(at1280.problems, [], '1280x720');
    assert.equal(at1280.panelScrolls, false, 'every tool reachable without scrolling at 1280x720');
    for (const mode of ['rotate', 'scale']) { // the other numeric rows
      await page.click(`#mode-${mode}`);
      assert.deepEqual((await overflow()).problems, [], `1280x720, ${mode}`);
      assert.equal((await overflow()).panelScrolls, false, `no scrolling at 1280x720 in ${mode} mode`);
    }
    await page.click('#mode-move');
    // With the notes a twist shows: the paper region's warning, the grey points' note.
    await page.selectOption('#twist-region', 'paper');
    await page.evaluate(() => { document.getElementById('markers-note').hidden = false; });
    const noted = await overflow();
    assert.deepEqual(noted.problems, [], '1280x720 with the notes');
    assert.equal(noted.panelScrolls, false, 'no scrolling at 1280x720 with the notes shown');
    await page.selectOption('#twist-region', 'auto');
    await page.evaluate(() => { document.getElementById('markers-note').hidden = true; });
    await screenshot(page, 'editor-1280x720.png');
    await page.setViewportSize({ width: 800, height: 600 });
    await frames(page);
    for (const expanded of ['false', 'true']) { // collapsed, then open
      if (await page.getAttribute('#panel-toggle', 'aria-expanded') !== expanded) await page.click('#panel-toggle');
      await frames(page);
      assert.equal(await page.isVisible('#panel'), expanded === 'true');
      assert.deepEqual((await overflow()).problems, [], `800x600, panel ${expanded === 'true' ? 'open' : 'collapsed'}`);
    }
    const open = await overflow();
    assert.deepEqual(open.problems, [], '800x600 with the panel open');
    const share = await page.evaluate(() => document.getElementById('panel').getBoundingClientRect().width / innerWidth);
    assert.ok(share <= 0.33, `the panel takes ${(100 * share).toFixed(0)}% of 800 px`);
    await screenshot(page, 'editor-800x600.png');
    assert.deepEqual(unexpectedErrors(page), []);
  });

  test('a notice shown again is counted, and an error that restates its code says it once', async () => {
    const mesh = await ownCopy('notice-bunny');
    const page = await editorOn(mesh);
    await press(page, 'Control+Shift+Z');
    await page.waitForSelector('.toast');
    await press(page, 'Control+Shift+Z');
    await page.waitForSelector('.toast:has-text("×2")');
    const toasts = await page.$$eval('.toast', (items) => items.map((item) => item.textContent));
    assert.deepEqual(toasts, ['Nothing to redo. (×2)']);
    assert.deepEqual(unexpectedErrors(page, [FAILED_REQUEST]), []);
  });

  test('the GLB download is the current shape: three.js GLTFLoader reads the page\'s positions', async () => {
    const mesh = await ownCopy('glb-bunny');
    const page = await editorOn(mesh);
    await postCommands(server, mesh, { op: 'move', points: [{ point: 0, by: [0.01, 0.02, 0] }] });
    const { positions } = await pageMatchesServer(page, server, mesh);
    const [download] = await Promise.all([page.waitForEvent('download'), page.click('#download-glb')]);
    assert.match(download.suggestedFilename(), new RegExp(`^${mesh}(-r\\d+)?\\.glb$`));
    const bytes = fs.readFileSync(await download.path());
    const buffer = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
    const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, '', resolve, reject));
    const meshes = [];
    gltf.scene.traverse((object) => { if (object.isMesh) meshes.push(object); });
    assert.equal(meshes.length, 1);
    assert.deepEqual(Array.from(meshes[0].geometry.attributes.position.array), Array.from(positions));
    assert.equal(meshes[0].geometry.attributes.normal.count, positions.length / 3, 'with normals');
    assert.deepEqual(unexpectedErrors(page), []);
  });
});
