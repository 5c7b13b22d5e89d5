"""Plain records passed between stages. Frames: world x east, y north, z up [m]; t in ns."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass(frozen=True)
class PoseStamped:
    """Camera pose: `T_world_camera` (4, 4) float64 maps camera coordinates into world."""

    t_ns: int
    T_world_camera: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """(3,) camera centre in world [m]."""
        return self.T_world_camera[:3, 3]


@dataclass(frozen=True)
class RangeImage:
    """Dense 3-D measurements of one frame, in the same form for simulated and stereo depth.

    points_world : (H, W, 3) float32, NaN where no valid depth [m]
    height_var_m2 : (H, W) float32, variance of the point's height [m²]
    footprint_m : (H, W) float32, ground size of the pixel [m]
    """

    t_ns: int
    pose: PoseStamped
    points_world: np.ndarray
    height_var_m2: np.ndarray
    footprint_m: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool, pixels that carry a measurement."""
        return np.isfinite(self.points_world[..., 2])


@dataclass(frozen=True)
class DepthFrame:
    """One depth image as a stereo camera delivers it: the unit that logs and vehicle links
    carry and replay feeds back. `navcore.depth.range_image` turns it into a RangeImage.

    depth_mm : (H, W) uint16 depth along the optical axis [mm], 0 where no depth
    intrinsics : (width, height, f, cx, cy) [px]
    truth : the true camera pose when simulated
    baseline_m : the stereo baseline the depth came from [m]; None: the mission's
        `stereo_noise.baseline` (simulated depth)
    """

    t_ns: int
    pose: PoseStamped
    depth_mm: np.ndarray
    intrinsics: tuple[int, int, float, float, float]
    truth: PoseStamped | None = None
    baseline_m: float | None = None


@dataclass
class LandingSite:
    """A candidate landing site at the centre of a safe patch (or an emergency pick).

    clearance_m: distance from the site to the border of its safe patch [m].
    score: in [0, 1], higher is better (see `navcore.detect.site_score`).
    failed: criteria the site fails (empty for a valid site).
    """

    x: float
    y: float
    z: float
    clearance_m: float
    slope_deg: float
    roughness_m: float
    confidence: float
    score: float
    t_last_seen_ns: int = 0
    remembered: bool = False
    failed: list[str] = field(default_factory=list)
    id: int = -1

    def to_dict(self) -> dict:
        """JSON-ready: floats rounded to 0.1 mm, non-finite floats as None."""
        return {k: ((round(v, 4) if math.isfinite(v) else None) if isinstance(v, float) else v)
                for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "LandingSite":
        vals = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
        return cls(**{k: (float("nan") if v is None else v) for k, v in vals.items()})


@dataclass(frozen=True)
class ImuBatch:
    """IMU samples in the body frame (x forward, y left, z up), in time order.

    t_ns : (N,) int64 sample times [ns]
    accel_mps2 : (N, 3) float64 specific force (acceleration minus gravity) [m/s²]
    gyro_radps : (N, 3) float64 angular rate [rad/s]
    """

    t_ns: np.ndarray
    accel_mps2: np.ndarray
    gyro_radps: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class SensorFrame:
    """What the vehicle delivers at one camera time (stereo mode): the image, the IMU
    samples since the previous frame, the LRF reading; the truth when simulated.

    image : (H, W) uint8 grayscale, None when the image was dropped
    imu : samples in (previous frame time, t_ns]; may be empty (IMU gap)
    lrf_range_m : range along the LRF axis [m], NaN on dropout
    intrinsics : (width, height, f, cx, cy) [px]
    truth : true camera pose; truth_depth_m : (H, W) float32 true depth [m] (NaN: none)
    """

    t_ns: int
    image: np.ndarray | None
    imu: ImuBatch
    lrf_range_m: float
    intrinsics: tuple[int, int, float, float, float]
    truth: PoseStamped | None = None
    truth_depth_m: np.ndarray | None = None
