// World-anchored elevation store: square tiles of the global finest grid, keyed by tile index,
// so a rolling map window that moves never loses terrain already drawn. Also the client-side
// hillshade (tinted by elevation) and the landing-label image.

import { globalOrigin } from './geo.js';

export const UNOBSERVED_I16 = -32768;
export const LABEL_RGBA = {
  0: [0, 0, 0, 0],           // unobserved: transparent
  1: [60, 190, 60, 200],     // safe: green
  2: [230, 50, 50, 200],     // hazard: red
  3: [230, 210, 40, 170],    // not evaluated: yellow
};

// Light from the north-west, 45° above the horizon (x east, y north, z up).
const AZ = (315 * Math.PI) / 180, ALT = (45 * Math.PI) / 180;
const LIGHT = [Math.sin(AZ) * Math.cos(ALT), Math.cos(AZ) * Math.cos(ALT), Math.sin(ALT)];
const RAMP = [ // elevation tint (low -> high), Mars-like
  [0.0, [70, 48, 40]], [0.3, [128, 80, 52]], [0.65, [194, 138, 88]], [1.0, [238, 218, 184]],
];

export function rampColour(t) {
  t = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0.5));
  for (let i = 1; i < RAMP.length; i++) {
    if (t <= RAMP[i][0]) {
      const [t0, c0] = RAMP[i - 1], [t1, c1] = RAMP[i];
      const f = (t - t0) / (t1 - t0);
      return [c0[0] + f * (c1[0] - c0[0]), c0[1] + f * (c1[1] - c0[1]), c0[2] + f * (c1[2] - c0[2])];
    }
  }
  return RAMP[RAMP.length - 1][1];
}

/** Lambertian hillshade in [0, 1] of a cell from its east-west and north-south gradients [m/m]. */
export function shadeFromGradient(dzdx, dzdy, zFactor = 1) {
  const nx = -dzdx * zFactor, ny = -dzdy * zFactor;
  const norm = Math.sqrt(nx * nx + ny * ny + 1);
  return Math.max(0, (nx * LIGHT[0] + ny * LIGHT[1] + LIGHT[2]) / norm);
}

/**
 * Hillshade RGBA (north up: first image row = northmost grid row) of an n x m grid given
 * padded by one cell on each side. `padded` : ((n+2) * (m+2)) float32, NaN = unobserved,
 * row = +y. Returns Uint8ClampedArray(n * m * 4).
 */
export function hillshadeRGBA(padded, n, m, resolution, { lo = 0, hi = 1, tint = true, zFactor = 1 } = {}) {
  const out = new Uint8ClampedArray(n * m * 4);
  const w = m + 2, span = hi - lo > 1e-9 ? hi - lo : 1;
  const inv2 = 1 / (2 * resolution), inv1 = 1 / resolution;
  for (let r = 0; r < n; r++) {
    const pr = r + 1;
    const outRow = n - 1 - r;
    for (let c = 0; c < m; c++) {
      const pc = c + 1;
      const z = padded[pr * w + pc];
      const o = (outRow * m + c) * 4;
      if (!Number.isFinite(z)) { out[o + 3] = 0; continue; }
      const zw = padded[pr * w + pc - 1], ze = padded[pr * w + pc + 1];
      const zs = padded[(pr - 1) * w + pc], zn = padded[(pr + 1) * w + pc];
      const fw = Number.isFinite(zw), fe = Number.isFinite(ze), fs = Number.isFinite(zs), fn = Number.isFinite(zn);
      const dzdx = fw && fe ? (ze - zw) * inv2 : fe ? (ze - z) * inv1 : fw ? (z - zw) * inv1 : 0;
      const dzdy = fs && fn ? (zn - zs) * inv2 : fn ? (zn - z) * inv1 : fs ? (z - zs) * inv1 : 0;
      const s = shadeFromGradient(dzdx, dzdy, zFactor);
      if (tint) {
        const [cr, cg, cb] = rampColour((z - lo) / span);
        const k = 0.3 + 0.85 * s;
        out[o] = cr * k; out[o + 1] = cg * k; out[o + 2] = cb * k;
      } else {
        const g = 30 + 215 * s;
        out[o] = g; out[o + 1] = g; out[o + 2] = g;
      }
      out[o + 3] = 255;
    }
  }
  return out;
}

/** RGBA (north up) of a landing-label window (uint8 rows x cols, row 0 = south edge). */
export function landingRGBA(labels, rows, cols, colours = LABEL_RGBA) {
  const out = new Uint8ClampedArray(rows * cols * 4);
  for (let r = 0; r < rows; r++) {
    const src = r * cols, dst = (rows - 1 - r) * cols;
    for (let c = 0; c < cols; c++) {
      const col = colours[labels[src + c]] || colours[0];
      const o = (dst + c) * 4;
      out[o] = col[0]; out[o + 1] = col[1]; out[o + 2] = col[2]; out[o + 3] = col[3];
    }
  }
  return out;
}

export class ElevationStore {
  constructor({ tile = 64, maxTiles = 4096 } = {}) {
    this.T = tile;
    this.maxTiles = maxTiles;
    this.clear();
    this.resolution = null;
    this.gx0 = 0; // world (x, y) of the centre of global finest cell [0, 0]
    this.gy0 = 0;
  }

  clear() {
    this.tiles = new Map();
    this.observed = 0;      // observed cells held
    this.received = 0;      // observed cells received over all messages (with repeats)
    this.messages = 0;
    this.lo = Infinity;
    this.hi = -Infinity;
    this._shadedRange = null;
    this.version = (this.version || 0) + 1;
  }

  /** Adopt a map window's grid; clears the store when the grid changes. True when cleared. */
  configure(win) {
    const [gx0, gy0] = globalOrigin(win);
    const same = this.resolution !== null && Math.abs(this.resolution - win.resolution) < 1e-9 &&
      Math.abs(gx0 - this.gx0) < 1e-6 && Math.abs(gy0 - this.gy0) < 1e-6;
    if (same) return false;
    const had = this.tiles.size > 0;
    this.clear();
    this.resolution = win.resolution;
    this.gx0 = gx0;
    this.gy0 = gy0;
    return had;
  }

  _key(tr, tc) { return `${tr},${tc}`; }

  tileAt(tr, tc, create = false) {
    const key = this._key(tr, tc);
    let t = this.tiles.get(key);
    if (!t && create) {
      const data = new Float32Array(this.T * this.T).fill(NaN);
      t = { tr, tc, key, data, rgba: null, dirty: true, version: 0, observed: 0, touched: 0 };
      this.tiles.set(key, t);
      if (this.tiles.size > this.maxTiles) this._evict();
    }
    return t;
  }

  _evict() {
    let oldest = null;
    for (const t of this.tiles.values()) if (!oldest || t.touched < oldest.touched) oldest = t;
    if (oldest) {
      this.tiles.delete(oldest.key);
      this.observed -= oldest.observed;
    }
  }

  /**
   * Write a binary `map` region: header {row0, col0, rows, cols, scale, offset, window},
   * q : Int16Array(rows * cols), row-major, row = +y. Unobserved cells (-32768) keep what
   * the store holds. Returns the number of cells that became observed.
   */
  applyRegion(header, q) {
    const { row0, col0, rows, cols, scale, offset } = header;
    if (q.length !== rows * cols) throw new Error(`map: ${q.length} values for ${rows}x${cols}`);
    if (header.window) this.configure(header.window);
    const T = this.T;
    const stamp = ++this.messages;
    let added = 0, received = 0, lo = this.lo, hi = this.hi;
    const tr0 = Math.floor(row0 / T), tr1 = Math.floor((row0 + rows - 1) / T);
    const tc0 = Math.floor(col0 / T), tc1 = Math.floor((col0 + cols - 1) / T);
    for (let tr = tr0; tr <= tr1; tr++) {
      const gr0 = Math.max(row0, tr * T), gr1 = Math.min(row0 + rows, (tr + 1) * T);
      for (let tc = tc0; tc <= tc1; tc++) {
        const gc0 = Math.max(col0, tc * T), gc1 = Math.min(col0 + cols, (tc + 1) * T);
        let tile = this.tileAt(tr, tc, false);
        let any = false;
        for (let gr = gr0; gr < gr1; gr++) {
          const src = (gr - row0) * cols - col0;
          const dst = (gr - tr * T) * T - tc * T;
          for (let gc = gc0; gc < gc1; gc++) {
            const v = q[src + gc];
            if (v === UNOBSERVED_I16) continue;
            if (!tile) tile = this.tileAt(tr, tc, true);
            const z = v * scale + offset;
            const i = dst + gc;
            if (Number.isNaN(tile.data[i])) { tile.observed++; added++; }
            tile.data[i] = z;
            received++;
            if (z < lo) lo = z;
            if (z > hi) hi = z;
            any = true;
          }
        }
        if (any) {
          tile.touched = stamp;
          this._markDirty(tr, tc, gr0 === tr * T, gr1 === (tr + 1) * T, gc0 === tc * T, gc1 === (tc + 1) * T);
        }
      }
    }
    this.observed += added;
    this.received += received;
    this.lo = lo;
    this.hi = hi;
    if (received) this.version++;
    return added;
  }

  _markDirty(tr, tc, south, north, west, east) {
    const mark = (r, c) => { const t = this.tiles.get(this._key(r, c)); if (t) t.dirty = true; };
    mark(tr, tc);
    const rows = [0, ...(south ? [-1] : []), ...(north ? [1] : [])];
    const cols = [0, ...(west ? [-1] : []), ...(east ? [1] : [])];
    for (const dr of rows) for (const dc of cols) if (dr || dc) mark(tr + dr, tc + dc);
  }

  /** Elevation [m] of global cell (row, col), NaN when unobserved. */
  get(gr, gc) {
    const T = this.T;
    const tr = Math.floor(gr / T), tc = Math.floor(gc / T);
    const t = this.tiles.get(this._key(tr, tc));
    return t ? t.data[(gr - tr * T) * T + (gc - tc * T)] : NaN;
  }

  /** Global finest cell [row, col] holding world (x, y). */
  cellOf(x, y) {
    const r = this.resolution || 1;
    return [Math.round((y - this.gy0) / r), Math.round((x - this.gx0) / r)];
  }

  /** World (x, y) of the centre of global cell (row, col). */
  cellCentre(gr, gc) {
    const r = this.resolution || 1;
    return [this.gx0 + gc * r, this.gy0 + gr * r];
  }

  sampleWorld(x, y) {
    if (!this.resolution) return NaN;
    const [gr, gc] = this.cellOf(x, y);
    return this.get(gr, gc);
  }

  /** World box [xmin, ymin, xmax, ymax] of a tile. */
  tileBox(t) {
    const r = this.resolution, T = this.T;
    const x0 = this.gx0 + t.tc * T * r - r / 2, y0 = this.gy0 + t.tr * T * r - r / 2;
    return [x0, y0, x0 + T * r, y0 + T * r];
  }

  /** World box of all tiles holding data, or null. */
  bbox() {
    let box = null;
    for (const t of this.tiles.values()) {
      if (!t.observed) continue;
      const b = this.tileBox(t);
      box = box ? [Math.min(box[0], b[0]), Math.min(box[1], b[1]), Math.max(box[2], b[2]), Math.max(box[3], b[3])] : b;
    }
    return box;
  }

  /** Tile data padded by one cell from the neighbouring tiles: ((T+2)^2) float32. */
  padded(t) {
    const T = this.T, w = T + 2;
    const out = new Float32Array(w * w).fill(NaN);
    for (let r = 0; r < T; r++) out.set(t.data.subarray(r * T, (r + 1) * T), (r + 1) * w + 1);
    for (let dr = -1; dr <= 1; dr++) {
      for (let dc = -1; dc <= 1; dc++) {
        if (!dr && !dc) continue;
        const n = this.tiles.get(this._key(t.tr + dr, t.tc + dc));
        if (!n) continue;
        const rs = dr === -1 ? [T - 1] : dr === 1 ? [0] : [...Array(T).keys()];
        const cs = dc === -1 ? [T - 1] : dc === 1 ? [0] : [...Array(T).keys()];
        for (const r of rs) {
          const pr = dr === -1 ? 0 : dr === 1 ? T + 1 : r + 1;
          for (const c of cs) {
            const pc = dc === -1 ? 0 : dc === 1 ? T + 1 : c + 1;
            out[pr * w + pc] = n.data[r * T + c];
          }
        }
      }
    }
    return out;
  }

  /**
   * Recompute the RGBA of dirty tiles (all tiles when the elevation range moved by more
   * than 10 %). Returns the tiles updated; each gets a new `rgba` and `version`.
   */
  shadeDirty({ tint = true, zFactor = 1, force = false } = {}) {
    if (!this.resolution) return [];
    const lo = Number.isFinite(this.lo) ? this.lo : 0, hi = Number.isFinite(this.hi) ? this.hi : 1;
    const key = `${tint}|${zFactor}`;
    const prev = this._shadedRange;
    const moved = !prev || prev.key !== key ||
      Math.abs(prev.lo - lo) > 0.1 * (hi - lo) || Math.abs(prev.hi - hi) > 0.1 * (hi - lo);
    const range = moved ? { lo, hi, key } : prev;
    this._shadedRange = range;
    const updated = [];
    for (const t of this.tiles.values()) {
      if (!(t.dirty || moved || force)) continue;
      t.rgba = hillshadeRGBA(this.padded(t), this.T, this.T, this.resolution,
                             { lo: range.lo, hi: range.hi, tint, zFactor });
      t.dirty = false;
      t.version++;
      updated.push(t);
    }
    return updated;
  }
}
