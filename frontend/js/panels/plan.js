// Pre-flight planning view: the selected mission's planned path, camera swath and landing
// circles over its prior terrain screened for slope (GET /missions/{name}/prior?format=png).

import { get, fetchGeoPng } from '../api.js';
import { state, bus, isActive } from '../state.js';
import { el, setChildren, $, fmt } from '../util.js';
import { buildPlan } from '../planning.js';
import { gridBox, unionBox, fmtLength } from '../geo.js';
import { setMode } from '../live.js';

let mapView = null;
let token = 0;

export function initPlan(view) {
  mapView = view;
  bus.on('mission', (detail) => loadPlan(detail));
  bus.on('mode', renderInfo);
  bus.on('plan', renderInfo);
  bus.on('circles', renderInfo);
  bus.on('run', renderInfo);
  renderInfo();
}

async function loadPlan(detail) {
  const my = ++token;
  if (!detail) { state.plan = null; mapView.setPrior(null); bus.emit('plan'); return; }
  const name = detail.name;
  if (!detail.valid || !detail.mission) {
    state.plan = { mission: name, invalid: true, error: detail.error, waypoints: [], footprints: [], circles: [], notes: [] };
    state.priorStatus = 'mission invalid';
    mapView.setPrior(null);
    bus.emit('plan');
    return;
  }
  let serverPlan = null;
  try {
    serverPlan = await get(`/missions/${encodeURIComponent(name)}/plan`);
  } catch { /* older server: the path is planned here */ }
  if (my !== token) return;
  state.plan = { ...buildPlan(detail.mission, serverPlan), mission: name, slopeMaxDeg: detail.mission.detector?.slope_max_deg };
  state.priorStatus = 'loading';
  mapView.setPrior(null);
  if (!isActive(state.run) || state.mode === 'plan') {
    setMode('plan');
    fitPlan();
  }
  bus.emit('plan');
  try {
    const { bitmap, geo } = await fetchGeoPng(`/missions/${encodeURIComponent(name)}/prior?format=png`);
    if (my !== token) { bitmap.close?.(); return; }
    mapView.setPrior(bitmap, geo);
    state.plan.priorGeo = geo;
    state.priorStatus = 'ok';
    if (state.mode === 'plan') fitPlan();
  } catch (err) {
    if (my !== token) return;
    if (err.status === 404) {
      // the notice is shown only when the prior route itself answers 404
      let routeMissing = true;
      try { await get(`/missions/${encodeURIComponent(name)}/prior`, { raw: true }); routeMissing = false; } catch (e2) { routeMissing = e2.status === 404; }
      state.priorStatus = routeMissing ? 'unavailable' : `prior terrain PNG failed: ${err.message}`;
    } else {
      state.priorStatus = `prior terrain failed: ${err.message}`;
    }
  }
  bus.emit('plan');
  mapView.requestDraw();
}

export function fitPlan() {
  const plan = state.plan;
  if (!plan) return;
  let pathBox = null;
  for (const fp of plan.footprints || []) for (const [x, y] of fp) pathBox = unionBox(pathBox, [x, y, x, y]);
  for (const [x, y] of plan.waypoints || []) pathBox = unionBox(pathBox, [x, y, x, y]);
  const g = plan.priorGeo;
  const box = unionBox(plan.terrainBox, g ? gridBox(g.origin, g.resolution, g.rows, g.cols) : null, pathBox);
  if (box) mapView.fit(box);
}

function renderInfo() {
  const box = $('#plan-info');
  const notice = $('#map-notice');
  const plan = state.plan;
  box.hidden = state.mode !== 'plan';
  notice.hidden = true;
  if (state.mode !== 'plan') {
    if (!state.runId) {
      notice.hidden = false;
      setChildren(notice, 'No run connected: start a run (or pick one in the run list); the Plan tab shows the selected mission before flight.');
    }
    return;
  }
  if (!plan) {
    setChildren(box, el('div', { class: 'muted' }, 'Select a mission to see its plan.'));
    return;
  }
  if (plan.invalid) {
    setChildren(box, el('strong', {}, plan.mission), el('div', { class: 'err' }, `invalid mission: ${plan.error || ''}`));
    return;
  }
  if (state.priorStatus === 'unavailable') {
    notice.hidden = false;
    setChildren(notice, el('span', { dataset: { testid: 'prior-unavailable' } }, 'prior terrain not available'));
  } else if (state.priorStatus && !['ok', 'loading'].includes(state.priorStatus)) {
    notice.hidden = false;
    setChildren(notice, state.priorStatus);
  }
  const planned = state.plannedCircles[plan.mission] || [];
  setChildren(box,
    el('div', { class: 'plan-title' }, el('strong', {}, `Plan · ${plan.mission}`)),
    el('table', { class: 'kv' }, el('tbody', {},
      [['path', `${fmtLength(plan.length)} · ${plan.waypoints.length} waypoints`],
       ['flight', `${fmt(plan.duration_s, 0)} s at ${plan.speed} m/s · ${plan.frameCount} frames at ${plan.frameRate}/s`],
       ['height', `${fmt(plan.heightMax, 1)} m above terrain`],
       ['footprint', `${fmt(plan.footprintWidth, 1)} m (2·h·tan(hfov/2), along track) × ${fmt(plan.swathWidth, 1)} m`],
       ['swath', `${fmt(plan.swathWidth, 1)} m across track`],
       ['circles', `${planned.length} planned${plan.circles.length ? ` · ${plan.circles.length} in the mission` : ''}`],
       ['prior', state.priorStatus === 'ok' ? `slope screened (limit ${plan.slopeMaxDeg ?? '?'}°)` : state.priorStatus === 'loading' ? 'loading…' : state.priorStatus === 'unavailable' ? 'not available' : state.priorStatus],
      ].map(([k, v]) => el('tr', {}, el('th', {}, k), el('td', {}, v))))),
    state.priorStatus === 'ok' ? el('div', { class: 'legend-row' },
      el('span', { class: 'sw', style: { background: 'rgb(60,190,60)' } }), `≤ ${(plan.slopeMaxDeg ?? 0) / 2}°`,
      el('span', { class: 'sw', style: { background: 'rgb(230,210,40)' } }), `≤ ${plan.slopeMaxDeg}°`,
      el('span', { class: 'sw', style: { background: 'rgb(230,50,50)' } }), `> ${plan.slopeMaxDeg}°`) : null,
    plan.notes.length ? el('ul', { class: 'notes' }, plan.notes.map(n => el('li', {}, n))) : null);
}
