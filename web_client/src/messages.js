// Error codes (PROTOCOL.md 1.4) in words for the user, and small page-wide notices.

const WORDS = {
  disconnected: 'Not connected to the server.',
  unknown_mesh: 'The server has no mesh of that name.',
  nothing_to_undo: 'Nothing to undo.',
  nothing_to_redo: 'Nothing to redo.',
  not_ready: 'The mesh is not ready yet.',
  mesh_exists: 'A different mesh with that name exists already.',
  bad_mesh: 'The file is not a mesh the server can read.',
  bad_format: 'The server does not accept this file type (use OBJ, OFF, PLY or STL).',
  too_large: 'Too large for the server.',
  too_many_meshes: 'The server holds as many meshes as it may; delete one first.',
  too_many_connections: 'The server has too many connections; try again later.',
  busy: 'The server is busy with this mesh; try again in a moment.',
  internal: 'The server had an internal error.',
  unauthorized: 'The server needs a valid access token.',
  forbidden: 'Not allowed with this access token (it may be view only).',
};

/** A sentence for an error from the client or the HTTP API (its code in words plus its message). */
export function describeError(error) {
  const words = WORDS[error?.code];
  const detail = error?.message && error.message !== words ? error.message : '';
  if (words && detail) return `${words} (${detail})`;
  return words ?? detail ?? String(error);
}

/** Shows a short message in the corner. level: info | warning | error. */
export function toast(message, level = 'info', ms = 4000) {
  const box = document.getElementById('toasts');
  const item = document.createElement('div');
  item.className = `toast ${level}`;
  item.setAttribute('role', level === 'error' ? 'alert' : 'status');
  item.textContent = message;
  box.appendChild(item);
  while (box.children.length > 4) box.firstChild.remove();
  setTimeout(() => item.remove(), ms);
}
