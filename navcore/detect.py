"""Landing-site detector (paper Section 6).

1. Slope: a plane fitted over the safe landing area (radius `safety_radius`) at the coarse
   layer whose cell matches the vehicle (the coarsest with cell <= keep_out_radius / 2).
2. Roughness, coarse to fine, only where every coarser test passed: the largest deviation
   from the local plane within the safe landing area, and the largest height step within any
   rock area (radius `rock_radius`) inside it; both against `roughness_max`.
3. Confidence after each layer: the fraction of confidently observed cells (count > 0 and
   std <= max_cell_std) in the safe landing area must reach `min_confidence`.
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
TILE = 128  # cells per tile side at the finest layers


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
    r = int(np.floor(radius_cells))
    u = np.arange(-r, r + 1)
    return (u[None, :] ** 2 + u[:, None] ** 2 <= radius_cells**2 + 1e-9).astype(np.float32)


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


def _evaluate(view: MapView, cfg: DetectorConfig, with_slope: bool,
              slice_rc: tuple[slice, slice] | None = None) -> _LayerResult:
    """All tests of one layer on a window (all arrays (R, C) of the window)."""
    res = view.resolution
    win = slice_rc or (slice(None), slice(None))
    elev, var, count = view.elevation[win], view.variance[win], view.count[win]
    conf_w = ((count > 0) & (var <= np.float32(cfg.max_cell_std**2))
              & np.isfinite(elev)).astype(np.float32)
    elev = np.nan_to_num(elev).astype(np.float32)
    k_safe = disk(cfg.safety_radius / res)
    a, b, c, s = plane_fit(elev, conf_w, k_safe)
    confidence = s / np.float32(k_safe.sum())
    d = np.where(conf_w > 0, elev - np.nan_to_num(c), 0).astype(np.float32)
    deviation = cv2.dilate(np.abs(d), k_safe.astype(np.uint8), borderType=cv2.BORDER_CONSTANT,
                           borderValue=0)
    k_rock = disk(max(cfg.rock_radius / res, 0.5)).astype(np.uint8)
    big = np.float32(1e6)
    hi = cv2.dilate(np.where(conf_w > 0, d, -big), k_rock, borderType=cv2.BORDER_CONSTANT,
                    borderValue=-float(big))
    lo = cv2.erode(np.where(conf_w > 0, d, big), k_rock, borderType=cv2.BORDER_CONSTANT,
                   borderValue=float(big))
    step = np.where(hi > -big, hi - lo, 0).astype(np.float32)
    inner = disk(max((cfg.safety_radius - cfg.rock_radius) / res, 0.0)).astype(np.uint8)
    step = cv2.dilate(step, inner, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    roughness = np.maximum(deviation, step)
    fail = np.zeros(elev.shape, np.uint8)
    slope = None
    if with_slope:
        slope = np.degrees(np.arctan(np.hypot(a, b) / np.float32(res))).astype(np.float32)
        fail |= np.where(slope > cfg.slope_max_deg, FAIL_SLOPE, 0).astype(np.uint8)
    fail |= np.where(roughness > cfg.roughness_max, FAIL_ROUGHNESS, 0).astype(np.uint8)
    fail |= np.where(~(confidence >= cfg.min_confidence), FAIL_CONFIDENCE, 0).astype(np.uint8)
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
        for k in range(k0, L):
            tk = time.perf_counter()
            view = mmap.view(k)
            up = 2 ** (L - 1 - k)
            candidates = _downsample_any(base_seen & ~decided, up) if cfg.early_exit else None
            res, count = self._layer(view, k == k0, candidates)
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

    def _layer(self, view: MapView, with_slope: bool, candidates: np.ndarray | None):
        """Evaluate one layer, only on tiles holding a candidate cell (all when None).

        Returns the layer result (NaN / 0 outside evaluated tiles) and the cells evaluated.
        """
        n = view.elevation.shape[0]
        if candidates is None or n <= TILE:
            if candidates is not None and not candidates.any():
                return _skipped(n, with_slope), 0
            return _evaluate(view, self.cfg, with_slope), n * n
        halo = int(np.ceil(2 * self.cfg.safety_radius / view.resolution)) + 2
        result = _skipped(n, with_slope)
        count = 0
        for r0 in range(0, n, TILE):
            for c0 in range(0, n, TILE):
                if not candidates[r0:r0 + TILE, c0:c0 + TILE].any():
                    continue
                win = (slice(max(r0 - halo, 0), min(r0 + TILE + halo, n)),
                       slice(max(c0 - halo, 0), min(c0 + TILE + halo, n)))
                part = _evaluate(view, self.cfg, with_slope, win)
                inner = (slice(r0 - win[0].start, r0 - win[0].start + TILE),
                         slice(c0 - win[1].start, c0 - win[1].start + TILE))
                dst = (slice(r0, r0 + TILE), slice(c0, c0 + TILE))
                for name in ("roughness_m", "confidence", "fail", "slope_deg"):
                    src = getattr(part, name)
                    if src is not None:
                        getattr(result, name)[dst] = src[inner]
                count += TILE * TILE
        return result, count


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
    return mask.reshape(n, f, n, f).any(axis=(1, 3))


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
