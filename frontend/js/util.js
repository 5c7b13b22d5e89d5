// Small DOM and formatting helpers shared by the console modules.

/** Create an element: el('div', {class: 'x', dataset: {testid: 'y'}, onclick}, ...children). */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === 'class') node.className = value;
    else if (key === 'dataset') Object.assign(node.dataset, value);
    else if (key === 'style' && typeof value === 'object') Object.assign(node.style, value);
    else if (key.startsWith('on') && typeof value === 'function') node.addEventListener(key.slice(2), value);
    else if (key in node && typeof value !== 'string') node[key] = value;
    else node.setAttribute(key, value === true ? '' : value);
  }
  for (const child of children.flat(Infinity)) {
    if (child === undefined || child === null || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

export const $ = (selector, root = document) => root.querySelector(selector);

/** Replace all children of `node`. */
export function setChildren(node, ...children) {
  node.replaceChildren();
  for (const c of children.flat(Infinity)) if (c !== null && c !== undefined && c !== false) node.append(c);
}

/** Seconds from integer nanoseconds, formatted m:ss.s */
export function fmtTime(ns) {
  if (ns === null || ns === undefined || !Number.isFinite(ns)) return '–';
  const s = ns / 1e9;
  const m = Math.floor(s / 60);
  const rest = s - 60 * m;
  return `${m}:${rest.toFixed(1).padStart(4, '0')}`;
}

/** A number with `digits` decimals, '–' for null/NaN. */
export function fmt(value, digits = 2, unit = '') {
  if (value === null || value === undefined || !Number.isFinite(Number(value))) return '–';
  return `${Number(value).toFixed(digits)}${unit}`;
}

export function fmtBytes(n) {
  if (!Number.isFinite(n)) return '–';
  const units = ['B', 'kB', 'MB', 'GB'];
  let i = 0;
  while (n >= 1024 && i < units.length - 1) { n /= 1024; i++; }
  return `${n.toFixed(i ? 1 : 0)} ${units[i]}`;
}

/** A fresh id that matches the server's name pattern ^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$. */
export function newId(prefix = 'c') {
  const rand = Math.random().toString(36).slice(2, 8);
  return `${prefix}${Date.now().toString(36)}${rand}`;
}

/** Run `fn` at most once per `ms`, trailing call included. */
export function throttle(fn, ms) {
  let last = 0, timer = null, pendingArgs = null;
  return (...args) => {
    pendingArgs = args;
    const now = performance.now();
    const wait = last + ms - now;
    if (wait <= 0) {
      last = now;
      fn(...pendingArgs);
    } else if (!timer) {
      timer = setTimeout(() => { timer = null; last = performance.now(); fn(...pendingArgs); }, wait);
    }
  };
}

/** Tiny publish/subscribe. */
export class Emitter {
  constructor() { this._handlers = new Map(); }
  on(topic, fn) {
    if (!this._handlers.has(topic)) this._handlers.set(topic, new Set());
    this._handlers.get(topic).add(fn);
    return () => this._handlers.get(topic).delete(fn);
  }
  emit(topic, payload) {
    for (const fn of this._handlers.get(topic) || []) {
      try { fn(payload); } catch (err) { console.error(`handler of '${topic}' failed`, err); }
    }
  }
}
