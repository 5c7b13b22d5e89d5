// World <-> screen transforms (north up) and grid georeferencing.
// World: x east, y north [m]. Screen: CSS pixels, x right, y down.
// Grids: row index grows with +y, col with +x; `origin` = world (x, y) of the centre of cell [0, 0].

export class View {
  constructor(width = 800, height = 600) {
    this.width = width;      // CSS px
    this.height = height;
    this.cx = 0;             // world point at the canvas centre [m]
    this.cy = 0;
    this.scale = 20;         // px per metre
  }
  toScreen(x, y) {
    return [this.width / 2 + (x - this.cx) * this.scale, this.height / 2 - (y - this.cy) * this.scale];
  }
  toWorld(sx, sy) {
    return [this.cx + (sx - this.width / 2) / this.scale, this.cy - (sy - this.height / 2) / this.scale];
  }
  /** Zoom by `factor` keeping the world point under screen (sx, sy) fixed. */
  zoomAt(sx, sy, factor, min = 0.05, max = 2000) {
    const [wx, wy] = this.toWorld(sx, sy);
    this.scale = Math.min(max, Math.max(min, this.scale * factor));
    this.cx = wx - (sx - this.width / 2) / this.scale;
    this.cy = wy + (sy - this.height / 2) / this.scale;
  }
  /** Pan by a screen delta [px]. */
  panBy(dx, dy) {
    this.cx -= dx / this.scale;
    this.cy += dy / this.scale;
  }
  /** Fit the world box [xmin, ymin, xmax, ymax] with a margin [px]. */
  fit(box, margin = 24) {
    const [x0, y0, x1, y1] = box;
    const w = Math.max(x1 - x0, 1e-3), h = Math.max(y1 - y0, 1e-3);
    this.cx = (x0 + x1) / 2;
    this.cy = (y0 + y1) / 2;
    this.scale = Math.max(0.05, Math.min((this.width - 2 * margin) / w, (this.height - 2 * margin) / h));
  }
  /** Visible world box [xmin, ymin, xmax, ymax]. */
  bounds() {
    const [x0, y1] = this.toWorld(0, 0);
    const [x1, y0] = this.toWorld(this.width, this.height);
    return [x0, y0, x1, y1];
  }
}

/** World box [xmin, ymin, xmax, ymax] covered by a grid of rows x cols cells. */
export function gridBox(origin, resolution, rows, cols) {
  const x0 = origin[0] - resolution / 2, y0 = origin[1] - resolution / 2;
  return [x0, y0, x0 + cols * resolution, y0 + rows * resolution];
}

/** The global finest grid of a map window: world (x, y) of the centre of global cell [0, 0]. */
export function globalOrigin(win) {
  return [win.origin[0] - win.start_col * win.resolution, win.origin[1] - win.start_row * win.resolution];
}

/** A "nice" scale-bar length [m] (1, 2 or 5 x 10^k) close to `targetPx` pixels. */
export function niceLength(pxPerMetre, targetPx = 100) {
  const raw = targetPx / pxPerMetre;
  const p = 10 ** Math.floor(Math.log10(raw));
  const m = raw / p;
  return (m >= 5 ? 5 : m >= 2 ? 2 : 1) * p;
}

export function fmtLength(m) {
  if (m >= 1000) return `${(m / 1000).toFixed(m >= 10000 ? 0 : 1)} km`;
  if (m >= 1) return `${+m.toFixed(1)} m`;
  return `${+(m * 100).toFixed(1)} cm`;
}

/** Union of boxes (null entries ignored); null when none. */
export function unionBox(...boxes) {
  let out = null;
  for (const b of boxes) {
    if (!b) continue;
    out = out ? [Math.min(out[0], b[0]), Math.min(out[1], b[1]), Math.max(out[2], b[2]), Math.max(out[3], b[3])] : [...b];
  }
  return out;
}
