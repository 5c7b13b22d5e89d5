// The 2D map panel: a north-up canvas with pan (drag), zoom (wheel), the elevation hillshade
// (world-anchored tiles), the landing map, georeferenced PNG layers, the vehicle, its
// trajectory and camera footprint, sites, landing circles (create: shift+drag or the circle
// tool; move: drag inside; resize: drag the edge), a scale bar and cursor coordinates.
// In plan mode it draws the mission's prior terrain, planned path and camera swath.

import { View, gridBox, niceLength, fmtLength } from './geo.js';
import { landingRGBA } from './elevation.js';

const EDGE_PX = 7;            // grab distance of a circle's edge [px]
const MIN_DRAG_PX = 4;        // below this a shift+click makes a default-size circle
const DEFAULT_RADIUS_PX = 60; // radius of a shift+click circle [px]
const COLOURS = {
  circle: '#4fc3f7', emergency: '#ff9f43', planned: '#c792ea', selected: '#ffffff',
  ok: '#5fd35f', insufficient_data: '#f5d547', no_valid_site: '#ff5c5c',
  site: '#39e27a', remembered: '#7fdbff', best: '#ffd166', vehicle: '#ff6b9a',
  trajectory: '#ff6b9a', footprint: '#ffd6e5', window: 'rgba(255,255,255,0.35)',
  target: '#ffd166', survey: '#ffd166', bsite: '#f78cff', touchdown: '#ff6b9a',
  path: '#8be9fd', swath: 'rgba(139,233,253,0.16)', terrain: 'rgba(255,255,255,0.5)',
};

function makeCanvas(w, h) {
  if (typeof OffscreenCanvas !== 'undefined') return new OffscreenCanvas(w, h);
  const c = document.createElement('canvas');
  c.width = w; c.height = h;
  return c;
}

export class MapView {
  /**
   * canvas: the <canvas>; model: the console state (mode, elev, window, landing, trajectory,
   * pose, footprint, sites, plan, ...); hooks: getCircles(), selectedCircle(), commitCircle(c, isNew),
   * selectCircle(id), onCursor(info), editable().
   */
  constructor(canvas, model, hooks) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.model = model;
    this.hooks = hooks;
    this.view = new View(canvas.clientWidth || 800, canvas.clientHeight || 600);
    this.options = { hillshade: true, tint: true, zFactor: 1, overlay: 'landing', opacity: 0.65,
                     trajectory: true, footprint: true, sites: true, remembered: true,
                     follow: true, grid: true, planPath: true };
    this.tool = 'pan';
    this.tileCanvases = new Map(); // tile key -> {canvas, version}
    this.tileStoreVersion = -1;
    this.landing = null;           // {canvas, labels, rows, cols, win, t_ns}
    this.overlay = null;           // {bitmap, geo, layer}
    this.prior = null;             // {bitmap, geo}
    this.drag = null;
    this.cursor = null;
    this.hasFitted = false;
    this.pending = false;
    this.frameMs = 0;
    this._bind();
    this.resize();
  }

  // ----------------------------------------------------------------- data
  /** A landing label window: uint8 labels (rows x cols, row 0 south), header.window. */
  setLanding(header, labels) {
    const { rows, cols, window: win } = header;
    let canvas = this.landing?.canvas;
    if (!canvas || canvas.width !== cols || canvas.height !== rows) canvas = makeCanvas(cols, rows);
    canvas.getContext('2d').putImageData(new ImageData(landingRGBA(labels, rows, cols), cols, rows), 0, 0);
    this.landing = { canvas, labels, rows, cols, win, t_ns: header.t_ns };
    this.requestDraw();
  }

  clearLive() {
    this.landing = null;
    this.overlay = null;
    this.tileCanvases.clear();
    this.tileStoreVersion = -1;
    this.requestDraw();
  }

  setOverlay(bitmap, geo, layer) {
    this.overlay?.bitmap?.close?.();
    this.overlay = bitmap ? { bitmap, geo, layer } : null;
    this.requestDraw();
  }

  setPrior(bitmap, geo) {
    this.prior?.bitmap?.close?.();
    this.prior = bitmap ? { bitmap, geo } : null;
    this.requestDraw();
  }

  /** Landing label at world (x, y): 0..3, or null outside the window. */
  labelAt(x, y) {
    const L = this.landing;
    if (!L) return null;
    const { win } = L;
    const c = Math.round((x - win.origin[0]) / win.resolution);
    const r = Math.round((y - win.origin[1]) / win.resolution);
    if (r < 0 || c < 0 || r >= L.rows || c >= L.cols) return null;
    return L.labels[r * L.cols + c];
  }

  // ----------------------------------------------------------------- view
  resize() {
    const rect = this.canvas.getBoundingClientRect();
    const w = Math.max(50, Math.round(rect.width || this.canvas.clientWidth || 800));
    const h = Math.max(50, Math.round(rect.height || this.canvas.clientHeight || 600));
    const dpr = window.devicePixelRatio || 1;
    if (this.canvas.width !== Math.round(w * dpr) || this.canvas.height !== Math.round(h * dpr)) {
      this.canvas.width = Math.round(w * dpr);
      this.canvas.height = Math.round(h * dpr);
    }
    this.dpr = dpr;
    this.view.width = w;
    this.view.height = h;
    this.requestDraw();
  }

  fit(box) {
    if (!box) return;
    this.view.fit(box, 30);
    this.hasFitted = true;
    this.requestDraw();
  }

  /** Centre on (x, y) when following; only when it leaves the middle of the view. */
  follow(x, y) {
    // never move the view under an operator who is about to draw or edit
    if (!this.options.follow || this.drag || this.shiftDown || this.tool === 'circle') return;
    const [sx, sy] = this.view.toScreen(x, y);
    const mx = this.view.width * 0.3, my = this.view.height * 0.3;
    if (sx < mx || sx > this.view.width - mx || sy < my || sy > this.view.height - my) {
      this.view.cx = x;
      this.view.cy = y;
    }
    this.requestDraw();
  }

  requestDraw() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      const t0 = performance.now();
      try { this.draw(); } catch (err) { console.error('map draw failed', err); }
      this.frameMs = performance.now() - t0;
    });
  }

  // ----------------------------------------------------------------- interaction
  _bind() {
    const c = this.canvas;
    c.addEventListener('wheel', (e) => {
      e.preventDefault();
      const [sx, sy] = this._pt(e);
      const unit = e.deltaMode === 1 ? 16 : e.deltaMode === 2 ? 400 : 1;
      this.view.zoomAt(sx, sy, Math.exp(-e.deltaY * unit * 0.0015));
      this.requestDraw();
      this._updateCursor(sx, sy);
    }, { passive: false });
    c.addEventListener('pointerdown', (e) => this._down(e));
    c.addEventListener('pointermove', (e) => this._move(e));
    c.addEventListener('pointerup', (e) => this._up(e));
    c.addEventListener('pointercancel', () => { this.drag = null; this.requestDraw(); });
    c.addEventListener('pointerleave', () => { if (!this.drag) { this.cursor = null; this.hooks.onCursor?.(null); } });
    c.addEventListener('dblclick', (e) => {
      const [sx, sy] = this._pt(e);
      this.view.zoomAt(sx, sy, e.shiftKey ? 0.5 : 2);
      this.requestDraw();
    });
    c.addEventListener('contextmenu', (e) => e.preventDefault());
    window.addEventListener('keydown', (e) => { if (e.key === 'Shift') this.shiftDown = true; });
    window.addEventListener('keyup', (e) => { if (e.key === 'Shift') this.shiftDown = false; });
    window.addEventListener('blur', () => { this.shiftDown = false; });
    new ResizeObserver(() => this.resize()).observe(c);
  }

  _pt(e) {
    const rect = this.canvas.getBoundingClientRect();
    return [e.clientX - rect.left, e.clientY - rect.top];
  }

  /** The circle under screen (sx, sy): {circle, part: 'edge' | 'inside'} or null. */
  hitCircle(sx, sy) {
    if (!this.hooks.editable?.()) return null;
    let best = null;
    for (const c of this.hooks.getCircles?.() || []) {
      if (c.readonly) continue;
      const [cx, cy] = this.view.toScreen(c.x, c.y);
      const d = Math.hypot(sx - cx, sy - cy), rpx = c.radius * this.view.scale;
      if (Math.abs(d - rpx) <= EDGE_PX) return { circle: c, part: 'edge' };
      if (d < rpx && (!best || c.radius < best.circle.radius)) best = { circle: c, part: 'inside' };
    }
    return best;
  }

  _down(e) {
    if (e.button !== 0 && e.pointerType === 'mouse') return;
    const [sx, sy] = this._pt(e);
    const [wx, wy] = this.view.toWorld(sx, sy);
    this.canvas.setPointerCapture?.(e.pointerId);
    const wantsCircle = e.shiftKey || this.tool === 'circle';
    const creating = wantsCircle && this.hooks.editable?.();
    if (wantsCircle && !creating) this.hooks.onCannotEdit?.();
    if (creating) {
      this.drag = { kind: 'create', sx, sy, wx, wy, draft: { x: wx, y: wy, radius: 0 } };
      return;
    }
    const hit = this.hitCircle(sx, sy);
    if (hit) {
      const c = hit.circle;
      this.drag = { kind: hit.part === 'edge' ? 'resize' : 'move', sx, sy, wx, wy, id: c.id,
                    orig: { ...c }, draft: { ...c }, moved: false };
      this.canvas.style.cursor = hit.part === 'edge' ? 'nwse-resize' : 'move';
      return;
    }
    this.drag = { kind: 'pan', sx, sy, lastX: sx, lastY: sy, moved: false };
    this.canvas.style.cursor = 'grabbing';
  }

  _move(e) {
    const [sx, sy] = this._pt(e);
    const d = this.drag;
    if (d) {
      const [wx, wy] = this.view.toWorld(sx, sy);
      if (Math.hypot(sx - d.sx, sy - d.sy) > 2) d.moved = true;
      if (d.kind === 'pan') {
        this.view.panBy(sx - d.lastX, sy - d.lastY);
        d.lastX = sx; d.lastY = sy;
        if (d.moved && this.options.follow) { this.options.follow = false; this.hooks.onFollowChange?.(false); }
      } else if (d.kind === 'create') {
        d.draft.radius = Math.hypot(wx - d.wx, wy - d.wy);
      } else if (d.kind === 'move') {
        d.draft.x = d.orig.x + (wx - d.wx);
        d.draft.y = d.orig.y + (wy - d.wy);
      } else if (d.kind === 'resize') {
        d.draft.radius = Math.max(0.05, Math.hypot(wx - d.orig.x, wy - d.orig.y));
      }
      this.requestDraw();
    } else {
      const hit = this.hitCircle(sx, sy);
      const creating = (e.shiftKey || this.tool === 'circle') && this.hooks.editable?.();
      this.canvas.style.cursor = creating ? 'crosshair' : hit ? (hit.part === 'edge' ? 'nwse-resize' : 'move') : 'grab';
    }
    this._updateCursor(sx, sy);
  }

  _up(e) {
    const d = this.drag;
    this.drag = null;
    this.canvas.releasePointerCapture?.(e.pointerId);
    this.canvas.style.cursor = 'grab';
    if (!d) return;
    const dragPx = Math.hypot(this._pt(e)[0] - d.sx, this._pt(e)[1] - d.sy);
    if (d.kind === 'create') {
      let radius = d.draft.radius;
      if (dragPx < MIN_DRAG_PX) radius = DEFAULT_RADIUS_PX / this.view.scale;
      radius = Math.min(1000, Math.max(0.1, radius));
      this.hooks.commitCircle?.({ x: d.wx, y: d.wy, radius }, true);
    } else if (d.kind === 'move' || d.kind === 'resize') {
      if (d.moved) this.hooks.commitCircle?.({ ...d.orig, x: d.draft.x, y: d.draft.y, radius: Math.min(1000, d.draft.radius) }, false);
      else this.hooks.selectCircle?.(d.id);
    }
    this.requestDraw();
  }

  _updateCursor(sx, sy) {
    const [x, y] = this.view.toWorld(sx, sy);
    const elev = this.model.elev;
    const z = this.model.mode === 'live' && elev ? elev.sampleWorld(x, y) : NaN;
    const label = this.model.mode === 'live' ? this.labelAt(x, y) : null;
    this.cursor = { x, y, z, label };
    this.hooks.onCursor?.(this.cursor);
  }

  // ----------------------------------------------------------------- drawing
  draw() {
    const { ctx, view } = this;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.fillStyle = '#0d1117';
    ctx.fillRect(0, 0, view.width, view.height);
    if (this.options.grid) this._grid();
    if (this.model.mode === 'plan') this._drawPlan();
    else this._drawLive();
    this._circles();
    this._scaleBar();
    this._north();
  }

  _img(img, box, alpha = 1) {
    const [x0, y0, x1, y1] = box;
    const [sx, sy] = this.view.toScreen(x0, y1);
    const w = (x1 - x0) * this.view.scale, h = (y1 - y0) * this.view.scale;
    if (sx > this.view.width || sy > this.view.height || sx + w < 0 || sy + h < 0) return;
    this.ctx.globalAlpha = alpha;
    this.ctx.drawImage(img, sx, sy, w, h);
    this.ctx.globalAlpha = 1;
  }

  _grid() {
    const { ctx, view } = this;
    const step = niceLength(view.scale, 80);
    const [x0, y0, x1, y1] = view.bounds();
    ctx.strokeStyle = 'rgba(255,255,255,0.05)';
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const [sx] = view.toScreen(x, 0);
      ctx.moveTo(Math.round(sx) + 0.5, 0); ctx.lineTo(Math.round(sx) + 0.5, view.height);
    }
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const [, sy] = view.toScreen(0, y);
      ctx.moveTo(0, Math.round(sy) + 0.5); ctx.lineTo(view.width, Math.round(sy) + 0.5);
    }
    ctx.stroke();
  }

  _syncTiles() {
    const elev = this.model.elev;
    if (!elev) return;
    const updated = elev.shadeDirty({ tint: this.options.tint, zFactor: this.options.zFactor });
    const T = elev.T;
    for (const t of updated) {
      let entry = this.tileCanvases.get(t.key);
      if (!entry) { entry = { canvas: makeCanvas(T, T), version: -1 }; this.tileCanvases.set(t.key, entry); }
      entry.canvas.getContext('2d').putImageData(new ImageData(t.rgba, T, T), 0, 0);
      entry.version = t.version;
    }
    if (this.tileCanvases.size > elev.tiles.size) {
      for (const key of this.tileCanvases.keys()) if (!elev.tiles.has(key)) this.tileCanvases.delete(key);
    }
  }

  _drawLive() {
    const { ctx, view, model } = this;
    const elev = model.elev;
    const res = elev?.resolution;
    ctx.imageSmoothingEnabled = res ? res * view.scale < 2 : true;
    if (this.options.hillshade && elev && res) {
      this._syncTiles();
      const [bx0, by0, bx1, by1] = view.bounds();
      for (const t of elev.tiles.values()) {
        const box = elev.tileBox(t);
        if (box[2] < bx0 || box[0] > bx1 || box[3] < by0 || box[1] > by1) continue;
        const entry = this.tileCanvases.get(t.key);
        if (!entry) continue;
        // overlap tiles by a fraction of a pixel to hide seams
        const pad = 0.5 / view.scale;
        this._img(entry.canvas, [box[0], box[1], box[2] + pad, box[3] + pad]);
      }
    }
    const ov = this.options.overlay;
    if (ov === 'landing' && this.landing) {
      const { win, rows, cols } = this.landing;
      this._img(this.landing.canvas, gridBox(win.origin, win.resolution, rows, cols), this.options.opacity);
    } else if (ov !== 'none' && ov !== 'landing' && this.overlay && this.overlay.layer === ov) {
      const g = this.overlay.geo;
      this._img(this.overlay.bitmap, gridBox(g.origin, g.resolution, g.rows, g.cols), this.options.opacity);
    }
    ctx.imageSmoothingEnabled = true;
    // map window outline
    const win = model.window;
    if (win) {
      const box = gridBox(win.origin, win.resolution, win.size, win.size);
      const [sx, sy] = view.toScreen(box[0], box[3]);
      ctx.setLineDash([6, 6]);
      ctx.strokeStyle = COLOURS.window;
      ctx.lineWidth = 1;
      ctx.strokeRect(sx, sy, (box[2] - box[0]) * view.scale, (box[3] - box[1]) * view.scale);
      ctx.setLineDash([]);
    }
    if (this.options.planPath && model.plan && model.plan.mission === model.run?.mission) this._planPath(0.45);
    if (this.options.trajectory) this._trajectory();
    if (this.options.footprint) this._footprint();
    if (this.options.sites) this._sites();
    this._behaviour();
    this._vehicle();
  }

  /** Landing behaviour (closed-loop runs): planned survey lines + swath outline, target, site, touchdown. */
  _behaviour() {
    const b = this.model.behaviour;
    if (!b || !b.available || b.runId !== this.model.runId) return;
    const { ctx, view } = this;
    const sv = b.survey;
    if (sv && sv.waypoints?.length >= 2) {
      const wps = sv.waypoints;
      if (Number.isFinite(sv.swath) && sv.swath > 0) {
        // the union of the planned camera swath: a thick stroke, its outline via destination-out
        const w = sv.swath * view.scale;
        const off = this._swathCanvas ||= document.createElement('canvas');
        if (off.width !== this.canvas.width || off.height !== this.canvas.height) { off.width = this.canvas.width; off.height = this.canvas.height; }
        const o = off.getContext('2d');
        o.setTransform(1, 0, 0, 1, 0, 0);
        o.clearRect(0, 0, off.width, off.height);
        o.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
        const path = () => { o.beginPath(); wps.forEach((p, i) => { const [sx, sy] = view.toScreen(p[0], p[1]); if (i) o.lineTo(sx, sy); else o.moveTo(sx, sy); }); };
        o.lineCap = 'butt'; o.lineJoin = 'miter'; o.miterLimit = 2;
        path(); o.strokeStyle = COLOURS.survey; o.lineWidth = w + 3; o.stroke();
        o.globalCompositeOperation = 'destination-out';
        path(); o.lineWidth = w; o.strokeStyle = '#000'; o.stroke();
        o.globalCompositeOperation = 'source-over';
        path(); o.lineWidth = w; o.strokeStyle = 'rgba(255,209,102,0.07)'; o.stroke();
        ctx.save();
        ctx.setTransform(1, 0, 0, 1, 0, 0);
        ctx.globalAlpha = 0.8;
        ctx.drawImage(off, 0, 0);
        ctx.restore();
      }
      this._poly(wps);
      ctx.strokeStyle = COLOURS.survey;
      ctx.lineWidth = 1.5;
      ctx.setLineDash([8, 5]);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    const t = b.target;
    if (t && Number.isFinite(t.x) && Number.isFinite(t.radius)) {
      const [sx, sy] = view.toScreen(t.x, t.y);
      const r = Math.max(3, t.radius * view.scale);
      ctx.beginPath(); ctx.arc(sx, sy, r, 0, Math.PI * 2);
      ctx.strokeStyle = 'rgba(0,0,0,0.6)'; ctx.lineWidth = 5; ctx.stroke();
      ctx.strokeStyle = COLOURS.target; ctx.lineWidth = 2.5; ctx.setLineDash([3, 4]); ctx.stroke(); ctx.setLineDash([]);
      ctx.beginPath();
      ctx.moveTo(sx - 7, sy); ctx.lineTo(sx + 7, sy); ctx.moveTo(sx, sy - 7); ctx.lineTo(sx, sy + 7);
      ctx.lineWidth = 1.5; ctx.stroke();
      ctx.fillStyle = COLOURS.target; ctx.font = '11px system-ui, sans-serif';
      ctx.fillText('target', sx + r * 0.72 + 4, sy - r * 0.72 - 4);
    }
    const s = b.site;
    if (s && Number.isFinite(s.x)) {
      const [sx, sy] = view.toScreen(s.x, s.y);
      ctx.beginPath(); ctx.arc(sx, sy, 7, 0, Math.PI * 2);
      ctx.strokeStyle = COLOURS.bsite; ctx.lineWidth = 2.5; ctx.stroke();
      ctx.beginPath(); ctx.arc(sx, sy, 2.5, 0, Math.PI * 2); ctx.fillStyle = COLOURS.bsite; ctx.fill();
    }
    const td = b.touchdown;
    if (td && Number.isFinite(td.x)) {
      const [sx, sy] = view.toScreen(td.x, td.y);
      ctx.beginPath();
      ctx.moveTo(sx - 8, sy - 8); ctx.lineTo(sx + 8, sy + 8); ctx.moveTo(sx + 8, sy - 8); ctx.lineTo(sx - 8, sy + 8);
      ctx.strokeStyle = '#000'; ctx.lineWidth = 5; ctx.stroke();
      ctx.strokeStyle = COLOURS.touchdown; ctx.lineWidth = 2.5; ctx.stroke();
      ctx.fillStyle = COLOURS.touchdown; ctx.font = '11px system-ui, sans-serif';
      ctx.fillText('touchdown', sx + 10, sy + 4);
    }
  }

  _poly(points, close = false) {
    const { ctx, view } = this;
    ctx.beginPath();
    points.forEach((p, i) => {
      const [sx, sy] = view.toScreen(p[0], p[1]);
      if (i) ctx.lineTo(sx, sy); else ctx.moveTo(sx, sy);
    });
    if (close) ctx.closePath();
  }

  _trajectory() {
    const tr = this.model.trajectory;
    if (!tr || tr.length < 2) return;
    const { ctx } = this;
    ctx.strokeStyle = COLOURS.trajectory;
    ctx.globalAlpha = 0.85;
    ctx.lineWidth = 2;
    ctx.lineJoin = 'round';
    // decimate: at most ~4000 vertices
    const stepN = Math.max(1, Math.floor(tr.length / 4000));
    const pts = [];
    for (let i = 0; i < tr.length; i += stepN) pts.push(tr[i]);
    pts.push(tr[tr.length - 1]);
    this._poly(pts);
    ctx.stroke();
    ctx.globalAlpha = 1;
  }

  _footprint() {
    const fp = this.model.footprint;
    if (!fp || fp.length < 3) return;
    const { ctx } = this;
    this._poly(fp, true);
    ctx.fillStyle = 'rgba(255,214,229,0.07)';
    ctx.fill();
    ctx.strokeStyle = COLOURS.footprint;
    ctx.lineWidth = 1.5;
    ctx.setLineDash([5, 4]);
    ctx.stroke();
    ctx.setLineDash([]);
  }

  _vehicle() {
    const pose = this.model.pose;
    if (!pose) return;
    const { ctx, view } = this;
    const [sx, sy] = view.toScreen(pose.x, pose.y);
    const yaw = ((pose.yaw_deg || 0) * Math.PI) / 180;
    ctx.save();
    ctx.translate(sx, sy);
    ctx.rotate(-yaw); // screen y is down: a world rotation by +yaw is -yaw on screen
    ctx.beginPath();
    ctx.moveTo(13, 0); ctx.lineTo(-8, 8); ctx.lineTo(-4, 0); ctx.lineTo(-8, -8); ctx.closePath();
    ctx.fillStyle = COLOURS.vehicle;
    ctx.strokeStyle = '#1a0a10';
    ctx.lineWidth = 1.5;
    ctx.fill();
    ctx.stroke();
    ctx.restore();
    ctx.fillStyle = '#ffd1df';
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillText(`z ${pose.z.toFixed(1)} m`, sx + 12, sy - 10);
  }

  _sites() {
    const { ctx, view } = this;
    const sites = this.model.sites || { current: [], remembered: [] };
    const currentIds = new Set((sites.current || []).map(s => s.id));
    if (this.options.remembered) {
      for (const s of sites.remembered || []) {
        if (currentIds.has(s.id)) continue;
        const [sx, sy] = view.toScreen(s.x, s.y);
        ctx.strokeStyle = COLOURS.remembered;
        ctx.lineWidth = 1.5;
        ctx.setLineDash([3, 3]);
        ctx.beginPath();
        ctx.arc(sx, sy, Math.max(5, (s.clearance_m || 0) * view.scale), 0, 2 * Math.PI);
        ctx.stroke();
        ctx.setLineDash([]);
        ctx.beginPath();
        ctx.moveTo(sx, sy - 5); ctx.lineTo(sx + 5, sy); ctx.lineTo(sx, sy + 5); ctx.lineTo(sx - 5, sy); ctx.closePath();
        ctx.stroke();
      }
    }
    for (const s of sites.current || []) {
      const [sx, sy] = view.toScreen(s.x, s.y);
      ctx.strokeStyle = COLOURS.site;
      ctx.lineWidth = 1;
      ctx.beginPath();
      ctx.arc(sx, sy, Math.max(6, (s.clearance_m || 0) * view.scale), 0, 2 * Math.PI);
      ctx.stroke();
      ctx.beginPath();
      ctx.arc(sx, sy, 4.5, 0, 2 * Math.PI);
      ctx.fillStyle = COLOURS.site;
      ctx.fill();
      ctx.strokeStyle = '#062';
      ctx.stroke();
    }
  }

  _star(sx, sy, r, fill) {
    const { ctx } = this;
    ctx.beginPath();
    for (let i = 0; i < 10; i++) {
      const a = -Math.PI / 2 + (i * Math.PI) / 5, rr = i % 2 ? r * 0.45 : r;
      const px = sx + rr * Math.cos(a), py = sy + rr * Math.sin(a);
      if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py);
    }
    ctx.closePath();
    ctx.fillStyle = fill;
    ctx.fill();
    ctx.strokeStyle = '#2b2100';
    ctx.lineWidth = 1;
    ctx.stroke();
  }

  _circles() {
    const { ctx, view } = this;
    const circles = [...(this.hooks.getCircles?.() || [])];
    const d = this.drag;
    const selected = this.hooks.selectedCircle?.();
    if (this.model.mode === 'plan' && this.model.plan) {
      for (const c of this.model.plan.circles || []) circles.push({ ...c, id: `mission:${c.label || ''}`, readonly: true, planned: true });
    }
    for (const c0 of circles) {
      const c = d && d.id === c0.id && d.draft ? { ...c0, ...d.draft } : c0;
      const [sx, sy] = view.toScreen(c.x, c.y);
      const rpx = c.radius * view.scale;
      const status = c.result?.status;
      const base = c.planned ? COLOURS.planned : c.emergency ? COLOURS.emergency : COLOURS.circle;
      ctx.lineWidth = c.id === selected ? 3 : 2;
      ctx.strokeStyle = c.id === selected ? COLOURS.selected : base;
      ctx.fillStyle = 'rgba(79,195,247,0.06)';
      ctx.beginPath();
      ctx.arc(sx, sy, rpx, 0, 2 * Math.PI);
      ctx.fill();
      if (c.planned) ctx.setLineDash([8, 5]);
      ctx.stroke();
      ctx.setLineDash([]);
      // centre cross
      ctx.beginPath();
      ctx.moveTo(sx - 5, sy); ctx.lineTo(sx + 5, sy); ctx.moveTo(sx, sy - 5); ctx.lineTo(sx, sy + 5);
      ctx.stroke();
      // label
      const text = `${c.label || c.id}${status ? ` · ${status}` : ''}`;
      ctx.font = '12px system-ui, sans-serif';
      ctx.fillStyle = status ? COLOURS[status] || base : base;
      ctx.fillText(text, sx - ctx.measureText(text).width / 2, sy - rpx - 6);
      // best site
      const best = c.result?.sites?.[0];
      if (best && c.result.status === 'ok' || (best && c.emergency)) {
        const [bx, by] = view.toScreen(best.x, best.y);
        ctx.strokeStyle = COLOURS.best;
        ctx.lineWidth = 1;
        ctx.setLineDash([2, 3]);
        ctx.beginPath(); ctx.moveTo(sx, sy); ctx.lineTo(bx, by); ctx.stroke();
        ctx.setLineDash([]);
        this._star(bx, by, 9, COLOURS.best);
      }
    }
    if (d && d.kind === 'create') {
      const [sx, sy] = view.toScreen(d.draft.x, d.draft.y);
      const rpx = Math.max(d.draft.radius * view.scale, 2);
      ctx.strokeStyle = '#ffffff';
      ctx.setLineDash([4, 4]);
      ctx.lineWidth = 2;
      ctx.beginPath(); ctx.arc(sx, sy, rpx, 0, 2 * Math.PI); ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = '#fff';
      ctx.font = '12px system-ui, sans-serif';
      ctx.fillText(`r ${fmtLength(d.draft.radius)}`, sx + rpx + 6, sy);
    }
  }

  _planPath(alpha = 1) {
    const plan = this.model.plan;
    if (!plan || !plan.waypoints.length) return;
    const { ctx, view } = this;
    ctx.globalAlpha = alpha;
    this._poly(plan.waypoints);
    ctx.strokeStyle = COLOURS.path;
    ctx.lineWidth = 2;
    ctx.setLineDash([10, 6]);
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.globalAlpha = 1;
  }

  _drawPlan() {
    const { ctx, view, model } = this;
    const plan = model.plan;
    if (this.prior) {
      const g = this.prior.geo;
      ctx.imageSmoothingEnabled = g.resolution * view.scale < 2;
      this._img(this.prior.bitmap, gridBox(g.origin, g.resolution, g.rows, g.cols), 1);
      ctx.imageSmoothingEnabled = true;
    }
    if (!plan) return;
    if (plan.terrainBox) {
      const [x0, y0, x1, y1] = plan.terrainBox;
      const [sx, sy] = view.toScreen(x0, y1);
      ctx.strokeStyle = COLOURS.terrain;
      ctx.lineWidth = 1;
      ctx.setLineDash([4, 4]);
      ctx.strokeRect(sx, sy, (x1 - x0) * view.scale, (y1 - y0) * view.scale);
      ctx.setLineDash([]);
    }
    // swath: union of the footprints, filled once so overlaps do not darken
    ctx.beginPath();
    for (const fp of plan.footprints) {
      fp.forEach((p, i) => {
        const [sx, sy] = view.toScreen(p[0], p[1]);
        if (i) ctx.lineTo(sx, sy); else ctx.moveTo(sx, sy);
      });
      ctx.closePath();
    }
    ctx.fillStyle = COLOURS.swath;
    ctx.fill('nonzero');
    if (plan.footprints.length) {
      for (const fp of [plan.footprints[0], plan.footprints[plan.footprints.length - 1]]) {
        this._poly(fp, true);
        ctx.strokeStyle = 'rgba(139,233,253,0.7)';
        ctx.lineWidth = 1;
        ctx.setLineDash([4, 3]);
        ctx.stroke();
        ctx.setLineDash([]);
      }
    }
    this._poly(plan.waypoints);
    ctx.strokeStyle = COLOURS.path;
    ctx.lineWidth = 2.5;
    ctx.lineJoin = 'round';
    ctx.stroke();
    ctx.font = '11px system-ui, sans-serif';
    plan.waypoints.forEach((w, i) => {
      const [sx, sy] = view.toScreen(w[0], w[1]);
      ctx.beginPath();
      ctx.arc(sx, sy, i === 0 ? 6 : 4, 0, 2 * Math.PI);
      ctx.fillStyle = i === 0 ? '#50fa7b' : i === plan.waypoints.length - 1 ? '#ff5555' : COLOURS.path;
      ctx.fill();
      ctx.fillStyle = '#e6edf3';
      ctx.fillText(`${i + 1}`, sx + 7, sy - 6);
    });
  }

  _scaleBar() {
    const { ctx, view } = this;
    const len = niceLength(view.scale, 110);
    const px = len * view.scale;
    const x = 16, y = view.height - 18;
    ctx.fillStyle = 'rgba(13,17,23,0.7)';
    ctx.fillRect(x - 8, y - 22, px + 16, 32);
    ctx.strokeStyle = '#e6edf3';
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(x, y - 5); ctx.lineTo(x, y); ctx.lineTo(x + px, y); ctx.lineTo(x + px, y - 5);
    ctx.stroke();
    ctx.fillStyle = '#e6edf3';
    ctx.font = '12px system-ui, sans-serif';
    ctx.fillText(fmtLength(len), x, y - 9);
  }

  _north() {
    const { ctx, view } = this;
    const x = view.width - 24, y = 30;
    ctx.fillStyle = 'rgba(230,237,243,0.85)';
    ctx.beginPath();
    ctx.moveTo(x, y - 14); ctx.lineTo(x + 7, y + 6); ctx.lineTo(x, y + 1); ctx.lineTo(x - 7, y + 6); ctx.closePath();
    ctx.fill();
    ctx.font = 'bold 11px system-ui, sans-serif';
    ctx.fillText('N', x - 4, y + 20);
  }
}
