"""Flight plans and trajectories: waypoints [x, y, h] (h above the terrain below, terrain
following), straight lines and lawnmower patterns, sampled at the camera frame rate."""

from __future__ import annotations

import numpy as np

from navcore.config import FlightConfig, LawnmowerPattern, LinePattern
from navcore.errors import InvalidInput
from navcore.geometry import nadir_pose
from navcore.sim.terrain import Dem, smoothed
from navcore.types import PoseStamped

FOLLOW_SIGMA_M = 1.0  # terrain following tracks the terrain smoothed at this scale [m]


def line_waypoints(p: LinePattern, rng: np.random.Generator) -> np.ndarray:
    """(2, 3) endpoints of a straight line through `p.center` (random heading if unset)."""
    heading = np.deg2rad(p.heading_deg) if p.heading_deg is not None else rng.uniform(0, 2 * np.pi)
    half = 0.5 * p.length * np.array([np.cos(heading), np.sin(heading)])
    c = np.asarray(p.center, dtype=float)
    return np.array([[*(c - half), p.height], [*(c + half), p.height]])


def _chord(v: float, p: LawnmowerPattern, rot: np.ndarray) -> tuple[float, float] | None:
    """Extent [u0, u1] along the line direction of the line at offset v, or None."""
    if p.circle is not None:
        cx, cy, r = p.circle
        c_uv = rot.T @ np.array([cx, cy])
        dv = v - c_uv[1]
        if abs(dv) >= r:
            return None
        du = np.sqrt(r * r - dv * dv)
        return c_uv[0] - du, c_uv[0] + du
    xmin, ymin, xmax, ymax = p.rect
    corners = rot.T @ np.array([[xmin, xmax, xmax, xmin], [ymin, ymin, ymax, ymax]])
    us = []
    for a, b in zip(corners.T, np.roll(corners, -1, axis=1).T):
        if (a[1] - v) * (b[1] - v) <= 0 and a[1] != b[1]:
            us.append(a[0] + (v - a[1]) / (b[1] - a[1]) * (b[0] - a[0]))
    return (min(us), max(us)) if len(us) >= 2 else None


def lawnmower_waypoints(p: LawnmowerPattern) -> np.ndarray:
    """(N, 3) boustrophedon waypoints covering the rectangle or circle, `p.spacing` apart."""
    h = np.deg2rad(p.heading_deg)
    rot = np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])  # (u, v) -> (x, y)
    if p.circle is not None:
        v_c = (rot.T @ np.array(p.circle[:2]))[1]
        v_lo, v_hi = v_c - p.circle[2], v_c + p.circle[2]
    else:
        xmin, ymin, xmax, ymax = p.rect
        vs = (rot.T @ np.array([[xmin, xmax, xmax, xmin], [ymin, ymin, ymax, ymax]]))[1]
        v_lo, v_hi = vs.min(), vs.max()
    n_lines = max(int(np.ceil((v_hi - v_lo) / p.spacing)), 1)
    offsets = v_lo + (v_hi - v_lo - (n_lines - 1) * p.spacing) / 2 + p.spacing * np.arange(n_lines)
    points = []
    for k, v in enumerate(offsets):
        chord = _chord(v, p, rot)
        if chord is None:
            continue
        u0, u1 = chord if k % 2 == 0 else chord[::-1]
        points += [rot @ np.array([u0, v]), rot @ np.array([u1, v])]
    if not points:
        raise InvalidInput("flight.pattern", p.model_dump(), "the pattern covers no line")
    return np.array([[x, y, p.height] for x, y in points])


def plan_waypoints(cfg: FlightConfig) -> np.ndarray:
    """(N, 3) waypoints [x, y, h] of the mission's flight."""
    if cfg.waypoints is not None:
        return np.asarray(cfg.waypoints, dtype=float)
    rng = np.random.default_rng(cfg.seed)
    if isinstance(cfg.pattern, LinePattern):
        return line_waypoints(cfg.pattern, rng)
    return lawnmower_waypoints(cfg.pattern)


class TerrainFollower:
    """Height of the smoothed terrain below the vehicle, for terrain following."""

    def __init__(self, dem: Dem):
        factor = max(int(0.25 / dem.resolution), 1)
        self.dem = smoothed(dem.block_mean(factor) if factor > 1 else dem, FOLLOW_SIGMA_M)

    def ground(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height [m] below (x, y); the nearest edge value outside the terrain."""
        x0, y0, x1, y1 = self.dem.extent
        return self.dem.height_at(np.clip(x, x0, x1), np.clip(y, y0, y1))


def sample_trajectory(waypoints: np.ndarray, speed: float, frame_rate: float,
                      follower: TerrainFollower, t0_ns: int = 0) -> list[PoseStamped]:
    """Nadir camera poses every 1 / frame_rate s along the polyline at `speed` [m/s];
    camera height = ground below + interpolated h; yaw along the direction of flight."""
    xy = waypoints[:, :2]
    seg = np.diff(xy, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    s_knots = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = float(s_knots[-1])
    n = int(np.floor(total / speed * frame_rate + 1e-9)) + 1
    s = np.minimum(np.arange(n) * speed / frame_rate, total)
    x = np.interp(s, s_knots, xy[:, 0])
    y = np.interp(s, s_knots, xy[:, 1])
    h = np.interp(s, s_knots, waypoints[:, 2])
    z = follower.ground(x, y) + h
    idx = np.clip(np.searchsorted(s_knots, s, side="right") - 1, 0, max(len(seg) - 1, 0))
    yaw = np.arctan2(seg[idx, 1], seg[idx, 0]) if len(seg) else np.zeros(n)
    dt_ns = 1e9 / frame_rate
    return [PoseStamped(int(t0_ns + k * dt_ns), nadir_pose(x[k], y[k], z[k], yaw[k]))
            for k in range(n)]
