"""Camera images of the terrain for the stereo chain (KLT tracking, semi-global matching).

Per pixel: the caster's depth d along the optical axis gives the world point
origin + d · ray; its intensity is albedo(x, y) · (ambient + (1 - ambient) · max(0, n · sun)),
n the DEM normal there (a shading grid precomputed from the DEM gradient, so rocks are
shaded; no cast shadows). Exposure is fixed: intensity 1 is white (255). Optional Gaussian
blur (optics), then shot noise (Gaussian approximation of Poisson: a pixel at intensity I
collects I · full_well_e electrons), then rounding to uint8. Pixels without terrain are black.
"""

from __future__ import annotations

import logging
import time

import cv2
import numpy as np

from navcore.config import CameraConfig, RenderConfig
from navcore.errors import InvalidInput
from navcore.geometry import Intrinsics, pixel_rays
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.terrain import Dem, World
from navcore.sim.texture import Albedo

log = logging.getLogger(__name__)


def sun_vector(cfg: RenderConfig) -> np.ndarray:
    """(3,) unit world vector towards the sun (azimuth 0 = +x, 90 = +y)."""
    az, el = np.deg2rad(cfg.sun_azimuth_deg), np.deg2rad(cfg.sun_elevation_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def shading_grid(dem: Dem, cfg: RenderConfig) -> np.ndarray:
    """(rows, cols) float32 Lambert shading ambient + (1 - ambient) · max(0, n · sun) of
    the DEM's cells, n the unit normal from the height gradient."""
    gy, gx = np.gradient(dem.height_m.astype(np.float64), dem.resolution)
    s = sun_vector(cfg)
    cos_sun = (s[2] - gx * s[0] - gy * s[1]) / np.sqrt(1.0 + gx * gx + gy * gy)
    return (cfg.ambient + (1.0 - cfg.ambient) * np.maximum(cos_sun, 0.0)).astype(np.float32)


class CameraRenderer:
    """Renders `world` through the pinhole `intr`; depth comes from `caster` (built on the
    same DEM), shot noise from `rng`."""

    def __init__(self, world: World, caster: HeightfieldCaster, intr: Intrinsics,
                 cfg: RenderConfig, rng: np.random.Generator):
        c, w = caster.dem, world.dem
        if (c.shape, c.resolution, tuple(c.origin)) != (w.shape, w.resolution, tuple(w.origin)):
            raise InvalidInput("caster", c.shape, f"must cast the world's DEM {w.shape}")
        self.caster = caster
        self.intr = intr
        self.cfg = cfg
        self.rng = rng
        self.albedo = Albedo(cfg)
        self.dem = world.dem
        self.shade = shading_grid(world.dem, cfg)
        self.rays_camera = pixel_rays(intr).astype(np.float32)      # (H, W, 3), z = 1
        self.rays_uv = np.ascontiguousarray(self.rays_camera[..., :2])

    def render(self, T_world_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image (H, W) uint8 and true depth (H, W) float32 [m] along the optical axis (NaN:
        no terrain) of a camera at T_world_camera (4, 4)."""
        T = np.asarray(T_world_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidInput("T_world_camera", T.shape, "expected a finite (4, 4) pose")
        R = T[:3, :3].astype(np.float32)
        depth = self.caster.cast(T[:3, 3], self.rays_camera @ R.T)
        return self.expose(self.intensity(depth, T)), depth

    def intensity(self, depth: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
        """(H, W) float32 noise-free intensity (1 = white, 0 where depth is NaN) of the
        points at `depth` (H, W) [m] seen from T_world_camera (4, 4)."""
        valid = ~np.isnan(depth)
        d = depth.copy()
        cv2.patchNaNs(d, 1.0)
        rot = T_world_camera[:2, :3]          # world x, y of a ray (u, v, 1): rot @ (u, v, 1)
        xy = cv2.transform(self.rays_uv, rot)
        xy_c = xy.view(np.complex64)[..., 0]    # x + iy: one multiply scales both
        np.multiply(xy_c, d, out=xy_c)          # offsets from the camera [m]
        origin = T_world_camera[:2, 3]
        albedo = self.albedo.sample_image(xy, origin, d * np.float32(1.0 / self.intr.f),
                                          valid.view(np.uint8))
        res = self.dem.resolution
        to_cells = np.array([[1 / res, 0, (origin[0] - self.dem.origin[0]) / res],
                             [0, 1 / res, (origin[1] - self.dem.origin[1]) / res]])
        shade = cv2.remap(self.shade, cv2.transform(xy, to_cells), None, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)
        albedo *= shade
        albedo *= valid
        return albedo

    def expose(self, intensity: np.ndarray) -> np.ndarray:
        """(H, W) uint8 image of `intensity` (H, W) float32: blur, shot noise, rounding."""
        if self.cfg.blur_sigma_px > 0:
            intensity = cv2.GaussianBlur(intensity, (0, 0), self.cfg.blur_sigma_px,
                                         borderType=cv2.BORDER_REPLICATE)
        if self.cfg.shot_noise:
            sigma = np.sqrt(np.maximum(intensity, 0) * np.float32(1.0 / self.cfg.full_well_e))
            intensity = intensity + sigma * self.rng.standard_normal(intensity.shape, np.float32)
        return cv2.multiply(intensity, 255.0, dtype=cv2.CV_8U)


def bench_render(frames: int = 10) -> dict[str, float]:
    """CPU ms per VGA frame (cast, texture + shading, total) on the rockfield mission's
    terrain at 5.5 m and a generated 240 x 60 m terrain (5 cm cells, undulation, rocks) at
    15 m. Run with OMP_NUM_THREADS=1 and cv2.setNumThreads(1) for one-core figures."""
    from pathlib import Path

    from navcore.config import (
        RockFieldConfig,
        TerrainConfig,
        UndulationConfig,
        load_mission,
    )
    from navcore.geometry import nadir_pose
    from navcore.sim.terrain import generate_world

    mission_path = Path(__file__).resolve().parents[2] / "missions" / "rockfield.yaml"
    big = TerrainConfig(size=(240.0, 60.0), resolution=0.05, seed=3,
                        undulation=UndulationConfig(amplitude=1.0, wavelength=40.0),
                        rocks=RockFieldConfig(density=0.05, diameter=0.5))
    cases = {"rockfield_5.5m": (load_mission(mission_path).terrain, 5.5, (4.0, 12.0, 26.0)),
             "big_15m": (big, 15.0, (40.0, 30.0, 200.0))}
    intr = Intrinsics.from_config(CameraConfig())
    out = {}
    for name, (tcfg, height, (x0, y, x1)) in cases.items():
        world = generate_world(tcfg)
        r = CameraRenderer(world, HeightfieldCaster(world.dem), intr, RenderConfig(),
                           np.random.default_rng(0))
        poses = [nadir_pose(x, y, float(world.dem.height_at(x, y)) + height, 0.3 * i)
                 for i, x in enumerate(np.linspace(x0, x1, frames))]
        r.render(poses[0])
        cast = shade = 0.0
        for T in poses:   # the render path, timed in its two halves
            t0 = time.process_time()
            depth = r.caster.cast(T[:3, 3], r.rays_camera @ T[:3, :3].astype(np.float32).T)
            t1 = time.process_time()
            r.expose(r.intensity(depth, T))
            cast, shade = cast + t1 - t0, shade + time.process_time() - t1
        cast, shade = cast / frames * 1e3, shade / frames * 1e3
        out |= {f"{name}_cast_ms": cast, f"{name}_texture_shading_ms": shade,
                f"{name}_total_ms": cast + shade}
        log.info("%s: cast %.1f ms, texture+shading %.1f ms, total %.1f ms per frame",
                 name, cast, shade, cast + shade)
    return out
