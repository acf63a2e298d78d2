// The token dialog (#token-dialog in index.html): asks for an access token, checks it with the
// server before it closes (GET /api/access through `check`), and says in words what is wrong.
// Enter submits, Esc or Cancel closes it without a token. The token is never logged.

import { describeError } from './messages.js';
import { isValidToken } from './token.js';

export class TokenDialog {
  constructor() {
    this.dialog = document.getElementById('token-dialog');
    this.form = document.getElementById('token-form');
    this.input = document.getElementById('token-input');
    this.message = document.getElementById('token-dialog-message');
    this.error = document.getElementById('token-dialog-error');
    this.ok = document.getElementById('token-ok');
    this.current = null; // the open request's promise
  }

  get isOpen() { return this.dialog.open; }

  /**
   * Shows the dialog (once: a second call while it is open gets the same promise).
   * @param {object} options
   * @param {string} options.message why a token is needed
   * @param {(token: string) => Promise<object>} options.check resolves (e.g. with the access
   *   answer) when the server takes the token, rejects with an error to show otherwise
   * @returns {Promise<{token: string, result: object}|null>} null when dismissed
   */
  ask({ message, check }) {
    if (this.current) {
      this.message.textContent = message;
      return this.current;
    }
    this.current = new Promise((resolve) => {
      const controller = new AbortController();
      const signal = controller.signal;
      let checking = false;
      const finish = (value) => {
        controller.abort();
        this.current = null;
        this.input.value = '';
        this.showError_(null);
        if (this.dialog.open) this.dialog.close();
        resolve(value);
      };
      this.form.addEventListener('submit', async (event) => {
        event.preventDefault(); // closed below, once the server took the token
        if (checking) return;
        const token = this.input.value.trim();
        if (!isValidToken(token)) {
          this.showError_('A token is 16 to 512 characters: letters, digits and - . _ ~ +.');
          this.input.focus();
          return;
        }
        checking = true;
        this.ok.disabled = true;
        this.showError_(null);
        try {
          const result = await check(token);
          finish({ token, result });
        } catch (error) {
          this.showError_(error?.code === 'unauthorized'
            ? 'The server did not accept this token.' : describeError(error));
          this.input.select();
        } finally {
          checking = false;
          this.ok.disabled = false;
        }
      }, { signal });
      document.getElementById('token-cancel').addEventListener('click', () => finish(null), { signal });
      this.dialog.addEventListener('cancel', (event) => { // Esc
        event.preventDefault();
        finish(null);
      }, { signal });
      this.message.textContent = message;
      this.input.value = '';
      this.showError_(null);
      this.dialog.showModal();
      this.input.focus();
    });
    return this.current;
  }

  showError_(text) {
    this.error.hidden = !text;
    this.error.textContent = text ?? '';
    if (text) this.input.setAttribute('aria-invalid', 'true');
    else this.input.removeAttribute('aria-invalid');
  }
}
