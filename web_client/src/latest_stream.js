// Streams the newest value of something the user is scrubbing (a dragged point, a slider) as
// commands: at most one send per displayed frame, at most `maxInFlight` unanswered, and values
// superseded before they were sent are skipped. The last value pushed is always sent.

export class LatestStream {
  /**
   * @param {(value) => Promise} send sends one value; its promise settles with the reply
   * @param {object} [options]
   * @param {number} [options.maxInFlight=2]
   * @param {(error) => void} [options.onError]
   */
  constructor(send, { maxInFlight = 2, onError = () => {} } = {}) {
    this.send = send;
    this.maxInFlight = maxInFlight;
    this.onError = onError;
    this.inFlight = 0;
    this.hasValue = false;
    this.value = undefined;
    this.waiters = [];
  }

  /** Remembers the newest value; it goes out at the next flush(). */
  push(value) {
    this.value = value;
    this.hasValue = true;
  }

  /** Call once per displayed frame: sends the newest value if there is room. */
  flush() {
    if (!this.hasValue || this.inFlight >= this.maxInFlight) return;
    const value = this.value;
    this.hasValue = false;
    this.value = undefined;
    this.inFlight++;
    Promise.resolve()
      .then(() => this.send(value))
      .catch((error) => this.onError(error))
      .finally(() => {
        this.inFlight--;
        this.settle_();
      });
  }

  /** Forgets a value not sent yet. */
  drop() {
    this.hasValue = false;
    this.value = undefined;
    this.settle_();
  }

  get idle() { return !this.hasValue && this.inFlight === 0; }

  /** Resolves when everything pushed has been sent and answered. */
  whenIdle() {
    if (this.idle) return Promise.resolve();
    return new Promise((resolve) => this.waiters.push(resolve));
  }

  settle_() {
    if (!this.idle) return;
    const waiters = this.waiters;
    this.waiters = [];
    for (const resolve of waiters) resolve();
  }
}
