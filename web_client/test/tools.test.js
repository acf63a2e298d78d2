// Unit tests of the editor's pure parts for transforms, keys, the weights decoder and
// messages: transform_math.js, keymap.js, influence.js (decodeWeights), messages.js (restates),
// collaboration.js (names).

import assert from 'node:assert/strict';
import { test } from 'node:test';
import { presenceLabel, validName } from '../src/collaboration.js';
import { decodeTwistRegion, decodeWeights } from '../src/influence.js';
import { actionOf, KEY_LAYOUTS, keysFor, shortcuts } from '../src/keymap.js';
import { restates } from '../src/messages.js';
import {
  centroid, conjugate, moveCommand, multiplyQuaternions, parseAngle, quaternionToAxisAngle, rotateCommand,
  rotateVector, scaleCommand, transformTargets,
} from '../src/transform_math.js';

const points = [
  { id: 0, kind: 'outer', position: [1, 0, 0] },
  { id: 1, kind: 'inner', position: [0, 2, 0] },
  { id: 2, kind: 'inner', position: [0, 0, 3] },
  { id: 3, kind: 'master', position: [0.5, 0.5, 0.5] },
];

test('a selection acts on itself about its centroid; with the master, on every point about the master', () => {
  assert.deepEqual(transformTargets([2, 0, 2], points), { ids: [0, 2], pivot: [0.5, 0, 1.5], rigid: false });
  assert.deepEqual(transformTargets([1, 3], points), { ids: [0, 1, 2, 3], pivot: [0.5, 0.5, 0.5], rigid: true });
  assert.deepEqual(centroid([]), [0, 0, 0]);
});

test('commands: one point keeps the single form, several name their points and the pivot', () => {
  assert.deepEqual(rotateCommand([4], [0, 1, 0], 0.5, null), { op: 'rotate', point: 4, axis: [0, 1, 0], angle: 0.5 });
  assert.deepEqual(rotateCommand([4, 6], [0, 1, 0], 0.5, [1, 2, 3]),
    { op: 'rotate', points: [4, 6], axis: [0, 1, 0], angle: 0.5, pivot: [1, 2, 3] });
  assert.deepEqual(scaleCommand([4], [2, 2, 2], null), { op: 'scale', point: 4, factor: [2, 2, 2] });
  assert.deepEqual(scaleCommand([1, 2], [2, 1, 1], [0, 0, 0]), { op: 'scale', points: [1, 2], factor: [2, 1, 1], pivot: [0, 0, 0] });
  const start = new Map([[0, [1, 0, 0]], [2, [0, 0, 3]]]);
  assert.deepEqual(moveCommand([0, 2], start, [0, 1, 0]),
    { op: 'move', points: [{ point: 0, to: [1, 1, 0] }, { point: 2, to: [0, 1, 3] }] });
});

test('quaternion increments: composing the steps sent gives the total turn', () => {
  const q = (axis, angle) => {
    const n = Math.hypot(...axis);
    const s = Math.sin(angle / 2) / n;
    return [axis[0] * s, axis[1] * s, axis[2] * s, Math.cos(angle / 2)];
  };
  const total = q([0.3, 1, -0.2], 1.1);
  const half = q([0.3, 1, -0.2], 0.4);
  const step = multiplyQuaternions(total, conjugate(half));
  const { axis, angle } = quaternionToAxisAngle(step);
  assert.ok(Math.abs(angle - 0.7) < 1e-12, `angle ${angle}`);
  const unit = [0.3, 1, -0.2].map((c) => c / Math.hypot(0.3, 1, -0.2));
  for (let k = 0; k < 3; ++k) assert.ok(Math.abs(axis[k] - unit[k]) < 1e-12);
  // A negative w is the same turn: the angle stays in [0, pi].
  const flipped = quaternionToAxisAngle(total.map((c) => -c));
  assert.ok(Math.abs(flipped.angle - 1.1) < 1e-12);
  assert.deepEqual(quaternionToAxisAngle([0, 0, 0, 1]), { axis: [0, 0, 1], angle: 0 });
  const turned = rotateVector([1, 0, 0], [0, 0, 1], Math.PI / 2);
  assert.ok(Math.abs(turned[0]) < 1e-15 && Math.abs(turned[1] - 1) < 1e-15);
});

test('typed angles: degrees by default, degree signs and radians', () => {
  assert.equal(parseAngle('90'), Math.PI / 2);
  assert.equal(parseAngle(' -45 ° '), -Math.PI / 4);
  assert.equal(parseAngle('180deg'), Math.PI);
  assert.equal(parseAngle('1.5 rad'), 1.5);
  assert.equal(parseAngle('1e1'), Math.PI / 18);
  for (const bad of ['', 'abc', '90 turns', '1e400', '--1', '90°°']) assert.equal(parseAngle(bad), null, bad);
});

test('keys: each layout maps its mode keys, every action has a key, no key means two actions', () => {
  const press = (key, mods = {}) => ({ key, code: mods.code ?? '', ctrlKey: false, metaKey: false, shiftKey: false, altKey: false, ...mods });
  assert.equal(actionOf(press('g')), 'mode-move');
  assert.equal(actionOf(press('r')), 'mode-rotate');
  assert.equal(actionOf(press('s')), 'mode-scale');
  assert.equal(actionOf(press('w'), 'threejs'), 'mode-move');
  assert.equal(actionOf(press('e'), 'threejs'), 'mode-rotate');
  assert.equal(actionOf(press('r'), 'threejs'), 'mode-scale');
  assert.equal(actionOf(press('z', { ctrlKey: true })), 'undo');
  assert.equal(actionOf(press('Z', { ctrlKey: true, shiftKey: true })), 'redo');
  assert.equal(actionOf(press('z', { metaKey: true })), 'undo');
  assert.equal(actionOf(press('z')), 'wireframe');
  assert.equal(actionOf(press('Z', { shiftKey: true })), 'flat');
  assert.equal(actionOf(press('?', { shiftKey: true })), 'help');
  assert.equal(actionOf(press('1', { code: 'Numpad1' })), 'view-front');
  assert.equal(actionOf(press('End', { code: 'Numpad1' })), 'view-front', 'numpad without NumLock');
  assert.equal(actionOf(press('1', { code: 'Digit1', ctrlKey: true })), 'view-back');
  assert.equal(actionOf(press('x')), null);
  assert.equal(actionOf(press('g', { ctrlKey: true })), null, 'Ctrl+G is not G');
  for (const layout of Object.keys(KEY_LAYOUTS)) {
    const seen = new Map();
    for (const entry of shortcuts(layout)) {
      assert.ok(entry.keys.length > 0, entry.action);
      assert.notEqual(keysFor(entry.action, layout), '');
      for (const key of entry.keys) {
        const name = JSON.stringify(key);
        assert.ok(!seen.has(name), `${layout}: ${name} is both ${seen.get(name)} and ${entry.action}`);
        seen.set(name, entry.action);
      }
    }
  }
  assert.equal(keysFor('redo'), 'Ctrl+Shift+Z or Ctrl+Y');
});

function weightsBuffer(point, ids, weights, magic = 'DWGT') {
  const buffer = new ArrayBuffer(12 + 8 * ids.length);
  const view = new DataView(buffer);
  [...magic].forEach((c, k) => view.setUint8(k, c.charCodeAt(0)));
  view.setUint32(4, point, true);
  view.setUint32(8, ids.length, true);
  ids.forEach((id, k) => view.setUint32(12 + 4 * k, id, true));
  weights.forEach((w, k) => view.setFloat32(12 + 4 * ids.length + 4 * k, w, true));
  return buffer;
}

test('the weights decoder reads a column and refuses every truncation and bad value', () => {
  const good = weightsBuffer(7, [1, 4, 9], [0.25, 1, 0.5]);
  const column = decodeWeights(good, 10);
  assert.equal(column.point, 7);
  assert.deepEqual([...column.ids], [1, 4, 9]);
  assert.deepEqual([...column.weights], [0.25, 1, 0.5]);
  for (let n = 0; n < good.byteLength; ++n) assert.throws(() => decodeWeights(good.slice(0, n), 10), /weights/, `${n} bytes`);
  const longer = new Uint8Array(good.byteLength + 1);
  longer.set(new Uint8Array(good));
  assert.throws(() => decodeWeights(longer.buffer, 10), /bytes/);
  assert.throws(() => decodeWeights(weightsBuffer(7, [1, 4, 10], [0.2, 0.2, 0.2]), 10), /vertex 10 of 10/);
  assert.throws(() => decodeWeights(weightsBuffer(7, [4, 4], [0.2, 0.2]), 10), /ascending/);
  for (const w of [0, -0.1, 1.5, NaN, Infinity]) {
    assert.throws(() => decodeWeights(weightsBuffer(7, [1], [w]), 10), /not in \(0, 1\]/, String(w));
  }
  const huge = new DataView(weightsBuffer(0, [], []));
  huge.setUint32(8, 0xffffffff, true);
  assert.throws(() => decodeWeights(huge.buffer, 10), /vertices, the mesh has 10/, 'a count beyond the mesh is refused before any allocation');
  const magic = new Uint8Array(weightsBuffer(0, [], []));
  magic[0] = 0x58;
  assert.throws(() => decodeWeights(magic.buffer, 10), /not a DWGT/);
});

test('the twist region decoder reads a DTWR buffer and refuses the rest', () => {
  const good = weightsBuffer(0, [2, 3, 8], [1, 0.5, 0.125], 'DTWR');
  const region = decodeTwistRegion(good, 10);
  assert.deepEqual([...region.ids], [2, 3, 8]);
  assert.deepEqual([...region.weights], [1, 0.5, 0.125]);
  for (let n = 0; n < good.byteLength; ++n) assert.throws(() => decodeTwistRegion(good.slice(0, n), 10), /twist region/, `${n} bytes`);
  assert.throws(() => decodeTwistRegion(weightsBuffer(1, [2], [1], 'DTWR'), 10), /bytes 4..7/);
  assert.throws(() => decodeTwistRegion(weightsBuffer(0, [2], [1]), 10), /not a DTWR/, 'a weights buffer is not a region');
  assert.throws(() => decodeWeights(good, 10), /not a DWGT/);
  assert.throws(() => decodeTwistRegion(weightsBuffer(0, [3, 2], [1, 1], 'DTWR'), 10), /ascending/);
});

test('an error message that only restates its code is not repeated', () => {
  assert.equal(restates('redo: nothing to redo', 'Nothing to redo.'), true);
  assert.equal(restates('Nothing to redo.', 'Nothing to redo.'), true);
  assert.equal(restates('points[0].point: 99 is not a control point', 'Nothing to redo.'), false);
  assert.equal(restates('anything', undefined), false);
});

test('a session name is what the server takes: 1 to 64 bytes of UTF-8, no control characters, trimmed', () => {
  assert.equal(validName('  Ann '), 'Ann');
  assert.equal(validName(''), null);
  assert.equal(validName('   '), null);
  assert.equal(validName('a'.repeat(64)), 'a'.repeat(64));
  assert.equal(validName('a'.repeat(65)), null);
  assert.equal(validName('é'.repeat(32)), 'é'.repeat(32)); // 64 bytes
  assert.equal(validName('é'.repeat(33)), null); // 66 bytes, 33 characters
  for (const control of ['a\u0000b', 'a\u001fb', 'a\u007fb', 'a\u0085b', 'a\u009fb']) assert.equal(validName(control), null);
  assert.equal(validName('a\u00a0b'), 'a\u00a0b');
  assert.equal(presenceLabel(1), 'Only you');
  assert.equal(presenceLabel(3), '3 here');
});
