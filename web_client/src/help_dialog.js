// The shortcut help (`?`): every key of the keymap table, grouped, in the layout chosen, and the
// choice of layout (Blender's G/R/S or the three.js editor's W/E/R).

import { currentLayout, KEY_LAYOUTS, keyText, shortcuts, storeLayout } from './keymap.js';

export class HelpDialog {
  constructor({ onLayout }) {
    this.dialog = document.getElementById('help-dialog');
    document.getElementById('transform-help').onclick = (event) => {
      event.preventDefault();
      this.toggle();
    };
    this.select = document.getElementById('key-layout');
    this.onLayout = onLayout;

    if (!this.select.options.length) {
      for (const [name, layout] of Object.entries(KEY_LAYOUTS)) this.select.add(new Option(layout.label, name));
      this.select.addEventListener('change', () => {
        storeLayout(this.select.value);
        this.render_();
        this.onLayout?.();
      });
    }
  }

  get isOpen() { return this.dialog.open; }

  toggle() {
    if (this.dialog.open) this.dialog.close();
    else {
      this.render_();
      this.dialog.showModal();
    }
  }

  render_() {
    const layout = currentLayout();
    this.select.value = layout;
    const box = document.getElementById('help-groups');
    box.replaceChildren();
    const groups = new Map();
    for (const entry of shortcuts(layout)) {
      if (!groups.has(entry.group)) groups.set(entry.group, []);
      groups.get(entry.group).push(entry);
    }
    for (const [group, entries] of groups) {
      const section = document.createElement('section');
      const title = document.createElement('h3');
      title.textContent = group;
      const list = document.createElement('dl');
      for (const entry of entries) {
        const keys = document.createElement('dt');
        for (const [k, key] of entry.keys.entries()) {
          if (k > 0) keys.append(' ');
          const kbd = document.createElement('kbd');
          kbd.textContent = keyText(key);
          keys.append(kbd);
        }
        const text = document.createElement('dd');
        text.textContent = entry.text;
        text.dataset.action = entry.action;
        list.append(keys, text);
      }
      section.append(title, list);
      box.append(section);
    }
  }
}
