// The mesh's history (shared by every editor: Undo takes back the newest entry, whoever made
// it; GET /api/meshes/{id}/entries), notices when another client's undo or redo takes back
// or brings again an entry, naming it and who made it, and who has the mesh open (the server's
// presence pushes), under the names they chose.

import { toast } from './messages.js';

const REFRESH_MS = 250;
const NAME_KEY = 'deformd.name';
const MAX_NAME_BYTES = 64;

/** The name this browser gave itself (localStorage), or null. */
export function storedName() {
  try {
    return validName(localStorage.getItem(NAME_KEY) ?? '') ?? null;
  } catch {
    return null;
  }
}

/** `text` trimmed if the server takes it as a name (1 to 64 bytes, no control characters), else null. */
export function validName(text) {
  const name = String(text).trim();
  if (!name || new TextEncoder().encode(name).length > MAX_NAME_BYTES) return null;
  return /[\u0000-\u001f\u007f-\u009f]/.test(name) ? null : name;
}

/** How the presence button reads: "Only you", "2 here", ... */
export function presenceLabel(count) {
  return count <= 1 ? 'Only you' : `${count} here`;
}

/**
 * How a history entry reads: "Ann's twist (3 commands, revision 12)".
 * @param {{revision, op, commands, by}} entry
 * @param {(by) => string} whose "your", "Ann's", "s5's", "an HTTP client's", ...
 */
export function describeEntry(entry, whose) {
  const count = entry.commands > 1 ? `${entry.commands} commands, ` : '';
  return `${whose(entry.by)} ${entry.op} (${count}revision ${entry.revision})`;
}

export class Collaboration {
  constructor({ client, api, meshId, signal }) {
    Object.assign(this, { client, api, meshId });
    this.entries = null; // the last GET entries
    this.names = new Map(); // session id -> name, of everyone seen here (kept after they leave)
    this.el = (id) => document.getElementById(id);
    const on = (type, fn) => client.addEventListener(type, (event) => fn(event.detail), { signal });
    // The history is asked for only while the mesh is ready: from its METADATA, which comes on
    // every (re)open once it is, until the connection goes. Before, a refresh due from the last
    // edits could reach a restarted server still restoring the mesh (409 not_ready).
    this.meshReady = false;
    on('status', ({ status }) => {
      if (status !== 'open') this.meshReady = false;
    });
    on('metadata', () => {
      this.meshReady = true;
      this.refresh();
    });
    on('edited', ({ undone, redone }) => {
      if (undone) toast(`Undid ${describeEntry(undone, (by) => this.whose_(by))}.`);
      if (redone) toast(`Redid ${describeEntry(redone, (by) => this.whose_(by))}.`);
      this.refresh();
    });
    on('update', ({ message, by }) => {
      for (const entry of message.undone ?? []) toast(`${this.who_(by)} undid ${describeEntry(entry, (b) => this.whose_(b))}.`, 'warning', 6000);
      for (const entry of message.redone ?? []) toast(`${this.who_(by)} redid ${describeEntry(entry, (b) => this.whose_(b))}.`, 'warning', 6000);
      this.refresh();
    });
    on('presence', ({ sessions }) => {
      for (const s of sessions) if (s.name) this.names.set(s.session, s.name);
      this.renderPresence_(sessions);
    });
    const nameField = this.el('session-name');
    nameField.value = client.name ?? '';
    nameField.addEventListener('change', () => this.rename_(nameField), { signal });
    this.el('presence-button').addEventListener('click', () => this.toggleHistory(), { signal });
    this.el('history-button').addEventListener('click', () => this.toggleHistory(), { signal });
    this.el('history-close').addEventListener('click', () => this.el('history-dialog').close(), { signal });
    this.el('history-button').hidden = false;
  }

  dispose() {
    clearTimeout(this.timer);
    this.el('history-button').hidden = true;
    this.el('presence-button').hidden = true;
    if (this.el('history-dialog').open) this.el('history-dialog').close();
  }

  /** A session for a sentence: "You", "Ann", "s5", "An HTTP client". */
  who_(by) {
    if (by === this.client.session) return 'You';
    if (by === 'http') return 'An HTTP client';
    if (by === null || by === undefined) return 'Someone';
    return this.names.get(by) ?? by;
  }

  whose_(by) {
    if (by === this.client.session) return 'your';
    if (by === 'http') return 'an HTTP client\'s';
    if (by === null || by === undefined) return 'an earlier';
    return `${this.names.get(by) ?? by}'s`;
  }

  /** The name field changed: keep it (localStorage) and tell the server. */
  async rename_(field) {
    const raw = field.value;
    const name = validName(raw);
    if (raw.trim() && !name) {
      toast('A name is 1 to 64 bytes without control characters.', 'warning');
      return;
    }
    try {
      if (name) localStorage.setItem(NAME_KEY, name);
      else localStorage.removeItem(NAME_KEY);
    } catch { /* storage refused: the name holds for this page */ }
    field.value = name ?? '';
    if (!name) return; // the server keeps the last name it was given until the next connection
    try {
      await this.client.setName(name);
    } catch (error) {
      toast(`The name was not taken: ${error.message}`, 'warning');
    }
  }

  /** The presence button and the dialog's list: everyone with the mesh open, you first. */
  renderPresence_(sessions) {
    const button = this.el('presence-button');
    button.hidden = sessions.length === 0;
    button.textContent = presenceLabel(sessions.length);
    const label = (s) => {
      const name = s.name ?? s.session;
      const you = s.session === this.client.session ? ' (you)' : '';
      return `${name}${you}${s.role === 'read' ? ' · viewing' : ''}`;
    };
    const ordered = [...sessions].sort((a, b) => (b.session === this.client.session) - (a.session === this.client.session));
    button.title = `On this mesh now: ${ordered.map(label).join(', ')}`;
    this.el('presence-list').replaceChildren(...ordered.map((s) => {
      const item = document.createElement('li');
      item.dataset.session = s.session;
      item.textContent = label(s);
      return item;
    }));
    if (this.entries) this.render_();
  }

  toggleHistory() {
    const dialog = this.el('history-dialog');
    if (dialog.open) dialog.close();
    else {
      dialog.show(); // not modal: the view stays usable
      this.refresh(true);
    }
  }

  /** Fetches the history again (coalesced: at most every REFRESH_MS). */
  refresh(now = false) {
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.load_(), now ? 0 : REFRESH_MS);
  }

  async load_() {
    if (!this.meshReady) return; // asked again when the mesh's METADATA comes
    try {
      this.entries = await this.api.entries(this.meshId);
    } catch {
      return; // not ready yet, or the connection is away: the next edit asks again
    }
    this.render_();
  }

  render_() {
    const { undo = [], redo = [] } = this.entries ?? {};
    const row = (entry, kind) => {
      const item = document.createElement('li');
      item.className = kind;
      item.dataset.revision = String(entry.revision);
      item.dataset.op = entry.op;
      item.dataset.by = entry.by ?? '';
      const who = entry.by === this.client.session ? 'you' : entry.by === 'http' ? 'HTTP' : this.names.get(entry.by) ?? entry.by ?? '—';
      item.textContent = `r${entry.revision} · ${entry.op}${entry.commands > 1 ? ` ×${entry.commands}` : ''} · ${who}`;
      return item;
    };
    // Newest first: the entry Undo takes back is at the top, below it the older ones.
    this.el('history-undo').replaceChildren(...[...undo].reverse().map((e) => row(e, 'undo')));
    this.el('history-redo').replaceChildren(...redo.map((e) => row(e, 'redo')));
    this.el('history-empty').hidden = undo.length + redo.length > 0;
  }
}
