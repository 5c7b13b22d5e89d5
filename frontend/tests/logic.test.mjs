// Unit tests of the console's pure logic: `node --test frontend/tests/` (Node 20+, no dependencies).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { deflateSync } from 'node:zlib';

import { unpack, typedPayload } from '../js/link.js';
import { ElevationStore, landingRGBA, hillshadeRGBA, shadeFromGradient } from '../js/elevation.js';
import { View, gridBox, globalOrigin, niceLength, unionBox } from '../js/geo.js';
import { lawnmowerWaypoints, planWaypoints, footprintSize, sampleFrames, footprintCorners, buildPlan } from '../js/planning.js';

function pack(header, payload) {
  const head = Buffer.from(JSON.stringify(header));
  const len = Buffer.alloc(4);
  len.writeUInt32BE(head.length);
  return new Uint8Array(Buffer.concat([len, head, deflateSync(Buffer.from(payload.buffer, payload.byteOffset, payload.byteLength), { level: 1 })]));
}

const WIN = { start_col: 84, start_row: -56, size: 512, resolution: 0.06, origin: [5.07, -3.33] };

test('link: header and zlib payload of a binary frame round-trip', async () => {
  const q = new Int16Array([0, 1, -2, -32768, 32767, 5]);
  const frame = pack({ type: 'map', rows: 2, cols: 3, dtype: 'int16' }, q);
  const { header, payload } = await unpack(frame.buffer);
  assert.equal(header.type, 'map');
  assert.deepEqual([...typedPayload(payload, 'int16', 6)], [...q]);
  await assert.rejects(unpack(new Uint8Array([0, 0, 0, 99, 1]).buffer), /malformed/);
  assert.throws(() => typedPayload(payload, 'int16', 7), /expected 14 bytes/);
});

test('geo: global origin of a window is the centre of global cell [0, 0]', () => {
  const [gx0, gy0] = globalOrigin(WIN);
  assert.ok(Math.abs(gx0 - 0.03) < 1e-9 && Math.abs(gy0 - 0.03) < 1e-9);  // (0 + 0.5) * 0.06
  assert.deepEqual(gridBox([0.5, 0.5], 1, 2, 3), [0, 0, 3, 2]);
});

test('geo: view is north up and zoom keeps the point under the cursor', () => {
  const v = new View(400, 300);
  v.cx = 10; v.cy = 20; v.scale = 10;
  assert.deepEqual(v.toScreen(10, 20), [200, 150]);
  assert.deepEqual(v.toScreen(11, 21), [210, 140]);   // east = right, north = up
  const [x, y] = v.toWorld(37, 91);
  assert.deepEqual(v.toScreen(x, y).map(n => +n.toFixed(9)), [37, 91]);
  const before = v.toWorld(50, 60);
  v.zoomAt(50, 60, 3.7);
  const after = v.toWorld(50, 60);
  assert.ok(Math.abs(before[0] - after[0]) < 1e-9 && Math.abs(before[1] - after[1]) < 1e-9);
  v.fit([0, 0, 40, 10], 0);
  assert.equal(v.scale, 10);
  assert.deepEqual([v.cx, v.cy], [20, 5]);
  assert.equal(niceLength(10, 100), 10);
  assert.equal(niceLength(37, 100), 2);
  assert.deepEqual(unionBox(null, [0, 0, 1, 1], [2, -1, 3, 0]), [0, -1, 3, 1]);
});

test('elevation: a region lands at its global cells, across tiles and negative indices', () => {
  const s = new ElevationStore({ tile: 4 });
  const rows = 3, cols = 5, row0 = -2, col0 = 2;
  const q = new Int16Array(rows * cols);
  for (let r = 0; r < rows; r++) for (let c = 0; c < cols; c++) q[r * cols + c] = 100 * r + c;
  q[1 * cols + 1] = -32768; // unobserved
  const added = s.applyRegion({ row0, col0, rows, cols, scale: 0.01, offset: 1, window: WIN }, q);
  assert.equal(added, 14);
  assert.equal(s.observed, 14);
  assert.ok(Math.abs(s.get(-2, 2) - 1.0) < 1e-6);
  assert.ok(Math.abs(s.get(0, 6) - (1 + 0.01 * 204)) < 1e-5);
  assert.ok(Number.isNaN(s.get(-1, 3)));
  assert.ok(Number.isNaN(s.get(5, 5)));
  assert.equal(s.tiles.size, 4); // rows -2..0 span tile rows -1, 0; cols 2..6 span tile cols 0, 1
  // world position of global cell (0, 6): centre at gx0 + 6 res, gy0 + 0 res
  const [x, y] = s.cellCentre(0, 6);
  assert.ok(Math.abs(x - 0.39) < 1e-9 && Math.abs(y - 0.03) < 1e-9);
  assert.ok(Math.abs(s.sampleWorld(x + 0.02, y - 0.02) - s.get(0, 6)) < 1e-9);
  // a later region with unobserved cells keeps what was drawn; new values overwrite
  const q2 = new Int16Array([-32768, 7]);
  s.applyRegion({ row0: -2, col0: 2, rows: 1, cols: 2, scale: 1, offset: 0, window: { ...WIN, start_col: 300, origin: [(300 + 0.5) * 0.06, WIN.origin[1]] } }, q2);
  assert.ok(Math.abs(s.get(-2, 2) - 1.0) < 1e-6);
  assert.equal(s.get(-2, 3), 7);
  assert.equal(s.observed, 14);
  // a different grid clears the store
  assert.equal(s.configure({ ...WIN, resolution: 0.1 }), true);
  assert.equal(s.observed, 0);
});

test('elevation: padded tiles see their neighbours', () => {
  const s = new ElevationStore({ tile: 2 });
  const q = new Int16Array(16).map((_, i) => i);
  s.applyRegion({ row0: 0, col0: 0, rows: 4, cols: 4, scale: 1, offset: 0, window: WIN }, q);
  const p = s.padded(s.tileAt(0, 0));
  // padded is 4x4, inner 2x2 = cells (0..1, 0..1); east neighbour column = col 2
  assert.equal(p[1 * 4 + 1], 0);
  assert.equal(p[1 * 4 + 3], 2);
  assert.equal(p[3 * 4 + 1], 8);
  assert.equal(p[3 * 4 + 3], 10);
  assert.ok(Number.isNaN(p[0]));
});

test('hillshade: a plane gives its Lambert shade; north-up output; unobserved transparent', () => {
  const n = 3, m = 3, res = 0.5, a = 0.2; // z = a x
  const padded = new Float32Array((n + 2) * (m + 2));
  for (let r = 0; r < n + 2; r++) for (let c = 0; c < m + 2; c++) padded[r * (m + 2) + c] = a * c * res;
  padded[(1 + 2) * (m + 2) + 1] = NaN; // cell row 2 (north), col 0
  const rgba = hillshadeRGBA(padded, n, m, res, { tint: false });
  const expected = shadeFromGradient(a, 0);
  const g = rgba[(1 * m + 1) * 4];
  assert.ok(Math.abs(g - (30 + 215 * expected)) <= 1);
  assert.equal(rgba[(0 * m + 0) * 4 + 3], 0);  // north row is the first image row
  assert.equal(rgba[(2 * m + 0) * 4 + 3], 255);
  // ground rising to the south-east faces the light (north-west): brighter than facing away
  assert.ok(shadeFromGradient(0.3, -0.3) > shadeFromGradient(-0.3, 0.3));
});

test('landing RGBA: row 0 (south) becomes the last image row', () => {
  const labels = new Uint8Array([1, 2, 0, 3]); // 2x2: south row [safe, hazard], north [unobserved, not evaluated]
  const rgba = landingRGBA(labels, 2, 2);
  assert.deepEqual([...rgba.slice(8, 12)], [60, 190, 60, 200]);   // image row 1 col 0 = south-west safe
  assert.deepEqual([...rgba.slice(12, 16)], [230, 50, 50, 200]);  // south-east hazard
  assert.equal(rgba[3], 0);                                        // north-west unobserved
  assert.deepEqual([...rgba.slice(4, 8)], [230, 210, 40, 170]);
});

test('planning: lawnmower matches navcore', () => {
  const close = (a, b) => a.length === b.length && a.every((p, i) => p.every((v, j) => Math.abs(v - b[i][j]) < 1e-5));
  assert.ok(close(lawnmowerWaypoints({ kind: 'lawnmower', rect: [2, 2, 14, 14], spacing: 3, height: 6 }),
    [[2, 3.5, 6], [14, 3.5, 6], [14, 6.5, 6], [2, 6.5, 6], [2, 9.5, 6], [14, 9.5, 6], [14, 12.5, 6], [2, 12.5, 6]]));
  assert.ok(close(lawnmowerWaypoints({ kind: 'lawnmower', circle: [10, 10, 7], spacing: 2.5, heading_deg: 30, height: 5 }),
    [[10.394959, 3.011151, 5], [15.855041, 6.163531, 5], [16.993899, 9.707802, 5], [6.756101, 3.797007, 5],
     [4.66026, 5.473724, 5], [16.58974, 12.361213, 5], [15.33974, 14.526276, 5], [3.41026, 7.638787, 5],
     [3.006101, 10.292198, 5], [13.243899, 16.202993, 5], [9.605041, 16.988849, 5], [4.144959, 13.836469, 5]]));
  const line = planWaypoints({ pattern: { kind: 'line', center: [5, 5], length: 10, heading_deg: 90 } });
  assert.ok(close(line.waypoints, [[5, 0, 5.5], [5, 10, 5.5]]));
});

test('planning: footprint and frames as navcore samples them', () => {
  const { along, across } = footprintSize({ width: 640, height: 480, hfov_deg: 100 }, 6);
  assert.ok(Math.abs(along - 14.301043) < 1e-5);          // = GET /missions/dem_field/plan footprint[0]
  assert.ok(Math.abs(across - 10.725782) < 1e-5);
  const frames = sampleFrames([[0, 0, 5], [10, 0, 5], [10, 4, 5]], 1, 2);
  assert.equal(frames.length, 29);                          // floor(14 / 1 * 2) + 1
  assert.equal(frames[20].x, 10);
  assert.ok(Math.abs(frames[20].yaw - Math.PI / 2) < 1e-12); // at a knot the next segment's heading
  const fp = footprintCorners(0, 0, Math.PI / 2, 4, 2);    // heading north: width along y
  assert.ok(Math.abs(fp[1][1] - 2) < 1e-12 && Math.abs(fp[1][0] - 1) < 1e-12);
  const plan = buildPlan({ terrain: { size: [30, 30], resolution: 0.02, origin: [0, 0] },
    flight: { waypoints: [[2, 12, 5.5], [28, 12, 5.5], [28, 18, 5.5], [2, 18, 5.5]], speed: 1, frame_rate: 2 },
    camera: { width: 640, height: 480, hfov_deg: 100 } });
  assert.equal(plan.length, 58);
  assert.equal(plan.frameCount, 117);                       // frames_total of the rockfield sim run
  assert.deepEqual(plan.terrainBox, [-0.01, -0.01, 29.99, 29.99]);
});
