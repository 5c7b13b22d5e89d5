// Runs: start a sim run, replay a log, the run list, and the status panel of the connected run.

import { get } from '../api.js';
import { state, bus, isActive } from '../state.js';
import { el, setChildren, $, fmt, fmtTime, fmtBytes, throttle } from '../util.js';
import { alertError, showAlert } from '../alerts.js';
import { connectRun, startRun, streamStats } from '../live.js';

export function initRuns() {
  $('#start-run').addEventListener('click', onStart);
  $('#replay-log').addEventListener('click', onReplay);
  $('#logs-refresh').addEventListener('click', refreshLogs);
  bus.on('missions', updateStartButton);
  bus.on('mission', updateStartButton);
  bus.on('runs', renderRuns);
  bus.on('run', renderRuns);
  bus.on('status', throttle(renderStatus, 250));
  bus.on('status', throttle(renderRuns, 1000));
  bus.on('stream', renderStatus);
  bus.on('logs', renderLogs);
  bus.on('runs-changed', () => refreshRuns());
  updateStartButton();
  refreshLogs();
  refreshRuns(true);
  setInterval(() => refreshRuns(), 3000);
  setInterval(() => renderStatus(), 1000);
}

function updateStartButton() {
  const m = state.missions.find(x => x.name === state.selectedMission);
  const btn = $('#start-run');
  btn.disabled = !m || !m.valid;
  btn.title = !m ? 'select a mission first' : m.valid ? `start a simulated run of ${m.name}` : `mission ${m.name} is invalid`;
  $('#start-mission').textContent = m ? m.name : 'no mission selected';
}

async function onStart() {
  const mission = state.selectedMission;
  if (!mission) return showAlert('warn', 'select a mission first');
  const speed = Number($('#start-speed').value) || 1;
  const btn = $('#start-run');
  btn.disabled = true;
  try {
    const run = await startRun({ mission, source: 'sim', speed });
    showAlert('ok', `sim run ${run.id} of ${mission} started`);
  } catch (err) {
    alertError(`start ${mission}`, err);
  } finally {
    updateStartButton();
  }
}

async function onReplay() {
  const log = $('#log-select').value;
  if (!log) return showAlert('warn', 'no log selected');
  const speed = Number($('#start-speed').value) || 1;
  try {
    const run = await startRun({ source: 'log', log, speed });
    showAlert('ok', `replay ${run.id} of ${log} started`);
  } catch (err) {
    alertError(`replay ${log}`, err);
  }
}

export async function refreshLogs() {
  try {
    state.logs = await get('/logs');
    bus.emit('logs');
  } catch (err) {
    alertError('logs', err);
  }
}

function logDuration(l) {
  return l.start_ns !== null && l.end_ns !== null ? l.end_ns - l.start_ns : null;
}

function renderLogs() {
  const sel = $('#log-select');
  const keep = sel.value;
  const active = new Set(state.runs.filter(isActive).map(r => r.log));
  setChildren(sel, state.logs.length ? state.logs.map(l => el('option', {
    value: l.name, disabled: !!l.error || active.has(l.name),
    title: l.error || `${l.messages ?? '?'} messages`,
  }, `${l.name} · ${fmtBytes(l.size_bytes)} · ${logDuration(l) !== null ? fmtTime(logDuration(l)) : l.error ? 'unreadable' : '?'}${active.has(l.name) ? ' (recording)' : ''}`))
    : el('option', { value: '' }, 'no logs in logs/'));
  if ([...sel.options].some(o => o.value === keep)) sel.value = keep;
  $('#replay-log').disabled = !state.logs.some(l => !l.error && !active.has(l.name));
}

export async function refreshRuns(initial = false) {
  try {
    state.runs = await get('/runs');
  } catch (err) {
    if (initial) alertError('runs', err);
    return;
  }
  const mine = state.runs.find(r => r.id === state.runId);
  if (mine && state.streamState !== 'open') { state.run = mine; bus.emit('status'); }
  bus.emit('runs');
  if (initial && !state.runId) {
    const latest = [...state.runs].reverse().find(isActive);
    if (latest) connectRun(latest.id);
  }
}

function renderRuns() {
  const list = $('#run-list');
  if (!state.runs.length) {
    setChildren(list, el('li', { class: 'empty' }, 'no runs yet'));
    return;
  }
  setChildren(list, [...state.runs].reverse().map(r => {
    const run = r.id === state.runId && state.run ? state.run : r;
    return el('li', {
      class: `run-item${r.id === state.runId ? ' selected' : ''}`, dataset: { testid: 'run-item', id: r.id, state: run.state },
      tabindex: 0, role: 'button', title: 'view this run', onclick: () => connectRun(r.id),
      onkeydown: (e) => { if (e.key === 'Enter') connectRun(r.id); },
    },
    el('div', { class: 'ri-head' },
      el('span', { class: 'ri-id mono' }, r.id),
      el('span', { class: `state state-${run.state}` }, run.state)),
    el('div', { class: 'ri-sub' }, `${r.mission} · ${r.source}${state.runLogs[r.id] ? ` (${state.runLogs[r.id]})` : ''} · ${run.frame}/${run.frames_total ?? '?'} frames · ×${fmt(run.speed, 2).replace(/\.?0+$/, '')}`));
  }));
  renderLogs();
}

const HEALTH_LABELS = {
  state: ['state', v => v], lag_ms: ['lag', v => `${fmt(v, 1)} ms`], frames_dropped: ['dropped frames', v => v],
  map_ms: ['map', v => `${fmt(v, 1)} ms`], detect_ms: ['detect', v => `${fmt(v, 1)} ms`], frame_ms: ['frame', v => `${fmt(v, 1)} ms`],
  agl_m: ['height AGL', v => `${fmt(v, 2)} m`],
};

function kv(rows) {
  return el('table', { class: 'kv' }, el('tbody', {}, rows.map(([k, v, cls]) => el('tr', { class: cls || '' }, el('th', {}, k), el('td', {}, v)))));
}

export function renderStatus() {
  const run = state.run;
  const stateText = run ? run.state : state.runId ? 'connecting' : 'idle';
  for (const node of [$('#run-state'), $('#hdr-run-state')]) {
    node.textContent = stateText;
    node.className = `state state-${stateText}`;
  }
  $('#hdr-run').textContent = run ? `${run.mission} · ${run.id}` : state.runId || 'no run';
  const conn = $('#conn');
  conn.textContent = state.runId ? `stream ${state.streamState}` : 'no stream';
  conn.className = `pill pill-${state.streamState}`;
  const box = $('#status-body');
  if (!run) {
    setChildren(box, el('p', { class: 'muted' }, state.runId ? `waiting for run ${state.runId}…` : 'No run connected. Select a mission and start a run, or pick one from the run list.'));
    return;
  }
  const h = run.health || {};
  const healthRows = Object.entries(h).filter(([k]) => k !== 'camera').map(([k, v]) => {
    const [label, f] = HEALTH_LABELS[k] || [k.replace(/_/g, ' '), x => (typeof x === 'number' ? fmt(x, 2) : typeof x === 'object' ? JSON.stringify(x) : String(x))];
    const bad = (k === 'state' && v !== 'nominal') || (k === 'frames_dropped' && v > 0) || (k === 'lag_ms' && v > 1000);
    return [label, f(v), bad ? 'warn' : ''];
  });
  const counts = Object.entries(run.counts || {}).map(([k, v]) => [k.replace(/_/g, ' '), Number(v).toLocaleString()]);
  const progress = run.frames_total ? Math.min(1, run.frame / run.frames_total) : null;
  const stats = streamStats();
  setChildren(box,
    kv([
      ['run', el('span', { class: 'mono' }, run.id)],
      ['mission', run.mission],
      ['source', `${run.source}${state.runLogs[run.id] ? ` · ${state.runLogs[run.id]}` : ''}`],
      ['state', el('span', { class: `state state-${run.state}` }, run.state)],
      ['time', `${fmtTime(run.t_ns)} / ${fmtTime(run.duration_ns ?? NaN)}`],
      ['frame', `${run.frame} / ${run.frames_total ?? '?'}`],
      ['speed', `×${run.speed}`],
      ['pose', run.pose ? `x ${fmt(run.pose.x, 2)}  y ${fmt(run.pose.y, 2)}  z ${fmt(run.pose.z, 2)} m · yaw ${fmt(run.pose.yaw_deg, 0)}°` : '–'],
      ['recording', run.log ? el('a', { href: `/api/v1/logs/${encodeURIComponent(run.log)}`, download: run.log }, run.log) : '–'],
    ]),
    progress !== null ? el('div', { class: 'progress', title: `${Math.round(progress * 100)} %` }, el('div', { class: 'progress-bar', style: { width: `${progress * 100}%` } })) : null,
    el('h3', {}, 'Health'), kv(healthRows),
    el('h3', {}, 'Counts'), kv(counts),
    el('h3', {}, 'Console'), kv([
      ['map cells', state.elev.observed.toLocaleString()],
      ['messages', stats ? `${stats.json} json · ${stats.binary} binary · ${fmtBytes(stats.bytes)}` : '–'],
      ['map / landing msgs', `${state.counters.mapMessages} / ${state.counters.landingMessages}`],
    ]),
    run.error ? el('div', { class: 'run-error', dataset: { testid: 'run-error' } }, run.error) : null,
  );
}
