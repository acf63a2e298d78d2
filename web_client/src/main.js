// The page: the mesh list at `/`, the editor at `/?mesh=ID`.

import { EditorPage } from './editor_page.js';
import { ListPage } from './list_page.js';
import { HttpApi } from './http_api.js';

const api = new HttpApi();
const wsUrl = new URL('ws', location.href.replace(/[?#].*$/, ''));
wsUrl.protocol = location.protocol === 'https:' ? 'wss:' : 'ws:';

/** Test and scripting hooks (documented in web_client/README.md). */
const hooks = { page: null, uploads: [] };
window.deformd = hooks;

let current = null;

function route() {
  current?.dispose();
  current = null;
  const meshId = new URLSearchParams(location.search).get('mesh');
  if (meshId) {
    current = new EditorPage({ meshId, api, wsUrl: wsUrl.href, hooks });
  } else {
    current = new ListPage({ api, hooks, open: navigateTo });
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
route();
