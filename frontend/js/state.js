// The console's state, shared by the panels, and its change bus.
// Topics: missions, mission, logs, runs, run, status, map, sites, circles, events, pose, plan, mode, stream.

import { Emitter } from './util.js';
import { ElevationStore } from './elevation.js';

export const bus = new Emitter();

export const state = {
  missions: [],
  selectedMission: null,    // name
  missionDetail: null,      // GET /missions/{name}
  logs: [],
  runs: [],
  runId: null,              // the run the console is connected to
  run: null,                // its RunPublic
  runMission: null,         // the mission dict of that run (when the server has it)
  runLogs: {},              // run id -> source log name (for replays started here)
  window: null,             // latest MapWindow
  elev: new ElevationStore(),
  trajectory: [],           // [[x, y, z]]
  pose: null,
  footprint: null,          // [[x, y]] x 4
  sites: { current: [], remembered: [], t_ns: 0 },
  circles: new Map(),       // id -> CirclePublic (+ pending)
  selectedCircle: null,
  events: [],
  mode: 'live',             // 'live' | 'plan'
  plan: null,               // buildPlan(...) + mission name
  priorStatus: '',          // '' | 'loading' | 'ok' | 'unavailable' | error text
  plannedCircles: {},       // mission -> [circle] (local, before a run)
  streamState: 'idle',
  behaviour: emptyBehaviourState(), // landing behaviour of a closed-loop run (panels/behaviour.js)
  counters: { mapMessages: 0, landingMessages: 0, siteMessages: 0, statusMessages: 0, poseMessages: 0 },
};

/** Reset everything that belongs to the connected run. */
export function resetLive() {
  state.run = null;
  state.runMission = null;
  state.window = null;
  state.elev.clear();
  state.trajectory = [];
  state.pose = null;
  state.footprint = null;
  state.sites = { current: [], remembered: [], t_ns: 0 };
  state.circles = new Map();
  state.selectedCircle = null;
  state.events = [];
  state.behaviour = emptyBehaviourState();
  for (const k of Object.keys(state.counters)) state.counters[k] = 0;
}

export function emptyBehaviourState() {
  return { runId: null, available: false, checked: false, data: null, final: false,
           survey: null, site: null, touchdown: null, target: null, history: [] };
}

const PLANNED_KEY = 'landing.plannedCircles';
export function loadPlannedCircles() {
  try { state.plannedCircles = JSON.parse(localStorage.getItem(PLANNED_KEY) || '{}') || {}; } catch { state.plannedCircles = {}; }
}
export function savePlannedCircles() {
  try { localStorage.setItem(PLANNED_KEY, JSON.stringify(state.plannedCircles)); } catch { /* quota */ }
}

export const ACTIVE = ['starting', 'running', 'paused'];
export const isActive = (run) => !!run && ACTIVE.includes(run.state);
