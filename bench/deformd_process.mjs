// What the bench programs share about running deformd: a `deformd serve` child on a free
// loopback port, and a `deformd load --json` run.
import { spawn, execFile } from 'node:child_process';
import { promisify } from 'node:util';

/** Starts `BINARY serve --host 127.0.0.1 --port 0 --ephemeral --mesh MESH FLAGS...`; resolves with
 *  {child, port, id} once its mesh is ready, rejects when it fails or exits first. */
export function startServe(binary, mesh, flags = []) {
  const child = spawn(binary, ['serve', '--host', '127.0.0.1', '--port', '0', '--ephemeral', '--mesh', mesh, ...flags],
    { stdio: ['ignore', 'ignore', 'pipe'] });
  return new Promise((resolve, reject) => {
    let log = '';
    child.stderr.on('data', (chunk) => {
      log += chunk;
      const port = /listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(log);
      const ready = /mesh (\S+) ready/.exec(log);
      if (port && ready) resolve({ child, port: Number(port[1]), id: ready[1] });
      if (/ failed/.test(log)) reject(new Error(log));
    });
    child.on('exit', (code) => reject(new Error(`deformd exited ${code}: ${log}`)));
  });
}

/** Runs `BINARY load ARGS... --json`; resolves with its summary. Asynchronous, so that a server
 *  in this process's event loop keeps running meanwhile. Exit status 1 (errors or inconsistent
 *  copies) still gives a summary, which says so. */
export async function loadJson(binary, args) {
  try {
    const { stdout } = await promisify(execFile)(binary, ['load', ...args, '--json'], { encoding: 'utf8', maxBuffer: 1 << 24 });
    return JSON.parse(stdout);
  } catch (error) {
    if (error.code === 1 && error.stdout) return JSON.parse(error.stdout);
    throw error;
  }
}
