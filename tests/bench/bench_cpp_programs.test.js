// The C++ benchmark programs of bench/ run on the test bunny (and the small generated meshes
// some of them add): each exits 0 and prints the rows docs/BENCHMARKS.md quotes, every figure a
// finite number. A program that no longer runs, or prints NaN where a figure should be, shows
// here; the figures themselves are not judged.
//   DEFORMD_BENCH_DIR=build/bench DEFORMD_MESH=build/testdata/bunny.off \
//     node --test tests/bench/bench_cpp_programs.test.js
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { execFile } from 'node:child_process';
import { promisify } from 'node:util';
import { mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';

const dir = process.env.DEFORMD_BENCH_DIR;
const mesh = process.env.DEFORMD_MESH;
assert.ok(dir && mesh, 'DEFORMD_BENCH_DIR and DEFORMD_MESH must name the bench programs and a mesh file');
const meshName = path.basename(mesh);

/** Runs DIR/NAME with `args`; resolves with its standard output (exit status 0 required). */
async function bench(name, args) {
  const { stdout } = await promisify(execFile)(path.join(dir, name), args,
    { encoding: 'utf8', timeout: 300_000, maxBuffer: 1 << 24 });
  assert.doesNotMatch(stdout, /\b-?(nan|inf)\b/i, `${name} printed a figure that is not a number:\n${stdout}`);
  return stdout;
}

/** The numbers of a row, after its label. */
function numbers(row) {
  return (row.match(/-?\d+(\.\d+)?(e[-+]?\d+)?/g) ?? []).map(Number);
}

test('bench_precompute: a row for the file and for each generated mesh, ratios to CGAL > 0', async () => {
  const out = await bench('bench_precompute', ['--sizes', '0', mesh]);
  for (const name of [meshName, 'pillar', 'torus', 'sphere']) {
    const row = out.split('\n').find((line) => line.startsWith(name + ' '));
    assert.ok(row, `no row for ${name}:\n${out}`);
    const figures = numbers(row.slice(name.length));
    assert.ok(figures.length >= 14, row);
    assert.ok(figures.slice(-2).every((ratio) => ratio > 0), row);
  }
  assert.match(out, new RegExp(`^${meshName} +1839 `, 'm'));
});

test('bench_twist: the region and update of each axis, on the pillar and the file', async () => {
  const out = await bench('bench_twist', [mesh]);
  for (const label of ['pillar, default', 'pillar, paper d=0.8', `${meshName}, long axis`, `${meshName}, ear`]) {
    const row = out.split('\n').find((line) => line.startsWith(label));
    assert.ok(row, `no row for ${label}:\n${out}`);
    assert.match(row, /region= *[1-9]\d* \| twist_region +[\d.]+ ms .* apply_twist +[\d.]+ ms/, row);
  }
});

test('bench_frames: exact and COMPACT sizes of a scrub step', async () => {
  const out = await bench('bench_frames', [mesh]);
  assert.match(out, new RegExp(`^${meshName}: 1839 vertices, [1-9]\\d* moved`, 'm'));
  assert.match(out, /^ {2}exact POSITIONS: [\d.]+ MB/m);
  assert.match(out, /^ {2}compact: [\d.]+ MB \([\d.]+ B a moved vertex\).* largest error [\d.e-]+ of the box diagonal/m);
});

test('bench_inside: every subdivision level gives the same answers', async () => {
  const out = await bench('bench_inside', ['--levels', '2', mesh]);
  const rows = out.split('\n').filter((line) => /^ {2}robust +\d+x/.test(line));
  assert.equal(rows.length, 3, out);  // 1x, 4x and 16x
  for (const row of rows) assert.match(row, /ns\/query .* differ from 1x 0$/, row);
});

test('bench_mesh_io: validation and reading of the file, also through OpenMesh', async () => {
  const out = await bench('bench_mesh_io', ['--runs', '1', mesh]);
  assert.match(out, /^off +1839 +[\d.]+ +[\d.]+ +\d+ +[\d.]+ +\d+ +[\d.]+%$/m);
  assert.match(out, /^off openmesh +1839 /m);
});

test('bench_deform and bench_editor: per-step figures on generated and subdivided meshes', async () => {
  const deform = await bench('bench_deform', ['--vertices', '2000', '--repeats', '2']);
  assert.match(deform, /master point, translation +\d+ touched, +[\d.]+ us/);
  assert.match(deform, /^memory per vertex \(bytes\): .* total [\d.]+$/m);
  const editor = await bench('bench_editor', ['2000']);
  assert.match(editor, /^mesh: \d+ vertices, 129 control points, precompute \d+ ms$/m);
  assert.match(editor, /^twist: first \(region of [1-9]\d* vertices\) [\d.]+ ms, scrub step median [\d.]+ ms$/m);
});

test('make_scan_mesh: a subdivided, noisy copy that reads back with at least the vertices asked', async () => {
  const out = mkdtempSync(path.join(tmpdir(), 'deformd-scan-'));
  try {
    const file = path.join(out, 'scan.off');
    const printed = await bench('make_scan_mesh', [mesh, file, '5000']);
    const [, vertices, faces] = /: (\d+) vertices, (\d+) faces/.exec(printed) ?? [];
    assert.ok(Number(vertices) >= 5000, printed);
    const header = readFileSync(file, 'utf8').split('\n').slice(0, 2).join(' ');
    assert.match(header, new RegExp(`^OFF\\s+${vertices} ${faces} `), header);
    const again = await bench('bench_mesh_io', ['--runs', '1', file]);
    assert.match(again, new RegExp(`^off +${vertices} `, 'm'));
  } finally {
    rmSync(out, { recursive: true, force: true });
  }
});
