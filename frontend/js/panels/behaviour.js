// Landing behaviour of a closed-loop run (missions with a `landing` block): state, case,
// target, chosen site, energy/range, the decision history, emergency landing and "set target
// from circle". Shown only while GET /runs/{id}/behaviour answers 200 (polled ~1 s while the
// run is active). The map draws state.behaviour (target, survey plan + swath, site, touchdown).

import { get, post, put } from '../api.js';
import { state, bus, isActive, emptyBehaviourState } from '../state.js';
import { el, setChildren, $, fmt, fmtTime } from '../util.js';
import { showAlert, alertError } from '../alerts.js';

let mapView = null;
let timer = null;
let busy = false;
let lastRunId = null;
let misses = 0;

export function initBehaviour(view) {
  mapView = view;
  $('#emergency-landing').addEventListener('click', emergency);
  bus.on('run', onRun);
  bus.on('events', (ev) => {
    if (!state.behaviour.available) return;
    if (!ev || (typeof ev.kind === 'string' && ev.kind.startsWith('behaviour.'))) { derive(); render(); mapView?.requestDraw(); }
  });
  bus.on('mode', render);
  bus.on('status', () => { if (state.behaviour.available && !isActive(state.run) && !state.behaviour.final) poll(); });
  timer = setInterval(() => poll(), 1000);
  onRun();
}

function onRun() {
  if (state.runId !== lastRunId) {
    lastRunId = state.runId;
    misses = 0;
    state.behaviour = emptyBehaviourState();
    render();
    mapView?.requestDraw();
  }
  poll();
}


/** Should we ask the server now? While the run is active, or once (to learn / take the final state). */
function wanted() {
  const b = state.behaviour;
  if (!state.runId || state.mode !== 'live') return false;
  if (b.checked && !b.available) return false;
  if (!state.run) return !b.checked;
  if (isActive(state.run)) return true;
  return !b.final;
}

async function poll() {
  if (busy || !wanted()) return;
  busy = true;
  const runId = state.runId;
  const endedBefore = !!state.run && !isActive(state.run);
  try {
    const data = await get(`/runs/${encodeURIComponent(runId)}/behaviour`);
    if (runId !== state.runId) return;
    apply(data);
    // the state taken after the run ended is final: no more polling
    if (endedBefore && state.run && !isActive(state.run)) state.behaviour.final = true;
  } catch (err) {
    if (runId !== state.runId) return;
    if (err.status === 404) {
      // a run that is just starting may not have its behaviour yet: ask a few times
      misses++;
      const starting = !state.run || state.run.state === 'starting';
      if (!starting || misses >= 3) { state.behaviour.checked = true; state.behaviour.available = false; render(); }
    }
  } finally {
    busy = false;
  }
}

function apply(data) {
  const b = state.behaviour;
  b.runId = state.runId;
  b.available = true;
  b.checked = true;
  b.data = data;
  derive();
  render();
  mapView?.requestDraw();
}

/** Map items from the polled state and the behaviour.* stream events (whichever is newer). */
function derive() {
  const b = state.behaviour;
  const d = b.data;
  const evs = [];
  for (const e of d?.events || []) evs.push({ t_ns: e.t_ns, kind: e.kind, message: e.message, data: e.data || {} });
  // the stream carries the same decisions (stamped with the run's clock): add only those the
  // last poll did not have yet
  const polled = new Map();
  for (const e of evs) { const k = `${e.kind}|${e.message}`; polled.set(k, (polled.get(k) || 0) + 1); }
  for (const e of state.events) {
    if (typeof e.kind !== 'string' || !e.kind.startsWith('behaviour.')) continue;
    const kind = e.kind.slice(10), k = `${kind}|${e.message}`;
    if (polled.get(k)) { polled.set(k, polled.get(k) - 1); continue; }
    evs.push({ t_ns: e.t_ns, kind, message: e.message, data: e.data || {} });
  }
  evs.sort((a, b2) => (a.t_ns ?? 0) - (b2.t_ns ?? 0));
  let survey = null, site = null, touchdown = null, target = null;
  for (const e of evs) {
    if (e.kind === 'survey' && Array.isArray(e.data.waypoints)) survey = { waypoints: e.data.waypoints, spacing: e.data.spacing_m, height: e.data.height_m };
    else if (e.kind === 'site_selected' && e.data.site) site = e.data.site;
    else if (e.kind === 'touchdown' && Number.isFinite(e.data.x)) touchdown = { x: e.data.x, y: e.data.y };
    else if (e.kind === 'target_changed' && Number.isFinite(e.data.x)) { target = { x: e.data.x, y: e.data.y, radius: e.data.radius }; survey = null; site = null; }
  }
  const overlap = state.runMission?.landing?.overlap ?? 0.3;
  if (survey && Number.isFinite(survey.spacing)) survey.swath = survey.spacing / Math.max(0.05, 1 - overlap);
  b.survey = survey;
  b.site = d ? d.site : site;
  b.touchdown = touchdown;
  b.target = d?.target || target;
  b.history = evs;
}

// --------------------------------------------------------------------------- render
function kv(rows) {
  return el('table', { class: 'kv' }, el('tbody', {}, rows.map(([k, v, cls]) => el('tr', { class: cls || '' }, el('th', {}, k), el('td', {}, v)))));
}

export function render() {
  const panel = $('#behaviour-panel');
  if (!panel) return;
  const b = state.behaviour;
  panel.hidden = !(b.available && b.runId === state.runId && state.mode === 'live');
  if (panel.hidden) return;
  const d = b.data || {};
  const st = $('#behaviour-state');
  st.textContent = d.state ?? '–';
  st.className = `state bh-state bh-${d.state || 'none'}`;
  const active = isActive(state.run) && !d.end;
  const btn = $('#emergency-landing');
  btn.disabled = !active || d.state === 'emergency' || d.state === 'landed';
  const v = d.vehicle || {};
  const t = b.target, s = b.site;
  const end = d.end ? (typeof d.end === 'object' ? JSON.stringify(d.end) : String(d.end)) : '–';
  setChildren($('#behaviour-body'),
    kv([
      ['case', el('span', { dataset: { testid: 'behaviour-case' } }, d.case ?? '–')],
      ['target', t ? `x ${fmt(t.x, 2)}  y ${fmt(t.y, 2)}  r ${fmt(t.radius, 2)} m` : '–'],
      ['site', s ? `x ${fmt(s.x, 2)}  y ${fmt(s.y, 2)}${Number.isFinite(s.score) ? ` · score ${fmt(s.score, 2)}` : ''}${s.failed?.length ? ` · fails ${s.failed.join(', ')}` : ''}` : 'none yet'],
      ['vehicle', Number.isFinite(v.x) ? `x ${fmt(v.x, 2)}  y ${fmt(v.y, 2)} · ${fmt(v.height_agl_m, 1)} m AGL` : '–'],
      ['energy', el('span', { dataset: { testid: 'behaviour-energy' } }, `${fmt(v.energy_wh, 1)} Wh`)],
      ['remaining range', el('span', { dataset: { testid: 'behaviour-range' } }, `${fmt(v.remaining_range_m, 0)} m`), Number.isFinite(v.remaining_range_m) && v.remaining_range_m < 20 ? 'warn' : ''],
      ['survey', b.survey ? `${b.survey.waypoints.length} waypoints · spacing ${fmt(b.survey.spacing, 2)} m` : '–'],
      ['touchdown', b.touchdown ? `x ${fmt(b.touchdown.x, 2)}  y ${fmt(b.touchdown.y, 2)}` : '–'],
      ['end', end],
    ]));
  const hist = (b.history || []).slice().reverse().slice(0, 200);
  setChildren($('#behaviour-events'), hist.length
    ? hist.map(e => el('li', { class: `event bh-ev bh-ev-${e.kind}`, dataset: { testid: 'behaviour-event', kind: e.kind } },
      el('span', { class: 'ev-t mono' }, fmtTime(e.t_ns)),
      el('span', { class: 'ev-kind' }, e.kind),
      el('span', { class: 'ev-msg' }, e.message)))
    : el('li', { class: 'empty' }, 'no decisions yet'));
  bus.emit('behaviour');
}

// --------------------------------------------------------------------------- commands
async function emergency() {
  if (!state.runId) return;
  const reason = 'operator: emergency landing (console)';
  if (!window.confirm(`Emergency landing for run ${state.runId}?\nThe vehicle lands at the best reachable site now.`)) return;
  try {
    const data = await post(`/runs/${encodeURIComponent(state.runId)}/emergency`, { reason });
    apply(data);
    showAlert('warn', `run ${state.runId}: emergency landing commanded`, { key: 'emergency' });
  } catch (err) {
    alertError('emergency landing', err);
  }
}

/** True when the connected run has a landing behaviour (the circles offer "set target"). */
export function hasBehaviour() {
  const b = state.behaviour;
  return !!(b && b.available && b.runId === state.runId && state.mode === 'live');
}

/** PUT /runs/{id}/target with the circle's x, y, radius (422: outside the terrain). */
export async function setTargetFromCircle(c) {
  if (!c || !state.runId) return null;
  try {
    const data = await put(`/runs/${encodeURIComponent(state.runId)}/target`, { x: +c.x, y: +c.y, radius: +c.radius });
    apply(data);
    showAlert('ok', `landing target set to ${c.label || 'circle'} (${fmt(c.x, 2)}, ${fmt(c.y, 2)}, r ${fmt(c.radius, 2)} m)`, { key: 'target' });
    return data;
  } catch (err) {
    if (err.status === 422) showAlert('error', `target ${c.label || ''}: ${err.problems.join('; ')}`, { key: 'target' });
    else alertError('set target', err);
    return null;
  }
}
