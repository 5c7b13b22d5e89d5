"""Landing-site detector (paper Section 6).

1. Slope: a plane fitted over the safe landing area (radius `safety_radius`) at the coarse
   layer whose cell matches the vehicle (the coarsest with cell <= keep_out_radius / 2).
2. Roughness, coarse to fine, only where every coarser test passed: the largest deviation
   from the local plane within the safe landing area, and the largest height step within any
   rock area (radius `rock_radius`) inside it; both against `roughness_max`.
3. Confidence after each layer: the fraction of confidently observed cells (count > 0 and
   std <= max_cell_std) in the safe landing area must reach `min_confidence`, and every
   cell of the keep-out zone (radius `keep_out_radius`) must be confidently observed.
An area that fails at a layer is not examined at finer ones (the early exit); cells are
processed in tiles and a tile without candidates is skipped.

The landing map (finest layer) labels: 0 unobserved, 1 safe, 2 hazard, 3 observed but not
evaluated (border, low confidence). A distance transform over the safe cells gives each
safe patch's site at its cell farthest from any border.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from navcore.config import DetectorConfig
from navcore.mapping import MapView, MultiResolutionMap
from navcore.types import LandingSite

UNOBSERVED, SAFE, HAZARD, NOT_EVALUATED = 0, 1, 2, 3
FAIL_SLOPE, FAIL_ROUGHNESS, FAIL_CONFIDENCE = 1, 2, 4
TILE = 32  # cells per tile side for the early exit


@dataclass
class LandingMap:
    """Detector products on the finest grid (n, n), world order (row = +y).

    label : uint8 (see module docstring); fail : uint8 bitmask FAIL_*
    slope_deg, roughness_m, confidence : float32, NaN where not evaluated
    clearance_m : float32, distance of each safe cell to the nearest non-safe cell
    """

    label: np.ndarray
    fail: np.ndarray
    slope_deg: np.ndarray
    roughness_m: np.ndarray
    confidence: np.ndarray
    clearance_m: np.ndarray
    elevation: np.ndarray
    origin: tuple[float, float]
    resolution: float
    t_ns: int = 0
    sites: list[LandingSite] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    cells_evaluated: list[int] = field(default_factory=list)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing world (x, y)."""
        return (int(np.floor((y - self.origin[1]) / self.resolution + 0.5)),
                int(np.floor((x - self.origin[0]) / self.resolution + 0.5)))

    def world_of(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World x, y [m] of cell centres."""
        return (self.origin[0] + np.asarray(cols) * self.resolution,
                self.origin[1] + np.asarray(rows) * self.resolution)


# --------------------------------------------------------------------------- kernels
def disk(radius_cells: float) -> np.ndarray:
    """(2r+1, 2r+1) float32 mask of the cells whose centres lie within radius_cells."""
    r = int(np.floor(radius_cells + 1e-9))
    u = np.arange(-r, r + 1)
    return (u[None, :] ** 2 + u[:, None] ** 2 <= radius_cells**2 + 1e-6).astype(np.float32)


def disk_max(a: np.ndarray, radius_cells: float, minimum: bool = False) -> np.ndarray:
    """Max (or min) of `a` over each cell's disk, cells outside the array ignored.

    A disk is the union of the centred rectangles [-d, d] x [-w(d), w(d)] at the rows d
    where its half-width w changes, and dilating by a union is the max of the dilations by
    its parts; each rectangle is separable, so this costs a few box passes, not r² reads.
    """
    r = int(np.floor(radius_cells + 1e-9))
    half = [int(np.floor(np.sqrt(max(radius_cells**2 + 1e-6 - d * d, 0)))) for d in range(r + 1)]
    ends = [d for d in range(r + 1) if d == r or half[d + 1] != half[d]]
    op = cv2.erode if minimum else cv2.dilate
    fill = np.finfo(np.float32).max if minimum else -np.finfo(np.float32).max
    out = None
    for d in ends:
        k = np.ones((2 * d + 1, 2 * half[d] + 1), np.uint8)
        part = op(a, k, borderType=cv2.BORDER_CONSTANT, borderValue=float(fill))
        out = part if out is None else (np.minimum if minimum else np.maximum)(out, part)
    return out


def _filter(a: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Correlation with zero padding (cells outside the window carry no data)."""
    return cv2.filter2D(a, cv2.CV_32F, kernel, borderType=cv2.BORDER_CONSTANT)


def plane_fit(elev: np.ndarray, weight: np.ndarray, kernel: np.ndarray):
    """Weighted least-squares plane z = a·dx + b·dy + c over each cell's kernel footprint.

    elev, weight : (R, C) float32 (elev finite where weight > 0); kernel : disk mask.
    Returns a, b [m per cell], c [m] (the plane at the centre) and the weight sum, each
    (R, C) float32; NaN where fewer than 3 cells carry weight or the fit is degenerate.
    """
    r = kernel.shape[0] // 2
    u = np.arange(-r, r + 1, dtype=np.float32)
    dx, dy = u[None, :] * kernel, u[:, None] * kernel
    z = np.where(weight > 0, elev, 0).astype(np.float32) * weight
    s, sx, sy = (_filter(weight, k) for k in (kernel, dx, dy))
    sxx, syy, sxy = (_filter(weight, k) for k in (dx * u[None, :], dy * u[:, None], dx * u[:, None]))
    sz, sxz, syz = (_filter(z, k) for k in (kernel, dx, dy))
    # Cramer's rule on [[sxx sxy sx] [sxy syy sy] [sx sy s]] [a b c] = [sxz syz sz]
    c00, c01, c02 = syy * s - sy * sy, sxy * s - sy * sx, sxy * sy - syy * sx
    det = sxx * c00 - sxy * c01 + sx * c02
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = (s >= 3) & (np.abs(det) > 1e-6 * np.maximum(s, 1) ** 3)
        inv = np.where(ok, 1 / np.where(ok, det, 1), np.nan).astype(np.float32)
        a = (sxz * c00 - sxy * (syz * s - sy * sz) + sx * (syz * sy - syy * sz)) * inv
        b = (sxx * (syz * s - sy * sz) - sxz * c01 + sx * (sxy * sz - syz * sx)) * inv
        c = (sxx * (syy * sz - sy * syz) - sxy * (sxy * sz - sx * syz) + sxz * c02) * inv
    return a, b, c, s


# --------------------------------------------------------------------------- per layer
@dataclass
class _LayerResult:
    slope_deg: np.ndarray | None
    roughness_m: np.ndarray
    confidence: np.ndarray
    fail: np.ndarray  # uint8 FAIL_* bits, for candidate cells


def confident(view: MapView, cfg: DetectorConfig) -> np.ndarray:
    """(n, n) float32 1 where a cell is observed at its own layer with std <= max_cell_std."""
    return ((view.count > 0) & (view.variance <= np.float32(cfg.max_cell_std**2))
            & np.isfinite(view.elevation)).astype(np.float32)


def slope_plane(view: MapView, cfg: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Slope [deg] of the plane fitted over each cell's safe landing area, and that plane's
    height at the cell centre [m]; (n, n) float32, NaN where the fit is undetermined."""
    a, b, c, _ = plane_fit(view.elevation, confident(view, cfg),
                           disk(cfg.safety_radius / view.resolution))
    slope = np.degrees(np.arctan(np.hypot(a, b) / np.float32(view.resolution)))
    return slope.astype(np.float32), c


def _layer_inputs(view: MapView, plane_c: np.ndarray, cfg: DetectorConfig):
    """Confident-cell weights and plane residual d = elevation - local plane (0 where not
    confident); both (n, n) float32."""
    conf_w = confident(view, cfg)
    d = view.elevation - plane_c
    conf_w[~np.isfinite(d)] = 0
    return conf_w, np.where(conf_w > 0, d, 0).astype(np.float32)


def _evaluate(conf_w: np.ndarray, d: np.ndarray, res: float, slope: np.ndarray | None,
              cfg: DetectorConfig) -> _LayerResult:
    """All tests of one layer on a window: conf_w, d (R, C) from `_layer_inputs`.

    Roughness: the largest |d| within the safe landing area, and the largest step
    max(d) - min(d) within any rock area that fits inside it.
    """
    k_safe = disk(cfg.safety_radius / res)
    confidence = _filter(conf_w, k_safe) / np.float32(k_safe.sum())
    deviation = disk_max(np.abs(d), cfg.safety_radius / res)
    big = np.float32(1e6)
    r_rock = max(cfg.rock_radius / res, 0.5)
    hi = disk_max(np.where(conf_w > 0, d, -big), r_rock)
    lo = disk_max(np.where(conf_w > 0, d, big), r_rock, minimum=True)
    step = np.where(hi > -big, hi - lo, 0).astype(np.float32)
    roughness = np.maximum(deviation, disk_max(step, max((cfg.safety_radius - cfg.rock_radius) / res, 0.0)))
    fail = np.where(roughness > cfg.roughness_max, FAIL_ROUGHNESS, 0).astype(np.uint8)
    # the keep-out zone itself must be fully observed: a rock could hide in any gap there
    gap = disk_max(np.float32(1) - conf_w, cfg.keep_out_radius / res) > 0
    low = ~(confidence >= cfg.min_confidence) | gap
    fail |= np.where(low, FAIL_CONFIDENCE, 0).astype(np.uint8)
    if slope is not None:
        fail |= np.where(slope > cfg.slope_max_deg, FAIL_SLOPE, 0).astype(np.uint8)
    return _LayerResult(slope, roughness, confidence, fail)


def slope_layer(mmap: MultiResolutionMap, cfg: DetectorConfig) -> int:
    """The coarsest layer whose cell is at most keep_out_radius / 2 (else the finest)."""
    for k, layer in enumerate(mmap.layers):
        if layer.resolution <= cfg.keep_out_radius / 2 + 1e-9:
            return k
    return mmap.n_layers - 1


# --------------------------------------------------------------------------- detector
class Detector:
    """Evaluates a map into a `LandingMap`; stateless apart from its config."""

    def __init__(self, cfg: DetectorConfig):
        self.cfg = cfg

    def run(self, mmap: MultiResolutionMap, t_ns: int = 0) -> LandingMap:
        """Label the finest grid and extract one site per safe patch."""
        t0 = time.perf_counter()
        cfg = self.cfg
        L = mmap.n_layers
        k0 = slope_layer(mmap, cfg)
        fine = mmap.view(L - 1)
        n = fine.elevation.shape[0]
        out = {name: np.full((n, n), np.nan, np.float32)
               for name in ("slope_deg", "roughness_m", "confidence")}
        fail = np.zeros((n, n), np.uint8)
        decided = np.zeros((n, n), bool)          # a failure at a coarser layer
        base_seen = np.isfinite(fine.elevation)
        evaluated = []
        timings = {}
        tk = time.perf_counter()
        slope, plane_c = slope_plane(mmap.view(k0), cfg)
        timings["plane"] = (time.perf_counter() - tk) * 1e3
        for k in range(k0, L):
            tk = time.perf_counter()
            view = mmap.view(k)
            up = 2 ** (L - 1 - k)
            candidates = None
            if cfg.early_exit and k > k0:
                candidates = _downsample_any(base_seen & ~decided, up)
            c_k = _bilinear_up(plane_c, 2 ** (k - k0))
            res, count = self._layer(view, c_k, slope if k == k0 else None, candidates)
            evaluated.append(count)
            for name, arr in (("slope_deg", res.slope_deg), ("roughness_m", res.roughness_m)):
                if arr is not None:
                    fine_arr = _upsample(arr, up)
                    take = ~decided & np.isfinite(fine_arr)
                    out[name][take] = np.fmax(out[name][take], fine_arr[take])
            conf_fine = _upsample(res.confidence, up)
            take = ~decided & np.isfinite(conf_fine)
            out["confidence"][take] = np.fmin(out["confidence"][take], conf_fine[take])
            fail_fine = _upsample(res.fail, up)
            new = ~decided & (fail_fine > 0) & base_seen
            fail[new] = fail_fine[new]
            decided |= new
            timings[f"layer{k}"] = (time.perf_counter() - tk) * 1e3
        for arr in out.values():
            arr[~base_seen] = np.nan
        label = np.full((n, n), SAFE, np.uint8)
        label[(fail & (FAIL_SLOPE | FAIL_ROUGHNESS)) > 0] = HAZARD
        label[fail == FAIL_CONFIDENCE] = NOT_EVALUATED
        label[~base_seen] = UNOBSERVED
        ts = time.perf_counter()
        lmap = LandingMap(label, fail, out["slope_deg"], out["roughness_m"], out["confidence"],
                          np.zeros((n, n), np.float32), fine.elevation, fine.origin,
                          fine.resolution, t_ns=t_ns, cells_evaluated=evaluated)
        lmap.clearance_m = clearance(label == SAFE, fine.resolution)
        lmap.sites = extract_sites(lmap, cfg, t_ns)
        timings["sites"] = (time.perf_counter() - ts) * 1e3
        timings["total"] = (time.perf_counter() - t0) * 1e3
        lmap.timings_ms = timings
        return lmap

    def _layer(self, view: MapView, plane_c: np.ndarray, slope: np.ndarray | None,
               candidates: np.ndarray | None):
        """Evaluate one layer, only on tiles holding a candidate cell (all when None, or
        when the tiles with their halos cover over 60% of the layer: then the whole layer
        in one pass is cheaper).

        Returns the layer result (NaN / 0 outside evaluated tiles) and the cells evaluated.
        """
        n = view.elevation.shape[0]
        if candidates is not None and not candidates.any():
            return _skipped(n, slope is not None), 0
        halo = int(np.ceil(self.cfg.safety_radius / view.resolution)) + 1
        tiles = [] if candidates is None else _candidate_tiles(candidates, halo)
        conf_w, d = _layer_inputs(view, plane_c, self.cfg)
        if candidates is None or sum(_area(w) for _, w in tiles) >= 0.6 * n * n:
            return _evaluate(conf_w, d, view.resolution, slope, self.cfg), n * n
        result = _skipped(n, slope is not None)
        for dst, win in tiles:
            part = _evaluate(conf_w[win], d[win], view.resolution,
                             None if slope is None else slope[win], self.cfg)
            inner = tuple(slice(d.start - w.start, d.stop - w.start) for d, w in zip(dst, win))
            for name in ("roughness_m", "confidence", "fail", "slope_deg"):
                src = getattr(part, name)
                if src is not None:
                    getattr(result, name)[dst] = src[inner]
        return result, int(sum(_area(d) for d, _ in tiles))


def _candidate_tiles(candidates: np.ndarray, halo: int):
    """(window, window + halo) slice pairs covering the TILE x TILE tiles that hold a
    candidate: one window per 8-connected group of such tiles (its bounding box)."""
    n = candidates.shape[0]
    m = -(-n // TILE)
    padded = np.zeros((m * TILE, m * TILE), bool)
    padded[:n, :n] = candidates
    has = padded.reshape(m, TILE, m, TILE).any(axis=(1, 3)).astype(np.uint8)
    count, _, stats, _ = cv2.connectedComponentsWithStats(has, connectivity=8)
    out = []
    for x, y, w, h, _ in stats[1:count]:
        dst = (slice(y * TILE, min((y + h) * TILE, n)), slice(x * TILE, min((x + w) * TILE, n)))
        win = tuple(slice(max(d.start - halo, 0), min(d.stop + halo, n)) for d in dst)
        out.append((dst, win))
    return out


def _area(win: tuple[slice, slice]) -> int:
    return (win[0].stop - win[0].start) * (win[1].stop - win[1].start)


def _bilinear_up(a: np.ndarray, f: int) -> np.ndarray:
    """Bilinear upsampling by f on cell centres (a linear field is reproduced exactly)."""
    if f == 1:
        return a
    n = a.shape[0] * f
    return cv2.resize(a, (n, n), interpolation=cv2.INTER_LINEAR)


def _skipped(n: int, with_slope: bool) -> _LayerResult:
    nan = lambda: np.full((n, n), np.nan, np.float32)  # noqa: E731
    return _LayerResult(nan() if with_slope else None, nan(), nan(), np.zeros((n, n), np.uint8))


def _upsample(a: np.ndarray, f: int) -> np.ndarray:
    return a if f == 1 else np.repeat(np.repeat(a, f, axis=0), f, axis=1)


def _downsample_any(mask: np.ndarray, f: int) -> np.ndarray:
    """(n, n) bool -> (n/f, n/f): any cell of each f x f block."""
    if f == 1:
        return mask
    n = mask.shape[0] // f
    rows = mask.reshape(n, f, n * f).max(axis=1)
    return rows.reshape(n, n, f).max(axis=2)


# --------------------------------------------------------------------------- sites
def clearance(safe: np.ndarray, resolution: float) -> np.ndarray:
    """Distance [m] from each safe cell to the nearest non-safe cell (0 on non-safe)."""
    if not safe.any():
        return np.zeros(safe.shape, np.float32)
    padded = np.pad(safe.astype(np.uint8), 1)           # outside the window is not safe
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    return (dist * resolution).astype(np.float32)


def site_score(clearance_m, slope_deg, roughness_m, confidence, cfg: DetectorConfig):
    """Score in [0, 1]: 0.4 clearance (saturating at safety_radius) + 0.2 each for slope
    and roughness margin to their limits and for confidence."""
    c = np.clip(np.asarray(clearance_m) / cfg.safety_radius, 0, 1)
    s = np.clip(1 - np.asarray(slope_deg) / cfg.slope_max_deg, 0, 1)
    r = np.clip(1 - np.asarray(roughness_m) / cfg.roughness_max, 0, 1)
    return 0.4 * c + 0.2 * s + 0.2 * r + 0.2 * np.clip(confidence, 0, 1)


def make_site(lmap: LandingMap, row: int, col: int, cfg: DetectorConfig, t_ns: int,
              failed: list[str] | None = None) -> LandingSite:
    """The site record of cell (row, col)."""
    x, y = lmap.world_of(row, col)
    vals = [float(np.nan_to_num(a[row, col], nan=v)) for a, v in (
        (lmap.slope_deg, 90.0), (lmap.roughness_m, 1.0), (lmap.confidence, 0.0))]
    clr = float(lmap.clearance_m[row, col])
    return LandingSite(x=float(x), y=float(y), z=float(np.nan_to_num(lmap.elevation[row, col])),
                       clearance_m=clr, slope_deg=vals[0], roughness_m=vals[1],
                       confidence=vals[2], score=float(site_score(clr, *vals, cfg)),
                       t_last_seen_ns=t_ns, failed=failed or [])


def patch_centres(safe: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the cell with the largest distance in each 8-connected safe patch."""
    if safe.size == 0 or not safe.any():
        return np.zeros(0, int), np.zeros(0, int)
    n_labels, labels = cv2.connectedComponents(safe.astype(np.uint8), connectivity=8)
    if n_labels <= 1:
        return np.zeros(0, int), np.zeros(0, int)
    flat = np.flatnonzero(labels)
    lab = labels.reshape(-1)[flat]
    order = np.lexsort((-dist.reshape(-1)[flat], lab))
    first = order[np.r_[True, np.diff(lab[order]) != 0]]
    return np.unravel_index(flat[first], safe.shape)


def extract_sites(lmap: LandingMap, cfg: DetectorConfig, t_ns: int) -> list[LandingSite]:
    """One site per safe patch, best score first."""
    rows, cols = patch_centres(lmap.label == SAFE, lmap.clearance_m)
    sites = [make_site(lmap, int(r), int(c), cfg, t_ns) for r, c in zip(rows, cols)]
    return sorted(sites, key=lambda s: -s.score)
