"""Frame-to-frame KLT feature tracking, the front end of the range-VIO (paper Section 4).

Per image: pyramidal Lucas-Kanade from the last good image, a forward-backward check,
geometric outlier rejection (homography RANSAC, or fundamental-matrix RANSAC once enough
tracks show off-plane parallax), then new Shi-Tomasi corners in the grid cells that ran
short, kept away from the surviving tracks by a mask.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from navcore.config import TrackerConfig
from navcore.errors import InvalidInput
from navcore.geometry import Intrinsics

log = logging.getLogger(__name__)

_MIN_GEOMETRY_POINTS = 8  # fewer tracks than this: no RANSAC (a model needs 4-8 points)


@dataclass(frozen=True)
class Tracks:
    """Features in one image.

    ids : (N,) int64 persistent track ids (a new feature gets a new id)
    uv : (N, 2) float32 pixel coordinates u (column), v (row) [px]
    """

    t_ns: int
    ids: np.ndarray
    uv: np.ndarray

    @classmethod
    def empty(cls, t_ns: int) -> Tracks:
        return cls(t_ns, np.empty(0, np.int64), np.empty((0, 2), np.float32))

    def __len__(self) -> int:
        return int(self.ids.shape[0])


def consistent_motion(p0: np.ndarray, p1: np.ndarray, cfg: TrackerConfig) -> np.ndarray:
    """(N,) bool, the tracks p0 -> p1 ((N, 2) float32 [px]) consistent with one two-view
    geometry.

    The homography explains flat ground, hovering and pure rotation, where the fundamental
    matrix is degenerate (any epipole fits, a patch moving the wrong way included). Only
    when at least `cfg.min_parallax_fraction` of the tracks leave the homography (parallax
    off the dominant plane) is the fundamental matrix fitted, and its inliers kept.
    Fewer than 8 tracks: all kept.
    """
    n = len(p0)
    if n < _MIN_GEOMETRY_POINTS:
        return np.ones(n, bool)
    _, mask_h = cv2.findHomography(p0, p1, cv2.RANSAC, cfg.ransac_px)
    if mask_h is None:
        return np.ones(n, bool)
    in_h = mask_h.ravel().astype(bool)
    off_plane = n - int(in_h.sum())
    if off_plane < max(_MIN_GEOMETRY_POINTS, cfg.min_parallax_fraction * n):
        return in_h
    F, mask_f = cv2.findFundamentalMat(p0, p1, cv2.FM_RANSAC, cfg.ransac_px, 0.99)
    if F is None or mask_f is None or F.shape != (3, 3):
        return in_h
    return mask_f.ravel().astype(bool)


class FeatureTracker:
    """KLT tracker over a stream of (H, W) uint8 images of the camera `intr`.

    Track ids are never reused, not even after `reset`.
    """

    def __init__(self, cfg: TrackerConfig, intr: Intrinsics):
        self.cfg = cfg
        self.intr = intr
        self._lk = {"winSize": (cfg.window_px, cfg.window_px), "maxLevel": cfg.pyramid_levels,
                    "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)}
        rows = np.linspace(0, intr.height, cfg.grid + 1).round().astype(int)
        cols = np.linspace(0, intr.width, cfg.grid + 1).round().astype(int)
        self._cells = [(rows[i], rows[i + 1], cols[j], cols[j + 1])
                       for i in range(cfg.grid) for j in range(cfg.grid)]
        self._quota = math.ceil(cfg.max_features / cfg.grid ** 2)
        # a feature whose window (and its derivative stencil) leaves the image tracks
        # poorly: no corners there, and tracks that get there are dropped
        self._border = cfg.window_px // 2 + 1
        self._next_id = 0
        self.reset()

    def reset(self) -> None:
        """Forget the last image and its tracks; the next image starts fresh tracks."""
        self._image: np.ndarray | None = None
        self._ids = np.empty(0, np.int64)
        self._uv = np.empty((0, 2), np.float32)

    def track(self, t_ns: int, image: np.ndarray | None) -> Tracks:
        """Tracks in `image` (H, W) uint8; None (a dropped frame) gives empty Tracks and the
        next image is tracked from the last good one."""
        if image is None:
            return Tracks.empty(t_ns)
        self._check(image)
        ids, uv = self._ids, self._uv
        if self._image is not None and len(ids):
            keep, uv = self._follow(image)
            ids, uv = ids[keep], uv[keep]
        ids, uv = self._replenish(image, ids, uv)
        self._image, self._ids, self._uv = image, ids, uv
        return Tracks(t_ns, ids.copy(), uv.copy())

    def _check(self, image: np.ndarray) -> None:
        shape = (self.intr.height, self.intr.width)
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != shape:
            got = (getattr(image, "shape", None), str(getattr(image, "dtype", type(image))))
            raise InvalidInput("image", got, f"must be a {shape} uint8 grayscale array")

    def _follow(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mask (N,) bool of the tracks that survive into `image`, and their (N, 2) pixels."""
        p0 = self._uv.reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._image, image, p0, None, **self._lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(image, self._image, p1, None, **self._lk)
        p1 = p1.reshape(-1, 2)
        fb_px = np.linalg.norm(back.reshape(-1, 2) - self._uv, axis=1)
        b = self._border
        w, h = self.intr.width - 1 - b, self.intr.height - 1 - b
        inside = (p1[:, 0] >= b) & (p1[:, 0] <= w) & (p1[:, 1] >= b) & (p1[:, 1] <= h)
        keep = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb_px < self.cfg.fb_max_px) & inside
        idx = np.flatnonzero(keep)
        keep[idx[~consistent_motion(self._uv[idx], p1[idx], self.cfg)]] = False
        return keep, p1

    def _cell_counts(self, uv: np.ndarray) -> np.ndarray:
        g = self.cfg.grid
        col = np.clip((uv[:, 0] * g / self.intr.width).astype(int), 0, g - 1)
        row = np.clip((uv[:, 1] * g / self.intr.height).astype(int), 0, g - 1)
        return np.bincount(row * g + col, minlength=g * g)

    def _replenish(self, image: np.ndarray, ids: np.ndarray,
                   uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add corners to the cells below their quota when fewer than `min_features`
        tracks remain or a cell is empty; emptiest cells first."""
        counts = self._cell_counts(uv)
        if len(ids) >= self.cfg.min_features and counts.all():
            return ids, uv
        mask = self._free_mask(uv)
        budget = self.cfg.max_features - len(ids)
        found = []
        for k in np.argsort(counts, kind="stable"):
            want = min(self._quota - int(counts[k]), budget)
            if want <= 0:
                continue
            r0, r1, c0, c1 = self._cells[k]
            pts = cv2.goodFeaturesToTrack(image[r0:r1, c0:c1], want, self.cfg.quality,
                                          self.cfg.min_distance_px, mask=mask[r0:r1, c0:c1])
            if pts is None:
                continue
            pts = pts.reshape(-1, 2) + np.float32([c0, r0])
            self._stamp(mask, pts)  # keeps the next cell's corners away from these
            found.append(pts)
            budget -= len(pts)
        if not found:
            return ids, uv
        new_uv = np.concatenate(found).astype(np.float32)
        new_ids = np.arange(self._next_id, self._next_id + len(new_uv), dtype=np.int64)
        self._next_id += len(new_uv)
        return np.concatenate([ids, new_ids]), np.concatenate([uv, new_uv])

    def _free_mask(self, uv: np.ndarray) -> np.ndarray:
        """(H, W) uint8, 255 where a new corner may go: inside the border margin and at
        least `min_distance_px` from every track."""
        mask = np.zeros((self.intr.height, self.intr.width), np.uint8)
        b = self._border
        mask[b:-b, b:-b] = 255
        self._stamp(mask, uv)
        return mask

    def _stamp(self, mask: np.ndarray, uv: np.ndarray) -> None:
        radius = math.ceil(self.cfg.min_distance_px)
        for u, v in np.rint(uv).astype(int):  # one disc per feature (at most max_features)
            cv2.circle(mask, (int(u), int(v)), radius, 0, -1)
