"""Robot-centric multi-resolution elevation map (paper Section 5).

Layer k (0 = coarsest) has cells `2**(L-1-k)` times the finest cell. Layer 0 holds the
aggregated height; each finer layer holds the residual against the sum of the coarser ones,
so the elevation at layer k is the sum of layers 0..k. A measurement updates layers down to
the one whose cell matches its pixel footprint (level of detail); finer layers are untouched.

Cells are indexed globally: layer-k cell (i, j) covers world x in [j·r_k, (j+1)·r_k) and y in
[i·r_k, (i+1)·r_k). Memory is fixed: the window of `size` finest cells per side is a double
rolling buffer, a global cell lives at memory index (global mod size) and keeps it while the
window moves; cells that leave the window are invalidated and reused on the other side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navcore.config import MapConfig
from navcore.types import RangeImage


@dataclass
class Layer:
    """One layer in memory layout: mean (height or residual) [m], its variance [m²] and the
    number of fused measurements; all (size, size)."""

    resolution: float
    size: int
    mean: np.ndarray
    var: np.ndarray
    count: np.ndarray

    @classmethod
    def empty(cls, resolution: float, size: int) -> "Layer":
        return cls(resolution, size, np.zeros((size, size), np.float32),
                   np.zeros((size, size), np.float32), np.zeros((size, size), np.uint32))

    def invalidate(self, rows: np.ndarray | slice, cols: np.ndarray | slice) -> None:
        """Forget the cells at memory rows x all columns and all rows x memory cols."""
        for a in (self.mean, self.var, self.count):
            a[rows, :] = 0
            a[:, cols] = 0


@dataclass(frozen=True)
class MapView:
    """World-ordered arrays of one layer: row 0 at the window's south edge (row = +y).

    elevation : (n, n) float32 [m], NaN where unobserved at this layer
    variance : (n, n) float32 [m²] of the layer's own cell estimate
    count : (n, n) uint32 measurements fused at this layer
    origin : world (x, y) of the centre of cell [0, 0]; resolution [m/cell]
    """

    elevation: np.ndarray
    variance: np.ndarray
    count: np.ndarray
    origin: tuple[float, float]
    resolution: float

    @property
    def observed(self) -> np.ndarray:
        return self.count > 0


class MultiResolutionMap:
    """Fixed-size multi-resolution elevation map; see the module docstring."""

    def __init__(self, cfg: MapConfig):
        self.cfg = cfg
        self.n_layers = cfg.layers
        self.shifts = [cfg.layers - 1 - k for k in range(cfg.layers)]  # log2 fine cells per cell
        self.layers = [Layer.empty(cfg.resolution * 2**s, cfg.size >> s) for s in self.shifts]
        self.start = np.zeros(2, np.int64)  # global finest (col, row) of the window's SW cell
        self.frames = 0
        self.points_fused = 0
        self.points_rejected = 0

    # ----------------------------------------------------------------- geometry
    @property
    def resolution(self) -> float:
        """Finest cell size [m]."""
        return self.cfg.resolution

    def origin(self, k: int | None = None) -> tuple[float, float]:
        """World (x, y) of the centre of world-ordered cell [0, 0] of layer k (default finest)."""
        k = self.n_layers - 1 if k is None else k
        s, res = self.shifts[k], self.layers[k].resolution
        return ((int(self.start[0]) >> s) + 0.5) * res, ((int(self.start[1]) >> s) + 0.5) * res

    def center(self) -> tuple[float, float]:
        """World (x, y) of the window's centre [m]."""
        half = self.cfg.size * self.resolution / 2
        return self.start[0] * self.resolution + half, self.start[1] * self.resolution + half

    def move_to(self, x: float, y: float) -> None:
        """Recentre the window on (x, y) [m] in whole coarsest cells, invalidating the cells
        that leave it; every other global cell keeps its memory and value."""
        step = 2 ** (self.n_layers - 1)
        target = np.floor(np.array([x, y]) / self.resolution).astype(np.int64) - self.cfg.size // 2
        target = (target // step) * step
        delta = target - self.start
        if not delta.any():
            return
        for layer, s in zip(self.layers, self.shifts):
            cols = _leaving(int(self.start[0]) >> s, int(delta[0]) >> s, layer.size)
            rows = _leaving(int(self.start[1]) >> s, int(delta[1]) >> s, layer.size)
            layer.invalidate(rows, cols)
        self.start = target

    # ----------------------------------------------------------------- fusion
    def fuse(self, image: RangeImage) -> int:
        """Fuse a range image; returns the number of points fused (invalid, non-finite,
        too noisy or outside-window points are rejected and counted)."""
        p = image.points_world.reshape(-1, 3)
        return self.fuse_points(p, image.height_var_m2.reshape(-1), image.footprint_m.reshape(-1))

    def fuse_points(self, points: np.ndarray, height_var: np.ndarray, footprint: np.ndarray) -> int:
        """Fuse points (N, 3) [m] with height variance (N,) [m²] and footprint (N,) [m].

        Per layer and cell the batch Kalman update needs sum(w), sum(w·z) and the count
        (w = 1 / variance). The residual against the coarser estimate b is constant within a
        cell, so sum(w·(z - b)) = sum(w·z) - b·sum(w): the sums are taken once per point at
        the finest layer it may update and block-summed to the coarser layers.
        """
        n_in = points.shape[0]
        size = self.cfg.size
        inv = np.float32(1 / self.resolution)
        with np.errstate(invalid="ignore", divide="ignore"):
            # window cell of each point; NaN casts to a negative int, so one unsigned
            # comparison per axis rejects NaN, below-window and above-window points
            cx = (np.floor(points[:, 0] * inv) - np.float32(self.start[0])).astype(np.int32)
            cy = (np.floor(points[:, 1] * inv) - np.float32(self.start[1])).astype(np.int32)
            keep = ((cx.view(np.uint32) < size) & (cy.view(np.uint32) < size)
                    & np.isfinite(points[:, 2]) & (height_var > 0)
                    & (height_var <= self.cfg.max_height_var) & np.isfinite(footprint))
            w = np.where(keep, np.float32(1) / height_var, np.float32(0))
            wz = np.where(keep, w * points[:, 2], np.float32(0))
        n_ok = int(np.count_nonzero(keep))
        self.frames += 1
        self.points_rejected += n_in - n_ok
        if n_ok == 0:
            return 0
        # memory index of window cell c: (start + c) mod size, with 0 <= start mod size, c < size
        mx, my = (_wrap(c + np.int32(int(o) % size), size) for c, o in zip((cx, cy), self.start))
        lod = self._lod(footprint, keep)
        sums = self._cell_sums(mx, my, keep, w, wz, lod)
        before = [layer.mean.copy() for layer in self.layers[:-1]]
        for k, (layer, (sw, swz, cnt)) in enumerate(zip(self.layers, sums)):
            touched = np.flatnonzero(cnt)
            if touched.size == 0:
                break
            base = 0.0
            if k > 0:
                new_base, old_base = self._coarser_at(k, touched, before)
                # keep each updated cell's prior height: its residual was taken against the
                # coarser estimate before this update, so shift it by that estimate's change
                seen = layer.count.reshape(-1)[touched] > 0
                layer.mean.reshape(-1)[touched] -= np.where(seen, new_base - old_base, 0)
                base = new_base
            _kalman_update(layer, touched, sw[touched], swz[touched] - base * sw[touched],
                           cnt[touched])
        self.points_fused += n_ok
        return n_ok

    def _coarser_at(self, k: int, cells: np.ndarray, before: list[np.ndarray]):
        """Sum of layers 0..k-1 above the flat layer-k `cells`, now and before this update."""
        row, col = np.divmod(cells, self.layers[k].size)
        new = np.zeros(cells.size, np.float64)
        old = np.zeros(cells.size, np.float64)
        for j in range(k):
            f = k - j
            parent = (row >> f) * self.layers[j].size + (col >> f)
            new += self.layers[j].mean.reshape(-1)[parent]
            old += before[j].reshape(-1)[parent]
        return new, old

    def _lod(self, footprint: np.ndarray, keep: np.ndarray) -> np.ndarray | None:
        """Finest layer index each point may update: the finest whose cell is at least the
        pixel footprint (None: every point updates every layer)."""
        if float(np.fmax.reduce(footprint, initial=0.0)) <= self.resolution:
            return None
        ratio = np.where(keep, footprint, 0) * np.float32(1 / self.resolution)
        levels = np.ceil(np.log2(np.maximum(ratio, 1.0)))
        return np.clip(self.n_layers - 1 - levels, 0, self.n_layers - 1).astype(np.int8)

    def _cell_sums(self, mx, my, keep, w, wz, lod):
        """Per layer (coarse to fine) flat arrays sum(w), sum(w·z), count over its cells."""
        out = []
        acc = None
        for k in reversed(range(self.n_layers)):
            layer, s = self.layers[k], self.shifts[k]
            n_cells = layer.size * layer.size
            sel = keep if lod is None else keep & (lod == k)
            if lod is not None or k == self.n_layers - 1:
                idx = np.where(sel, (my >> s) * layer.size + (mx >> s), n_cells)
                direct = [np.bincount(idx, v, minlength=n_cells + 1)[:n_cells]
                          for v in (w, wz, None)]
            else:
                direct = [np.zeros(n_cells)] * 3
            if acc is not None:
                direct = [d + _block_sum(a, layer.size) for d, a in zip(direct, acc)]
            acc = direct
            out.append(direct)
        return out[::-1]
    # ----------------------------------------------------------------- extraction
    def view(self, k: int | None = None) -> MapView:
        """World-ordered elevation at layer k (sum of layers 0..k), default the finest.

        A finer layer cell without measurements contributes a zero residual, so the
        elevation is defined wherever the base layer is observed; `count` is layer k's own.
        """
        k = self.n_layers - 1 if k is None else k
        n = self.layers[k].size
        elev = np.zeros((n, n), np.float32)
        for j in range(k + 1):
            elev += _upsample(self._ordered(j, self.layers[j].mean), 2 ** (k - j))
        base_seen = _upsample(self._ordered(0, self.layers[0].count) > 0, 2**k)
        elev[~base_seen] = np.nan
        layer = self.layers[k]
        return MapView(elev, self._ordered(k, layer.var), self._ordered(k, layer.count),
                       self.origin(k), layer.resolution)

    def _ordered(self, k: int, a: np.ndarray) -> np.ndarray:
        """Memory layout -> world order (row 0 = window's south edge) for layer k."""
        s = self.shifts[k]
        n = self.layers[k].size
        r0, c0 = (int(self.start[1]) >> s) % n, (int(self.start[0]) >> s) % n
        return np.roll(a, (-r0, -c0), axis=(0, 1))

    # ----------------------------------------------------------------- persistence
    def state(self) -> dict[str, np.ndarray]:
        """All memory, for `from_state` (npz-friendly)."""
        out = {"start": self.start.copy(),
               "stats": np.array([self.frames, self.points_fused, self.points_rejected])}
        for k, layer in enumerate(self.layers):
            out[f"mean{k}"], out[f"var{k}"], out[f"count{k}"] = layer.mean, layer.var, layer.count
        return out

    @classmethod
    def from_state(cls, cfg: MapConfig, state: dict[str, np.ndarray]) -> "MultiResolutionMap":
        m = cls(cfg)
        m.start = np.asarray(state["start"], np.int64).copy()
        m.frames, m.points_fused, m.points_rejected = (int(v) for v in state["stats"])
        for k, layer in enumerate(m.layers):
            layer.mean[:] = state[f"mean{k}"]
            layer.var[:] = state[f"var{k}"]
            layer.count[:] = state[f"count{k}"]
        return m


def _kalman_update(layer: Layer, cells: np.ndarray, sw: np.ndarray, swr: np.ndarray,
                   cnt: np.ndarray) -> None:
    """Fuse into flat `cells` (M,) the sums of weights sw = sum 1/R_i and of weighted
    residuals swr = sum r_i / R_i of `cnt` new measurements.

    In information form a cell with prior (mu, P) gets P' = 1 / (1/P + sw) and
    mu' = P' (mu / P + swr), exactly what sequential scalar Kalman updates give. An
    unobserved cell carries no prior information.
    """
    mean, var, count = (a.reshape(-1) for a in (layer.mean, layer.var, layer.count))
    seen = count[cells] > 0
    prior_info = np.where(seen, 1.0 / np.where(seen, var[cells], 1.0), 0.0)
    post_var = 1.0 / (prior_info + sw)
    mean[cells] = post_var * (prior_info * mean[cells] + swr)
    var[cells] = post_var
    count[cells] += cnt.astype(np.uint32)


def _wrap(i: np.ndarray, n: int) -> np.ndarray:
    """i mod n for 0 <= i < 2n (int32, branch-free)."""
    return i - np.int32(n) * (i >= n)


def _block_sum(a: np.ndarray, n: int) -> np.ndarray:
    """Flat (2n)² memory-layout array -> flat n² sums over aligned 2x2 blocks."""
    b = a.reshape(n, 2, n, 2)
    return ((b[:, 0, :, 0] + b[:, 0, :, 1]) + (b[:, 1, :, 0] + b[:, 1, :, 1])).reshape(-1)


def _leaving(start: int, delta: int, n: int) -> np.ndarray:
    """Memory indices of the global indices that leave a window [start, start + n) when it
    moves by `delta` cells."""
    if abs(delta) >= n:
        return np.arange(n)
    g = np.arange(start, start + delta) if delta > 0 else np.arange(start + n + delta, start + n)
    return np.mod(g, n)


def _upsample(a: np.ndarray, factor: int) -> np.ndarray:
    """Repeat each cell factor x factor times."""
    if factor == 1:
        return a
    return np.repeat(np.repeat(a, factor, axis=0), factor, axis=1)
