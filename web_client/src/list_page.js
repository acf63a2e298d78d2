// The mesh list: every mesh on the server with its state, and uploads (file picker or drop)
// with a progress bar through the upload and the server's precomputation. With a read token
// (view only) neither uploads nor deletes are offered.

import { describeError } from './messages.js';
import { formatOfFileName, meshIdFromFileName } from './http_api.js';
import { STAGE_WORDS } from './stages.js';

const POLL_BUSY_MS = 300;
const POLL_IDLE_MS = 3000;

export class ListPage {
  constructor({ api, access, hooks, open }) {
    this.api = api;
    this.access = access;
    this.hooks = hooks;
    this.open = open;
    this.section = document.getElementById('list-page');
    this.rows = document.getElementById('mesh-rows');
    this.empty = document.getElementById('mesh-empty');
    this.error = document.getElementById('list-error');
    this.uploadList = document.getElementById('uploads');
    this.abort = new AbortController();
    this.meshes = [];
    this.activeUploads = 0;
    this.pollTimer = null;
    this.disposed = false;
  }

  start() {
    this.section.hidden = false;
    document.title = 'deformd: meshes';
    document.getElementById('mesh-title').textContent = '';
    document.getElementById('readout').textContent = '';
    const status = document.getElementById('connection');
    status.textContent = '';
    status.dataset.status = 'idle';
    this.hooks.page = 'list';
    this.hooks.meshes = () => this.meshes;
    this.hooks.readOnly = () => this.access.readOnly;
    this.applyReadOnly_();

    const signal = this.abort.signal;
    const input = document.getElementById('file-input');
    input.addEventListener('change', () => {
      for (const file of input.files) this.upload(file);
      input.value = '';
    }, { signal });
    const zone = document.getElementById('drop-zone');
    const stop = (event) => { event.preventDefault(); event.stopPropagation(); };
    zone.addEventListener('dragenter', (e) => { stop(e); zone.classList.add('dragging'); }, { signal });
    zone.addEventListener('dragover', (e) => { stop(e); e.dataTransfer.dropEffect = 'copy'; }, { signal });
    zone.addEventListener('dragleave', (e) => { stop(e); if (!zone.contains(e.relatedTarget)) zone.classList.remove('dragging'); }, { signal });
    zone.addEventListener('drop', (e) => {
      stop(e);
      zone.classList.remove('dragging');
      for (const file of e.dataTransfer.files) this.upload(file);
    }, { signal });
    // A file dropped next to the zone should not replace the page.
    window.addEventListener('dragover', (e) => e.preventDefault(), { signal });
    window.addEventListener('drop', (e) => e.preventDefault(), { signal });
    this.refresh();
  }

  dispose() {
    this.disposed = true;
    this.abort.abort();
    clearTimeout(this.pollTimer);
    document.getElementById('drop-zone').hidden = false;
    this.section.hidden = true;
    this.rows.replaceChildren();
    this.uploadList.replaceChildren();
  }

  /** View only: no upload zone, no Delete buttons (the server would refuse them: 403). */
  applyReadOnly_() {
    document.getElementById('drop-zone').hidden = this.access.readOnly;
  }

  async refresh() {
    clearTimeout(this.pollTimer);
    try {
      this.meshes = await this.api.listMeshes();
      if (this.disposed) return;
      this.error.hidden = true;
      this.render_();
    } catch (error) {
      if (this.disposed) return;
      this.error.textContent = `Could not get the list of meshes: ${describeError(error)}`;
      this.error.hidden = false;
      if (error.status === 401) {
        // The token is missing or no longer taken: ask for one (a new one reloads the page),
        // and stop polling meanwhile.
        this.access.refused();
        return;
      }
    }
    if (this.disposed) return;
    const busy = this.activeUploads > 0 || this.meshes.some((m) => m.state === 'precomputing');
    this.pollTimer = setTimeout(() => this.refresh(), busy ? POLL_BUSY_MS : POLL_IDLE_MS);
  }

  render_() {
    this.empty.hidden = this.meshes.length > 0;
    const rows = this.meshes.map((mesh) => {
      const tr = document.createElement('tr');
      tr.dataset.mesh = mesh.id;
      tr.dataset.state = mesh.state;
      const name = document.createElement('td');
      if (mesh.state === 'failed') {
        name.textContent = mesh.id;
      } else {
        const link = document.createElement('a');
        link.href = `?mesh=${encodeURIComponent(mesh.id)}`;
        link.textContent = mesh.id;
        link.addEventListener('click', (event) => {
          if (event.button !== 0 || event.ctrlKey || event.metaKey || event.shiftKey) return;
          event.preventDefault();
          this.open(mesh.id);
        });
        name.appendChild(link);
      }
      const state = document.createElement('td');
      if (mesh.state === 'precomputing') {
        const bar = document.createElement('progress');
        bar.max = 1;
        bar.value = mesh.progress ?? 0;
        bar.setAttribute('aria-label', `Preparing ${mesh.id}`);
        state.append(bar);
      } else if (mesh.state === 'failed') {
        state.className = 'state-failed';
        state.textContent = `failed: ${describeError(mesh.error)}`;
      } else {
        state.textContent = mesh.state;
      }
      const cells = [mesh.vertices, mesh.faces, mesh.control_points, mesh.revision, mesh.clients].map((value) => {
        const td = document.createElement('td');
        td.className = 'number';
        td.textContent = value === undefined || value === null ? '–' : String(value);
        return td;
      });
      const actions = document.createElement('td');
      if (!this.access.readOnly) {
        const remove = document.createElement('button');
        remove.type = 'button';
        remove.textContent = 'Delete';
        remove.setAttribute('aria-label', `Delete ${mesh.id}`);
        remove.addEventListener('click', () => this.remove_(mesh.id));
        actions.append(remove);
      }
      tr.append(name, state, ...cells, actions);
      return tr;
    });
    this.rows.replaceChildren(...rows);
  }

  async remove_(id) {
    if (!confirm(`Delete the mesh "${id}" from the server? Everyone editing it loses it.`)) return;
    try {
      await this.api.deleteMesh(id);
    } catch (error) {
      this.error.textContent = `Could not delete ${id}: ${describeError(error)}`;
      this.error.hidden = false;
    }
    this.refresh();
  }

  /**
   * Uploads one file and follows its precomputation until it is ready or failed. Resolves with
   * its record in hooks.uploads (state 'ready' or 'failed'); never rejects.
   */
  async upload(file) {
    const entry = this.addUploadEntry_(file);
    const format = formatOfFileName(file.name);
    const refusal = this.uploadRefusal_(file, format);
    if (refusal) {
      entry.fail(refusal);
      return entry.record;
    }
    this.activeUploads++;
    try {
      const summary = await this.send_(file, format, entry);
      entry.record.id = summary.id;
      entry.label.textContent = `${file.name} → ${summary.id}`;
      this.refresh();
      const final = await this.follow_(summary, entry.show);
      this.showOutcome_(file, summary, final, entry);
    } catch (error) {
      entry.fail(`Upload of "${file.name}" failed: ${describeError(error)}`);
    } finally {
      this.activeUploads--;
      this.refresh();
    }
    return entry.record;
  }

  /**
   * Adds the upload's record to hooks.uploads and its item (name, progress bar, message) to the
   * top of the upload list. Returns them with show(state, text, progress) (a new phase:
   * progress null is indeterminate) and fail(text) (the record and the item say it failed).
   */
  addUploadEntry_(file) {
    const record = { name: file.name, id: null, state: 'uploading', phases: [], error: null };
    this.hooks.uploads.push(record);
    const item = document.createElement('li');
    const label = document.createElement('span');
    label.textContent = file.name;
    const bar = document.createElement('progress');
    bar.max = 1;
    bar.value = 0;
    bar.setAttribute('aria-label', `Upload of ${file.name}`);
    const message = document.createElement('span');
    message.className = 'message';
    message.setAttribute('role', 'status');
    item.append(label, bar, message);
    this.uploadList.prepend(item);
    const show = (state, text, progress) => {
      record.state = state;
      record.phases.push({ state, progress, at: performance.now() });
      message.textContent = text;
      if (progress === null) bar.removeAttribute('value');
      else bar.value = progress;
    };
    const fail = (text) => {
      record.state = 'failed';
      record.error = text;
      item.classList.add('failed');
      bar.hidden = true;
      message.textContent = text;
      message.setAttribute('role', 'alert');
    };
    return { record, label, bar, message, show, fail };
  }

  /** Why `file` is not sent (a view-only token, or a name of no mesh format), or null. */
  uploadRefusal_(file, format) {
    if (this.access.readOnly) return `"${file.name}" was not uploaded: this access token is view only.`;
    if (!format) return `"${file.name}" is not an OBJ, OFF, PLY or STL file (by its name), so it was not uploaded.`;
    return null;
  }

  /** A mesh id for `fileName` that no listed mesh has: its name's id, else with -2, -3, ... */
  freeMeshId_(fileName) {
    const taken = new Set(this.meshes.map((m) => m.id));
    const base = meshIdFromFileName(fileName);
    let id = base;
    for (let n = 2; taken.has(id) && n < 1000; ++n) id = `${base}-${n}`;
    return id;
  }

  /**
   * Sends the file with the form's model options under a free id, showing the upload's
   * progress; if that id was taken meanwhile, again with the id left to the server. Resolves
   * with the server's mesh summary; rejects with the API's error.
   */
  async send_(file, format, { show }) {
    const id = this.freeMeshId_(file.name);
    const modelOptions = {
      inner: document.getElementById('upload-inner').value,
      outer: document.getElementById('upload-outer').value,
    };
    show('uploading', 'Uploading… 0%', 0);
    const onProgress = (fraction) => show('uploading', `Uploading… ${Math.round(100 * fraction)}%`, fraction);
    try {
      return await this.api.upload(file, { format, id, modelOptions, onProgress });
    } catch (error) {
      if (error.code !== 'mesh_exists') throw error;
      return this.api.upload(file, { format, modelOptions, onProgress }); // server picks the id
    }
  }

  /**
   * Shows how the server's preparation ended: ready offers "Open ID" (in this tab), failed says
   * why; any other state (the page went away meanwhile) changes nothing.
   */
  showOutcome_(file, summary, final, { bar, message, fail }) {
    if (final.state === 'ready') {
      bar.hidden = true;
      const open = document.createElement('a');
      open.className = 'button';
      open.href = `?mesh=${encodeURIComponent(summary.id)}`;
      open.textContent = `Open ${summary.id}`;
      open.addEventListener('click', (event) => {
        if (event.button !== 0 || event.ctrlKey || event.metaKey || event.shiftKey) return;
        event.preventDefault();
        this.open(summary.id);
      });
      message.replaceChildren('Ready. ', open);
    } else if (final.state === 'failed') {
      fail(`The server could not prepare "${file.name}": ${describeError(final.error)}`);
    }
  }

  /**
   * Polls the mesh until it is ready or failed (or the page goes), showing each precomputation
   * stage and its progress. Resolves with the last summary.
   */
  async follow_(summary, show) {
    let current = summary;
    for (;;) {
      if (current.state === 'ready') {
        show('ready', 'Ready.', 1);
        return current;
      }
      if (current.state === 'failed') return current;
      const stage = STAGE_WORDS[current.stage] ?? 'preparing';
      const progress = current.progress ?? 0;
      show('precomputing', `Server is ${stage}… ${Math.round(100 * progress)}%`, progress);
      if (this.disposed) return current;
      await new Promise((resolve) => setTimeout(resolve, POLL_BUSY_MS / 3));
      current = await this.api.getMesh(summary.id);
    }
  }
}
