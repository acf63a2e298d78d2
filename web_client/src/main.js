// The page: the mesh list at `/`, the editor at `/?mesh=ID`. An access token in the fragment
// (`#token=...`, as `deformd serve` prints the editor's URL) moves to sessionStorage and out of
// the address bar before anything else runs.

import { Access } from './access.js';
import { EditorPage } from './editor_page.js';
import { ListPage } from './list_page.js';
import { HttpApi } from './http_api.js';
import { toast } from './messages.js';
import { isValidToken, takeTokenFromUrl, TokenStore } from './token.js';

const store = new TokenStore();
const fromUrl = takeTokenFromUrl(location.href);
let badTokenInUrl = false;
if (fromUrl.token !== null) {
  history.replaceState(history.state, '', fromUrl.url); // routing uses the query: it stays
  if (isValidToken(fromUrl.token)) store.set(fromUrl.token);
  else badTokenInUrl = fromUrl.token !== '';
}

const api = new HttpApi(undefined, { token: () => store.get() });
const access = new Access({ api, store });
const wsUrl = new URL('ws', location.href.replace(/[?#].*$/, ''));
wsUrl.protocol = location.protocol === 'https:' ? 'wss:' : 'ws:';

/** Test and scripting hooks (documented in web_client/README.md). */
const hooks = {
  page: null,
  uploads: [],
  role: () => access.role,
  readOnly: () => access.readOnly,
  tokenDialogOpen: () => access.dialog.isOpen,
};
window.deformd = hooks;

let current = null;

function route() {
  current?.dispose();
  current = null;
  const meshId = new URLSearchParams(location.search).get('mesh');
  if (meshId) {
    current = new EditorPage({ meshId, api, access, wsUrl: wsUrl.href, hooks });
  } else {
    current = new ListPage({ api, access, hooks, open: navigateTo });
  }
  current.start();
}

function navigateTo(meshId) {
  const url = new URL(location.href);
  url.search = meshId ? `?mesh=${encodeURIComponent(meshId)}` : '';
  history.pushState(null, '', url);
  route();
}

document.getElementById('home-link').addEventListener('click', (event) => {
  if (event.button !== 0 || event.ctrlKey || event.metaKey || event.shiftKey) return;
  event.preventDefault();
  navigateTo(null);
});
window.addEventListener('popstate', route);
// A link with a token opened in this tab while it is open (only the fragment changed).
window.addEventListener('hashchange', async () => {
  const { token, url } = takeTokenFromUrl(location.href);
  if (token === null) return;
  history.replaceState(history.state, '', url);
  if (!isValidToken(token)) {
    toast('The token in the link was not a valid access token; it was ignored.', 'warning', 6000);
    return;
  }
  store.set(token);
  if (await access.check() === 'unauthorized') await access.askForToken('The server did not accept the token in the link. Enter one for this server.', { force: true });
  else route();
});
access.addEventListener('change', route); // a new token: reload the list, reconnect the editor

access.start({ badTokenInUrl }).then((result) => {
  if (result === 'ok' && badTokenInUrl) toast('The token in the link was not a valid access token; it was ignored.', 'warning', 6000);
  route();
});
