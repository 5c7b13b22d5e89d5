"""A simulated flight as a stream of depth frames: cast from the terrain with the paper's
disparity noise (`depth: simulated`) or produced by the stereo chain from rendered images,
IMU and LRF (`depth: stereo`, see navcore.vision)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from navcore.config import Mission
from navcore.geometry import Intrinsics
from navcore.sim.flight import TerrainFollower, plan_waypoints, sample_trajectory
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.sensors import SimulatedRangeSensor
from navcore.sim.terrain import World, load_world
from navcore.depth import range_image
from navcore.types import DepthFrame, PoseStamped, RangeImage


class SimulatedFlight:
    """The mission's world, trajectory and simulated range sensor."""

    def __init__(self, mission: Mission, world: World | None = None):
        self.mission = mission
        self.world = world or load_world(mission.terrain, Path(mission.base_dir))
        self.intrinsics = Intrinsics.from_config(mission.camera)
        self.caster = HeightfieldCaster(self.world.dem)
        rng = np.random.default_rng(mission.seed)
        self.sensor = SimulatedRangeSensor(self.caster, self.intrinsics, mission.stereo_noise, rng)
        self.waypoints = plan_waypoints(mission.flight)
        self.chain = None  # the stereo chain of the last `depth_frames` pass (stereo mode)
        if mission.depth == "stereo":
            from navcore.sim.visual import VisualFlight

            self.visual = VisualFlight(mission, self.world)
            self.poses = [self.visual.trajectory.pose(int(t)) for t in self.visual.times_ns]
        else:
            self.poses: list[PoseStamped] = sample_trajectory(
                self.waypoints, mission.flight.speed, mission.flight.frame_rate,
                TerrainFollower(self.world.dem))

    def depth_frames(self) -> Iterator[DepthFrame]:
        """One depth frame (uint16 mm, as logs carry it) per pose, in time order."""
        if self.mission.depth == "stereo":
            yield from self._stereo_frames()
            return
        for pose in self.poses:
            yield self.sensor.measure_frame(pose)

    def _stereo_frames(self) -> Iterator[DepthFrame]:
        from navcore.vision import StereoDepthChain

        T0, v0 = self.visual.initial_state()
        self.chain = StereoDepthChain(self.mission, self.intrinsics,
                                      int(self.visual.times_ns[0]), T0, v0)
        for frame in self.visual.frames():
            yield self.chain.process(frame)

    def frames(self) -> Iterator[RangeImage]:
        """One range image per pose, in time order, from the quantised depth frames, so a
        replayed log gives the same range images."""
        for frame in self.depth_frames():
            yield range_image(frame, self.mission.stereo_noise)
