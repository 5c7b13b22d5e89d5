// Events list, camera image area and the 3D viewer iframe.

import { get } from '../api.js';
import { state, bus } from '../state.js';
import { el, setChildren, $, fmtTime } from '../util.js';

// --------------------------------------------------------------------------- events
export function initEvents() {
  bus.on('events', renderEvents);
  bus.on('run', renderEvents);
  renderEvents();
}

function renderEvents() {
  const list = $('#event-list');
  const evs = state.events.slice(-200).reverse();
  $('#events-count').textContent = state.events.length ? `(${state.events.length})` : '';
  if (!evs.length) { setChildren(list, el('li', { class: 'empty' }, 'no events')); return; }
  setChildren(list, evs.map(ev => el('li', { class: `event kind-${ev.kind}`, dataset: { testid: 'event-item', kind: ev.kind } },
    el('span', { class: 'ev-t mono' }, fmtTime(ev.t_ns)),
    el('span', { class: 'ev-kind' }, ev.kind),
    el('span', { class: 'ev-msg' }, ev.message))));
}

// --------------------------------------------------------------------------- camera
let lastCamera = null;

export function initCamera() {
  bus.on('status', renderCamera);
  bus.on('run', renderCamera);
  renderCamera();
}

/** `health.camera` (future): an image URL, a data URI, {url}, {jpeg_b64 | png_b64}, or anything else (shown as JSON). */
function cameraSource(cam) {
  if (typeof cam === 'string') return cam;
  if (cam && typeof cam === 'object') {
    if (cam.url) return cam.url;
    if (cam.jpeg_b64) return `data:image/jpeg;base64,${cam.jpeg_b64}`;
    if (cam.png_b64) return `data:image/png;base64,${cam.png_b64}`;
  }
  return null;
}

function renderCamera() {
  const box = $('#camera-view');
  const cam = state.run?.health?.camera;
  if (!cam) {
    if (lastCamera !== 'none') {
      setChildren(box, el('div', { class: 'placeholder', dataset: { testid: 'camera-placeholder' } }, 'no camera image in simulated-depth mode'));
      lastCamera = 'none';
    }
    return;
  }
  const src = cameraSource(cam);
  const key = src || JSON.stringify(cam);
  if (key === lastCamera) return;
  lastCamera = key;
  setChildren(box, src ? el('img', { src, alt: 'current camera image', class: 'camera-img' })
    : el('pre', { class: 'mono small' }, JSON.stringify(cam, null, 2)));
}

// --------------------------------------------------------------------------- 3D viewer
export function initViewer() {
  $('#viewer-retry').addEventListener('click', loadViewer);
  loadViewer();
}

/** The viewer URL with a wildcard host (0.0.0.0, ::) replaced by the page's host. */
export function viewerUrl(url, loc = window.location) {
  try {
    const u = new URL(url, loc.href);
    if (['0.0.0.0', '[::]', '::'].includes(u.hostname)) u.hostname = loc.hostname;
    return u.href;
  } catch { return url; }
}

async function loadViewer() {
  const box = $('#viewer');
  setChildren(box, el('div', { class: 'placeholder' }, 'looking for the 3D viewer…'));
  try {
    const info = await get('/viewer');
    if (!info || !info.url) throw Object.assign(new Error('no url'), { status: 404 });
    const src = viewerUrl(info.url);
    setChildren(box, el('iframe', { src, title: '3D view', class: 'viewer-frame', dataset: { testid: 'viewer-frame' },
                                    allow: 'fullscreen', referrerpolicy: 'no-referrer' }),
      el('a', { href: src, target: '_blank', rel: 'noopener', class: 'small' }, 'open in a new tab ↗'));
  } catch (err) {
    setChildren(box, el('div', { class: 'placeholder', dataset: { testid: 'viewer-unavailable' } },
      err.status === 404 ? '3D view unavailable' : `3D view unavailable (${err.message})`));
  }
}
