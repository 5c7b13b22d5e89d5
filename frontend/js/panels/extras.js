// Events list, camera image area and the 3D viewer iframe.

import { get, put } from '../api.js';
import { state, bus } from '../state.js';
import { el, setChildren, $, fmtTime, throttle } from '../util.js';

// --------------------------------------------------------------------------- events
export function initEvents() {
  bus.on('events', throttle(renderEvents, 300));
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
  bus.on('status', throttle(renderCamera, 500));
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
  $('#viewer-retry').addEventListener('click', (e) => { e.preventDefault(); loadViewer(); });
  bus.on('run', followRun);
  loadViewer();
}

const LOOPBACK = ['0.0.0.0', '[::]', '::', '127.0.0.1', 'localhost', '[::1]'];

/**
 * The viewer URL as this browser can reach it: the server names 127.0.0.1 when viser listens
 * on all interfaces, so a console opened from another host uses its own host name (same port).
 */
export function viewerUrl(url, loc = window.location, port = null) {
  try {
    const u = new URL(url, loc.href);
    if (LOOPBACK.includes(u.hostname) && !LOOPBACK.includes(loc.hostname)) u.hostname = loc.hostname;
    if (['0.0.0.0', '[::]', '::'].includes(u.hostname)) u.hostname = loc.hostname || '127.0.0.1';
    if (port && !u.port) u.port = String(port);
    return u.href;
  } catch { return url; }
}

let viewerInfo = null;

/** Point the viewer at the console's run (PUT /viewer/{run_id}); quiet when there is none. */
async function followRun() {
  if (!viewerInfo || !state.runId || viewerInfo.run_id === state.runId) return;
  try {
    viewerInfo = await put(`/viewer/${encodeURIComponent(state.runId)}`);
    renderViewerCaption();
  } catch { /* no token or an older server: the viewer keeps its run */ }
}

function renderViewerCaption() {
  const cap = document.querySelector('#viewer .viewer-caption');
  if (cap) cap.textContent = viewerInfo?.run_id ? `showing run ${viewerInfo.run_id}` : 'no run selected in the viewer';
}

async function loadViewer() {
  const box = $('#viewer');
  setChildren(box, el('div', { class: 'placeholder' }, 'looking for the 3D viewer…'));
  try {
    const info = await get('/viewer');
    if (!info || !info.url) throw Object.assign(new Error('no url'), { status: 404 });
    viewerInfo = info;
    const src = viewerUrl(info.url, window.location, info.port);
    setChildren(box, el('iframe', { src, title: '3D view', class: 'viewer-frame', dataset: { testid: 'viewer-frame' },
                                    allow: 'fullscreen', referrerpolicy: 'no-referrer' }),
      el('div', { class: 'viewer-foot small' }, el('span', { class: 'viewer-caption muted' }),
        el('a', { href: src, target: '_blank', rel: 'noopener' }, 'open in a new tab ↗')));
    renderViewerCaption();
    followRun();
  } catch (err) {
    viewerInfo = null;
    setChildren(box, el('div', { class: 'placeholder', dataset: { testid: 'viewer-unavailable' } },
      err.status === 404 ? '3D view unavailable' : `3D view unavailable (${err.message})`));
  }
}
