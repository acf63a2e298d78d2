// Writes the Stanford bunny of the npm package `bunny` (public domain) as an OFF file.
// usage: node bunny_to_off.js OUT.off
'use strict';
const fs = require('fs');
const path = require('path');
const out = process.argv[2];
if (!out) {
  console.error('usage: node bunny_to_off.js OUT.off');
  process.exit(2);
}
let bunny;
try {
  bunny = require(path.join(__dirname, 'node_modules', 'bunny'));
} catch (e) {
  console.error('bunny_to_off: the npm package bunny is missing; run scripts/setup.sh');
  process.exit(1);
}
const lines = ['OFF', `${bunny.positions.length} ${bunny.cells.length} 0`];
for (const p of bunny.positions) lines.push(p.join(' '));
for (const c of bunny.cells) lines.push(`${c.length} ${c.join(' ')}`);
fs.writeFileSync(out + '.tmp', lines.join('\n') + '\n');
fs.renameSync(out + '.tmp', out);
