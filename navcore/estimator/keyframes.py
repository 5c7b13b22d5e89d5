"""Keyframe selection (paper Section 4): a rolling buffer of keyframes chosen by the image
overlap with the last keyframe on a fronto-parallel plane at the LRF distance, and by the
number of features tracked through the bundle-adjustment window."""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from navcore.config import KeyframeConfig
from navcore.errors import InvalidInput
from navcore.geometry import Intrinsics, project
from navcore.types import PoseStamped

log = logging.getLogger(__name__)

OVERLAP_GRID_COLS = 128  # sample columns of the overlap grid (rows follow the aspect ratio)


@dataclass
class Keyframe:
    """One camera image with its tracked features.

    image : (H, W) uint8
    pose : the VIO camera pose, replaced by the refined one after bundle adjustment
    ids : (N,) int64 feature track ids; uv : (N, 2) float32 pixel positions [px]
    lrf_range_m : LRF range [m], NaN on dropout
    """

    t_ns: int
    image: np.ndarray
    pose: PoseStamped
    ids: np.ndarray
    uv: np.ndarray
    lrf_range_m: float


@lru_cache(maxsize=8)
def _grid_rays(intr: Intrinsics) -> np.ndarray:
    """(M, 3) camera rays (z = 1) through the centres of a regular grid of cells tiling
    the image [-0.5, W - 0.5] x [-0.5, H - 0.5]."""
    cols = OVERLAP_GRID_COLS
    rows = max(1, round(cols * intr.height / intr.width))
    u = (np.arange(cols) + 0.5) * (intr.width / cols) - 0.5
    v = (np.arange(rows) + 0.5) * (intr.height / rows) - 0.5
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([(uu - intr.cx) / intr.f, (vv - intr.cy) / intr.f, np.ones_like(uu)], -1)
    rays = rays.reshape(-1, 3)
    rays.flags.writeable = False
    return rays


def image_overlap(T_world_a: np.ndarray, T_world_b: np.ndarray, intr: Intrinsics,
                  distance_m: float) -> float:
    """Fraction in [0, 1] of camera a's footprint on the fronto-parallel plane `distance_m`
    [m] in front of a that camera b also sees: a grid of a's pixels is put on that plane and
    projected into b (resolution 1/128 of the image width)."""
    if not (math.isfinite(distance_m) and distance_m > 0):
        raise InvalidInput("distance_m", distance_m, "must be a finite distance > 0")
    rays = _grid_rays(intr)
    points_world = (distance_m * rays) @ T_world_a[:3, :3].T + T_world_a[:3, 3]
    uvz = project(T_world_b, intr, points_world)
    u, v, z = uvz[:, 0], uvz[:, 1], uvz[:, 2]
    seen = ((z > 0) & (u >= -0.5) & (u <= intr.width - 0.5)
            & (v >= -0.5) & (v <= intr.height - 0.5))
    return float(np.count_nonzero(seen)) / len(rays)


def common_ids(frames: Sequence[Keyframe]) -> np.ndarray:
    """(K,) int64 feature ids present in every frame (sorted)."""
    ids = frames[0].ids
    for frame in frames[1:]:
        ids = np.intersect1d(ids, frame.ids)
    return np.asarray(ids, np.int64)


class KeyframeBuffer:
    """Rolling buffer of the last `cfg.buffer` keyframes.

    Rule of `consider(frame)`, with o the overlap of the frame with the last keyframe
    (`image_overlap` on a plane at the frame's LRF range, or at the last finite LRF range
    seen when the reading is NaN) and n the number of feature ids the frame shares with
    every keyframe of its bundle-adjustment window (the last `cfg.window` keyframes):

    - the first frame is always a keyframe; without any finite LRF range yet, no other is;
    - a frame becomes a keyframe when o < max_overlap and n >= min_tracked;
    - it must become one, whatever n, when o < min_overlap or when the next frame would be
      below it: o - (o_prev - o) < min_overlap, o_prev being the previous frame's overlap
      with the same keyframe (1 right after a new keyframe) — a linear extrapolation.
    """

    def __init__(self, cfg: KeyframeConfig, intr: Intrinsics):
        self.cfg = cfg
        self.intr = intr
        self._keyframes: deque[Keyframe] = deque(maxlen=cfg.buffer)
        self._distance_m = math.nan  # last finite LRF range [m]
        self._prev_overlap = 1.0

    @property
    def keyframes(self) -> list[Keyframe]:
        """Keyframes in time order, oldest first."""
        return list(self._keyframes)

    def consider(self, frame: Keyframe) -> bool:
        """Add `frame` as a keyframe if the rule above selects it; True when added."""
        if math.isfinite(frame.lrf_range_m) and frame.lrf_range_m > 0:
            self._distance_m = float(frame.lrf_range_m)
        if not self._keyframes:
            return self._add(frame)
        if not math.isfinite(self._distance_m):
            return False
        last = self._keyframes[-1]
        overlap = image_overlap(last.pose.T_world_camera, frame.pose.T_world_camera,
                                self.intr, self._distance_m)
        predicted = 2.0 * overlap - self._prev_overlap
        self._prev_overlap = overlap
        n_tracked = len(common_ids([*self.window(frame), frame]))
        forced = min(overlap, predicted) < self.cfg.min_overlap
        if forced or (overlap < self.cfg.max_overlap and n_tracked >= self.cfg.min_tracked):
            log.debug("keyframe t_ns=%d overlap=%.3f tracked=%d forced=%s", frame.t_ns,
                      overlap, n_tracked, forced)
            return self._add(frame)
        return False

    def window(self, current: Keyframe) -> list[Keyframe]:
        """The last `cfg.window` keyframes other than `current` (oldest first): the
        keyframes refined together with the current image."""
        others = [kf for kf in self._keyframes if kf is not current]
        return others[-self.cfg.window:]

    def update_poses(self, poses: Sequence[PoseStamped]) -> int:
        """Replace the pose of every buffered keyframe whose `t_ns` matches one of `poses`
        (e.g. `RefineResult.poses`); returns how many were replaced."""
        by_time = {p.t_ns: p for p in poses}
        replaced = 0
        for kf in self._keyframes:
            if kf.t_ns in by_time:
                kf.pose = by_time[kf.t_ns]
                replaced += 1
        return replaced

    def _add(self, frame: Keyframe) -> bool:
        self._keyframes.append(frame)
        self._prev_overlap = 1.0
        return True
