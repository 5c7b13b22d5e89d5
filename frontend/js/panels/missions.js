// Missions: the list (GET /missions) and the YAML editor (GET/PUT/POST/DELETE /missions/{name})
// with the server's 422 problem list next to it.

import { get, put, post, del } from '../api.js';
import { state, bus } from '../state.js';
import { el, setChildren, $ } from '../util.js';
import { showAlert, alertError } from '../alerts.js';

const NAME = /^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$/;
let loadedYaml = '';
let mode = 'edit'; // 'edit' | 'new'

export function initMissions() {
  $('#missions-refresh').addEventListener('click', () => refreshMissions());
  $('#mission-new').addEventListener('click', () => startNew());
  $('#editor-save').addEventListener('click', () => save());
  $('#editor-create').addEventListener('click', () => create());
  $('#editor-delete').addEventListener('click', () => remove());
  $('#editor-revert').addEventListener('click', () => revert());
  $('#editor-text').addEventListener('input', () => markDirty());
  $('#editor-text').addEventListener('keydown', (e) => {
    if ((e.ctrlKey || e.metaKey) && e.key === 's') { e.preventDefault(); mode === 'new' ? create() : save(); }
    if (e.key === 'Tab') { // indent with two spaces instead of leaving the field
      e.preventDefault();
      const t = e.target, s = t.selectionStart;
      t.setRangeText('  ', s, t.selectionEnd, 'end');
      markDirty();
    }
  });
  bus.on('missions', renderList);
  refreshMissions();
}

export async function refreshMissions() {
  try {
    state.missions = await get('/missions');
    bus.emit('missions');
  } catch (err) {
    alertError('missions', err);
  }
}

function renderList() {
  const list = $('#mission-list');
  if (!state.missions.length) {
    setChildren(list, el('li', { class: 'empty' }, 'no missions in missions/'));
    return;
  }
  setChildren(list, state.missions.map(m => el('li', {
    class: `mission-item${m.name === state.selectedMission ? ' selected' : ''}${m.valid ? '' : ' invalid'}`,
    dataset: { testid: 'mission-item', name: m.name, valid: String(m.valid) },
    tabindex: 0, role: 'button', title: m.error || m.description,
    onclick: () => selectMission(m.name),
    onkeydown: (e) => { if (e.key === 'Enter' || e.key === ' ') { e.preventDefault(); selectMission(m.name); } },
  },
  el('div', { class: 'mi-head' },
    el('span', { class: 'mi-name' }, m.name),
    el('span', { class: `badge ${m.valid ? 'badge-ok' : 'badge-bad'}` }, m.valid ? 'valid' : 'invalid'),
    el('span', { class: 'badge' }, m.terrain), el('span', { class: 'badge' }, m.depth)),
  el('div', { class: 'mi-desc' }, m.description || '(no description)'),
  m.valid ? null : el('div', { class: 'mi-error' }, m.error || ''))));
}

export async function selectMission(name, { keepEditor = false } = {}) {
  state.selectedMission = name;
  bus.emit('missions');
  try {
    const detail = await get(`/missions/${encodeURIComponent(name)}`);
    if (state.selectedMission !== name) return;
    state.missionDetail = detail;
    if (!keepEditor) loadEditor(detail);
    bus.emit('mission', detail);
  } catch (err) {
    alertError(`mission ${name}`, err);
  }
}

function loadEditor(detail) {
  mode = 'edit';
  loadedYaml = detail.yaml;
  $('#editor-text').value = detail.yaml;
  $('#editor-name').textContent = detail.name;
  $('#editor-newname').hidden = true;
  $('#editor-create').hidden = true;
  $('#editor-save').hidden = false;
  $('#editor-delete').hidden = false;
  showProblems(detail.valid ? [] : splitError(detail.error), detail.valid ? '' : 'the stored mission is invalid:');
  markDirty();
}

/** A MissionError's text "source: a; b" into lines. */
function splitError(text) {
  if (!text) return [];
  return String(text).split(/;\s+|\n/).filter(Boolean);
}

function markDirty() {
  const dirty = mode === 'new' || $('#editor-text').value !== loadedYaml;
  $('#editor-panel').classList.toggle('dirty', dirty);
  $('#editor-dirty').textContent = mode === 'new' ? 'new' : dirty ? 'modified' : '';
}

function showProblems(problems, title = '') {
  const box = $('#editor-errors');
  if (problems.length) $('#editor-details').open = true;
  box.hidden = !problems.length;
  setChildren(box, title ? el('li', { class: 'err-title' }, title) : null,
    problems.map(p => el('li', { dataset: { testid: 'mission-error' } }, p)));
}

function startNew() {
  mode = 'new';
  $('#editor-details').open = true;
  const template = state.missionDetail?.yaml || '# A new mission: one line that says what it is for.\nterrain:\n  size: [20.0, 20.0]\nflight:\n  waypoints: [[2.0, 10.0, 5.5], [18.0, 10.0, 5.5]]\n';
  $('#editor-text').value = template;
  $('#editor-name').textContent = '(new)';
  const nameBox = $('#editor-newname');
  nameBox.hidden = false;
  nameBox.value = state.selectedMission ? `${state.selectedMission}_copy` : '';
  nameBox.focus();
  $('#editor-create').hidden = false;
  $('#editor-save').hidden = true;
  $('#editor-delete').hidden = true;
  showProblems([]);
  markDirty();
}

async function save() {
  const name = state.selectedMission;
  if (!name) return showAlert('warn', 'select a mission to save');
  try {
    const detail = await put(`/missions/${encodeURIComponent(name)}`, { yaml: $('#editor-text').value });
    state.missionDetail = detail;
    loadEditor(detail);
    showAlert('ok', `mission ${name} saved`);
    await refreshMissions();
    bus.emit('mission', detail);
  } catch (err) {
    if (err.status === 422) showProblems(err.problems, `not saved: ${err.problems.length} problem(s)`);
    else { showProblems(err.problems, `not saved (HTTP ${err.status})`); alertError(`save ${name}`, err); }
  }
}

async function create() {
  const name = $('#editor-newname').value.trim();
  if (!NAME.test(name)) {
    showProblems([`name: must match ${NAME.source} (got '${name}')`], 'not created:');
    return;
  }
  try {
    const detail = await post('/missions', { name, yaml: $('#editor-text').value });
    showAlert('ok', `mission ${name} created`);
    await refreshMissions();
    state.selectedMission = name;
    state.missionDetail = detail;
    loadEditor(detail);
    bus.emit('missions');
    bus.emit('mission', detail);
  } catch (err) {
    showProblems(err.problems, err.status === 422 ? `not created: ${err.problems.length} problem(s)` : `not created (HTTP ${err.status})`);
  }
}

async function remove() {
  const name = state.selectedMission;
  if (!name) return;
  if (!window.confirm(`Delete mission '${name}' (missions/${name}.yaml)?`)) return;
  try {
    await del(`/missions/${encodeURIComponent(name)}`);
    showAlert('ok', `mission ${name} deleted`);
    state.selectedMission = null;
    state.missionDetail = null;
    $('#editor-text').value = '';
    $('#editor-name').textContent = '';
    loadedYaml = '';
    showProblems([]);
    await refreshMissions();
    bus.emit('mission', null);
  } catch (err) {
    alertError(`delete ${name}`, err);
  }
}

function revert() {
  if (mode === 'new') {
    if (state.missionDetail) loadEditor(state.missionDetail);
    return;
  }
  $('#editor-text').value = loadedYaml;
  showProblems([]);
  markDirty();
}
