"""A simulated flight as a stream of sensor frames (the `depth: stereo` source): rendered
camera images, IMU and laser range finder along a smooth 6-DoF trajectory, with the
mission's sensor faults applied."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from navcore.config import FaultConfig, Mission
from navcore.geometry import Intrinsics
from navcore.sim.flight import TerrainFollower
from navcore.sim.inertial import ImuSimulator, LaserRangeFinder
from navcore.sim.motion import Trajectory
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.render import CameraRenderer
from navcore.sim.terrain import World
from navcore.types import ImuBatch, PoseStamped, SensorFrame

SENSOR_FAULTS = ("image_drop", "imu_gap", "lrf_dropout")


class SensorRig:
    """Camera, IMU and LRF on a moving body (`motion`: a `Trajectory` or a
    `FollowingBody`), with the mission's sensor faults. Seeds: render, IMU, LRF and faults
    draw from independent streams of `mission.seed`."""

    def __init__(self, mission: Mission, world: World, motion):
        self.motion = motion
        self.intrinsics = Intrinsics.from_config(mission.camera)
        caster = HeightfieldCaster(world.dem)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(mission.seed).spawn(4)]
        self.renderer = CameraRenderer(world, caster, self.intrinsics, mission.render, rngs[0])
        self.imu = ImuSimulator(mission.imu, rngs[1])
        self.lrf = LaserRangeFinder(mission.lrf, caster, rngs[2])
        self._fault_rng = rngs[3]
        self.faults = [f for f in mission.faults if f.kind in SENSOR_FAULTS]

    def frame(self, t_prev_ns: int, t_ns: int, image: bool = True) -> SensorFrame:
        """The sensor frame at `t_ns` with the IMU samples in (t_prev_ns, t_ns]; `image`
        False: no image (the camera is too close to the ground)."""
        intr = self.intrinsics
        t_s = (t_ns - self.motion.t0_ns) / 1e9
        imu = self._imu_without_gaps(self.imu.measure(self.motion, t_prev_ns, t_ns))
        T_wc = self.motion.T_world_camera(t_s)
        picture, depth = self.renderer.render(T_wc) if image else (None, None)
        if self._lost("image_drop", t_s):
            picture = None
        R = self.motion.rotation(np.array([t_s]))[0]
        rng_m = self.lrf.measure(R, T_wc[:3, 3])
        if self._lost("lrf_dropout", t_s):
            rng_m = float("nan")
        return SensorFrame(t_ns, picture, imu, rng_m,
                           (intr.width, intr.height, intr.f, intr.cx, intr.cy),
                           truth=PoseStamped(t_ns, T_wc), truth_depth_m=depth)

    def _active(self, kind: str, t_s: float) -> list[FaultConfig]:
        return [f for f in self.faults if f.kind == kind and f.active(t_s)]

    def _lost(self, kind: str, t_s: float) -> bool:
        """Whether a reading is lost to an active fault of `kind` (by its fraction)."""
        return any(self._fault_rng.random() < f.fraction for f in self._active(kind, t_s))

    def _imu_without_gaps(self, batch: ImuBatch) -> ImuBatch:
        """`batch` less the samples inside an `imu_gap` fault."""
        gaps = [f for f in self.faults if f.kind == "imu_gap"]
        if not gaps or not len(batch):
            return batch
        t_s = (batch.t_ns - self.motion.t0_ns) / 1e9
        keep = ~np.any([(f.t_s <= t_s) & (t_s < f.t_s + f.duration_s) for f in gaps], axis=0)
        return ImuBatch(batch.t_ns[keep], batch.accel_mps2[keep], batch.gyro_radps[keep])


class VisualFlight:
    """The mission's smooth trajectory and the sensor rig that flies it."""

    def __init__(self, mission: Mission, world: World):
        self.mission = mission
        self.world = world
        self.trajectory = Trajectory.from_flight(
            mission.flight, TerrainFollower(world.dem), max_accel_mps2=mission.vehicle.max_accel,
            gravity_mps2=mission.imu.gravity)
        self.rig = SensorRig(mission, world, self.trajectory)
        self.intrinsics = self.rig.intrinsics
        self.times_ns = self.trajectory.frame_times_ns(mission.flight.frame_rate)

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(4, 4) T_world_body and (3,) velocity [m/s] at take-off (known to the vehicle)."""
        t = np.array([0.0])
        T = np.eye(4)
        T[:3, :3] = self.trajectory.rotation(t)[0]
        T[:3, 3] = self.trajectory.position(t)[0]
        return T, self.trajectory.velocity(t)[0]

    def __len__(self) -> int:
        return len(self.times_ns)

    def frames(self) -> Iterator[SensorFrame]:
        """One sensor frame per camera time, in time order."""
        t_prev = int(self.times_ns[0]) - 1
        for t_ns in (int(t) for t in self.times_ns):
            yield self.rig.frame(t_prev, t_ns)
            t_prev = t_ns
