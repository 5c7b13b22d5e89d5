"""Terrain world: the DEM type, procedural generators and DEM import.

Grid convention (everywhere): row index grows with +y, column with +x; `origin` is the world
(x, y) of the centre of cell [0, 0]; `resolution` in metres per cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from navcore.config import CraterConfig, RockFieldConfig, TerrainConfig
from navcore.errors import DemError


@dataclass(frozen=True)
class Dem:
    """Heights `height_m` (rows, cols) float32 [m] on a regular grid."""

    height_m: np.ndarray
    resolution: float
    origin: tuple[float, float]

    @property
    def shape(self) -> tuple[int, int]:
        return self.height_m.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cell centres [m]."""
        rows, cols = self.shape
        x0, y0 = self.origin
        return x0, y0, x0 + (cols - 1) * self.resolution, y0 + (rows - 1) * self.resolution

    def cell_coords(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (col, row) of world points; integer values are cell centres."""
        return ((np.asarray(x) - self.origin[0]) / self.resolution,
                (np.asarray(y) - self.origin[1]) / self.resolution)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (cols,) and y (rows,) of the cell centres [m]."""
        rows, cols = self.shape
        return (self.origin[0] + np.arange(cols) * self.resolution,
                self.origin[1] + np.arange(rows) * self.resolution)

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear height [m] at world (x, y); NaN outside the grid. Shapes broadcast."""
        c, r = self.cell_coords(x, y)
        rows, cols = self.shape
        inside = (c >= 0) & (c <= cols - 1) & (r >= 0) & (r <= rows - 1)  # False for NaN
        c = np.where(inside, c, 0.0)
        r = np.where(inside, r, 0.0)
        c0 = np.minimum(np.floor(c).astype(np.int64), max(cols - 2, 0))
        r0 = np.minimum(np.floor(r).astype(np.int64), max(rows - 2, 0))
        fc, fr = c - c0, r - r0
        h = self.height_m
        c1, r1 = np.minimum(c0 + 1, cols - 1), np.minimum(r0 + 1, rows - 1)
        z = ((h[r0, c0] * (1 - fc) + h[r0, c1] * fc) * (1 - fr)
             + (h[r1, c0] * (1 - fc) + h[r1, c1] * fc) * fr)
        return np.where(inside, z, np.nan)

    def block_mean(self, factor: int) -> "Dem":
        """A coarser DEM averaging `factor` x `factor` blocks (ragged edges cropped)."""
        rows, cols = (s // factor * factor for s in self.shape)
        h = self.height_m[:rows, :cols].reshape(rows // factor, factor, cols // factor, factor)
        shift = (factor - 1) / 2 * self.resolution
        return Dem(h.mean(axis=(1, 3)).astype(np.float32), self.resolution * factor,
                   (self.origin[0] + shift, self.origin[1] + shift))


@dataclass(frozen=True)
class World:
    """A terrain with its ground truth.

    dem: the full terrain; base: the same terrain without rocks (for true slope);
    rocks_xyd : (N, 3) float64, rock centre x, y and diameter [m] (height = diameter / 2).
    """

    dem: Dem
    base: Dem
    rocks_xyd: np.ndarray


# --------------------------------------------------------------------------- generators
def _grid(cfg: TerrainConfig) -> tuple[np.ndarray, np.ndarray]:
    cols = int(round(cfg.size[0] / cfg.resolution)) + 1
    rows = int(round(cfg.size[1] / cfg.resolution)) + 1
    x = cfg.origin[0] + np.arange(cols, dtype=np.float64) * cfg.resolution
    y = cfg.origin[1] + np.arange(rows, dtype=np.float64) * cfg.resolution
    return x, y


def plane_height(x: np.ndarray, y: np.ndarray, slope_deg: float, aspect_deg: float,
                 center: tuple[float, float]) -> np.ndarray:
    """Height [m] of a plane through `center` at height 0 that falls towards `aspect_deg`."""
    a = np.deg2rad(aspect_deg)
    along = (x - center[0]) * np.cos(a) + (y - center[1]) * np.sin(a)
    return -np.tan(np.deg2rad(slope_deg)) * along


def undulation_height(x: np.ndarray, y: np.ndarray, amplitude: float, wavelength: float,
                      octaves: int, rng: np.random.Generator) -> np.ndarray:
    """Sum of random plane waves, wavelength halving per octave, scaled to RMS `amplitude`."""
    z = np.zeros(np.broadcast_shapes(x.shape, y.shape))
    weights = []
    for k in range(octaves):
        for _ in range(3):
            theta, phase = rng.uniform(0, 2 * np.pi, size=2)
            kx, ky = 2 * np.pi / (wavelength / 2**k) * np.array([np.cos(theta), np.sin(theta)])
            w = 0.5**k
            z = z + w * np.sin(kx * x + ky * y + phase)
            weights.append(w)
    rms = np.sqrt(0.5 * np.sum(np.square(weights)))
    return z * (amplitude / rms)


def crater_height(x: np.ndarray, y: np.ndarray, c: CraterConfig) -> np.ndarray:
    """Bowl (paraboloid, or flat floor with a `wall_deg` wall) plus a Gaussian raised rim."""
    r = np.hypot(x - c.x, y - c.y)
    if c.wall_deg > 0:
        wall_run = c.depth / np.tan(np.deg2rad(c.wall_deg))
        bowl = -c.depth * np.clip((c.radius - r) / max(wall_run, 1e-9), 0.0, 1.0)
    else:
        bowl = -c.depth * np.clip(1.0 - (r / c.radius) ** 2, 0.0, None)
    rim = c.rim_height * np.exp(-(((r - c.radius) / c.rim_width) ** 2))
    return bowl + rim


def sample_rock_diameters(cfg: RockFieldConfig, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count,) diameters [m]: fixed, or drawn from a truncated power law N(>D) ∝ D^-b."""
    if cfg.sfd is None:
        return np.full(count, float(cfg.diameter))
    lo, hi, b = cfg.sfd.d_min, cfg.sfd.d_max, cfg.sfd.exponent
    u = rng.uniform(size=count)
    return (lo**-b - u * (lo**-b - hi**-b)) ** (-1.0 / b)


def place_rocks(cfg: RockFieldConfig, region: tuple[float, float, float, float],
                rng: np.random.Generator, existing: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) rocks [x, y, diameter] at `cfg.density` [rocks/m²] in `region` (or
    `cfg.region`), not overlapping each other nor `existing` (returned first).

    Largest rocks are placed first; a rock that finds no free spot in 50 tries is dropped.
    """
    xmin, ymin, xmax, ymax = cfg.region or region
    count = int(round(cfg.density * max(xmax - xmin, 0) * max(ymax - ymin, 0)))
    diam = np.sort(sample_rock_diameters(cfg, count, rng))[::-1]
    placed = np.zeros((0, 3)) if existing is None else existing
    for d in diam:
        tries = rng.uniform((xmin + d / 2, ymin + d / 2), (xmax - d / 2, ymax - d / 2), (50, 2))
        if len(placed):
            gap = np.hypot(tries[:, None, 0] - placed[None, :, 0],
                           tries[:, None, 1] - placed[None, :, 1])
            free = np.all(gap >= (d + placed[None, :, 2]) / 2 + cfg.margin, axis=1)
            if not free.any():
                continue
            tries = tries[free]
        placed = np.vstack([placed, [tries[0, 0], tries[0, 1], d]])
    return placed


def stamp_rocks(dem: Dem, rocks_xyd: np.ndarray) -> np.ndarray:
    """Heights with half-sphere rocks standing on `dem` at their centres; (rows, cols)."""
    h = dem.height_m.copy()
    res = dem.resolution
    for x, y, d in rocks_xyd:
        r = d / 2
        c0, r0 = dem.cell_coords(x - r, y - r)
        c1, r1 = dem.cell_coords(x + r, y + r)
        cs = slice(max(int(np.floor(c0)), 0), min(int(np.ceil(c1)) + 1, h.shape[1]))
        rs = slice(max(int(np.floor(r0)), 0), min(int(np.ceil(r1)) + 1, h.shape[0]))
        if cs.start >= cs.stop or rs.start >= rs.stop:
            continue
        px = dem.origin[0] + np.arange(cs.start, cs.stop) * res
        py = dem.origin[1] + np.arange(rs.start, rs.stop) * res
        rho2 = (px[None, :] - x) ** 2 + (py[:, None] - y) ** 2
        ground = float(dem.height_at(x, y))
        cap = ground + np.sqrt(np.clip(r * r - rho2, 0.0, None))
        h[rs, cs] = np.where(rho2 < r * r, np.maximum(h[rs, cs], cap), h[rs, cs])
    return h


def generate_world(cfg: TerrainConfig) -> World:
    """A seeded procedural terrain with its rocks; reproducible for equal configs."""
    rng = np.random.default_rng(cfg.seed)
    x, y = _grid(cfg)
    X, Y = x[None, :], y[:, None]
    center = (cfg.origin[0] + cfg.size[0] / 2, cfg.origin[1] + cfg.size[1] / 2)
    z = np.full((y.size, x.size), cfg.base_height, dtype=np.float64)
    if cfg.plane is not None:
        z = z + plane_height(X, Y, cfg.plane.slope_deg, cfg.plane.aspect_deg, center)
    if cfg.undulation is not None:
        u = cfg.undulation
        z = z + undulation_height(X, Y, u.amplitude, u.wavelength, u.octaves, rng)
    for crater in cfg.craters:
        z = z + crater_height(X, Y, crater)
    base = Dem(z.astype(np.float32), cfg.resolution, tuple(cfg.origin))
    rocks = np.zeros((0, 3))
    fields = cfg.rocks if isinstance(cfg.rocks, list) else [cfg.rocks] if cfg.rocks else []
    for field in fields:
        rocks = place_rocks(field, base.extent, rng, rocks)
    dem = Dem(stamp_rocks(base, rocks), cfg.resolution, tuple(cfg.origin)) if len(rocks) else base
    return World(dem=dem, base=base, rocks_xyd=rocks)


# --------------------------------------------------------------------------- import
def read_dem_array(path: Path) -> np.ndarray:
    """Heights (rows, cols) float32 from `.npy` (row = +y) or GeoTIFF (first row north)."""
    if not path.exists():
        raise DemError(str(path), "file does not exist")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            data = np.load(path, allow_pickle=False)
        elif suffix in (".tif", ".tiff"):
            import tifffile

            data = np.flipud(tifffile.imread(path))
        else:
            raise DemError(str(path), f"unknown DEM format '{suffix}' (use .npy, .tif, .tiff)")
    except DemError:
        raise
    except Exception as err:  # noqa: BLE001 - any reader failure is a bad file
        raise DemError(str(path), f"cannot read ({err})") from None
    data = np.squeeze(data)
    if data.ndim != 2 or min(data.shape) < 2:
        raise DemError(str(path), f"expected a 2-D height array, found shape {data.shape}")
    if not np.issubdtype(data.dtype, np.number):
        raise DemError(str(path), f"expected numbers, found dtype {data.dtype}")
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DemError(str(path), f"{int(bad.sum())} non-finite heights, first at row {r}, col {c}")
    return data.astype(np.float32)


def load_world(cfg: TerrainConfig, base_dir: Path) -> World:
    """The mission's terrain: an imported DEM (no known rocks) or a generated one."""
    if cfg.dem is None:
        return generate_world(cfg)
    path = Path(cfg.dem)
    path = path if path.is_absolute() else base_dir / path
    dem = Dem(read_dem_array(path), cfg.resolution, tuple(cfg.origin))
    return World(dem=dem, base=dem, rocks_xyd=np.zeros((0, 3)))


def smoothed(dem: Dem, sigma_m: float) -> Dem:
    """A Gaussian-smoothed copy (sigma in metres), used for terrain following."""
    sigma = max(sigma_m / dem.resolution, 0.5)
    h = cv2.GaussianBlur(dem.height_m, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    return Dem(h, dem.resolution, dem.origin)
