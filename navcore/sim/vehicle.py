"""Kinematic vehicle for the closed loop: mobility commands, speed/acceleration limits, a
fixed integration step and a battery from which the remaining range is known at any time.

Position is the camera centre, world x east, y north, z up [m]; heights in commands are
above the terrain below (terrain following, as `navcore.sim.flight`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from navcore.config import VehicleConfig
from navcore.errors import InvalidInput
from navcore.geometry import nadir_pose
from navcore.sim.flight import TerrainFollower
from navcore.sim.terrain import Dem
from navcore.types import PoseStamped

ARRIVE_TOL_M = 0.25        # horizontal distance at which a fly_to counts as reached [m]
TOUCHDOWN_AGL_M = 0.05     # height above the true terrain that counts as touchdown [m]


@dataclass(frozen=True)
class Command:
    """A mobility command: `fly_to` (x, y [m], h above terrain [m]), `hover`, or `land`
    at (x, y) (translate at the current height, then descend)."""

    kind: str
    x: float = 0.0
    y: float = 0.0
    h: float = 0.0

    def to_dict(self) -> dict:
        return {"kind": self.kind, "x": round(self.x, 3), "y": round(self.y, 3),
                "h": round(self.h, 3)}


class Vehicle:
    """Point-mass vehicle integrated every `dt_s` [s]; starts landed at (x, y)."""

    def __init__(self, cfg: VehicleConfig, dem: Dem, x: float, y: float, dt_s: float = 0.05):
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InvalidInput("dt_s", dt_s, "must be a positive number of seconds")
        self.cfg = cfg
        self.dem = dem
        self.follower = TerrainFollower(dem)
        self.dt_s = dt_s
        z = float(dem.height_at(x, y))
        if not math.isfinite(z):
            raise InvalidInput("start", (x, y), "take-off point lies off the terrain")
        self.pos = np.array([x, y, z], float)
        self.vel = np.zeros(3)
        self.yaw_rad = 0.0
        self.energy_wh = cfg.battery_wh
        self.used_wh = 0.0
        self.t_ns = 0
        self.landed = True
        self.command = Command("hover")

    def hover_at(self, h: float) -> None:
        """Start airborne instead, hovering `h` [m] above the terrain below."""
        if not (math.isfinite(h) and h > 0):
            raise InvalidInput("h", h, "must be a positive height above terrain [m]")
        self.pos[2] = self.ground_z() + h
        self.landed = False

    # ----------------------------------------------------------------- state
    def ground_z(self) -> float:
        """True terrain height below the vehicle [m]."""
        return float(np.nan_to_num(self.dem.height_at(self.pos[0], self.pos[1]), nan=0.0))

    def height_agl(self) -> float:
        """Height above the true terrain below [m]."""
        return float(self.pos[2] - self.ground_z())

    def pose(self) -> PoseStamped:
        """Nadir camera pose, yaw along the direction of motion."""
        return PoseStamped(self.t_ns, nadir_pose(*self.pos, self.yaw_rad))

    def remaining_range_m(self, reserve: bool = True) -> float:
        """Horizontal distance [m] the battery still allows at `max_speed`, after keeping
        energy for the final descent and (with `reserve`) the reserve fraction."""
        usable = self.energy_wh - (self.cfg.reserve_fraction * self.cfg.battery_wh if reserve else 0)
        descent_wh = self.cfg.hover_w * max(self.height_agl(), 0) / self.cfg.descent_rate / 3600
        t_s = (usable - descent_wh) * 3600 / self.cfg.cruise_w
        return max(t_s, 0.0) * self.cfg.max_speed

    def at(self, x: float, y: float, tol_m: float = ARRIVE_TOL_M) -> bool:
        """Whether the vehicle is within `tol_m` of (x, y) and nearly stopped."""
        return (math.hypot(self.pos[0] - x, self.pos[1] - y) <= tol_m
                and float(np.linalg.norm(self.vel[:2])) < 0.3)

    @property
    def empty(self) -> bool:
        return self.energy_wh <= 0

    # ----------------------------------------------------------------- commands
    def apply(self, cmd: Command) -> None:
        """Take a new mobility command (ignored once landed after a `land`)."""
        if cmd.kind not in ("fly_to", "hover", "land"):
            raise InvalidInput("command.kind", cmd.kind, "must be fly_to, hover or land")
        if cmd.kind == "fly_to" and not cmd.h > 0:
            raise InvalidInput("command.h", cmd.h, "fly_to needs a height above terrain > 0 [m]")
        self.command = cmd
        if cmd.kind != "land":
            self.landed = False

    def drain(self, fraction: float) -> None:
        """Lose `fraction` of the battery capacity at once (a fault)."""
        self.energy_wh = max(self.energy_wh - fraction * self.cfg.battery_wh, 0.0)

    def step(self) -> None:
        """Integrate one step of `dt_s` under the current command."""
        if self.landed or self.empty:
            self.vel[:] = 0
            return
        cmd, dt = self.command, self.dt_s
        if cmd.kind == "hover":
            target_xy, target_z = self.pos[:2].copy(), self.pos[2]
        else:
            target_xy = np.array([cmd.x, cmd.y])
            ground = float(self.follower.ground(target_xy[0], target_xy[1]))
            target_z = ground + cmd.h if cmd.kind == "fly_to" else self.pos[2]
        self._horizontal(target_xy, dt)
        descending = cmd.kind == "land" and math.hypot(*(self.pos[:2] - target_xy)) < ARRIVE_TOL_M
        self._vertical(target_z, descending, dt)
        self._spend(dt)
        self.t_ns += round(dt * 1e9)

    def _horizontal(self, target_xy: np.ndarray, dt: float) -> None:
        """Accelerate towards the velocity that stops at the target (|a| <= max_accel)."""
        d = target_xy - self.pos[:2]
        dist = float(np.hypot(*d))
        speed = min(self.cfg.max_speed, math.sqrt(2 * self.cfg.max_accel * dist), dist / dt)
        v_want = d / dist * speed if dist > 1e-9 else np.zeros(2)
        dv = v_want - self.vel[:2]
        n = float(np.hypot(*dv))
        if n > self.cfg.max_accel * dt:
            dv *= self.cfg.max_accel * dt / n
        self.vel[:2] += dv
        self.pos[:2] += self.vel[:2] * dt
        if np.hypot(*self.vel[:2]) > 0.05:
            self.yaw_rad = float(math.atan2(self.vel[1], self.vel[0]))

    def _vertical(self, target_z: float, descending: bool, dt: float) -> None:
        """Climb/descend towards `target_z` within the rate limits; touch down when landing."""
        if descending:
            self.vel[2] = -self.cfg.descent_rate
        else:
            self.vel[2] = float(np.clip((target_z - self.pos[2]) / 0.5,
                                        -self.cfg.descent_rate, self.cfg.climb_rate))
        self.pos[2] += self.vel[2] * dt
        ground = self.ground_z()
        if self.pos[2] <= ground + TOUCHDOWN_AGL_M and (descending or self.vel[2] < 0):
            self.pos[2] = ground
            self.vel[:] = 0
            self.landed = descending

    def _spend(self, dt: float) -> None:
        """Battery drain: hover power, rising linearly to cruise power at max_speed."""
        frac = min(float(np.hypot(*self.vel[:2])) / self.cfg.max_speed, 1.0)
        wh = (self.cfg.hover_w + (self.cfg.cruise_w - self.cfg.hover_w) * frac) * dt / 3600
        wh = min(wh, self.energy_wh)
        self.energy_wh -= wh
        self.used_wh += wh
