"""Ray casting against a height field, vectorised with OpenCV bilinear lookups.

A ray is parametrised by its height z: p(z) = o + (z - o_z) / d_z · d, with d_z < 0. The
first hit is the highest z where the terrain h(p(z)) reaches the ray.

Method, per frame:
1. secant iteration against a smooth surface S (the DEM blurred at `smooth_m`, stored coarse)
   finds where each ray meets the large-scale terrain;
2. where the terrain around that point is gentle (max slope · tan(ray angle) < 0.6, so the
   ray crosses it once and cannot be occluded), a few secant steps on the DEM finish the hit;
3. elsewhere (rocks, steep walls) the band [S + r_lo, S + r_hi] of the local relief is marched
   top-down, so the first crossing is found in order (occlusion kept), then refined by
   regula falsi. Only these pixels pay for the march.
"""

from __future__ import annotations

import cv2
import numpy as np

from navcore.errors import InvalidInput
from navcore.sim.terrain import Dem, smoothed

_MAX_GRID = 32000  # cv2.remap takes grids and maps below 32767 cells per side


class HeightfieldCaster:
    """Casts rays against `dem`; precomputes the smooth surface and relief bounds once."""

    def __init__(self, dem: Dem, smooth_m: float = 0.5, relief_block_m: float = 0.04,
                 band_samples: int = 8, refine_steps: int = 4, secant_steps: int = 1):
        if max(dem.shape) > _MAX_GRID:
            raise InvalidInput("terrain.dem", dem.shape, f"at most {_MAX_GRID} cells per side")
        self.dem = dem
        self.h = np.ascontiguousarray(dem.height_m, dtype=np.float32)
        factor = max(int(round(smooth_m / dem.resolution / 4)), 1)
        self.surface = smoothed(dem.block_mean(factor) if factor > 1 else dem, smooth_m)
        self.s = np.ascontiguousarray(self.surface.height_m, dtype=np.float32)
        self._bounds(max(int(round(relief_block_m / dem.resolution)), 1))
        self.band_samples = band_samples
        self.refine_steps = refine_steps
        self.secant_steps = secant_steps

    def _bounds(self, b: int) -> None:
        """Per block of b x b cells: max DEM slope and the relief band of h - S, stored as
        one 3-channel grid (slope, relief top, relief bottom) so one lookup reads all three."""
        xs, ys = self.dem.cell_centers()
        col, row = self.surface.cell_coords(xs, ys)
        col = np.broadcast_to(col.astype(np.float32)[None, :], self.dem.shape)
        row = np.broadcast_to(row.astype(np.float32)[:, None], self.dem.shape)
        s_full = cv2.remap(self.s, np.ascontiguousarray(col), np.ascontiguousarray(row),
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        gy, gx = np.gradient(self.h, self.dem.resolution)
        rows, cols = -(-self.dem.shape[0] // b), -(-self.dem.shape[1] // b)
        blocks = lambda a: _pad_to(a, rows * b, cols * b).reshape(rows, b, cols, b)  # noqa: E731
        resid = blocks(self.h - s_full)
        r_hi = resid.max(axis=(1, 3)).astype(np.float32)
        r_lo = resid.min(axis=(1, 3)).astype(np.float32)
        steep = blocks(np.sqrt(gx * gx + gy * gy)).max(axis=(1, 3)).astype(np.float32)
        self.band = (float(r_lo.min()) - 1e-3, float(r_hi.max()) + 1e-3)
        kernel = np.ones((3, 3), np.uint8)  # one block of slack around each sample
        self.relief = np.dstack([cv2.dilate(steep, kernel),
                                 cv2.dilate(r_hi, kernel) + np.float32(1e-3),
                                 cv2.erode(r_lo, kernel) - np.float32(1e-3)])
        shift = (b - 1) / 2 * self.dem.resolution
        self.relief_grid = Dem(self.relief[..., 0], self.dem.resolution * b,
                               (self.dem.origin[0] + shift, self.dem.origin[1] + shift))
        gy, gx = np.gradient(self.s, self.surface.resolution)
        self.s_grad_max = float(np.sqrt(gx * gx + gy * gy).max())
        self.h_range = (float(self.h.min()), float(self.h.max()))

    def _relief(self, rays: "_Rays", z_s: np.ndarray):
        """Max slope and relief band [lo, hi] met along each ray's segment through the
        global band around z_s, sampled every block (nearest; one block of slack)."""
        on_r = rays.on(self.relief_grid)
        length = (self.band[1] - self.band[0]) * float(np.nanmax(rays.tan, initial=0.0))
        n = min(int(np.ceil(length / self.relief_grid.resolution)) + 2, 64)
        samples = [_nearest(self.relief, *on_r(z_s + np.float32(dz)))
                   for dz in np.linspace(self.band[1], self.band[0], n)]
        steep = np.maximum.reduce([r[..., 0] for r in samples])
        hi = np.maximum.reduce([r[..., 1] for r in samples])
        lo = np.minimum.reduce([r[..., 2] for r in samples])
        return steep, lo, hi

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Ray parameter t (dirs' shape[:-1]) float32 of the first hit, NaN for a miss.

        origin : (3,) ray origin [m]; dirs : (..., 3) directions with d_z < 0 (any scale).
        The hit point is origin + t · dirs.
        """
        shape = dirs.shape[:-1]
        n = int(np.prod(shape))
        image = dirs.ndim == 3 and max(shape) < _MAX_GRID and min(shape) >= 16
        d = dirs.astype(np.float32) if image else _as_image(dirs.reshape(-1, 3).astype(np.float32))
        rays = _Rays(origin, d)
        if image:  # smooth quantities on every 8th pixel, then interpolated (exactly bilinear)
            grid = self._subsample(shape)
            coarse = _Rays(origin, grid.take(d))
            z_s_c = self._surface_hit(coarse, origin)
            steep_c, lo_c, hi_c = self._relief(coarse, z_s_c)
            z_s = grid.interp(z_s_c)
            # conservative: a pixel is complex when any of its 4 surrounding samples is
            complex_c = ~(steep_c * coarse.tan < 0.6) & np.isfinite(z_s_c)
            complex_ = grid.spread(complex_c.astype(np.uint8), np.maximum) > 0
            idx = np.flatnonzero(complex_)
            lo_at, hi_at = grid.spread_at(lo_c, np.minimum, idx), grid.spread_at(hi_c, np.maximum, idx)
        else:
            z_s = self._surface_hit(rays, origin)
            steep, lo, hi = self._relief(rays, z_s)
            complex_ = ~(steep * rays.tan < 0.6) & np.isfinite(z_s)
            idx = np.flatnonzero(complex_)
            lo_at, hi_at = lo.reshape(-1)[idx], hi.reshape(-1)[idx]
        z = self._secant(rays.on(self.dem), z_s)
        if idx.size:
            zc = self._march_complex(rays.subset(idx), _as_column(z_s.reshape(-1)[idx]),
                                     _as_column(lo_at), _as_column(hi_at))
            z.reshape(-1)[idx] = zc.reshape(-1)[: idx.size]
        self.last_complex_fraction = float(complex_.mean())
        t = (z - np.float32(origin[2])) / rays.dz
        t[~(t > 0) | (d[..., 2] >= 0)] = np.nan          # upward or horizontal rays never hit
        return t.reshape(-1)[:n].reshape(shape)

    def _subsample(self, shape: tuple[int, int]) -> "_Subsample":
        cache = self.__dict__.setdefault("_grids", {})
        if shape not in cache:
            cache[shape] = _Subsample(shape, step=8)
        return cache[shape]

    def _surface_hit(self, rays: "_Rays", origin: np.ndarray) -> np.ndarray:
        """z where each ray meets the smooth surface S (secant iteration from below the ray)."""
        below = float(self.surface.height_at(*origin[:2]))
        if not np.isfinite(below):
            below = float(np.mean(self.s))
        z0 = np.full(rays.dz.shape, below, dtype=np.float32)
        return self._secant(rays.on(self.surface), z0, steps=4, grid=self.s, edge=True)

    def _secant(self, on, z0: np.ndarray, steps: int | None = None,
                grid: np.ndarray | None = None, edge: bool = False) -> np.ndarray:
        """Secant iteration on g(z) = grid(p(z)) - z starting at z0 (branch-free); `edge`
        extends the grid by its edge values (the smooth surface) instead of NaN."""
        grid = self.h if grid is None else grid
        look = _lookup_edge if edge else _lookup
        g0 = look(grid, *on(z0)) - z0
        z1 = z0 + g0
        for _ in range(self.secant_steps if steps is None else steps):
            g1 = look(grid, *on(z1)) - z1
            dg = g1 - g0
            step = -g1 * (z1 - z0) * dg / (dg * dg + np.float32(1e-12))
            z0, g0 = z1, g1
            z1 = z1 + np.clip(step, -5.0, 5.0)
        return np.where(np.isfinite(z1), z1, z0)

    def _march(self, rays: "_Rays", top: np.ndarray, bottom: np.ndarray,
               n: int) -> tuple[np.ndarray, np.ndarray]:
        """First crossing between heights top and bottom, marched top-down in n steps,
        then refined; returns z and whether a crossing was bracketed below `top`."""
        on = rays.on(self.dem)
        span = bottom - top
        zs = np.stack([top + span * np.float32(k / n) for k in range(n + 1)])
        gs = np.stack([_lookup(self.h, *on(zk)) - zk for zk in zs])
        under = gs >= 0
        first = np.argmax(under, axis=0)[None]
        ok = np.take_along_axis(under, first, 0)[0] & (first[0] > 0)
        prev = np.maximum(first - 1, 0)
        z_lo, g_lo = (np.take_along_axis(a, first, 0)[0] for a in (zs, gs))
        z_hi, g_hi = (np.take_along_axis(a, prev, 0)[0] for a in (zs, gs))
        for _ in range(self.refine_steps):
            zm = _falsi(z_hi, g_hi, z_lo, g_lo)
            gm = _lookup(self.h, *on(zm)) - zm
            up = (gm < 0).astype(np.float32)          # the crossing lies below zm
            z_hi, g_hi = z_hi + (zm - z_hi) * up, g_hi + (gm - g_hi) * up
            z_lo, g_lo = zm + (z_lo - zm) * up, gm + (g_lo - gm) * up
        return _falsi(z_hi, g_hi, z_lo, g_lo), ok

    def _march_complex(self, rays: "_Rays", z_s, lo, hi) -> np.ndarray:
        """March the local relief band; rays it fails (no crossing bracketed) are marched
        again over the DEM's whole height range; NaN where that finds nothing either."""
        k = np.minimum(np.float32(self.s_grad_max) * rays.tan, np.float32(0.75))
        margin = k * (hi - lo) / (1 - k) + np.float32(2e-3)   # S varies along the band
        # samples at most ~3 DEM cells apart along the ray (at least band_samples, at most 32)
        reach = float(np.nanmax((hi - lo + 2 * margin) * rays.tan, initial=0.0))
        n = int(np.clip(np.ceil(reach / (3 * self.dem.resolution)), self.band_samples, 32))
        z, ok = self._march(rays, z_s + hi + margin, z_s + lo - margin, n)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            sub = rays.subset(bad)
            top = np.full(sub.dz.shape, self.h_range[1] + 0.01, np.float32)
            bottom = np.full(sub.dz.shape, self.h_range[0] - 0.01, np.float32)
            zb, okb = self._march(sub, top, bottom, 64)
            zb[~okb] = np.nan
            z.reshape(-1)[bad] = zb.reshape(-1)[: bad.size]
        return z


class _Rays:
    """Rays with world x, y affine in z: x = ax + bx · z, y = ay + by · z; (R, C) arrays."""

    def __init__(self, origin: np.ndarray | None, d: np.ndarray | None, **arrays):
        if arrays:
            self.__dict__.update(arrays)
            return
        self.dz = np.minimum(d[..., 2], np.float32(-1e-9))
        self.bx, self.by = d[..., 0] / self.dz, d[..., 1] / self.dz
        self.ax = np.float32(origin[0]) - self.bx * np.float32(origin[2])
        self.ay = np.float32(origin[1]) - self.by * np.float32(origin[2])

    @property
    def tan(self) -> np.ndarray:
        """Horizontal run per unit of descent (tangent of the ray's angle from nadir)."""
        return np.sqrt(self.bx * self.bx + self.by * self.by)

    def on(self, dem: Dem):
        """z -> fractional (col, row) on `dem`'s grid."""
        inv = np.float32(1.0 / dem.resolution)
        a_c, b_c = (self.ax - np.float32(dem.origin[0])) * inv, self.bx * inv
        a_r, b_r = (self.ay - np.float32(dem.origin[1])) * inv, self.by * inv
        return lambda z: (a_c + b_c * z, a_r + b_r * z)

    def subset(self, idx: np.ndarray) -> "_Rays":
        """The rays at flat indices `idx`, laid out as a column image."""
        pick = {k: _as_column(v.reshape(-1)[idx]) for k, v in self.__dict__.items()}
        return _Rays(None, None, **pick)


class _Subsample:
    """Every `step`-th pixel of an (H, W) image (last row and column included)."""

    def __init__(self, shape: tuple[int, int], step: int):
        self.shape = shape
        self.rows, self.cols = (np.unique(np.linspace(0, s - 1, -(-(s - 1) // step) + 1)
                                          .round().astype(np.int64)) for s in shape)
        # fractional sample index of every full-resolution pixel
        self.map_c = np.broadcast_to(np.interp(np.arange(shape[1]), self.cols,
                                               np.arange(self.cols.size)).astype(np.float32)[None, :], shape).copy()
        self.map_r = np.broadcast_to(np.interp(np.arange(shape[0]), self.rows,
                                               np.arange(self.rows.size)).astype(np.float32)[:, None], shape).copy()
        self.floor_c = np.floor(self.map_c).astype(np.int32)
        self.floor_r = np.floor(self.map_r).astype(np.int32)

    def take(self, a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a[self.rows][:, self.cols])

    def interp(self, a: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of sample values to full resolution."""
        return cv2.remap(a, self.map_c, self.map_r, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def spread_at(self, a: np.ndarray, op, idx: np.ndarray) -> np.ndarray:
        """`spread(a, op)` at the flat full-resolution indices idx only."""
        k = np.ones((2, 2), np.uint8)
        a = (cv2.dilate if op is np.maximum else cv2.erode)(a, k, anchor=(0, 0),
                                                             borderType=cv2.BORDER_REPLICATE)
        r = self.floor_r.reshape(-1)[idx]
        c = self.floor_c.reshape(-1)[idx]
        return a[r, c]

    def spread(self, a: np.ndarray, op) -> np.ndarray:
        """Conservative upsampling: each pixel takes op (max/min) of the 2x2 samples around it."""
        k = np.ones((2, 2), np.uint8)
        a = (cv2.dilate if op is np.maximum else cv2.erode)(a, k, anchor=(0, 0),
                                                             borderType=cv2.BORDER_REPLICATE)
        return cv2.remap(a, self.floor_c.astype(np.float32), self.floor_r.astype(np.float32),
                         cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)


def _lookup(grid: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear values of `grid` at fractional (col, row); NaN outside."""
    return cv2.remap(grid, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=np.nan)


def _lookup_edge(grid: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear values of `grid`, extended beyond its border by the edge values."""
    return cv2.remap(grid, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _nearest(grid: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Nearest-cell values of `grid` (edge values outside; NaN coordinates give NaN)."""
    out = cv2.remap(grid, col, row, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    bad = ~(np.isfinite(col) & np.isfinite(row))
    if bad.any():
        out[bad] = np.nan
    return out


def _falsi(z_hi, g_hi, z_lo, g_lo) -> np.ndarray:
    """Regula-falsi point between a point above (g < 0) and below (g >= 0) the terrain."""
    dg = g_lo - g_hi
    w = np.clip(-g_hi * dg / (dg * dg + np.float32(1e-12)), 0.0, 1.0)
    return z_hi + (z_lo - z_hi) * w


def _pad_to(a: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """Crop or edge-pad a 2-D array to (rows, cols)."""
    a = a[:rows, :cols]
    return np.pad(a, ((0, rows - a.shape[0]), (0, cols - a.shape[1])), mode="edge")


def _as_image(flat: np.ndarray, width: int = 1024) -> np.ndarray:
    """(N, 3) rays -> (ceil(N / width), width, 3), padded with straight-down rays."""
    n = flat.shape[0]
    out = np.zeros((-(-n // width) * width, 3), dtype=np.float32)
    out[:, 2] = -1.0
    out[:n] = flat
    return out.reshape(-1, width, 3)


def _as_column(flat: np.ndarray, width: int = 1024) -> np.ndarray:
    """(N,) -> (ceil(N / width), width), edge-padded (remap maps must be 2-D, < 32767 rows)."""
    n = flat.shape[0]
    out = np.empty(-(-n // width) * width, dtype=flat.dtype)
    out[:n] = flat
    out[n:] = flat[-1] if n else 0
    return out.reshape(-1, width)
