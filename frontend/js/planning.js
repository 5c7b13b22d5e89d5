// Pre-flight planning drawn client-side from a mission's `flight` and `camera`
// (a port of navcore/sim/flight.py: waypoints, line and lawnmower patterns, sampling).
// The server's GET /missions/{name}/plan is preferred when it exists.

const DEG = Math.PI / 180;

function rot(h) { return [[Math.cos(h), -Math.sin(h)], [Math.sin(h), Math.cos(h)]]; } // (u, v) -> (x, y)
const apply = (R, [a, b]) => [R[0][0] * a + R[0][1] * b, R[1][0] * a + R[1][1] * b];
const applyT = (R, [a, b]) => [R[0][0] * a + R[1][0] * b, R[0][1] * a + R[1][1] * b];

function chord(v, p, R) {
  if (p.circle) {
    const [cx, cy, r] = p.circle;
    const c = applyT(R, [cx, cy]);
    const dv = v - c[1];
    if (Math.abs(dv) >= r) return null;
    const du = Math.sqrt(r * r - dv * dv);
    return [c[0] - du, c[0] + du];
  }
  const [xmin, ymin, xmax, ymax] = p.rect;
  const corners = [[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]].map(q => applyT(R, q));
  const us = [];
  for (let i = 0; i < 4; i++) {
    const a = corners[i], b = corners[(i + 1) % 4];
    if ((a[1] - v) * (b[1] - v) <= 0 && a[1] !== b[1]) us.push(a[0] + ((v - a[1]) / (b[1] - a[1])) * (b[0] - a[0]));
  }
  return us.length >= 2 ? [Math.min(...us), Math.max(...us)] : null;
}

/** Boustrophedon waypoints [x, y, h] over a rectangle or circle (as navcore). */
export function lawnmowerWaypoints(p) {
  const spacing = p.spacing ?? 4, height = p.height ?? 5.5;
  const R = rot((p.heading_deg ?? 0) * DEG);
  let vLo, vHi;
  if (p.circle) {
    const vc = applyT(R, p.circle.slice(0, 2))[1];
    vLo = vc - p.circle[2]; vHi = vc + p.circle[2];
  } else {
    const [xmin, ymin, xmax, ymax] = p.rect;
    const vs = [[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]].map(q => applyT(R, q)[1]);
    vLo = Math.min(...vs); vHi = Math.max(...vs);
  }
  const nLines = Math.max(Math.ceil((vHi - vLo) / spacing), 1);
  const points = [];
  for (let k = 0; k < nLines; k++) {
    const v = vLo + (vHi - vLo - (nLines - 1) * spacing) / 2 + spacing * k;
    const ch = chord(v, p, R);
    if (!ch) continue;
    const [u0, u1] = k % 2 === 0 ? ch : [ch[1], ch[0]];
    points.push([...apply(R, [u0, v]), height], [...apply(R, [u1, v]), height]);
  }
  return points;
}

/** {waypoints: [[x, y, h]], notes: [string]} of a mission's `flight` block. */
export function planWaypoints(flight) {
  const notes = [];
  if (flight.waypoints) return { waypoints: flight.waypoints.map(w => [...w]), notes };
  const p = flight.pattern;
  if (!p) return { waypoints: [], notes: ['flight has neither waypoints nor a pattern'] };
  if (p.kind === 'line') {
    let heading = p.heading_deg;
    if (heading === null || heading === undefined) {
      heading = 0;
      notes.push('line heading is random (seeded on the server); drawn east-west');
    }
    const h = heading * DEG, half = [0.5 * p.length * Math.cos(h), 0.5 * p.length * Math.sin(h)];
    const c = p.center, height = p.height ?? 5.5;
    return { waypoints: [[c[0] - half[0], c[1] - half[1], height], [c[0] + half[0], c[1] + half[1], height]], notes };
  }
  return { waypoints: lawnmowerWaypoints(p), notes };
}

/**
 * Ground footprint [m] of the nadir camera at height h: `along` = image width direction
 * = 2 h tan(hfov/2), `across` = along * height / width. navcore flies with yaw along the
 * direction of flight and the image x axis along yaw, so the image width lies along track.
 */
export function footprintSize(camera, h) {
  const cam = { width: 640, height: 480, hfov_deg: 100, ...(camera || {}) };
  const along = 2 * h * Math.tan((cam.hfov_deg * DEG) / 2);
  return { along, across: (along * cam.height) / cam.width };
}

/** Camera poses along the path every 1/frame_rate s at `speed` [m/s] (x, y, h, yaw [rad]). */
export function sampleFrames(waypoints, speed = 1, frameRate = 2, maxFrames = 20000) {
  if (!waypoints.length) return [];
  const knots = [0];
  for (let i = 1; i < waypoints.length; i++) {
    knots.push(knots[i - 1] + Math.hypot(waypoints[i][0] - waypoints[i - 1][0], waypoints[i][1] - waypoints[i - 1][1]));
  }
  const total = knots[knots.length - 1];
  const n = Math.min(Math.floor((total / speed) * frameRate + 1e-9) + 1, maxFrames);
  const step = n === maxFrames && n > 1 ? total / (n - 1) : speed / frameRate;
  const frames = [];
  let seg = 0;
  for (let k = 0; k < n; k++) {
    const s = Math.min(k * step, total);
    while (seg < waypoints.length - 2 && s >= knots[seg + 1]) seg++;
    const a = waypoints[seg], b = waypoints[Math.min(seg + 1, waypoints.length - 1)];
    const len = knots[Math.min(seg + 1, knots.length - 1)] - knots[seg];
    const f = len > 0 ? (s - knots[seg]) / len : 0;
    frames.push({ x: a[0] + f * (b[0] - a[0]), y: a[1] + f * (b[1] - a[1]), h: a[2] + f * (b[2] - a[2]),
                  yaw: len > 0 ? Math.atan2(b[1] - a[1], b[0] - a[0]) : 0 });
  }
  return frames;
}

/** Four world corners of a footprint centred at (x, y), `along` along yaw, `across` across. */
export function footprintCorners(x, y, yaw, along, across) {
  const c = Math.cos(yaw), s = Math.sin(yaw), a = along / 2, b = across / 2;
  return [[-a, -b], [a, -b], [a, b], [-a, b]].map(([u, v]) => [x + c * u - s * v, y + s * u + c * v]);
}

/** Everything the plan view draws and reports, from a mission dict (and an optional server plan). */
export function buildPlan(mission, serverPlan = null) {
  const flight = mission.flight || {};
  const camera = mission.camera || {};
  const { waypoints, notes } = serverPlan?.waypoints
    ? { waypoints: serverPlan.waypoints, notes: ['path from GET /missions/{name}/plan'] }
    : planWaypoints(flight);
  const speed = serverPlan?.speed ?? flight.speed ?? 1, frameRate = serverPlan?.frame_rate ?? flight.frame_rate ?? 2;
  const frames = sampleFrames(waypoints, speed, frameRate);
  let length = 0;
  for (let i = 1; i < waypoints.length; i++) length += Math.hypot(waypoints[i][0] - waypoints[i - 1][0], waypoints[i][1] - waypoints[i - 1][1]);
  const footprints = frames.map(f => {
    const { along, across } = footprintSize(camera, f.h);
    return footprintCorners(f.x, f.y, f.yaw, along, across);
  });
  const hs = waypoints.map(w => w[2]);
  const hMax = hs.length ? Math.max(...hs) : 0;
  const fp = footprintSize(camera, hMax);
  return { waypoints, frames, footprints, notes, length, speed, frameRate,
           duration_s: length / speed, frameCount: frames.length,
           footprintWidth: fp.along, swathWidth: fp.across, heightMax: hMax,
           terrainBox: terrainBox(mission.terrain), circles: missionCircles(mission) };
}

/** World box of a generated terrain (size + origin + resolution), null for a DEM of unknown size. */
export function terrainBox(terrain) {
  if (!terrain || !terrain.size) return null;
  const res = terrain.resolution ?? 0.02, [ox, oy] = terrain.origin ?? [0, 0];
  return [ox - res / 2, oy - res / 2, ox - res / 2 + terrain.size[0], oy - res / 2 + terrain.size[1]];
}

/** Landing circles a mission may carry (none in the current mission schema). */
export function missionCircles(mission) {
  const raw = mission.circles || mission.landing?.circles || mission.landing_circles || [];
  return Array.isArray(raw) ? raw.filter(c => c && Number.isFinite(c.x) && Number.isFinite(c.y) && c.radius > 0) : [];
}
