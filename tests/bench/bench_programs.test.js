// The benchmark programs of bench/ written in JavaScript run against the server as it is now:
// each one on the test bunny for a second or a few rounds, exiting 0 and printing its figures,
// with no error on deformd's side. They speak the protocol from outside the C++ tree, so a change
// of the protocol that one of them no longer follows shows here (bench_stream's Node server once
// forwarded a METADATA the load tool no longer took, and its comparison measured nothing). The
// figures themselves are not judged: they are docs/BENCHMARKS.md's.
//   DEFORMD_BINARY=build/app/deformd DEFORMD_MESH=build/testdata/bunny.off \
//     node --experimental-websocket --test tests/bench/bench_programs.test.js
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { execFile } from 'node:child_process';
import { promisify } from 'node:util';
import { fileURLToPath } from 'node:url';
import path from 'node:path';

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const binary = process.env.DEFORMD_BINARY;
const mesh = process.env.DEFORMD_MESH;
assert.ok(binary && mesh, 'DEFORMD_BINARY and DEFORMD_MESH must name the server and a mesh file');

/** Runs bench/NAME with `args`; resolves with its standard output (exit status 0 required). */
async function bench(name, args) {
  const { stdout } = await promisify(execFile)(process.execPath,
    ['--experimental-websocket', path.join(root, 'bench', name), ...args],
    { cwd: root, encoding: 'utf8', timeout: 120_000, maxBuffer: 1 << 24 });
  return stdout;
}

test('bench_stream: deformd and the Node server both stream to the load tool, deformd without errors', async () => {
  const out = await bench('bench_stream.mjs', [binary, mesh, '--seconds', '1', '--watchers', '3']);
  const deformd = /^ {2}deformd +([\d.]+) frames\/s .* errors (\d+) +consistent (\w+)$/m.exec(out);
  const node = /^ {2}node ws +([\d.]+) frames\/s .* commands (\d+) /m.exec(out);
  assert.ok(deformd && node, out);
  assert.ok(Number(deformd[1]) > 0, `deformd streamed nothing:\n${out}`);
  assert.equal(deformd[2], '0', out);
  assert.equal(deformd[3], 'true', out);
  assert.ok(Number(node[1]) > 0 && Number(node[2]) > 0, `the Node server's clients streamed nothing:\n${out}`);
});

test('bench_slow_client: a pair of runs without and with the slow client, without errors', async () => {
  const out = await bench('bench_slow_client.mjs', [binary, mesh, '--pairs', '1', '--seconds', '1', '--clients', '2']);
  const pair = /^pair {2}1: without p99 +[\d.]+ \(errors (\d+), .*with p99 +[\d.]+ \(errors (\d+), /m.exec(out);
  assert.ok(pair, out);
  assert.deepEqual([pair[1], pair[2]], ['0', '0'], out);
  assert.match(out, /^median p99 without [\d.]+ ms, with [\d.]+ ms/m);
  assert.match(out, /^largest RSS growth with the slow client: -?[\d.]+ MB/m);
});

test('bench_transport: plain and TLS rounds', async () => {
  const out = await bench('bench_transport.mjs', [binary, mesh, '1']);
  assert.match(out, /^plain: open [\d.]+ ms .* move round trip p50 [\d.]+ ms/m);
  assert.match(out, /^TLS {2}: open [\d.]+ ms .* move round trip p50 [\d.]+ ms/m);
});

test('bench_durability: commands acknowledged, logged and restored', async () => {
  const out = await bench('bench_durability.mjs', [binary, mesh, '50', '1']);
  assert.match(out, /^durable: acknowledged commands\/s/m);
  assert.match(out, /^50 commands logged/m);
  assert.match(out, /restored at revision \d+/);
  assert.match(out, /^restart to ready: [\d. /]+ ms/m);
});

test('bench_browser_editor: the editor opens the mesh and applies an update', async () => {
  const out = await bench('bench_browser_editor.mjs', [binary, mesh, '--runs', '1', '--moves', '1']);
  assert.match(out, /: open to the first frame [\d.]+ ms/);
  assert.match(out, /update of \d+ vertices: [\d.]+ ms/);
});
