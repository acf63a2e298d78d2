// The editor in Chromium on a mesh file: how long from opening it to the first rendered frame,
// and how long the page takes to apply one update (decode, positions, normals, the vertex
// buffer handed to WebGL), from the editor's own User Timing measures (editor_page.js
// onPositions_). For each MESH: `deformd serve --ephemeral --mesh MESH`, then RUNS times a fresh
// page opens the editor on it; after the first opening, MOVES moves of control points (one at a
// time, by another client over HTTP) and the page's measure of each update.
//
//   node bench/bench_browser_editor.mjs DEFORMD MESH... [--runs N] [--moves N]
//
// Uses the e2e harness (tests/e2e/harness.js: Debian's Chromium, swiftshader WebGL).
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const args = process.argv.slice(2);
const option = (name, fallback) => {
  const at = args.indexOf(name);
  if (at < 0) return fallback;
  const value = Number(args[at + 1]);
  args.splice(at, 2);
  return value;
};
const runs = option('--runs', 3);
const moves = option('--moves', 8);
const [binary, ...meshes] = args;
if (!binary || meshes.length === 0) {
  console.error('usage: node bench/bench_browser_editor.mjs DEFORMD MESH... [--runs N] [--moves N]');
  process.exit(2);
}
process.env.DEFORMD_BINARY = path.resolve(binary);
const harness = await import(path.join(path.dirname(fileURLToPath(import.meta.url)), '..', 'tests', 'e2e', 'harness.js'));
const { editorTimings, ensureClientBuilt, getJson, launchBrowser, newPage, openEditor, postCommands, startServer, waitForMeshReady } = harness;

const median = (values) => {
  const sorted = [...values].sort((a, b) => a - b);
  return sorted.length % 2 ? sorted[(sorted.length - 1) / 2] : (sorted[sorted.length / 2 - 1] + sorted[sorted.length / 2]) / 2;
};

ensureClientBuilt();
const browser = await launchBrowser();
try {
  for (const file of meshes) {
    const id = path.basename(file).replace(/\.[^.]*$/, '');
    const server = await startServer({ args: ['--ephemeral', '--mesh', path.resolve(file)], timeoutMs: 120_000 });
    try {
      await waitForMeshReady(server, id, 600_000);
      const opens = [];
      const updates = [];
      for (let run = 0; run < runs; ++run) {
        const page = await newPage(browser.context);
        page.setDefaultTimeout(120_000);
        await openEditor(page, server, id);
        const { openToFirstFrame } = await editorTimings(page);
        opens.push(openToFirstFrame.ms);
        if (run === 0) {
          const { control_points: controlPoints } = await getJson(server, `/api/meshes/${id}`);
          for (let k = 0; k < moves; ++k) {
            const point = (k * 7) % controlPoints.length;
            const before = await page.evaluate(() => window.deformd.revision());
            const [reply] = await postCommands(server, id, [{ op: 'move', points: [{ id: point, by: [0.01, 0, 0] }] }]);
            await page.waitForFunction((r) => window.deformd.revision() > r, before);
            const { deltas } = await editorTimings(page);
            updates.push({ changed: reply.changed, ms: deltas.at(-1).ms });
          }
        }
        await page.close();
      }
      console.log(`${id}: open to the first frame ${opens.map((ms) => ms.toFixed(0)).join(', ')} ms (median ${median(opens).toFixed(0)})`);
      for (const u of updates) console.log(`  update of ${u.changed} vertices: ${u.ms.toFixed(2)} ms`);
      const big = updates.filter((u) => u.changed >= 15000);
      if (big.length) console.log(`  median of the updates of 15k vertices or more: ${median(big.map((u) => u.ms)).toFixed(2)} ms (${big.length})`);
    } finally {
      await server.stop();
    }
  }
} finally {
  await browser.close();
}
