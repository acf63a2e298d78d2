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
    // Scratch for local updates: a vertex is marked with the stamp of the update that touched it.
    this.stamp = new Uint32Array(vertexCount);
    this.currentStamp = 0;
    this.touched = new Uint32Array(vertexCount);
  }

  /** Computes every normal. positions, normals: 3V floats. */
  computeAll(positions, normals) {
    normals.fill(0);
    const idx = this.indices;
    for (let f = 0; f < idx.length; f += 3) {
      const a = 3 * idx[f], b = 3 * idx[f + 1], c = 3 * idx[f + 2];
      const ux = positions[b] - positions[a], uy = positions[b + 1] - positions[a + 1], uz = positions[b + 2] - positions[a + 2];
      const vx = positions[c] - positions[a], vy = positions[c + 1] - positions[a + 1], vz = positions[c + 2] - positions[a + 2];
      const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      normals[a] += nx; normals[a + 1] += ny; normals[a + 2] += nz;
      normals[b] += nx; normals[b + 1] += ny; normals[b + 2] += nz;
      normals[c] += nx; normals[c + 1] += ny; normals[c + 2] += nz;
    }
    for (let i = 0; i < normals.length; i += 3) normalize(normals, i);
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
      this.currentStamp = 1;
    }
    const stampValue = this.currentStamp;
    const { stamp, touched, faceStart, faces, indices } = this;
    let count = 0;
    for (let k = 0; k < changed.length; ++k) {
      const v = changed[k];
      for (let j = faceStart[v]; j < faceStart[v + 1]; ++j) {
        const f = 3 * faces[j];
        for (let c = 0; c < 3; ++c) {
          const w = indices[f + c];
          if (stamp[w] !== stampValue) {
            stamp[w] = stampValue;
            touched[count++] = w;
          }
        }
      }
    }
    const list = touched.subarray(0, count).sort();
    for (let k = 0; k < count; ++k) {
      const v = list[k];
      let sx = 0, sy = 0, sz = 0;
      for (let j = faceStart[v]; j < faceStart[v + 1]; ++j) {
        const f = 3 * faces[j];
        const a = 3 * indices[f], b = 3 * indices[f + 1], c = 3 * indices[f + 2];
        const ux = positions[b] - positions[a], uy = positions[b + 1] - positions[a + 1], uz = positions[b + 2] - positions[a + 2];
        const vx = positions[c] - positions[a], vy = positions[c + 1] - positions[a + 1], vz = positions[c + 2] - positions[a + 2];
        sx += uy * vz - uz * vy; sy += uz * vx - ux * vz; sz += ux * vy - uy * vx;
      }
      const i = 3 * v;
      normals[i] = sx; normals[i + 1] = sy; normals[i + 2] = sz;
      normalize(normals, i);
    }
    return list;
  }
}

function normalize(n, i) {
  const length = Math.hypot(n[i], n[i + 1], n[i + 2]);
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
