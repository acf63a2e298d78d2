// Words for the stages a precomputing mesh reports (PROTOCOL.md 1.3, `mesh_state`'s `stage`).
export const STAGE_WORDS = {
  queued: 'waiting for its turn',
  read: 'reading the file',
  load: 'loading it from storage',
  voronoi: 'finding Voronoi vertices',
  inside: 'testing which lie inside',
  prune: 'pruning control points',
  weights: 'computing weights',
};
