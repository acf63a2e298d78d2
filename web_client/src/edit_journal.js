// What a client sends again after its connection dropped. The server acknowledges a command
// only once it is durable, so an acknowledged edit is never sent again (it would apply twice).
// An edit sent and never answered may or may not have been applied: it is sent again only when
// the server opens the mesh at exactly the revision this client last knew, which shows that
// none of them was applied (nor anyone else's edit).

// Commands are kept as they went on the wire (protocol version 2): `point` names a control
// point, `id` is only ever the request id.

export class EditJournal {
  constructor() {
    /**
     * The newest revision the server is known to have reached: from METADATA, replies, other
     * editors' updates and STATE messages (not from position frames, so that an edit of ours
     * whose frame came before its reply does not count as known). null before the first open.
     */
    this.revision = null;
    /** Edit commands sent on a connection that dropped before their replies, in the order sent. */
    this.unacknowledged = [];
  }

  /** Notes a revision the server reached (a reply's, an update's, a STATE's). Never goes back. */
  saw(revision) {
    if (!Number.isSafeInteger(revision)) return;
    if (this.revision === null || revision > this.revision) this.revision = revision;
  }

  /**
   * The connection dropped with these edit commands unanswered (in the order they were sent).
   * Their request ids are dropped: a new connection numbers its requests again.
   */
  dropped(commands) {
    for (const command of commands) this.unacknowledged.push(withoutRequestId(command));
  }

  /**
   * The mesh was opened (again) at `serverRevision` (METADATA's revision): decides what becomes
   * of the unacknowledged edits, forgets them, and takes the server's revision as the known one.
   * @returns {{outcome: 'first'|'same'|'ahead'|'behind', resend: object[], dropped: object[],
   *   knownRevision: number|null, serverRevision: number}}
   *   - first: the first open, nothing to do;
   *   - same: the server is where this client left it, so none was applied: send `resend`
   *     again, in order;
   *   - ahead: the mesh moved on (other editors, or some of these edits were stored just before
   *     the connection dropped); which ones is unknown, so none is sent again (`dropped`);
   *   - behind: the server is at an older revision than this client knew: it lost acknowledged
   *     edits (a server without a data directory restarted, a store restored from a backup, the
   *     mesh made again); none is sent again (`dropped`).
   */
  reopened(serverRevision) {
    const knownRevision = this.revision;
    const pending = this.unacknowledged;
    this.unacknowledged = [];
    this.revision = serverRevision;
    const outcome = knownRevision === null ? 'first'
      : serverRevision === knownRevision ? 'same'
        : serverRevision > knownRevision ? 'ahead' : 'behind';
    const resend = outcome === 'same' ? pending : [];
    const dropped = outcome === 'same' ? [] : pending;
    return { outcome, resend, dropped, knownRevision, serverRevision };
  }
}

/** A copy of `command` without its request id (`id`, on every op in protocol version 2). */
export function withoutRequestId(command) {
  const { id, ...rest } = command;
  return rest;
}
