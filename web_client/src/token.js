// Access tokens (PROTOCOL.md, access control): their syntax, taking one out of the page's URL
// fragment (`#token=...`, as `deformd serve` prints it), keeping it in sessionStorage, and the
// ways it travels to the server: `Authorization: Bearer TOKEN` on HTTP, the subprotocol
// `deformd.bearer.TOKEN` on the WebSocket. Tokens never go into a URL the client builds (URLs
// land in logs and history) and are never logged. Pure functions, usable from Node.

/** 16 to 512 characters of A-Z a-z 0-9 - . _ ~ + (all of them valid in a subprotocol name). */
export const TOKEN_PATTERN = /^[A-Za-z0-9\-._~+]{16,512}$/;

/** The sessionStorage key of the page's token (one per tab; gone when the tab closes). */
export const TOKEN_STORAGE_KEY = 'deformd.token';

/** The WebSocket subprotocol the server answers with, and the prefix that carries a token. */
export const WS_SUBPROTOCOL = 'deformd';
export const WS_BEARER_PREFIX = 'deformd.bearer.';

export function isValidToken(token) {
  return typeof token === 'string' && TOKEN_PATTERN.test(token);
}

/**
 * Takes `token=...` out of a URL fragment (`#token=T`, `#view=a&token=T&x=1`, ...).
 * Returns {token, hash}: `token` is the (percent-decoded) value, '' when the parameter is
 * there but empty, null when it is not there; `hash` is the fragment without it ('' when
 * nothing is left, else '#rest' with the other parameters in their order and spelling).
 * `+` stays `+` (a token character), unlike in a query string.
 */
export function takeTokenFromHash(hash) {
  const text = (hash ?? '').replace(/^#/, '');
  if (text === '') return { token: null, hash: '' };
  let token = null;
  const rest = [];
  for (const part of text.split('&')) {
    const eq = part.indexOf('=');
    const name = eq < 0 ? part : part.slice(0, eq);
    if (name === 'token') {
      const raw = eq < 0 ? '' : part.slice(eq + 1);
      try {
        token = decodeURIComponent(raw);
      } catch {
        token = raw; // a stray %: keep it as written (it then fails isValidToken)
      }
    } else if (part !== '') {
      rest.push(part);
    }
  }
  if (token === null) return { token: null, hash: hash.startsWith('#') ? hash : `#${hash}` };
  return { token, hash: rest.length ? `#${rest.join('&')}` : '' };
}

/**
 * The same for a whole URL: {token, url} with the token's parameter removed from the fragment
 * (path and query kept; no `#` left when the fragment held only the token).
 */
export function takeTokenFromUrl(href) {
  const at = href.indexOf('#');
  if (at < 0) return { token: null, url: href };
  const { token, hash } = takeTokenFromHash(href.slice(at));
  return { token, url: token === null ? href : href.slice(0, at) + hash };
}

/** The subprotocols to offer on the WebSocket: none without a token (any server accepts that). */
export function webSocketProtocols(token) {
  return token ? [WS_SUBPROTOCOL, WS_BEARER_PREFIX + token] : [];
}

/** HTTP headers that carry the token (none without one). */
export function authorizationHeaders(token) {
  return token ? { Authorization: `Bearer ${token}` } : {};
}

/** Replaces every occurrence of `token` in `text` (for messages that might quote it). */
export function redactToken(text, token) {
  const s = String(text);
  return token ? s.split(token).join('[token]') : s;
}

/**
 * The page's token in sessionStorage (or any object with getItem/setItem/removeItem; without
 * one, in memory). `get()` gives null when none is stored.
 */
export class TokenStore {
  constructor(storage = safeSessionStorage(), key = TOKEN_STORAGE_KEY) {
    this.storage = storage;
    this.key = key;
    this.memory = null;
  }

  get() {
    if (!this.storage) return this.memory;
    try {
      return this.storage.getItem(this.key) || null;
    } catch {
      return this.memory;
    }
  }

  set(token) {
    this.memory = token || null;
    if (!this.storage) return;
    try {
      if (token) this.storage.setItem(this.key, token);
      else this.storage.removeItem(this.key);
    } catch {
      // storage refused (private mode, quota): the in-memory copy serves this page
    }
  }

  clear() { this.set(null); }
}

function safeSessionStorage() {
  try {
    return globalThis.sessionStorage ?? null;
  } catch {
    return null; // e.g. sandboxed iframes throw on access
  }
}
