"""Frames, poses and pinhole projection.

Camera frame: x right, y down (image rows), z along the optical axis. A nadir camera looks
along world -z. `T_a_b` (4, 4) maps coordinates in frame b into frame a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navcore.config import CameraConfig


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics: image size [px], focal length `f` [px], principal point [px]."""

    width: int
    height: int
    f: float
    cx: float
    cy: float

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> "Intrinsics":
        f = (cfg.width / 2) / np.tan(np.deg2rad(cfg.hfov_deg) / 2)
        return cls(cfg.width, cfg.height, float(f), (cfg.width - 1) / 2, (cfg.height - 1) / 2)

    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.f, 0, self.cx], [0, self.f, self.cy], [0, 0, 1.0]])


def pixel_rays(intr: Intrinsics) -> np.ndarray:
    """(H, W, 3) float64 ray directions in the camera frame, scaled so that z = 1."""
    u = (np.arange(intr.width) - intr.cx) / intr.f
    v = (np.arange(intr.height) - intr.cy) / intr.f
    rays = np.empty((intr.height, intr.width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    return rays


def nadir_pose(x: float, y: float, z: float, yaw_rad: float = 0.0) -> np.ndarray:
    """(4, 4) T_world_camera of a camera at (x, y, z) looking straight down.

    With yaw 0 the image x axis points east and the image y axis (rows) points south.
    """
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:3, 0] = (c, s, 0.0)
    T[:3, 1] = (s, -c, 0.0)
    T[:3, 2] = (0.0, 0.0, -1.0)
    T[:3, 3] = (x, y, z)
    return T


def project(T_world_camera: np.ndarray, intr: Intrinsics, points_world: np.ndarray) -> np.ndarray:
    """(N, 3) pixel coordinates u, v [px] and depth z [m] of world points (N, 3)."""
    T_cw = np.linalg.inv(T_world_camera)
    pc = points_world @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.f * pc[:, 0] / z + intr.cx
        v = intr.f * pc[:, 1] / z + intr.cy
    return np.stack([u, v, z], axis=1)


def ground_footprint(intr: Intrinsics, height_m: float) -> tuple[float, float]:
    """Width and height [m] of a nadir image on flat ground `height_m` below."""
    return intr.width * height_m / intr.f, intr.height * height_m / intr.f


# Body frame (IMU): x forward, y left, z up. The camera looks down the body's -z axis with
# image x along body x: camera (x, y, z) = body (x, -y, -z).
R_BODY_CAMERA = np.diag([1.0, -1.0, -1.0])


def T_world_camera_from_body(R_world_body: np.ndarray, p_world_body: np.ndarray) -> np.ndarray:
    """(4, 4) camera pose of a body at rotation (3, 3) and position (3,) (camera at the body
    origin)."""
    T = np.eye(4)
    T[:3, :3] = R_world_body @ R_BODY_CAMERA
    T[:3, 3] = p_world_body
    return T
