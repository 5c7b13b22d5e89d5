"""Shared fixtures: small synthetic worlds and maps built from analytic surfaces.

Maps are built by fusing points that sample an analytic height function directly (no ray
casting), so each test knows the exact terrain the map should hold.
"""

from __future__ import annotations

import numpy as np
import pytest

from navcore.config import MapConfig
from navcore.mapping import MultiResolutionMap
from navcore.sim.terrain import Dem

SMALL_MAP = MapConfig(layers=3, resolution=0.1, size=64)


def surface_points(mmap: MultiResolutionMap, height_fn, per_cell: int = 2,
                   mask_fn=None) -> np.ndarray:
    """(N, 3) points on a regular grid, `per_cell` x `per_cell` per finest cell of the map's
    current window, z = height_fn(x, y); `mask_fn(x, y) -> bool` keeps a subset."""
    res = mmap.resolution
    n = mmap.cfg.size * per_cell
    step = res / per_cell
    x0 = float(mmap.start[0]) * res + step / 2
    y0 = float(mmap.start[1]) * res + step / 2
    xs = x0 + np.arange(n) * step
    ys = y0 + np.arange(n) * step
    X, Y = np.meshgrid(xs, ys)
    X, Y = X.ravel(), Y.ravel()
    if mask_fn is not None:
        keep = mask_fn(X, Y)
        X, Y = X[keep], Y[keep]
    Z = np.asarray(height_fn(X, Y), dtype=np.float64) * np.ones_like(X)
    return np.stack([X, Y, Z], axis=1)


def fuse_surface(mmap: MultiResolutionMap, height_fn, per_cell: int = 2, mask_fn=None,
                 var: float = 1e-4, footprint: float | None = None) -> int:
    """Fuse points of `height_fn` with variance `var` [m²] and a footprint (default: half the
    finest cell, so every layer is updated); returns the number fused."""
    pts = surface_points(mmap, height_fn, per_cell, mask_fn)
    fp = mmap.resolution / 2 if footprint is None else footprint
    n = mmap.fuse_points(pts, np.full(len(pts), var), np.full(len(pts), fp))
    assert n == len(pts), "every synthetic point lies inside the window"
    return n


def rock_surface(rocks_xyr, base=lambda x, y: 0.0 * x):
    """Height function: `base` plus half-sphere rocks [(x, y, radius), ...] standing on it."""
    def h(x, y):
        z = np.asarray(base(x, y), dtype=np.float64) * np.ones_like(x)
        for cx, cy, r in rocks_xyr:
            rho2 = (x - cx) ** 2 + (y - cy) ** 2
            cap = np.sqrt(np.clip(r * r - rho2, 0.0, None))
            z = np.maximum(z, np.where(rho2 < r * r, np.asarray(base(cx, cy)) + cap, z))
        return z
    return h


def flat_dem(height: float = 0.0, size_m: float = 10.0, resolution: float = 0.05,
             origin=(0.0, 0.0)) -> Dem:
    n = int(round(size_m / resolution)) + 1
    return Dem(np.full((n, n), height, np.float32), resolution, tuple(origin))


@pytest.fixture
def small_map() -> MultiResolutionMap:
    """A 3-layer map, 0.1 m finest cells, 64 x 64 (6.4 m window starting at world (0, 0))."""
    return MultiResolutionMap(SMALL_MAP)


@pytest.fixture(scope="session")
def helpers():
    """The module's helper functions, for tests that build their own maps and worlds."""
    class H:
        pass
    h = H()
    h.surface_points = surface_points
    h.fuse_surface = fuse_surface
    h.rock_surface = rock_surface
    h.flat_dem = flat_dem
    h.SMALL_MAP = SMALL_MAP
    return h
