// Smooth vertex normals (area-weighted face normals) that can be updated locally: after a
// DELTA only the vertices around the changed ones are recomputed, so a drag costs in
// proportion to the vertices it touches, not to the mesh.

export class VertexNormals {
  /**
   * @param {Uint32Array} indices 3F triangle corners
   * @param {number} vertexCount
   */
  constructor(indices, vertexCount) {
    this.indices = indices;
    this.vertexCount = vertexCount;
    // Vertex -> incident faces, as CSR.
    const start = new Uint32Array(vertexCount + 1);
    for (let k = 0; k < indices.length; ++k) start[indices[k] + 1]++;
    for (let v = 0; v < vertexCount; ++v) start[v + 1] += start[v];
    const faces = new Uint32Array(indices.length);
    const fill = start.slice(0, vertexCount);
    for (let k = 0; k < indices.length; ++k) faces[fill[indices[k]]++] = (k / 3) | 0;
    this.faceStart = start;
    this.faces = faces;
    // Each face's area-weighted normal (3F floats, the cross product of two edges), kept so
    // that a local update recomputes each changed face once and reads the others.
    this.faceNormals = new Float32Array(indices.length);
    // Scratch for local updates: a vertex (a face) is marked with the stamp of the update that
    // touched it.
    this.stamp = new Uint32Array(vertexCount);
    this.faceStamp = new Uint32Array(indices.length / 3);
    this.currentStamp = 0;
    this.touched = new Uint32Array(vertexCount);
  }

  /** Computes every normal. positions, normals: 3V floats. */
  computeAll(positions, normals) {
    normals.fill(0);
    const idx = this.indices;
    for (let f = 0; f < idx.length; f += 3) {
      this.faceNormal_(f, positions);
      const fn = this.faceNormals;
      const nx = fn[f], ny = fn[f + 1], nz = fn[f + 2];
      const a = 3 * idx[f], b = 3 * idx[f + 1], c = 3 * idx[f + 2];
      normals[a] += nx; normals[a + 1] += ny; normals[a + 2] += nz;
      normals[b] += nx; normals[b + 1] += ny; normals[b + 2] += nz;
      normals[c] += nx; normals[c + 1] += ny; normals[c + 2] += nz;
    }
    for (let i = 0; i < normals.length; i += 3) normalize(normals, i);
  }

  /** Recomputes faceNormals at f (3 x the face index) from positions. */
  faceNormal_(f, positions) {
    const idx = this.indices;
    const a = 3 * idx[f], b = 3 * idx[f + 1], c = 3 * idx[f + 2];
    const ux = positions[b] - positions[a], uy = positions[b + 1] - positions[a + 1], uz = positions[b + 2] - positions[a + 2];
    const vx = positions[c] - positions[a], vy = positions[c + 1] - positions[a + 1], vz = positions[c + 2] - positions[a + 2];
    const fn = this.faceNormals;
    fn[f] = uy * vz - uz * vy; fn[f + 1] = uz * vx - ux * vz; fn[f + 2] = ux * vy - uy * vx;
  }

  /**
   * Recomputes the normals of every vertex sharing a face with a changed vertex.
   * @param {Uint32Array} changed vertex ids whose positions changed
   * @returns {Uint32Array} the vertices whose normals were rewritten, ascending
   *   (a view into scratch memory: valid until the next call)
   */
  updateAround(changed, positions, normals) {
    if (++this.currentStamp === 0xffffffff) {
      this.stamp.fill(0);
      this.faceStamp.fill(0);
      this.currentStamp = 1;
    }
    const stampValue = this.currentStamp;
    const { stamp, faceStamp, touched, faceStart, faces, indices, faceNormals: fn } = this;
    // The faces of the changed vertices, each recomputed once, and their corners.
    let count = 0;
    let low = this.vertexCount, high = -1;
    for (let k = 0; k < changed.length; ++k) {
      const v = changed[k];
      for (let j = faceStart[v]; j < faceStart[v + 1]; ++j) {
        const face = faces[j];
        if (faceStamp[face] === stampValue) continue;
        faceStamp[face] = stampValue;
        const f = 3 * face;
        this.faceNormal_(f, positions);
        for (let c = 0; c < 3; ++c) {
          const w = indices[f + c];
          if (stamp[w] !== stampValue) {
            stamp[w] = stampValue;
            touched[count++] = w;
            if (w < low) low = w;
            if (w > high) high = w;
          }
        }
      }
    }
    // Ascending: a pass over the marks of their range (sequential, cheaper than a sort unless
    // the range is far larger than the count), else a sort.
    let list;
    if (count > 0 && high - low < 8 * count) {
      list = touched.subarray(0, count);
      let k = 0;
      for (let w = low; w <= high; ++w) if (stamp[w] === stampValue) list[k++] = w;
    } else {
      list = touched.subarray(0, count).sort();
    }
    for (let k = 0; k < count; ++k) {
      const v = list[k];
      let sx = 0, sy = 0, sz = 0;
      for (let j = faceStart[v]; j < faceStart[v + 1]; ++j) {
        const f = 3 * faces[j];
        sx += fn[f]; sy += fn[f + 1]; sz += fn[f + 2];
      }
      const i = 3 * v;
      normals[i] = sx; normals[i + 1] = sy; normals[i + 2] = sz;
      normalize(normals, i);
    }
    return list;
  }
}

function normalize(n, i) {
  const length = Math.sqrt(n[i] * n[i] + n[i + 1] * n[i + 1] + n[i + 2] * n[i + 2]); // (Math.hypot: slower)
  if (length > 0) {
    n[i] /= length; n[i + 1] /= length; n[i + 2] /= length;
  } else {
    n[i] = 0; n[i + 1] = 1; n[i + 2] = 0;
  }
}

/**
 * Groups ascending vertex ids into [first, last] runs, joining runs closer than `gap`, and at
 * most `maxRuns` of them (beyond that: one run from the first to the last id). Used to upload
 * only the changed parts of a vertex buffer.
 * @returns {number[]} flat [first0, last0, first1, last1, ...]
 */
export function vertexRuns(ids, gap = 32, maxRuns = 32) {
  if (ids.length === 0) return [];
  const runs = [ids[0], ids[0]];
  for (let k = 1; k < ids.length; ++k) {
    const id = ids[k];
    if (id - runs[runs.length - 1] <= gap) {
      runs[runs.length - 1] = id;
    } else {
      if (runs.length >= 2 * maxRuns) return [ids[0], ids[ids.length - 1]];
      runs.push(id, id);
    }
  }
  return runs;
}
