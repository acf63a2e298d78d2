// End-to-end test of the editor across a server crash, in headless Chromium: `deformd serve
// --data-dir DIR` (with an edit token) is killed with SIGKILL and started again on the same
// port and data directory. The open tab reconnects by itself to the same mesh at the same
// revision and positions, sends no edit again, undo goes on through the page, and "Edit log"
// downloads the mesh's commands (fetched with the token), which `deformd apply` replays to the
// server's mesh.
// Run: DEFORMD_BINARY=build/app/deformd node --test tests/e2e/restart.test.js

import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import {
  after, assertEditLog, before, describe, deformdBinary, downloadEditLog, ensureClientBuilt, freshDataDir, getJson, grabbablePoint, launchBrowser,
  maxDifference, mouseDrag, newPage, pageMatchesServer, parseBinaryPlyPositions, randomToken, screenshot,
  serverPositions, sphereObj, startServer, test, waitForEditorReady, withToken,
} from './harness.js';

const MESH = 'ball';
const EDIT = randomToken();
// Chromium logs the attempts to reach the server while it is down.
const SERVER_DOWN = [/WebSocket connection to .* failed/, /Failed to load resource: net::ERR_CONNECTION_REFUSED/];

describe('the editor across a server crash', { timeout: 150_000 }, () => {
  let dataDir;
  let server;
  let browser;
  const meshObj = sphereObj(24, 32);

  before(async () => {
    ensureClientBuilt();
    dataDir = freshDataDir();
    [server, browser] = await Promise.all([startServer({ dataDir, tokens: { edit: EDIT } }), launchBrowser()]);
  });

  after(async () => {
    await browser?.close();
    await server?.stop();
    if (dataDir) fs.rmSync(dataDir, { recursive: true, force: true });
  });

  test('after SIGKILL and a restart the page is back on the same mesh and revision; undo and the edit log work', async (t) => {
    const put = await fetch(`${server.url}/api/meshes/${MESH}?format=obj`, {
      method: 'PUT', headers: withToken(server, { 'Content-Type': 'application/octet-stream' }), body: meshObj,
    });
    assert.equal(put.status, 201, await put.text());

    const page = await newPage(browser.context);
    await page.goto(`${server.url}/?mesh=${MESH}#token=${EDIT}`);
    await waitForEditorReady(page);
    const rest = await pageMatchesServer(page, server, MESH);
    await mouseDrag(page, await grabbablePoint(page), 50, -40);
    const afterFirst = await pageMatchesServer(page, server, MESH);
    await mouseDrag(page, await grabbablePoint(page), -45, 35);
    // Settled: every command the page sent is answered, so acknowledged (durable).
    const edited = await pageMatchesServer(page, server, MESH);
    assert.ok(afterFirst.revision > rest.revision && edited.revision > afterFirst.revision, 'both drags applied');
    assert.ok(maxDifference(edited.positions, afterFirst.positions) > 0.01, 'the second drag changed the mesh');
    await page.evaluate(() => { window.beforeTheCrash = true; });

    const port = server.port;
    await server.kill();
    await page.waitForFunction(() => window.deformd.status() === 'reconnecting');
    const restartedAt = Date.now();
    server = await startServer({ port, dataDir, tokens: { edit: EDIT } });
    const startedMs = Date.now() - restartedAt;
    await page.waitForFunction((revision) => {
      const d = window.deformd;
      return d.status() === 'open' && d.meshState() === 'ready' && d.revision() === revision &&
        !document.querySelector('#overlay:not([hidden])');
    }, edited.revision, { timeout: 30_000 });
    t.diagnostic(`server up ${startedMs} ms after the restart began, the page back at revision ${edited.revision} after ${Date.now() - restartedAt} ms`);
    assert.equal(await page.evaluate(() => window.beforeTheCrash), true, 'the page reconnected by itself (no reload)');
    await page.waitForFunction((revision) => document.getElementById('readout').textContent.startsWith(`rev ${revision} `), edited.revision);
    const back = await pageMatchesServer(page, server, MESH);
    assert.equal(back.revision, edited.revision, 'the same revision');
    assert.equal(maxDifference(back.positions, edited.positions), 0, 'the same positions');
    // Nothing waits to be sent again: every command the page sent is answered, and the server
    // is still at the revision of the crash.
    assert.equal(await page.evaluate(() => window.deformd.idle()), true, 'the page has nothing unanswered');
    assert.equal(await page.evaluate(() => window.deformd.client.pendingCount), 0);
    assert.equal((await getJson(server, `/api/meshes/${MESH}`)).revision, edited.revision, 'no edit was sent again');
    assert.equal(await page.locator('#toasts .toast.warning, #toasts .toast.error').count(), 0, 'no warning: nothing was lost');
    await screenshot(page, 'editor-after-crash.png');

    await page.click('#undo');
    const undone = await pageMatchesServer(page, server, MESH);
    assert.equal(undone.revision, edited.revision + 1, 'undo is a new revision');
    assert.equal(maxDifference(undone.positions, afterFirst.positions), 0, 'undo after the restart takes back the second drag');

    // The edit log, fetched with the token and saved from memory (a link cannot send it).
    assert.equal(await page.isVisible('#download-history'), true, 'a stored mesh offers its edit log');
    const log = await downloadEditLog(page);
    assert.equal(log.fileName, `${MESH}-edits.jsonl`);
    const revisions = assertEditLog(log.records);
    assert.equal(revisions.at(-1), undone.revision, `the log ends with the undo: ${revisions.join(' ')}`);
    assert.equal(log.records.at(-1).op, 'undo');
    assert.ok(!page.requestUrls.some((url) => url.split('#')[0].includes(EDIT)), 'no request URL holds the token');
    assert.deepEqual(page.errors.filter((text) => !SERVER_DOWN.some((pattern) => pattern.test(text))), []);

    // Replayed offline on the uploaded file, the log gives the server's mesh.
    const work = fs.mkdtempSync(path.join(os.tmpdir(), 'deformd-e2e-apply-'));
    try {
      fs.writeFileSync(path.join(work, 'ball.obj'), meshObj);
      fs.writeFileSync(path.join(work, 'edits.jsonl'), log.text);
      execFileSync(deformdBinary(), ['apply', path.join(work, 'ball.obj'), '--commands', path.join(work, 'edits.jsonl'), '--out', path.join(work, 'out.ply')],
        { stdio: ['ignore', 'pipe', 'pipe'], timeout: 60_000 });
      const replayed = parseBinaryPlyPositions(fs.readFileSync(path.join(work, 'out.ply')));
      const difference = maxDifference(replayed, await serverPositions(server, MESH));
      assert.ok(difference < 1e-5, `deformd apply of the log gives the server's positions (largest difference ${difference})`);
    } finally {
      fs.rmSync(work, { recursive: true, force: true });
    }
    await page.close();
  });

  test('a server that keeps nothing (--ephemeral) offers no edit log', async () => {
    const ephemeral = await startServer({ args: ['--ephemeral'] });
    try {
      const page = await newPage(browser.context);
      await page.goto(`${ephemeral.url}/?mesh=pillar`);
      await waitForEditorReady(page);
      await page.waitForSelector('#download-history', { state: 'hidden' });
      assert.equal(await page.isVisible('#download-obj'), true, 'the mesh downloads stay');
      const answer = await fetch(`${ephemeral.url}/api/meshes/pillar/history`);
      assert.equal(answer.status, 404, 'and the server has none');
      await page.close();
    } finally {
      await ephemeral.stop();
    }
  });
});
