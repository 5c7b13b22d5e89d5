// Landing circles: one item per circle with its live result (ranked sites, or the cause and
// coverage), label, emergency toggle and delete. In plan mode the circles are planned ones,
// kept in the browser and sent to the next run of the mission.

import { state, bus, savePlannedCircles } from '../state.js';
import { el, setChildren, $, fmt, throttle } from '../util.js';
import { putCircle, deleteCircle, circlesForMap } from '../live.js';
import { alertError } from '../alerts.js';
import { hasBehaviour, setTargetFromCircle } from './behaviour.js';

let mapView = null;
const items = new Map(); // id -> li

export function initCircles(view) {
  mapView = view;
  for (const t of ['circles', 'mode', 'run', 'mission']) bus.on(t, render);
  bus.on('behaviour', throttle(render, 1000));
  bus.on('status', throttle(render, 1000));
  render();
}

const CAUSES = {
  insufficient_data: 'too little of the circle is observed',
  no_valid_site: 'no site in the circle passes the criteria',
};

function minCoverage() {
  const m = state.mode === 'plan' ? state.missionDetail?.mission : state.runMission;
  return m?.query?.min_coverage ?? null;
}

export function render() {
  const list = $('#circle-list');
  const circles = circlesForMap();
  $('#circles-mode').textContent = state.mode === 'plan'
    ? `planned for ${state.selectedMission || '–'} (sent to its next run)`
    : state.runId ? `run ${state.runId}` : 'no run';
  const ids = new Set(circles.map(c => c.id));
  for (const [id, li] of items) if (!ids.has(id)) { li.remove(); items.delete(id); }
  if (!circles.length) {
    if (!list.querySelector('.empty')) list.append(el('li', { class: 'empty' }, 'Shift+drag on the map (or pick the ◯ tool) to draw a landing circle.'));
  } else {
    list.querySelector('.empty')?.remove();
  }
  circles.forEach((c, i) => {
    let li = items.get(c.id);
    if (!li) { li = build(c); items.set(c.id, li); }
    update(li, c);
    if (list.children[i] !== li) list.insertBefore(li, list.children[i] || null);
  });
}

function build(c) {
  const label = el('input', { class: 'ci-label', value: c.label || '', maxlength: 64, title: 'label', 'aria-label': 'circle label' });
  const emergency = el('input', { type: 'checkbox', class: 'ci-emergency', title: 'emergency: the best site even if it fails the criteria' });
  const li = el('li', { class: 'circle-item', dataset: { testid: 'circle-item', id: c.id } },
    el('div', { class: 'ci-head' },
      label,
      el('span', { class: 'badge ci-status', dataset: { testid: 'circle-status' } }, ''),
      el('label', { class: 'ci-em' }, emergency, 'emergency'),
      el('button', { class: 'icon ci-target', title: 'set the landing behaviour\'s target to this circle (PUT /target)', dataset: { testid: 'set-target' }, hidden: true }, 'Set target from circle'),
      el('button', { class: 'icon ci-goto', title: 'centre the map on this circle' }, 'go'),
      el('button', { class: 'icon danger ci-delete', title: 'delete this circle', dataset: { testid: 'circle-delete' } }, '✕')),
    el('div', { class: 'ci-geo muted' }),
    el('div', { class: 'ci-result' }));
  const current = () => circlesForMap().find(x => x.id === c.id);
  label.addEventListener('change', () => change(current(), { label: label.value.trim() }));
  emergency.addEventListener('change', () => change(current(), { emergency: emergency.checked }));
  li.querySelector('.ci-delete').addEventListener('click', (e) => { e.stopPropagation(); deleteCircle(c.id); });
  li.querySelector('.ci-target').addEventListener('click', (e) => { e.stopPropagation(); const cc = current(); if (cc) setTargetFromCircle(cc); });
  li.querySelector('.ci-goto').addEventListener('click', (e) => { e.stopPropagation(); const cc = current(); if (cc) goto(cc.x, cc.y, cc.radius); });
  li.addEventListener('click', (e) => {
    if (e.target.closest('input,button,tr')) return;
    state.selectedCircle = c.id;
    render();
    mapView?.requestDraw();
  });
  return li;
}

function goto(x, y, radius) {
  if (!mapView) return;
  mapView.options.follow = false;
  bus.emit('follow');
  if (radius) mapView.fit([x - radius * 1.6, y - radius * 1.6, x + radius * 1.6, y + radius * 1.6]);
  else { mapView.view.cx = x; mapView.view.cy = y; mapView.requestDraw(); }
}

async function change(c, patch) {
  if (!c) return;
  const next = { ...c, ...patch };
  if (state.mode === 'plan') {
    const list = state.plannedCircles[state.selectedMission] || [];
    state.plannedCircles[state.selectedMission] = list.map(x => (x.id === c.id ? { ...x, ...patch } : x));
    savePlannedCircles();
    bus.emit('circles');
    mapView?.requestDraw();
    return;
  }
  try { await putCircle(next); } catch (err) { alertError(`circle ${c.label}`, err); }
}

function update(li, c) {
  li.classList.toggle('selected', state.selectedCircle === c.id);
  li.classList.toggle('emergency', !!c.emergency);
  li.classList.toggle('pending', !!c.pending);
  const label = li.querySelector('.ci-label');
  if (document.activeElement !== label) label.value = c.label || '';
  li.querySelector('.ci-emergency').checked = !!c.emergency;
  li.querySelector('.ci-target').hidden = !(state.mode === 'live' && hasBehaviour());
  const r = c.result;
  const status = state.mode === 'plan' ? 'planned' : r ? r.status : c.pending ? 'pending' : 'no result';
  const badge = li.querySelector('.ci-status');
  badge.textContent = status;
  badge.className = `badge ci-status status-${status.replace(/ /g, '_')}`;
  badge.dataset.status = status;
  li.dataset.status = status;
  li.querySelector('.ci-geo').textContent = `x ${fmt(c.x, 2)}  y ${fmt(c.y, 2)}  r ${fmt(c.radius, 2)} m${r ? ` · coverage ${fmt(r.coverage * 100, 0)} %` : ''}`;
  const box = li.querySelector('.ci-result');
  if (state.mode === 'plan') { setChildren(box); return; }
  if (!r) { setChildren(box, el('div', { class: 'muted' }, c.pending ? 'querying…' : 'no result yet')); return; }
  if (r.status !== 'ok' && !(r.sites || []).length) {
    const minCov = minCoverage();
    setChildren(box, el('div', { class: `cause cause-${r.status}` },
      el('strong', {}, r.status), ` — ${CAUSES[r.status] || ''}`, el('br'),
      `coverage ${fmt(r.coverage * 100, 0)} %${minCov !== null ? ` (needs ${fmt(minCov * 100, 0)} %)` : ''}`));
    return;
  }
  const rows = (r.sites || []).map((s, i) => {
    const dist = Math.hypot(s.x - c.x, s.y - c.y);
    const failed = (s.failed || []).length > 0;
    return el('tr', {
      class: `${i === 0 ? 'best' : ''}${failed ? ' failed' : ''}`, dataset: { testid: 'site-row', siteId: s.id },
      title: `site ${s.id} at (${fmt(s.x, 2)}, ${fmt(s.y, 2)})${s.remembered ? ' · remembered' : ''}${failed ? ` · fails: ${s.failed.join(', ')}` : ''}`,
      onclick: () => goto(s.x, s.y),
    },
    el('td', {}, i === 0 ? '★' : `${i + 1}`),
    el('td', {}, fmt(dist, 2)),
    el('td', {}, fmt(s.clearance_m, 2)),
    el('td', {}, fmt(s.slope_deg, 1)),
    el('td', {}, s.roughness_m === null ? '–' : fmt(s.roughness_m * 100, 1)),
    el('td', {}, fmt(s.confidence * 100, 0)),
    el('td', {}, fmt(s.score, 3)),
    el('td', {}, s.remembered ? 'R' : ''));
  });
  setChildren(box,
    r.status !== 'ok' ? el('div', { class: `cause cause-${r.status}` }, el('strong', {}, r.status), ' — emergency pick shown') : null,
    el('table', { class: 'sites' },
      el('thead', {}, el('tr', {}, ['#', 'dist m', 'clear m', 'slope °', 'rough cm', 'conf %', 'score', ''].map(h => el('th', {}, h)))),
      el('tbody', {}, rows)));
}
