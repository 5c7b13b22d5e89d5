"""Simulated range sensor: the paper's Monte-Carlo mode (`depth: simulated`).

Each frame casts every pixel's ray against the terrain and perturbs the true point along
its ray by the depth noise of a stereo pair with a 0.25 px disparity error:
sigma_z = z² · sigma_d / (f · B)   (z depth [m], f focal length [px], B baseline [m]).
"""

from __future__ import annotations

import numpy as np

from navcore.config import StereoNoiseConfig
from navcore.depth import depth_sigma, range_image_from_depth, to_depth_frame
from navcore.geometry import Intrinsics, pixel_rays
from navcore.sim.raycast import HeightfieldCaster
from navcore.types import DepthFrame, PoseStamped, RangeImage


class SimulatedRangeSensor:
    """Range images from ray casting `caster`'s terrain through a pinhole camera."""

    def __init__(self, caster: HeightfieldCaster, intr: Intrinsics, noise: StereoNoiseConfig,
                 rng: np.random.Generator):
        self.caster = caster
        self.intr = intr
        self.noise = noise
        self.rng = rng
        self.rays_camera = pixel_rays(intr).astype(np.float32)  # (H, W, 3), z = 1

    def true_depth(self, pose: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
        """Depth (H, W) float32 [m] along the optical axis (NaN: no terrain) and the world
        ray directions (H, W, 3) scaled so that a point is origin + depth · direction."""
        R = pose.T_world_camera[:3, :3].astype(np.float32)
        dirs = self.rays_camera @ R.T
        return self.caster.cast(pose.position, dirs), dirs

    def noisy_depth(self, pose: PoseStamped) -> np.ndarray:
        """(H, W) float32 depth [m] perturbed by the disparity noise model; NaN: none."""
        depth, _ = self.true_depth(pose)
        sigma = depth_sigma(depth, self.intr.f, self.noise)
        return depth + sigma * self.rng.standard_normal(depth.shape, dtype=np.float32)

    def measure(self, pose: PoseStamped) -> RangeImage:
        """A noisy range image with per-pixel height variance and pixel footprint."""
        return range_image_from_depth(self.noisy_depth(pose), pose, self.intr, self.noise)

    def measure_frame(self, pose: PoseStamped) -> DepthFrame:
        """A noisy depth frame quantised to millimetres, as a stereo camera delivers it
        (simulation knows the truth, so the estimated pose is the true pose)."""
        return to_depth_frame(self.noisy_depth(pose), pose, self.intr, truth=pose)
