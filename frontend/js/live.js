// The connection to one run: its WebSocket stream into the console state, controls, circles.

import { get, post, put, del } from './api.js';
import { state, bus, resetLive, isActive, savePlannedCircles } from './state.js';
import { RunStream } from './stream.js';
import { typedPayload } from './link.js';
import { showAlert, alertError } from './alerts.js';
import { newId } from './util.js';

let stream = null;
let mapView = null;

export function initLive(view) { mapView = view; }

/** Connect the console to run `runId` (its stream replaces any other). */
export function connectRun(runId) {
  if (stream) { stream.close(); stream = null; }
  if (state.runId !== runId) {
    resetLive();
    mapView?.clearLive();
    if (mapView) mapView.hasFitted = false;
  }
  state.runId = runId;
  if (!runId) { state.streamState = 'idle'; bus.emit('run'); bus.emit('status'); bus.emit('circles'); bus.emit('events'); return; }
  setMode('live');
  stream = new RunStream(runId, { onJson, onBinary, onState });
  stream.connect();
  bus.emit('run');
  get(`/runs/${runId}`).then(run => { if (state.runId === runId && !state.run) { state.run = run; bus.emit('status'); loadRunMission(run); } })
    .catch(err => { if (err.status === 404) showAlert('warn', `run ${runId} is not known to the server`); });
}

export function reconnect() { stream?.reconnect(); }
export function streamStats() { return stream?.stats || null; }

export function setMode(mode) {
  if (state.mode === mode) return;
  state.mode = mode;
  bus.emit('mode');
}

function onState(s, detail) {
  state.streamState = s;
  bus.emit('stream', detail);
  if (s === 'gone') showAlert('warn', `run ${state.runId}: ${detail || 'unknown run'}`, { key: 'stream' });
}

async function loadRunMission(run) {
  if (!run?.mission || state.runMission) return;
  try {
    const detail = await get(`/missions/${encodeURIComponent(run.mission)}`);
    if (state.run?.id === run.id) { state.runMission = detail.mission; bus.emit('status'); }
  } catch { /* a replay of a mission that is not in missions/ */ }
}

function onJson(msg) {
  switch (msg.type) {
    case 'snapshot': {
      state.run = msg.run;
      state.window = msg.window;
      state.elev.configure(msg.window);
      state.trajectory = (msg.trajectory || []).map(p => [...p]);
      state.circles = new Map((msg.circles || []).map(c => [c.id, c]));
      state.events = msg.events || [];
      if (msg.run.pose) state.pose = msg.run.pose;
      if (mapView && !mapView.hasFitted) {
        const w = msg.window, half = (w.size * w.resolution) / 2;
        const cx = w.origin[0] - w.resolution / 2 + half, cy = w.origin[1] - w.resolution / 2 + half;
        mapView.fit([cx - half, cy - half, cx + half, cy + half]);
      }
      loadRunMission(msg.run);
      bus.emit('status'); bus.emit('circles'); bus.emit('events'); bus.emit('pose');
      break;
    }
    case 'status': {
      const prev = state.run?.state;
      state.run = msg.run;
      state.counters.statusMessages++;
      bus.emit('status');
      if (prev && prev !== msg.run.state) bus.emit('runs-changed');
      break;
    }
    case 'pose': {
      state.pose = msg.pose;
      state.footprint = msg.footprint;
      state.counters.poseMessages++;
      const last = state.trajectory[state.trajectory.length - 1];
      const p = msg.pose;
      if (!last || last[0] !== p.x || last[1] !== p.y || last[2] !== p.z) state.trajectory.push([p.x, p.y, p.z]);
      if (state.trajectory.length > 50000) state.trajectory.splice(0, state.trajectory.length - 50000);
      mapView?.follow(p.x, p.y);
      bus.emit('pose');
      break;
    }
    case 'sites':
      state.sites = { current: msg.current || [], remembered: msg.remembered || [], t_ns: msg.t_ns };
      state.counters.siteMessages++;
      bus.emit('sites');
      break;
    case 'circle':
      if (msg.deleted) state.circles.delete(msg.circle.id);
      else state.circles.set(msg.circle.id, msg.circle);
      if (msg.deleted && state.selectedCircle === msg.circle.id) state.selectedCircle = null;
      bus.emit('circles');
      break;
    case 'event':
      onEvent(msg);
      break;
    default:
      console.debug('unhandled stream message', msg.type);
  }
  mapView?.requestDraw();
}

function onEvent(ev) {
  state.events.push(ev);
  if (state.events.length > 2000) state.events.splice(0, state.events.length - 2000);
  bus.emit('events', ev);
  const where = `run ${state.runId}`;
  if (ev.kind === 'run_failed') showAlert('error', `${where} failed: ${ev.message}`, { key: `failed-${state.runId}` });
  else if (ev.kind === 'run_stopped') showAlert('warn', `${where} stopped: ${ev.message}`);
  else if (ev.kind === 'run_finished') showAlert('ok', `${where} finished: ${ev.message}`);
  else if (/error|fail|lost|degraded|emergency/i.test(ev.kind)) showAlert('warn', `${where}: ${ev.kind}: ${ev.message}`);
  if (ev.kind === 'run_failed' || ev.kind === 'run_stopped' || ev.kind === 'run_finished') bus.emit('runs-changed');
  if (ev.kind === 'seeked') resync();
}

/** After a seek the server rebuilt its map: drop ours and take a fresh snapshot. */
function resync() {
  state.elev.clear();
  state.trajectory = [];
  mapView?.clearLive();
  stream?.reconnect();
}

function onBinary(header, payload) {
  if (header.type === 'map') {
    const q = typedPayload(payload, header.dtype || 'int16', header.rows * header.cols);
    state.window = header.window;
    state.elev.applyRegion(header, q);
    state.counters.mapMessages++;
    bus.emit('map');
  } else if (header.type === 'landing') {
    const labels = typedPayload(payload, 'uint8', header.rows * header.cols);
    state.window = header.window;
    mapView?.setLanding(header, labels);
    state.counters.landingMessages++;
    bus.emit('map');
  }
  mapView?.requestDraw();
}

// --------------------------------------------------------------------------- runs
export async function startRun(body) {
  // drop the current run at once, so nothing on screen (or in consoleState) is mistaken for the new one
  const previous = state.runId;
  connectRun(null);
  let run;
  try {
    run = await post('/runs', body);
  } catch (err) {
    if (previous) connectRun(previous);
    throw err;
  }
  mapView?.clearLive();
  if (body.source === 'log') state.runLogs[run.id] = body.log;
  connectRun(run.id);
  state.run = run;
  bus.emit('status');
  bus.emit('runs-changed');
  // planned circles of this mission go to the new run
  const planned = state.plannedCircles[run.mission] || [];
  for (const c of planned) {
    putCircle({ ...c, id: c.id || newId() }).catch(err => alertError(`circle ${c.label}`, err));
  }
  return run;
}

export async function control(action, extra = {}) {
  if (!state.runId) return null;
  try {
    const run = await post(`/runs/${state.runId}/control`, { action, ...extra });
    state.run = run;
    bus.emit('status');
    return run;
  } catch (err) {
    alertError(`${action}`, err);
    return null;
  }
}

// --------------------------------------------------------------------------- circles
export function circlesForMap() {
  if (state.mode === 'plan') return state.plannedCircles[state.selectedMission] || [];
  return [...state.circles.values()];
}

/** Create or update a circle of the connected run (optimistically shown). */
export async function putCircle(c) {
  const id = c.id || newId();
  const body = { x: +c.x, y: +c.y, radius: +c.radius, emergency: !!c.emergency, label: (c.label || '').slice(0, 64) };
  const prev = state.circles.get(id);
  state.circles.set(id, { ...(prev || {}), ...body, id, result: prev?.result ?? null, pending: true });
  bus.emit('circles');
  mapView?.requestDraw();
  try {
    const out = await put(`/runs/${state.runId}/circles/${encodeURIComponent(id)}`, body);
    state.circles.set(id, out);
    return out;
  } catch (err) {
    if (prev) state.circles.set(id, prev); else state.circles.delete(id);
    throw err;
  } finally {
    bus.emit('circles');
    mapView?.requestDraw();
  }
}

export async function deleteCircle(id) {
  if (state.mode === 'plan') {
    const list = state.plannedCircles[state.selectedMission] || [];
    state.plannedCircles[state.selectedMission] = list.filter(c => c.id !== id);
    savePlannedCircles();
    bus.emit('circles');
    mapView?.requestDraw();
    return;
  }
  const prev = state.circles.get(id);
  state.circles.delete(id);
  bus.emit('circles');
  try {
    await del(`/runs/${state.runId}/circles/${encodeURIComponent(id)}`);
  } catch (err) {
    if (err.status !== 404 && prev) { state.circles.set(id, prev); bus.emit('circles'); }
    alertError(`delete circle ${prev?.label || id}`, err);
  }
  mapView?.requestDraw();
}

/** Create/update a circle in whichever mode the map is in. */
export async function commitCircle(c, isNew) {
  const list = state.mode === 'plan' ? (state.plannedCircles[state.selectedMission] || []) : [...state.circles.values()];
  const label = c.label || nextLabel(list);
  const circle = { emergency: false, ...c, label, id: isNew ? newId() : c.id };
  state.selectedCircle = circle.id;
  if (state.mode === 'plan') {
    const name = state.selectedMission;
    if (!name) return;
    const others = list.filter(x => x.id !== circle.id);
    state.plannedCircles[name] = [...others, { id: circle.id, x: circle.x, y: circle.y, radius: circle.radius, emergency: circle.emergency, label: circle.label }];
    savePlannedCircles();
    bus.emit('circles');
    mapView?.requestDraw();
    return;
  }
  if (!state.runId) return;
  try {
    await putCircle(circle);
  } catch (err) {
    alertError(`circle ${circle.label}`, err);
  }
}

function nextLabel(list) {
  const used = new Set(list.map(c => c.label));
  for (let i = 1; ; i++) if (!used.has(`C${i}`)) return `C${i}`;
}

export function canEditCircles() {
  if (state.mode === 'plan') return !!state.selectedMission;
  return !!state.runId;
}

export { isActive };
