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
  const detail = error?.message && !restates(error.message, words) ? error.message : '';
  if (words && detail) return `${words} (${detail})`;
  return words ?? detail ?? String(error);
}

/**
 * True when `detail` says no more than `words`: the same text, or the same after an "op: "
 * prefix ("redo: nothing to redo" restates "Nothing to redo.").
 */
export function restates(detail, words) {
  if (!words) return false;
  const plain = (text) => text.toLowerCase().replace(/[^a-z0-9 ]+/g, ' ').replace(/\s+/g, ' ').trim();
  const said = plain(words);
  const text = plain(detail);
  return text === said || text.replace(/^[a-z_]+ /, '') === said;
}

/**
 * Shows a short message in the corner. level: info | warning | error. The same message shown
 * again while it is on screen is counted ("×2") and kept longer, not repeated.
 */
export function toast(message, level = 'info', ms = 4000) {
  const box = document.getElementById('toasts');
  for (const shown of box.children) {
    if (shown.dataset.message !== message || shown.dataset.level !== level) continue;
    const count = Number(shown.dataset.count) + 1;
    shown.dataset.count = String(count);
    shown.textContent = `${message} (×${count})`;
    clearTimeout(Number(shown.dataset.timer));
    shown.dataset.timer = String(setTimeout(() => shown.remove(), ms));
    return;
  }
  const item = document.createElement('div');
  item.dataset.message = message;
  item.dataset.level = level;
  item.dataset.count = '1';
  item.className = `toast ${level}`;
  item.setAttribute('role', level === 'error' ? 'alert' : 'status');
  item.textContent = message;
  box.appendChild(item);
  while (box.children.length > 4) box.firstChild.remove();
  item.dataset.timer = String(setTimeout(() => item.remove(), ms));
}
