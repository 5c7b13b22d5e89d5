// Transport and timeline: pause/resume/stop, speed, and a scrubber (seek via control) with
// event marks (events carry t_ns) and the current time.

import { state, bus, isActive } from '../state.js';
import { el, setChildren, $, fmtTime, throttle } from '../util.js';
import { control } from '../live.js';

const SPEEDS = [0.25, 0.5, 1, 2, 4, 8, 16, 32, 64, 100];
let scrub = null; // fraction while dragging

export function initTimeline() {
  const speed = $('#tl-speed');
  setChildren(speed, SPEEDS.map(s => el('option', { value: s }, `×${s}`)));
  speed.value = '1';
  speed.addEventListener('change', () => control('speed', { speed: Number(speed.value) }));
  $('#tl-play').addEventListener('click', () => control(state.run?.state === 'paused' ? 'resume' : 'pause'));
  $('#tl-stop').addEventListener('click', () => { if (window.confirm(`Stop run ${state.runId}?`)) control('stop'); });
  const track = $('#tl-track');
  track.addEventListener('pointerdown', (e) => {
    if (!seekable()) return;
    track.setPointerCapture(e.pointerId);
    scrub = frac(e);
    render();
  });
  track.addEventListener('pointermove', (e) => {
    const d = duration();
    const hover = $('#tl-hover');
    if (d) {
      const f = frac(e);
      hover.textContent = fmtTime(f * d);
      hover.style.left = `${f * 100}%`;
      hover.hidden = false;
    }
    if (scrub !== null) { scrub = frac(e); render(); }
  });
  track.addEventListener('pointerleave', () => { $('#tl-hover').hidden = true; });
  track.addEventListener('pointerup', (e) => {
    if (scrub === null) return;
    const f = frac(e);
    scrub = null;
    const d = duration();
    if (d && seekable()) control('seek', { t_s: Math.max(0, (f * d) / 1e9) });
    render();
  });
  track.addEventListener('keydown', (e) => {
    if (!seekable() || !state.run) return;
    const step = (e.shiftKey ? 10 : 2) * 1e9;
    if (e.key === 'ArrowRight' || e.key === 'ArrowLeft') {
      e.preventDefault();
      const t = Math.max(0, state.run.t_ns + (e.key === 'ArrowRight' ? step : -step));
      control('seek', { t_s: t / 1e9 });
    }
  });
  const later = throttle(render, 150);
  for (const t of ['status', 'events', 'run', 'logs']) bus.on(t, later);
  render();
}

function frac(e) {
  const rect = $('#tl-track').getBoundingClientRect();
  return Math.min(1, Math.max(0, (e.clientX - rect.left) / Math.max(rect.width, 1)));
}

/** Duration of the connected run [ns]: its own, its source log's, or estimated from frames. */
export function duration() {
  const run = state.run;
  if (!run) return null;
  if (run.duration_ns) return run.duration_ns;
  const logName = state.runLogs[run.id];
  const log = logName && state.logs.find(l => l.name === logName);
  if (log && log.end_ns !== null && log.start_ns !== null && log.end_ns > log.start_ns) return log.end_ns - log.start_ns;
  if (run.frames_total && run.frame > 1 && run.t_ns > 0) return (run.t_ns / (run.frame - 1)) * (run.frames_total - 1);
  return null;
}

function seekable() {
  return isActive(state.run) && state.run.source !== 'live' && !!duration();
}

function render() {
  const run = state.run;
  const active = isActive(run);
  $('#tl-play').disabled = !active;
  $('#tl-play').textContent = run?.state === 'paused' ? '▶ Resume' : 'Pause';
  $('#tl-play').title = run?.state === 'paused' ? 'resume' : 'pause';
  $('#tl-stop').disabled = !active;
  $('#tl-speed').disabled = !active;
  if (run && document.activeElement !== $('#tl-speed')) {
    const s = String(run.speed);
    if (![...$('#tl-speed').options].some(o => o.value === s)) $('#tl-speed').append(el('option', { value: s }, `×${s}`));
    $('#tl-speed').value = s;
  }
  const d = duration();
  const track = $('#tl-track');
  track.classList.toggle('disabled', !seekable());
  track.title = !run ? 'no run' : run.source === 'live' ? 'live runs cannot seek' : !active ? `run ${run.state}` : 'click or drag to seek';
  const f = scrub !== null ? scrub : run && d ? Math.min(1, run.t_ns / d) : 0;
  $('#tl-progress').style.width = `${f * 100}%`;
  $('#tl-handle').style.left = `${f * 100}%`;
  $('#tl-time').textContent = run ? `${fmtTime(scrub !== null && d ? scrub * d : run.t_ns)} / ${d ? fmtTime(d) : '?'}` : '–';
  $('#tl-frames').textContent = run ? `frame ${run.frame}/${run.frames_total ?? '?'}` : '';
  const marks = $('#tl-marks');
  const evs = d ? state.events.filter(ev => Number.isFinite(ev.t_ns)) : [];
  setChildren(marks, evs.slice(-300).map(ev => el('span', {
    class: `tl-mark kind-${ev.kind}`, style: { left: `${Math.min(1, ev.t_ns / d) * 100}%` },
    title: `${fmtTime(ev.t_ns)} ${ev.kind}: ${ev.message}`, dataset: { testid: 'timeline-mark' },
  })));
}
