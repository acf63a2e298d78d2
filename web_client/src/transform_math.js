// The commands a transform of selected control points sends (PROTOCOL.md 1.2: move, rotate and
// scale of several points about a pivot), and the small rotation sums they need. Pure: no
// three.js, no DOM, so the unit tests run it in Node.

/** The transform modes, in the order the page shows them. */
export const TRANSFORM_MODES = ['move', 'rotate', 'scale'];

/** TransformControls' name of each mode. */
export const GIZMO_MODE = { move: 'translate', rotate: 'rotate', scale: 'scale' };

/**
 * The points a transform of `selection` (control point ids) acts on, and its pivot.
 * The master point is the global handle: a selection that holds it acts on every control point,
 * about the master's position, so the whole mesh moves, turns or scales rigidly (eq. 3 with
 * rows of W summing to 1). Otherwise the selection, about the centroid of its positions.
 * @param {number[]} selection ids (any order; repeats ignored)
 * @param {{id, kind, position}[]} points every control point, indexed by id
 * @returns {{ids: number[], pivot: number[], rigid: boolean}} ids ascending
 */
export function transformTargets(selection, points) {
  const master = points.find((p) => p.kind === 'master');
  const rigid = Boolean(master) && selection.includes(master.id);
  const ids = rigid ? points.map((p) => p.id) : [...new Set(selection)].sort((a, b) => a - b);
  const pivot = rigid ? [...master.position] : centroid(ids.map((id) => points[id].position));
  return { ids, pivot, rigid };
}

/** Mean of [x,y,z] points ([0,0,0] for none). */
export function centroid(positions) {
  const sum = [0, 0, 0];
  for (const p of positions) for (let k = 0; k < 3; ++k) sum[k] += p[k];
  const n = Math.max(1, positions.length);
  return sum.map((s) => s / n);
}

/**
 * A move of every point in `ids` by `delta` from `start` (id -> [x,y,z], the positions when the
 * gesture began): absolute targets (`to`), so a later move of the same gesture supersedes it.
 */
export function moveCommand(ids, start, delta) {
  return { op: 'move', points: ids.map((id) => ({ point: id, to: add(start.get(id), delta) })) };
}

/**
 * A rotate by `angle` radians about `axis`: one point alone turns its frame in place; several
 * turn about `pivot` (positions and frames).
 */
export function rotateCommand(ids, axis, angle, pivot) {
  if (ids.length === 1 && !pivot) return { op: 'rotate', point: ids[0], axis: [...axis], angle };
  return { op: 'rotate', points: [...ids], axis: [...axis], angle, pivot: [...pivot] };
}

/** A scale by `factor` ([fx,fy,fz] in world axes): as rotateCommand, about `pivot` for several. */
export function scaleCommand(ids, factor, pivot) {
  if (ids.length === 1 && !pivot) return { op: 'scale', point: ids[0], factor: [...factor] };
  return { op: 'scale', points: [...ids], factor: [...factor], pivot: [...pivot] };
}

/**
 * Axis and angle of the unit quaternion [x,y,z,w]: angle in [0, pi], axis unit. A rotation by
 * (nearly) nothing gives angle 0 and axis [0,0,1].
 */
export function quaternionToAxisAngle([x, y, z, w]) {
  if (w < 0) [x, y, z, w] = [-x, -y, -z, -w];
  const s = Math.hypot(x, y, z);
  if (s < 1e-12) return { axis: [0, 0, 1], angle: 0 };
  return { axis: [x / s, y / s, z / s], angle: 2 * Math.atan2(s, w) };
}

/** a * b for quaternions [x,y,z,w] (b first, then a). */
export function multiplyQuaternions([ax, ay, az, aw], [bx, by, bz, bw]) {
  return [
    aw * bx + ax * bw + ay * bz - az * by,
    aw * by - ax * bz + ay * bw + az * bx,
    aw * bz + ax * by - ay * bx + az * bw,
    aw * bw - ax * bx - ay * by - az * bz,
  ];
}

/** The inverse of a unit quaternion. */
export function conjugate([x, y, z, w]) { return [-x, -y, -z, w]; }

/** Turns [x,y,z] about `axis` (unit) by `angle` radians (Rodrigues). */
export function rotateVector(v, axis, angle) {
  const c = Math.cos(angle);
  const s = Math.sin(angle);
  const d = dot(axis, v);
  const cross = [axis[1] * v[2] - axis[2] * v[1], axis[2] * v[0] - axis[0] * v[2], axis[0] * v[1] - axis[1] * v[0]];
  return [0, 1, 2].map((k) => v[k] * c + cross[k] * s + axis[k] * d * (1 - c));
}

/**
 * Parses a typed angle: a number with an optional unit, `deg`/`°` (the default) or `rad`
 * ("90", "90°", "-45 deg", "1.5rad"). Returns radians, or null for text that is not an angle.
 */
export function parseAngle(text) {
  const match = /^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?)\s*(°|deg|degrees?|rad|radians?)?\s*$/i.exec(String(text));
  if (!match) return null;
  const value = Number(match[1]);
  if (!Number.isFinite(value)) return null;
  return /^rad/i.test(match[2] ?? '') ? value : (value * Math.PI) / 180;
}

export function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
export function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
export function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
