"""Feature-level flight simulation (no images): landmarks on the terrain projected by the
true camera into tracks, with the IMU and LRF of `navcore.sim.inertial`, so the range-VIO
can be tested and benchmarked without rendering."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navcore.config import ImuConfig, LrfConfig
from navcore.estimator.tracker import Tracks
from navcore.geometry import Intrinsics, T_world_camera_from_body, ground_footprint, project
from navcore.sim.inertial import ImuSimulator, LaserRangeFinder
from navcore.sim.raycast import HeightfieldCaster
from navcore.types import ImuBatch


@dataclass(frozen=True)
class SimFrame:
    """One camera frame of `feature_frames`: the sensor data and the true body state."""

    t_ns: int
    imu: ImuBatch
    tracks: Tracks
    lrf_range_m: float
    R_world_body: np.ndarray
    p_world_body: np.ndarray


def feature_frames(world, traj, imu: ImuConfig, lrf: LrfConfig, intr: Intrinsics,
                   frame_rate: float, rng: np.random.Generator, visible: int = 150,
                   pixel_sigma_px: float = 0.5):
    """Feature-level simulation (no images) of a flight `traj` (navcore.sim.motion
    Trajectory) over `world`: landmarks scattered on the terrain so that about `visible`
    are in view at the mean flight height, projected by the true camera with
    `pixel_sigma_px` noise into tracks whose id is the landmark's; IMU (ImuSimulator) and
    LRF (LaserRangeFinder) from navcore.sim.inertial. Yields a `SimFrame` per frame after
    the first; the first frame's time is `traj.frame_times_ns(frame_rate)[0]`."""
    imu_sim = ImuSimulator(imu, rng)
    lrf_sim = LaserRangeFinder(lrf, HeightfieldCaster(world.dem), rng)
    x0, y0, x1, y1 = world.dem.extent
    times = traj.frame_times_ns(frame_rate)
    s_all = (times - traj.t0_ns) * 1e-9
    height = float(np.mean(traj.position(s_all)[:, 2]
                           - world.dem.height_at(*traj.position(s_all)[:, :2].T)))
    area = float(np.prod(ground_footprint(intr, height)))
    xy = rng.uniform([x0, y0], [x1, y1], (int(visible / area * (x1 - x0) * (y1 - y0)), 2))
    landmarks = np.column_stack([xy, world.dem.height_at(xy[:, 0], xy[:, 1])])
    for t_prev, t, s in zip(times[:-1].tolist(), times[1:].tolist(), s_all[1:]):
        R, p = traj.rotation(np.array([s]))[0], traj.position(np.array([s]))[0]
        uvz = project(T_world_camera_from_body(R, p), intr, landmarks)
        seen = np.flatnonzero((uvz[:, 2] > 0) & (uvz[:, 0] >= 0) & (uvz[:, 0] <= intr.width - 1)
                              & (uvz[:, 1] >= 0) & (uvz[:, 1] <= intr.height - 1))
        uv = uvz[seen, :2] + rng.normal(0.0, pixel_sigma_px, (len(seen), 2))
        yield SimFrame(t, imu_sim.measure(traj, t_prev, t),
                       Tracks(t, seen.astype(np.int64), uv.astype(np.float32)),
                       lrf_sim.measure(R, p), R, p)
