// The operator console: wires the panels, the map and the stream together.

import { initToken, getToken, setToken, onUnauthorized, fetchGeoPng } from './api.js';
import { state, bus, loadPlannedCircles, isActive } from './state.js';
import { $, el, setChildren, fmt } from './util.js';
import { initAlerts, showAlert, dismissAlert } from './alerts.js';
import { MapView } from './mapview.js';
import { initLive, reconnect, setMode, circlesForMap, commitCircle, canEditCircles, streamStats } from './live.js';
import { initMissions } from './panels/missions.js';
import { initRuns } from './panels/runs.js';
import { initCircles } from './panels/circles.js';
import { initTimeline } from './panels/timeline.js';
import { initEvents, initCamera, initViewer } from './panels/extras.js';
import { initPlan, fitPlan } from './panels/plan.js';
import { initBehaviour } from './panels/behaviour.js';
import { gridBox, unionBox } from './geo.js';

const PNG_LAYERS = ['variance', 'slope', 'roughness', 'count'];
const LAYER_UNITS = { variance: 'm²', slope: '°', roughness: 'm', count: 'obs' };
const LABEL_NAMES = { 0: 'unobserved', 1: 'safe', 2: 'hazard', 3: 'not evaluated' };

// --------------------------------------------------------------------------- token
function initTokenUi() {
  const input = $('#token-input');
  input.value = getToken();
  const status = () => {
    $('#token-status').textContent = getToken() ? 'token set' : 'no token';
    $('#token-status').className = getToken() ? 'ok' : 'bad';
  };
  status();
  $('#token-form').addEventListener('submit', (e) => {
    e.preventDefault();
    setToken(input.value.trim());
    status();
    dismissAlert('auth');
    $('#token-form').classList.remove('needs-token');
    showAlert('ok', 'token saved in this browser');
    reconnect();
  });
  $('#token-show').addEventListener('click', () => {
    input.type = input.type === 'password' ? 'text' : 'password';
    $('#token-show').textContent = input.type === 'password' ? 'show' : 'hide';
  });
  onUnauthorized((path) => {
    $('#token-form').classList.add('needs-token');
    showAlert('error', `401 Unauthorized (${path}): the API token is missing or wrong. Open the console link the server printed (…/#token=…) or paste the token in the field at the top right.`,
      { key: 'auth', sticky: true, action: { label: 'enter token', run: () => $('#token-input').focus() } });
  });
  if (!getToken()) {
    $('#token-form').classList.add('needs-token');
    showAlert('warn', 'No API token: viewing works, but starting runs, editing missions and the live stream need the token (open the link the server printed, …/#token=…).', { key: 'auth', sticky: true });
  }
}

// --------------------------------------------------------------------------- map
let mapView;

function initMap() {
  const canvas = $('#map');
  mapView = new MapView(canvas, state, {
    getCircles: () => circlesForMap(),
    selectedCircle: () => state.selectedCircle,
    commitCircle: (c, isNew) => commitCircle(c, isNew),
    selectCircle: (id) => { state.selectedCircle = id; bus.emit('circles'); mapView.requestDraw(); },
    editable: () => canEditCircles(),
    onCursor: renderCursor,
    onFollowChange: () => bus.emit('follow'),
    onCannotEdit: () => showAlert('warn', 'Landing circles belong to a run: connect to a run (run list) or switch the map to Plan with a mission selected.', { key: 'cannot-edit' }),
  });
  initLive(mapView);
  const o = mapView.options;
  const bind = (id, key, parse = (n) => n.checked) => {
    const node = $(id);
    if (node.type === 'checkbox') node.checked = o[key]; else node.value = o[key];
    node.addEventListener(node.type === 'checkbox' ? 'change' : 'input', () => {
      o[key] = parse(node);
      if (key === 'tint' || key === 'zFactor') state.elev._shadedRange = null;
      if (key === 'overlay') { refreshOverlay(true); renderLegend(); }
      if (key === 'follow' && o.follow && state.pose) { mapView.view.cx = state.pose.x; mapView.view.cy = state.pose.y; }
      mapView.requestDraw();
    });
  };
  bind('#opt-hillshade', 'hillshade');
  bind('#opt-tint', 'tint');
  bind('#opt-overlay', 'overlay', n => n.value);
  bind('#opt-opacity', 'opacity', n => Number(n.value));
  bind('#opt-trajectory', 'trajectory');
  bind('#opt-footprint', 'footprint');
  bind('#opt-sites', 'sites');
  bind('#opt-follow', 'follow');
  bind('#opt-zfactor', 'zFactor', n => Number(n.value));
  bus.on('follow', () => { $('#opt-follow').checked = o.follow; });
  for (const btn of document.querySelectorAll('[data-tool]')) {
    btn.addEventListener('click', () => setTool(btn.dataset.tool));
  }
  $('#map-fit').addEventListener('click', fitMap);
  for (const btn of document.querySelectorAll('[data-mode]')) {
    btn.addEventListener('click', () => { setMode(btn.dataset.mode); if (btn.dataset.mode === 'plan') fitPlan(); else fitMap(); });
  }
  bus.on('mode', () => {
    for (const btn of document.querySelectorAll('[data-mode]')) btn.classList.toggle('active', btn.dataset.mode === state.mode);
    document.body.dataset.mode = state.mode;
    $('#live-controls').hidden = state.mode !== 'live';
    renderLegend();
    mapView.requestDraw();
  });
  bus.emit('mode');
  bus.on('map', () => renderLegendThrottled());
  bus.on('behaviour', () => renderLegendThrottled());
  window.addEventListener('keydown', (e) => {
    if (e.target.closest('input, textarea, select')) return;
    if (e.key === 'c') setTool(mapView.tool === 'circle' ? 'pan' : 'circle');
    else if (e.key === 'Escape') setTool('pan');
    else if (e.key === 'f') fitMap();
  });
  setInterval(() => refreshOverlay(false), 2000);
}

function setTool(tool) {
  mapView.tool = tool;
  for (const btn of document.querySelectorAll('[data-tool]')) btn.classList.toggle('active', btn.dataset.tool === tool);
  $('#map').dataset.tool = tool;
}

function fitMap() {
  if (state.mode === 'plan') return fitPlan();
  const win = state.window;
  let trBox = null;
  for (const [x, y] of state.trajectory) trBox = unionBox(trBox, [x, y, x, y]);
  const box = unionBox(state.elev.bbox(), win ? gridBox(win.origin, win.resolution, win.size, win.size) : null, trBox);
  if (box) mapView.fit(box);
}

let overlayBusy = false;
async function refreshOverlay(force) {
  const layer = mapView.options.overlay;
  if (!PNG_LAYERS.includes(layer) || !state.runId || state.mode !== 'live' || overlayBusy) return;
  if (!force && !isActive(state.run) && mapView.overlay?.layer === layer && mapView.overlay.runId === state.runId) return;
  overlayBusy = true;
  const runId = state.runId;
  try {
    const { bitmap, geo } = await fetchGeoPng(`/runs/${runId}/map?layer=${layer}&format=png`);
    if (runId !== state.runId || mapView.options.overlay !== layer) { bitmap.close?.(); return; }
    mapView.setOverlay(bitmap, geo, layer);
    mapView.overlay.runId = runId;
    renderLegend();
  } catch (err) {
    if (force) showAlert('warn', `${layer} layer: ${err.message}`, { key: 'overlay' });
  } finally {
    overlayBusy = false;
  }
}

let legendTimer = null;
function renderLegendThrottled() {
  if (legendTimer) return;
  legendTimer = setTimeout(() => { legendTimer = null; renderLegend(); }, 500);
}

function renderLegend() {
  const box = $('#map-legend');
  if (state.mode !== 'live') { box.hidden = true; return; }
  box.hidden = false;
  const parts = [];
  const elev = state.elev;
  if (mapView.options.hillshade && Number.isFinite(elev.lo)) {
    parts.push(el('div', { class: 'legend-row' }, el('span', { class: 'ramp ramp-elev' }), `elevation ${fmt(elev.lo, 2)} … ${fmt(elev.hi, 2)} m`));
  }
  const ov = mapView.options.overlay;
  if (ov === 'landing') {
    parts.push(el('div', { class: 'legend-row' },
      el('span', { class: 'sw', style: { background: 'rgb(60,190,60)' } }), 'safe',
      el('span', { class: 'sw', style: { background: 'rgb(230,50,50)' } }), 'hazard',
      el('span', { class: 'sw', style: { background: 'rgb(230,210,40)' } }), 'not evaluated'));
  } else if (PNG_LAYERS.includes(ov)) {
    const r = mapView.overlay?.layer === ov ? mapView.overlay.geo.range : null;
    parts.push(el('div', { class: 'legend-row' }, el('span', { class: 'ramp ramp-viridis' }),
      `${ov}${r ? ` ${fmt(r[0], ov === 'count' ? 0 : 3)} … ${fmt(r[1], ov === 'count' ? 0 : 3)} ${LAYER_UNITS[ov]}` : ' (loading…)'}`));
  }
  parts.push(el('div', { class: 'legend-row' },
    el('span', { class: 'sym sym-site' }), 'site', el('span', { class: 'sym sym-remembered' }), 'remembered',
    el('span', { class: 'sym sym-best' }), 'best in circle'));
  if (state.behaviour?.available && state.behaviour.runId === state.runId) {
    parts.push(el('div', { class: 'legend-row' },
      el('span', { class: 'sym sym-target' }), 'target', el('span', { class: 'sw', style: { background: '#ffd166' } }), 'survey plan / swath',
      el('span', { class: 'sw', style: { background: '#f78cff' } }), 'chosen site', el('span', { class: 'sw', style: { background: '#ff6b9a' } }), '✕ touchdown'));
  }
  setChildren(box, parts);
}

function renderCursor(c) {
  const node = $('#cursor');
  if (!c) { node.textContent = ''; return; }
  const z = Number.isFinite(c.z) ? ` · z ${c.z.toFixed(3)} m` : '';
  const label = c.label !== null && c.label !== undefined ? ` · ${LABEL_NAMES[c.label] ?? c.label}` : '';
  node.textContent = `x ${c.x.toFixed(2)} m · y ${c.y.toFixed(2)} m${z}${label}`;
}

// --------------------------------------------------------------------------- test contract
function exposeState() {
  window.consoleState = {
    /** observed elevation cells held by the console (distinct cells received over the stream) */
    get mapCells() { return state.elev.observed; },
    /** observed cells received, repeats included */
    get mapCellsReceived() { return state.elev.received; },
    get mapMessages() { return state.counters.mapMessages; },
    get landingMessages() { return state.counters.landingMessages; },
    get runId() { return state.runId; },
    get runState() { return state.run?.state ?? null; },
    get streamState() { return state.streamState; },
    get mode() { return state.mode; },
    get mission() { return state.selectedMission; },
    get circles() { return circlesForMap().map(c => ({ id: c.id, x: c.x, y: c.y, radius: c.radius, status: c.result?.status ?? null, sites: c.result?.sites?.length ?? 0 })); },
    get sites() { return { current: state.sites.current.length, remembered: state.sites.remembered.length }; },
    get events() { return state.events.map(e => e.kind); },
    get view() { const v = mapView.view; return { cx: v.cx, cy: v.cy, scale: v.scale, width: v.width, height: v.height }; },
    get stream() { return streamStats(); },
    get tiles() { return state.elev.tiles.size; },
    get drawMs() { return mapView.frameMs; },
    /** landing behaviour of the connected run: null unless GET /behaviour answered 200 */
    get behaviour() {
      const b = state.behaviour;
      if (!b?.available || b.runId !== state.runId) return null;
      return { state: b.data?.state ?? null, case: b.data?.case ?? null, target: b.target, site: b.site,
               survey: b.survey ? b.survey.waypoints.length : 0, touchdown: b.touchdown, events: (b.history || []).map(e => e.kind) };
    },
    /** canvas CSS pixel of world (x, y) */
    worldToCanvas: (x, y) => mapView.view.toScreen(x, y),
    /** same as worldToCanvas: CSS px relative to the canvas' top-left corner */
    worldToScreen: (x, y) => mapView.view.toScreen(x, y),
    canvasToWorld: (sx, sy) => mapView.view.toWorld(sx, sy),
  };
}

// --------------------------------------------------------------------------- boot
function boot() {
  initAlerts($('#alerts'));
  initToken();
  loadPlannedCircles();
  initTokenUi();
  initMap();
  initCircles(mapView);
  initPlan(mapView);
  initMissions();
  initRuns();
  initTimeline();
  initEvents();
  initCamera();
  initViewer();
  initBehaviour(mapView);
  exposeState();
  setTool('pan');
  renderLegend();
}

boot();
