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
        # a seeded bank of N(0, 1) samples, 8 frames' worth; each frame reads a window at a
        # random offset: independent within a frame, and drawing it costs a copy, not a
        # Gaussian generator per pixel (a value recurs in other frames at unrelated pixels)
        self._bank = rng.standard_normal(8 * intr.width * intr.height, dtype=np.float32)

    def _unit_noise(self, shape: tuple[int, int]) -> np.ndarray:
        n = shape[0] * shape[1]
        start = int(self.rng.integers(0, self._bank.size - n + 1))
        return self._bank[start:start + n].reshape(shape)

    def true_depth(self, pose: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
        """Depth (H, W) float32 [m] along the optical axis (NaN: no terrain) and the world
        ray directions (H, W, 3) scaled so that a point is origin + depth · direction."""
        R = pose.T_world_camera[:3, :3].astype(np.float32)
        dirs = self.rays_camera @ R.T
        return self.caster.cast(pose.position, dirs), dirs

    def noisy_depth(self, pose: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) float32 depth [m] perturbed by the disparity noise model (NaN: none) and
        the world ray directions (H, W, 3)."""
        depth, dirs = self.true_depth(pose)
        sigma = depth_sigma(depth, self.intr.f, self.noise)
        return depth + sigma * self._unit_noise(depth.shape), dirs

    def measure(self, pose: PoseStamped) -> RangeImage:
        """A noisy range image with per-pixel height variance and pixel footprint."""
        depth, dirs = self.noisy_depth(pose)
        return range_image_from_depth(depth, pose, self.intr, self.noise, dirs)

    def measure_frame(self, pose: PoseStamped) -> DepthFrame:
        """A noisy depth frame quantised to millimetres, as a stereo camera delivers it
        (simulation knows the truth, so the estimated pose is the true pose)."""
        return to_depth_frame(self.noisy_depth(pose)[0], pose, self.intr, truth=pose)
