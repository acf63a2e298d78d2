// The editor's keyboard shortcuts: one table that the key handler, the help overlay (`?`) and
// the buttons' titles all read. Two layouts differ only in the transform mode keys: Blender's
// G/R/S (the default) and the three.js editor's W/E/R; the help overlay switches between them
// (kept in localStorage under `deformd.keys`).

export const KEY_LAYOUTS = {
  blender: { label: 'Blender (G / R / S)', move: 'g', rotate: 'r', scale: 's' },
  threejs: { label: 'three.js editor (W / E / R)', move: 'w', rotate: 'e', scale: 'r' },
};
const LAYOUT_KEY = 'deformd.keys';

/** The layout in use ('blender' unless the user chose 'threejs'). */
export function currentLayout(storage = globalThis.localStorage) {
  try {
    const stored = storage?.getItem(LAYOUT_KEY);
    return KEY_LAYOUTS[stored] ? stored : 'blender';
  } catch {
    return 'blender';
  }
}

export function storeLayout(name, storage = globalThis.localStorage) {
  if (!KEY_LAYOUTS[name]) throw new Error(`unknown key layout ${name}`);
  try { storage?.setItem(LAYOUT_KEY, name); } catch { /* private mode: this page only */ }
}

/**
 * The shortcuts of `layout`: [{action, keys: [{key, ctrl, shift, alt}], text, group}]. `key` is
 * KeyboardEvent.key lower-cased, or a `code` (KeyboardEvent.code) for the numpad. `ctrl`
 * stands for Ctrl or Cmd. Unset modifiers must be up, except Shift for printable symbols.
 */
export function shortcuts(layout = 'blender') {
  const modes = KEY_LAYOUTS[layout] ?? KEY_LAYOUTS.blender;
  const k = (key, mods = {}) => ({ key, ctrl: false, shift: false, alt: false, ...mods });
  return [
    { group: 'Transform', action: 'mode-move', text: 'Move mode', keys: [k(modes.move)] },
    { group: 'Transform', action: 'mode-rotate', text: 'Rotate mode', keys: [k(modes.rotate)] },
    { group: 'Transform', action: 'mode-scale', text: 'Scale mode', keys: [k(modes.scale)] },
    { group: 'Transform', action: 'cancel', text: 'Cancel the drag in progress (restores the pose), else clear the selection', keys: [k('Escape')] },
    { group: 'Selection', action: 'select-all', text: 'Select every shown control point', keys: [k('a')] },
    { group: 'Selection', action: 'select-none', text: 'Select none', keys: [k('a', { alt: true })] },
    { group: 'Selection', action: 'influence', text: 'Influence view on/off (weights of the hovered or selected point)', keys: [k('i')] },
    { group: 'History', action: 'undo', text: 'Undo', keys: [k('z', { ctrl: true })] },
    { group: 'History', action: 'redo', text: 'Redo', keys: [k('z', { ctrl: true, shift: true }), k('y', { ctrl: true })] },
    { group: 'View', action: 'frame', text: 'Frame the current shape', keys: [k('f'), k('Home')] },
    { group: 'View', action: 'frame-selection', text: 'Frame the selection', keys: [k('.'), k('NumpadDecimal')] },
    { group: 'View', action: 'view-front', text: 'Front view (from +Z)', keys: [k('1'), k('Numpad1')] },
    { group: 'View', action: 'view-back', text: 'Back view (from -Z)', keys: [k('1', { ctrl: true }), k('Numpad1', { ctrl: true })] },
    { group: 'View', action: 'view-right', text: 'Side view (from +X)', keys: [k('3'), k('Numpad3')] },
    { group: 'View', action: 'view-left', text: 'Other side (from -X)', keys: [k('3', { ctrl: true }), k('Numpad3', { ctrl: true })] },
    { group: 'View', action: 'view-top', text: 'Top view (from +Y)', keys: [k('7'), k('Numpad7')] },
    { group: 'View', action: 'view-bottom', text: 'Bottom view (from -Y)', keys: [k('7', { ctrl: true }), k('Numpad7', { ctrl: true })] },
    { group: 'View', action: 'ortho', text: 'Orthographic / perspective', keys: [k('5'), k('Numpad5')] },
    { group: 'View', action: 'wireframe', text: 'Wireframe on/off', keys: [k('z')] },
    { group: 'View', action: 'flat', text: 'Flat shading on/off', keys: [k('z', { shift: true })] },
    { group: 'View', action: 'xray', text: 'X-ray on/off', keys: [k('z', { alt: true })] },
    { group: 'Page', action: 'panel', text: 'Show / hide the tool panel', keys: [k('t')] },
    { group: 'Page', action: 'history', text: 'The history: its entries and who made them', keys: [k('h')] },
    { group: 'Page', action: 'help', text: 'This help', keys: [k('?')] },
  ];
}

/** The action of a keydown event under `layout`, or null. */
export function actionOf(event, layout = 'blender') {
  const key = event.key?.length === 1 ? event.key.toLowerCase() : event.key;
  const ctrl = Boolean(event.ctrlKey || event.metaKey);
  for (const entry of shortcuts(layout)) {
    for (const want of entry.keys) {
      const byCode = want.key.startsWith('Numpad');
      if (byCode ? event.code !== want.key : key !== want.key) continue;
      // Printable symbols ('?', '.') need Shift on some layouts: only letters check it.
      const shiftMatters = byCode || /^[a-z]$/.test(want.key) || want.key.length > 1;
      if (ctrl !== want.ctrl || Boolean(event.altKey) !== want.alt) continue;
      if (shiftMatters && Boolean(event.shiftKey) !== want.shift) continue;
      // A digit key of the numpad is matched by its code entry (its key is the digit too).
      if (!byCode && /^Numpad/.test(event.code ?? '') && /^[0-9.]$/.test(want.key)) continue;
      return entry.action;
    }
  }
  return null;
}

/** "Ctrl+Shift+Z" for a key entry. */
export function keyText({ key, ctrl, shift, alt }) {
  const names = { Escape: 'Esc', Home: 'Home', '.': 'Period (.)', '?': '?' };
  let name = names[key] ?? (key.startsWith('Numpad') ? `Numpad ${key.slice(6).replace('Decimal', '.')}` : key.toUpperCase());
  if (alt) name = `Alt+${name}`;
  if (shift) name = `Shift+${name}`;
  if (ctrl) name = `Ctrl+${name}`;
  return name;
}

/** The keys of `action` in words, for a button's title: "G" or "Ctrl+Z". */
export function keysFor(action, layout = 'blender') {
  const entry = shortcuts(layout).find((e) => e.action === action);
  return entry ? entry.keys.map(keyText).join(' or ') : '';
}
