"""Depth images to range images, with the paper's stereo noise model for the variance."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from navcore.config import StereoNoiseConfig
from navcore.geometry import Intrinsics, pixel_rays
from navcore.types import DepthFrame, PoseStamped, RangeImage

MAX_DEPTH_M = 65.535  # uint16 millimetres


def depth_sigma(depth_m: np.ndarray, f_px: float, noise: StereoNoiseConfig) -> np.ndarray:
    """Depth standard deviation [m] of stereo with disparity error `noise.disparity_sigma_px`:
    sigma_z = z² · sigma_d / (f · B)."""
    return depth_m * depth_m * np.float32(noise.disparity_sigma_px / (f_px * noise.baseline))


@lru_cache(maxsize=8)
def _rays(intr: Intrinsics) -> np.ndarray:
    return pixel_rays(intr).astype(np.float32)


def range_image_from_depth(depth_m: np.ndarray, pose: PoseStamped, intr: Intrinsics,
                           noise: StereoNoiseConfig, dirs: np.ndarray | None = None) -> RangeImage:
    """Points, height variance and footprint of a depth image (H, W) [m] (NaN: no depth);
    `dirs` (H, W, 3): the world rays (z = 1 in the camera), computed when not given."""
    if dirs is None:
        dirs = _rays(intr) @ pose.T_world_camera[:3, :3].astype(np.float32).T
    # OpenCV's per-element ops beat numpy's broadcasting over the channel axis here
    depth3 = cv2.merge([depth_m, depth_m, depth_m])
    x, y, z = (float(v) for v in pose.position)
    points = cv2.add(cv2.multiply(depth3, dirs), (x, y, z, 0.0))
    sigma = depth_sigma(depth_m, intr.f, noise)
    # a depth error moves the point along its ray; its height changes by dirs_z per metre
    height_var = (sigma * dirs[..., 2]) ** 2
    footprint = depth_m / np.float32(intr.f)
    return RangeImage(pose.t_ns, pose, points, height_var, footprint)


def to_depth_frame(depth_m: np.ndarray, pose: PoseStamped, intr: Intrinsics,
                   truth: PoseStamped | None = None,
                   baseline_m: float | None = None) -> DepthFrame:
    """Quantise depth [m] (NaN: none) to uint16 millimetres."""
    valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m < MAX_DEPTH_M)
    mm = np.zeros(depth_m.shape, np.uint16)
    mm[valid] = np.rint(depth_m[valid] * 1000.0).astype(np.uint16)
    return DepthFrame(pose.t_ns, pose, mm, (intr.width, intr.height, intr.f, intr.cx, intr.cy),
                      truth, baseline_m)


def range_image(frame: DepthFrame, noise: StereoNoiseConfig) -> RangeImage:
    """The range image of a depth frame; its variance uses the frame's own baseline when
    it carries one (stereo depth), else `noise.baseline`."""
    if frame.baseline_m is not None:
        noise = noise.model_copy(update={"baseline": frame.baseline_m})
    depth = frame.depth_mm.astype(np.float32) * np.float32(1e-3)
    depth[frame.depth_mm == 0] = np.nan
    return range_image_from_depth(depth, frame.pose, Intrinsics(*frame.intrinsics), noise)
