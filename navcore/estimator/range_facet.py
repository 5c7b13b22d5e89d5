"""Laser range on a terrain facet (xVIO's range-facet model).

The LRF measures the distance from the body origin, along its axis, to the terrain. The
terrain there is modelled by a facet: the plane through three landmarks whose image
projections surround the laser spot. The factor ties the body pose to those landmarks, so
the range regains metric scale over any topography, also without inertial excitation.

range(T, a, b, c) = n · (a - p) / (n · d),   n = (b - a) × (c - a),
p = body origin in world, d = R_world_body · axis_body.
"""

from __future__ import annotations

from itertools import combinations

import gtsam
import numpy as np

from navcore.errors import InvalidInput


def _skew(w: np.ndarray) -> np.ndarray:
    """(3, 3) matrix [w]x with [w]x v = w × v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def facet_range(R_world_body: np.ndarray, p_world_body: np.ndarray, axis_body: np.ndarray,
                a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Distance [m] along the LRF ray from the body origin to the plane through the world
    points a, b, c (3,) [m]; inf when the ray is parallel to the plane."""
    n = np.cross(b - a, c - a)
    den = float(n @ (R_world_body @ axis_body))
    return float(n @ (a - p_world_body)) / den if den != 0.0 else np.inf


def facet_range_jacobians(R_world_body: np.ndarray, p_world_body: np.ndarray,
                          axis_body: np.ndarray, a: np.ndarray, b: np.ndarray,
                          c: np.ndarray) -> tuple[float, list[np.ndarray]]:
    """Range [m] and its (1, 6), (1, 3), (1, 3), (1, 3) Jacobians with respect to the
    body pose (gtsam Pose3 tangent: rotation, then translation, both in the body frame)
    and the three points."""
    d = R_world_body @ axis_body
    n = np.cross(b - a, c - a)
    num, den = float(n @ (a - p_world_body)), float(n @ d)
    rng = num / den
    d_rot = (num / den**2) * (n @ R_world_body @ _skew(axis_body))
    d_trans = -(n @ R_world_body) / den
    J_pose = np.concatenate([d_rot, d_trans])[None, :]
    dn = [_skew(c - b), _skew(a - c), _skew(b - a)]  # d n / d a, d n / d b, d n / d c
    J_points = []
    for i, dn_i in enumerate(dn):
        d_num = (a - p_world_body) @ dn_i + (n if i == 0 else 0.0)
        d_den = d @ dn_i
        J_points.append(((d_num - rng * d_den) / den)[None, :])
    return rng, [J_pose, *J_points]


def range_facet_factor(pose_key: int, point_keys: tuple[int, int, int], range_m: float,
                       axis_body: np.ndarray, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """A factor on (pose, a, b, c): predicted facet range minus the measured `range_m`."""
    axis = np.asarray(axis_body, dtype=float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        keys = this.keys()
        pose = values.atPose3(keys[0])
        pts = [values.atPoint3(k) for k in keys[1:]]
        rng, J = facet_range_jacobians(pose.rotation().matrix(), pose.translation(), axis, *pts)
        if H is not None:
            for i, J_i in enumerate(J):
                H[i] = J_i
        return np.array([rng - range_m])

    return gtsam.CustomFactor(noise, [pose_key, *point_keys], error)


def laser_spot_px(K: np.ndarray, R_body_camera: np.ndarray, axis_body: np.ndarray) -> np.ndarray:
    """(2,) pixel [px] where the LRF axis (from the camera centre) meets the image."""
    a_cam = R_body_camera.T @ np.asarray(axis_body, dtype=float)
    if a_cam[2] <= 1e-6:
        raise InvalidInput("lrf.axis_body", tuple(axis_body), "must point in front of the camera")
    uvw = K @ (a_cam / a_cam[2])
    return uvw[:2]


def select_facet(uv_px: np.ndarray, spot_px: np.ndarray, nearest: int = 16,
                 min_area_ratio: float = 0.15) -> np.ndarray | None:
    """Indices (3,) of the compact triangle of image points (N, 2) [px] that contains the
    laser spot (2,) [px], among the `nearest` points to it; None when no triangle does.

    Compact: the smallest largest vertex distance to the spot, among triangles whose area
    is at least `min_area_ratio` times that distance squared (no slivers)."""
    if len(uv_px) < 3:
        return None
    dist = np.hypot(*(uv_px - spot_px).T)
    near = np.argsort(dist)[:nearest]
    tri = np.array(list(combinations(range(len(near)), 3)))
    v = uv_px[near][tri] - spot_px  # (T, 3, 2), spot at the origin
    cross = v[:, :, 0] * np.roll(v[:, :, 1], -1, axis=1) - v[:, :, 1] * np.roll(v[:, :, 0], -1, axis=1)
    inside = np.all(cross > 0, axis=1) | np.all(cross < 0, axis=1)
    reach = dist[near][tri].max(axis=1)
    area = 0.5 * np.abs(cross.sum(axis=1))
    ok = inside & (area >= min_area_ratio * reach**2)
    if not ok.any():
        return None
    best = np.flatnonzero(ok)[np.argmin(reach[ok])]
    return near[tri[best]]
