// The mesh's history (shared by every editor: Undo takes back the newest entry, whoever made
// it; GET /api/meshes/{id}/entries) and notices when another client's undo or redo takes back
// or brings again an entry, naming it and who made it.

import { toast } from './messages.js';

const REFRESH_MS = 250;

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
    this.el = (id) => document.getElementById(id);
    const on = (type, fn) => client.addEventListener(type, (event) => fn(event.detail), { signal });
    on('status', ({ status }) => {
      if (status === 'open') this.refresh();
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
    this.el('history-button').addEventListener('click', () => this.toggleHistory(), { signal });
    this.el('history-close').addEventListener('click', () => this.el('history-dialog').close(), { signal });
    this.el('history-button').hidden = false;
  }

  dispose() {
    clearTimeout(this.timer);
    this.el('history-button').hidden = true;
    if (this.el('history-dialog').open) this.el('history-dialog').close();
  }

  /** A session for a sentence: "You", "s5", "An HTTP client". */
  who_(by) {
    if (by === this.client.session) return 'You';
    if (by === 'http') return 'An HTTP client';
    if (by === null || by === undefined) return 'Someone';
    return by;
  }

  whose_(by) {
    if (by === this.client.session) return 'your';
    if (by === 'http') return 'an HTTP client\'s';
    if (by === null || by === undefined) return 'an earlier';
    return `${by}'s`;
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
      const who = entry.by === this.client.session ? 'you' : entry.by === 'http' ? 'HTTP' : entry.by ?? '—';
      item.textContent = `r${entry.revision} · ${entry.op}${entry.commands > 1 ? ` ×${entry.commands}` : ''} · ${who}`;
      return item;
    };
    // Newest first: the entry Undo takes back is at the top, below it the older ones.
    this.el('history-undo').replaceChildren(...[...undo].reverse().map((e) => row(e, 'undo')));
    this.el('history-redo').replaceChildren(...redo.map((e) => row(e, 'redo')));
    this.el('history-empty').hidden = undo.length + redo.length > 0;
  }
}
