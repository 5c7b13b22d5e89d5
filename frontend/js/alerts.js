// The alerts area: run events (run_failed, ...), API errors, the 401 notice.

import { el } from './util.js';

let root = null;
const keyed = new Map();

export function initAlerts(node) { root = node; }

/**
 * Show an alert. level: 'error' | 'warn' | 'info' | 'ok'. A `key` replaces an earlier alert
 * with the same key; `sticky` alerts stay until closed (errors are sticky by default).
 */
export function showAlert(level, text, { key, sticky = level === 'error', timeout = 8000, action } = {}) {
  if (!root) { console.warn(text); return null; }
  if (key && keyed.has(key)) keyed.get(key).remove();
  const close = el('button', { class: 'alert-close', title: 'dismiss', 'aria-label': 'dismiss', onclick: () => dismiss() }, '×');
  const node = el('div', { class: `alert alert-${level}`, role: level === 'error' ? 'alert' : 'status', dataset: { testid: 'alert', level } },
    el('span', { class: 'alert-text' }, text), action ? el('button', { class: 'alert-action', onclick: action.run }, action.label) : null, close);
  const dismiss = () => { node.remove(); if (key && keyed.get(key) === node) keyed.delete(key); };
  if (key) keyed.set(key, node);
  root.prepend(node);
  while (root.children.length > 6) root.lastElementChild.remove();
  if (!sticky) setTimeout(dismiss, timeout);
  return dismiss;
}

export function dismissAlert(key) {
  const node = keyed.get(key);
  if (node) { node.remove(); keyed.delete(key); }
}

/** An API error as an alert (422 problem lists joined). */
export function alertError(context, err) {
  const problems = err?.problems ? err.problems.join('; ') : String(err?.message || err);
  if (err?.status === 401) return null; // the 401 notice covers it
  return showAlert('error', `${context}: ${problems}`);
}
