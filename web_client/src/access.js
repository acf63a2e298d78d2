// The page's access: its token (sessionStorage), what the server says the token may do
// (GET /api/access: role edit|read, auth token|none), the "View only" note and the token
// button in the top bar, and the token dialog when a token is needed or refused.
// Events: `change` {role} after the user entered a new token (the page reloads its data).

import { TokenDialog } from './token_dialog.js';

export class Access extends EventTarget {
  /**
   * @param {object} options
   * @param {import('./http_api.js').HttpApi} options.api sends `store.get()` as its token
   * @param {import('./token.js').TokenStore} options.store
   */
  constructor({ api, store }) {
    super();
    this.api = api;
    this.store = store;
    this.dialog = new TokenDialog();
    /** 'edit' | 'read' | null (not known yet, or refused) */
    this.role = null;
    /** 'token' | 'none' | null */
    this.auth = null;
    this.dismissed = false; // the user closed the dialog: do not open it again by itself
    this.note = document.getElementById('view-only');
    this.button = document.getElementById('token-button');
    this.button.addEventListener('click', () => this.askForToken('Enter an access token for this server.', { force: true }));
  }

  token() { return this.store.get(); }

  get readOnly() { return this.role === 'read'; }

  /**
   * Asks the server what the current token may do. Returns 'ok', 'unauthorized' or
   * 'unreachable' (network or another error: the pages show their own).
   */
  async check() {
    try {
      this.setAccess_(await this.api.access());
      return 'ok';
    } catch (error) {
      if (error.status === 401 || error.code === 'unauthorized') {
        this.role = null;
        this.auth = 'token';
        this.update_();
        return 'unauthorized';
      }
      if (error.status === 404) { // a server without access control
        this.setAccess_({ role: 'edit', auth: 'none' });
        return 'ok';
      }
      return 'unreachable';
    }
  }

  /**
   * Before the first page: check the token, and ask for one while the server refuses it.
   * Resolves with the check's result ('ok', 'unauthorized' when the user dismissed the dialog,
   * 'unreachable').
   */
  async start({ badTokenInUrl = false } = {}) {
    const result = await this.check();
    if (result !== 'unauthorized') return result;
    const message = badTokenInUrl ? 'The token in the link is not a valid access token. Enter one for this server.'
      : this.token() ? 'The server did not accept the stored access token. Enter one for this server.'
        : 'This server needs an access token.';
    return (await this.askForToken(message, { quiet: true })) ? 'ok' : 'unauthorized';
  }

  /**
   * A request was refused with 401 (HTTP) or the WebSocket could not connect: find out
   * whether the token is the reason and, if so, ask for one. Resolves with the check's result.
   */
  async refused() {
    const result = await this.check();
    if (result === 'unauthorized' && !this.dismissed) {
      this.askForToken('The server did not accept the access token (it may have changed). Enter one for this server.');
    }
    return result;
  }

  /**
   * Shows the token dialog. On a token the server takes: stores it, updates the role and
   * fires `change` (unless `quiet`). Resolves true when a token was taken.
   */
  async askForToken(message, { force = false, quiet = false } = {}) {
    if (this.dismissed && !force) return false;
    const answer = await this.dialog.ask({ message, check: (token) => this.api.access(token) });
    if (!answer) {
      this.dismissed = true;
      this.update_();
      return false;
    }
    this.dismissed = false;
    this.store.set(answer.token);
    this.setAccess_(answer.result);
    if (!quiet) this.dispatchEvent(new CustomEvent('change', { detail: { role: this.role } }));
    return true;
  }

  /** The role a WebSocket's hello reported (it holds for that connection). */
  noteRole(role) {
    if (role !== 'edit' && role !== 'read') return;
    this.role = role;
    this.update_();
  }

  setAccess_(answer) {
    this.role = answer?.role === 'read' ? 'read' : 'edit';
    this.auth = answer?.auth === 'token' ? 'token' : 'none';
    this.update_();
  }

  update_() {
    this.note.hidden = this.role !== 'read';
    // Offered whenever the server works with tokens (to enter one, or to change a read token).
    this.button.hidden = this.auth !== 'token';
  }
}
