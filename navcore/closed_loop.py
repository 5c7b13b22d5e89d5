"""Landing in closed loop: simulated vehicle + range sensor + pipeline + landing behaviour.

Every `1 / flight.frame_rate` s the sensor images the terrain from the vehicle's current
pose, the pipeline fuses it, faults due by then fire, and the behaviour ticks and commands
the vehicle; the vehicle integrates at `dt_s` in between. Ends at touchdown, timeout or an
empty battery.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from navcore.autonomy import Event, LandingBehaviour
from navcore.config import FaultConfig, Mission
from navcore.depth import range_image
from navcore.detect import LandingMap
from navcore.errors import InvalidInput
from navcore.eval import truth_unsafe
from navcore.geometry import Intrinsics
from navcore.pipeline import Pipeline
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.sensors import SimulatedRangeSensor
from navcore.sim.terrain import World, load_world
from navcore.sim.vehicle import Vehicle
from navcore.types import DepthFrame

MIN_IMAGING_AGL_M = 1.0   # no frames below this height (take-off, final descent) [m]


@dataclass
class ClosedLoopResult:
    """Outcome of a closed-loop flight. `touchdown_safe`: ground truth of the touchdown
    cell (None when it cannot be judged); `end`: touchdown | timeout | battery_empty."""

    end: str
    case: str | None
    touchdown_xy: tuple[float, float] | None
    touchdown_safe: bool | None
    time_s: float
    energy_used_wh: float
    remaining_wh: float
    events: list[Event] = field(default_factory=list)
    frames: int = 0

    def to_dict(self) -> dict:
        return {"end": self.end, "case": self.case, "touchdown_xy": self.touchdown_xy,
                "touchdown_safe": self.touchdown_safe, "time_s": round(self.time_s, 2),
                "energy_used_wh": round(self.energy_used_wh, 3),
                "remaining_wh": round(self.remaining_wh, 3), "frames": self.frames,
                "events": [e.to_dict() for e in self.events]}


def check_target(mission: Mission, world: World) -> None:
    """Raise `InvalidInput` naming `landing` when the target circle leaves the terrain."""
    c = mission.landing
    if c is None:
        raise InvalidInput("landing", None, "closed-loop landing needs a 'landing' block")
    x0, y0, x1, y1 = world.dem.extent
    if not (x0 <= c.x - c.radius and c.x + c.radius <= x1
            and y0 <= c.y - c.radius and c.y + c.radius <= y1):
        raise InvalidInput("landing", {"x": c.x, "y": c.y, "radius": c.radius},
                           f"target circle must lie inside the terrain [{x0:g}, {y0:g}, {x1:g},"
                           f" {y1:g}] m")


def touchdown_truth(world: World, lmap: LandingMap | None, mission: Mission,
                    x: float, y: float) -> bool | None:
    """Whether the touchdown point is truly safe (`navcore.eval.truth_unsafe` on the
    landing map's grid); None when the point lies outside the map window."""
    if lmap is None:
        return None
    r, c = lmap.cell_of(x, y)
    n = lmap.label.shape[0]
    if not (0 <= r < n and 0 <= c < n):
        return None
    return not bool(truth_unsafe(world, lmap, mission.detector)[r, c])


class ClosedLoop:
    """The closed loop one frame at a time: `frames()` yields each depth frame; the caller
    fuses it into `pipeline` (under `lock` when given) and the loop then lets the behaviour
    tick (under the same lock) and integrates the vehicle until the next frame."""

    def __init__(self, mission: Mission, world: World | None = None, dt_s: float = 0.05,
                 pipeline: Pipeline | None = None, lock=None):
        self.mission = mission
        self.world = world or load_world(mission.terrain, Path(mission.base_dir))
        check_target(mission, self.world)
        home = mission.flight.waypoints[0][:2] if mission.flight.waypoints else None
        if home is None:
            raise InvalidInput("flight.waypoints", None, "closed loop takes off from waypoint 0")
        self.intr = Intrinsics.from_config(mission.camera)
        self.sensor = SimulatedRangeSensor(HeightfieldCaster(self.world.dem), self.intr,
                                           mission.stereo_noise, np.random.default_rng(mission.seed))
        self.vehicle = Vehicle(mission.vehicle, self.world.dem, float(home[0]), float(home[1]), dt_s)
        self.stereo: StereoSensing | None = None
        if mission.depth == "stereo":  # starts in a hover at waypoint 0 to level the VIO
            self.vehicle.hover_at(mission.flight.waypoints[0][2])
            self.stereo = StereoSensing(mission, self.world, self.vehicle)
        self.pipe = pipeline or Pipeline(mission)
        self.lock = lock or contextlib.nullcontext()
        self.behaviour = LandingBehaviour(mission, self.intr, (float(home[0]), float(home[1])))
        self.dt_s = dt_s
        self.end = "timeout"
        self.frames_taken = 0

    def frames(self, max_time_s: float = 600.0) -> Iterator[DepthFrame]:
        """Depth frames at the camera rate until touchdown, timeout or an empty battery."""
        if not (math.isfinite(max_time_s) and max_time_s > 0):
            raise InvalidInput("max_time_s", max_time_s, "must be a positive number of seconds")
        veh, mission = self.vehicle, self.mission
        faults = sorted(mission.faults, key=lambda f: f.t_s)
        steps_per_frame = max(round(1 / (mission.flight.frame_rate * self.dt_s)), 1)
        step = 0
        while veh.t_ns < max_time_s * 1e9:
            if step % steps_per_frame == 0:
                t_ns = veh.t_ns
                while faults and faults[0].t_s * 1e9 <= t_ns:
                    _fire(faults.pop(0), veh, self.behaviour, t_ns)
                if self.stereo is not None:
                    yield self.stereo.frame(t_ns, veh.height_agl())
                    self.frames_taken += 1
                elif veh.height_agl() >= MIN_IMAGING_AGL_M:
                    yield self.sensor.measure_frame(veh.pose())
                    self.frames_taken += 1
                with self.lock:
                    self.pipe.t_ns = t_ns
                    cmd = None if self._levelling(t_ns) else self.behaviour.tick(t_ns, self.pipe, veh)
                if cmd is not None:
                    veh.apply(cmd)
                if self.behaviour.state == "landed":
                    self.end = "touchdown"
                    return
            if veh.empty:
                self.end = "battery_empty"
                return
            veh.step()
            if self.stereo is not None:
                self.stereo.follow(veh)
            step += 1

    def _levelling(self, t_ns: int) -> bool:
        """Stereo mode: the behaviour waits in the first hover while the VIO levels itself."""
        return self.stereo is not None and t_ns < self.mission.flight.hover_s * 1e9

    def result(self) -> ClosedLoopResult:
        veh, behaviour = self.vehicle, self.behaviour
        xy = (float(veh.pos[0]), float(veh.pos[1])) if self.end == "touchdown" else None
        safe = None
        if xy is not None:
            with self.lock:
                lmap = self.pipe.detect()
            safe = touchdown_truth(self.world, lmap, self.mission, *xy)
        return ClosedLoopResult(self.end, behaviour.case, xy, safe, veh.t_ns / 1e9, veh.used_wh,
                                veh.energy_wh, behaviour.events, self.frames_taken)


class StereoSensing:
    """Stereo mode in the closed loop: a rotorcraft body follows the kinematic vehicle, its
    camera, IMU and LRF feed the stereo chain, which gives the depth frames."""

    def __init__(self, mission: Mission, world: World, vehicle: Vehicle):
        from navcore.sim.follow import FollowingBody
        from navcore.sim.visual import SensorRig
        from navcore.vision import StereoDepthChain

        self.body = FollowingBody(vehicle.pos, vehicle.yaw_rad, mission.imu.rate_hz,
                                  mission.imu.gravity, vehicle.t_ns)
        self.rig = SensorRig(mission, world, self.body)
        T0 = np.eye(4)
        T0[:3, :3], T0[:3, 3] = self.body.rotation(np.zeros(1))[0], vehicle.pos
        self.chain = StereoDepthChain(mission, self.rig.intrinsics, vehicle.t_ns, T0, np.zeros(3))
        self._t_prev_ns = vehicle.t_ns - 1

    def follow(self, vehicle: Vehicle) -> None:
        """Extend the body's motion to the vehicle's new state."""
        self.body.advance(vehicle.pos, vehicle.yaw_rad, vehicle.t_ns)

    def frame(self, t_ns: int, height_agl_m: float) -> DepthFrame:
        """The chain's depth frame at `t_ns` (no image below MIN_IMAGING_AGL_M)."""
        sensors = self.rig.frame(self._t_prev_ns, t_ns, image=height_agl_m >= MIN_IMAGING_AGL_M)
        self._t_prev_ns = t_ns
        return self.chain.process(sensors)


def fly_closed_loop(mission: Mission, world: World | None = None, max_time_s: float = 600.0,
                    dt_s: float = 0.05) -> ClosedLoopResult:
    """Fly `mission` (which needs a `landing` block) until touchdown, timeout or an empty
    battery; take-off from the first flight waypoint."""
    loop = ClosedLoop(mission, world, dt_s)
    for frame in loop.frames(max_time_s):
        loop.pipe.feed(range_image(frame, mission.stereo_noise))
    return loop.result()


def _fire(fault: FaultConfig, vehicle: Vehicle, behaviour: LandingBehaviour, t_ns: int) -> None:
    """Apply one due fault to the vehicle or the behaviour at `t_ns`."""
    behaviour.t_ns = t_ns
    if fault.kind == "battery_drop":
        vehicle.drain(fault.fraction)
        behaviour.note("fault", f"battery drop of {fault.fraction:.0%} at {fault.t_s:.1f} s",
                       fault=fault.kind, fraction=fault.fraction,
                       remaining_wh=round(vehicle.energy_wh, 3))
    else:
        behaviour.note("fault", f"operator emergency at {fault.t_s:.1f} s", fault=fault.kind)
        behaviour.emergency("operator emergency command")
