"""Pre-flight planning: the mission's prior terrain screened for slope, and its flight plan."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from navcore.config import Mission
from navcore.detect import disk, plane_fit
from navcore.geometry import Intrinsics, ground_footprint
from navcore.products import hillshade
from navcore.sim.flight import plan_waypoints
from navcore.sim.terrain import Dem, load_world

MAX_KERNEL = 31  # cells per side of the slope disk; finer DEMs are block-averaged first


def prior_slope(mission: Mission) -> tuple[np.ndarray, np.ndarray, Dem]:
    """Slope [deg] of the plane over each cell's safe landing area on the mission's DEM,
    (rows, cols) float32 with the DEM used (block-averaged when its cells are so fine that
    the safe landing area spans more than MAX_KERNEL cells) and its heights."""
    dem = load_world(mission.terrain, Path(mission.base_dir)).dem
    radius = mission.detector.safety_radius
    factor = max(int(np.ceil(2 * radius / dem.resolution / MAX_KERNEL)), 1)
    if factor > 1:
        dem = dem.block_mean(factor)
    r_cells = max(radius / dem.resolution, 1.5)
    a, b, _, _ = plane_fit(dem.height_m, np.ones(dem.shape, np.float32), disk(r_cells))
    slope = np.degrees(np.arctan(np.hypot(a, b) / dem.resolution)).astype(np.float32)
    return slope, dem.height_m, dem


def prior_png(slope: np.ndarray, heights: np.ndarray, resolution: float, slope_max: float) -> bytes:
    """North-up PNG: hillshade tinted green (slope <= half the limit), yellow, red (> limit)."""
    shade = hillshade(heights, resolution).astype(np.float32)[..., None] / 255
    colour = np.zeros(slope.shape + (3,), np.float32)
    colour[...] = (60, 190, 60)
    colour[slope > slope_max / 2] = (40, 210, 230)
    colour[~(slope <= slope_max)] = (50, 50, 230)
    img = (0.35 + 0.65 * shade) * colour
    ok, png = cv2.imencode(".png", np.flipud(img.astype(np.uint8)))
    return png.tobytes()


def flight_plan(mission: Mission) -> dict:
    """Waypoints [x, y, h] and the camera's ground footprint at each waypoint's height."""
    wps = plan_waypoints(mission.flight)
    intr = Intrinsics.from_config(mission.camera)
    return {"waypoints": wps.tolist(), "speed": mission.flight.speed,
            "frame_rate": mission.flight.frame_rate,
            "footprint": [list(ground_footprint(intr, float(h))) for h in wps[:, 2]],
            "hfov_deg": mission.camera.hfov_deg}
