"""Dense stereo between the current image and a keyframe (paper Section 4): pair selection,
rectification, semi-global matching, triangulation into a RangeImage on the current
camera's own (unrectified) pixel grid, as the simulated depth mode delivers it.

Rectification: both cameras are rotated into one frame whose x axis is the baseline from
the current camera to the keyframe (so matching is horizontal whatever the flight
direction, and the current image is always the left, reference image) and whose z axis is
the mean optical axis. Without lens distortion the rectifying maps are homographies
K_rect R_rect_cam K^-1, applied with cv2.warpPerspective (the same maps as
cv2.initUndistortRectifyMap + cv2.remap, about five times faster).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from navcore.config import StereoConfig, StereoNoiseConfig
from navcore.depth import range_image_from_depth
from navcore.errors import InvalidInput
from navcore.geometry import Intrinsics
from navcore.types import PoseStamped, RangeImage

log = logging.getLogger(__name__)

_COARSE_LEVELS = 2        # the disparity range is found on images 2**2 = 4 times smaller
_RANGE_MARGIN_PX = 8.0    # slack around the coarse range, full-resolution pixels
_MIN_COARSE_VALID = 50    # fewer coarse matches: search from the max_depth_m disparity


def select_pair(keyframes: Sequence[PoseStamped], current: PoseStamped, height_m: float,
                cfg: StereoConfig) -> int | None:
    """Index of the keyframe to match the current image against, None when none fits.

    A keyframe fits when its baseline to the current camera is within
    [min_baseline_ratio, max_baseline_ratio] x height_m [m] and at most
    `max_baseline_tilt_deg` out of the current image plane. Among those the largest
    baseline wins: depth noise falls as 1 / baseline, and the band's upper bound is
    already the largest baseline that keeps enough overlap (0.5 x height leaves about
    75 % of a 100 deg image). Ties go to the most recent keyframe.
    """
    if not (math.isfinite(height_m) and height_m > 0):
        raise InvalidInput("height_m", height_m, "must be a finite height above ground > 0")
    if not keyframes:
        return None
    positions = np.array([k.position for k in keyframes], dtype=np.float64)
    b = positions - current.position
    length = np.linalg.norm(b, axis=1)
    axis = current.T_world_camera[:3, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        tilt_sin = np.abs(b @ axis) / length
    fits = ((length >= cfg.min_baseline_ratio * height_m)
            & (length <= cfg.max_baseline_ratio * height_m)
            & (tilt_sin <= np.sin(np.deg2rad(cfg.max_baseline_tilt_deg))))
    if not fits.any():
        return None
    score = np.where(fits, length, -np.inf)
    return int(len(score) - 1 - np.argmax(score[::-1]))


@dataclass(frozen=True)
class Rectification:
    """A rectified pair: the current camera is the left one.

    R_rect_cur, R_rect_ref : (3, 3) rotations from each camera frame into the rectified one
    K_rect : (3, 3) camera matrix of both rectified images (focal length of the camera)
    size : (width, height) [px] of the rectified grid (the current image's footprint on
    it, plus `pad_px` empty columns on the left so that SGBM evaluates every overlap pixel)
    baseline_m : distance between the camera centres [m], along rectified +x
    """

    R_rect_cur: np.ndarray
    R_rect_ref: np.ndarray
    K_rect: np.ndarray
    size: tuple[int, int]
    baseline_m: float

    def homography(self, R_rect_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
        """(3, 3) map from a camera's pixels to rectified pixels."""
        return self.K_rect @ R_rect_cam @ np.linalg.inv(K)


def rectify(T_world_cur: np.ndarray, T_world_ref: np.ndarray, intr: Intrinsics,
            pad_px: int = 0) -> Rectification | None:
    """Rectifying rotations and grid for the pair (4, 4) poses; None when the geometry is
    too oblique (baseline within ~12 deg of the optical axis, or the grid reaching behind
    a camera).

    Rectified frame: x along the baseline (current -> reference camera), y = z_mean x x,
    z = x x y, z_mean the mean of the two optical axes. The grid is the bounding box of
    the current image on the rectified plane, at most half the image diagonal from the
    principal point each way (a rotation about the optical axis loses nothing; a tilted
    baseline stretches the far corners, which are cut).
    """
    b = T_world_ref[:3, 3] - T_world_cur[:3, 3]
    baseline = float(np.linalg.norm(b))
    if not baseline > 1e-6:
        raise InvalidInput("pose_ref", baseline, "needs a baseline to pose_cur (> 1 um)")
    x = b / baseline
    z_mean = T_world_cur[:3, 2] + T_world_ref[:3, 2]
    y = np.cross(z_mean / np.linalg.norm(z_mean), x)
    if np.linalg.norm(y) < 0.2:
        return None
    y /= np.linalg.norm(y)
    R_world_rect = np.column_stack([x, y, np.cross(x, y)])
    R_rect_cur = R_world_rect.T @ T_world_cur[:3, :3]
    R_rect_ref = R_world_rect.T @ T_world_ref[:3, :3]
    cap = 0.5 * math.hypot(intr.width, intr.height) + 1.0
    c = np.array([intr.cx, intr.cy])
    lo, hi = _footprint(R_rect_cur, intr, cap)
    lo, hi = np.floor(lo + c), np.ceil(hi + c)  # whole-pixel shifts: no resampling if unrotated
    width, height = int(hi[0] - lo[0]) + 1 + pad_px, int(hi[1] - lo[1]) + 1
    cx, cy = c - lo + (pad_px, 0)
    K_rect = np.array([[intr.f, 0.0, cx], [0.0, intr.f, cy], [0.0, 0.0, 1.0]])
    grid = np.array([[0, 0, 1], [width - 1, 0, 1], [width - 1, height - 1, 1],
                     [0, height - 1, 1]], dtype=np.float64).T
    rays = np.linalg.inv(K_rect) @ grid
    for R_rect_cam in (R_rect_cur, R_rect_ref):          # the grid must face both cameras
        q = R_rect_cam.T @ rays
        if (q[2] <= 0.05 * np.linalg.norm(q, axis=0)).any():
            return None
    return Rectification(R_rect_cur, R_rect_ref, K_rect, (width, height), baseline)


def _footprint(R_rect_cam: np.ndarray, intr: Intrinsics, cap: float):
    """Bounding box (lo (2,), hi (2,)) [px] of the camera's image border on the rectified
    plane, relative to the principal point, clipped to [-cap, cap]."""
    n = 32
    u = np.concatenate([np.linspace(0, intr.width - 1, n), np.full(n, intr.width - 1.0),
                        np.linspace(intr.width - 1, 0, n), np.zeros(n)])
    v = np.concatenate([np.zeros(n), np.linspace(0, intr.height - 1, n),
                        np.full(n, intr.height - 1.0), np.linspace(intr.height - 1, 0, n)])
    q = R_rect_cam @ np.stack([(u - intr.cx) / intr.f, (v - intr.cy) / intr.f, np.ones_like(u)])
    ahead = q[2] > 1e-3 * np.linalg.norm(q, axis=0)
    xy = np.where(ahead, intr.f * q[:2] / np.where(ahead, q[2], 1.0),
                  np.sign(q[:2]) * cap)              # behind the plane: out to the cap
    xy = np.clip(xy, -cap, cap)
    return xy.min(axis=1), xy.max(axis=1)


@dataclass(frozen=True)
class StereoTiming:
    """One `range_image` call: valid_fraction of the current image's pixels; wall-clock
    sgm_ms (coarse and fine semi-global matching) and total_ms [ms]; baseline_m [m]; the
    disparity search range [min_disparity_px, min_disparity_px + num_disparities) [px]."""

    valid_fraction: float
    sgm_ms: float
    total_ms: float
    baseline_m: float
    min_disparity_px: int
    num_disparities: int


def _sgbm(block_size: int, num_disparities: int, uniqueness: int, speckle_px: int,
          p1: int = 8, p2: int = 32) -> cv2.StereoSGBM:
    """Semi-global matcher; smoothness penalties p1, p2 times the block area."""
    area = block_size * block_size
    return cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=num_disparities, blockSize=block_size,
        P1=p1 * area, P2=p2 * area, disp12MaxDiff=1, preFilterCap=63,
        uniquenessRatio=uniqueness, speckleWindowSize=speckle_px, speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)


class StereoMatcher:
    """Range images from the current image and a keyframe image, both (H, W) uint8 of the
    camera `intr`, and their poses; depth variance from `noise`'s disparity error at the
    pair's actual baseline."""

    def __init__(self, cfg: StereoConfig, intr: Intrinsics, noise: StereoNoiseConfig):
        self.cfg = cfg
        self.intr = intr
        self.noise = noise
        self.K = intr.K()
        self._fine = _sgbm(cfg.block_size, cfg.num_disparities, cfg.uniqueness, 100, cfg.p1,
                           cfg.p2)
        scale = 2 ** _COARSE_LEVELS
        # the coarse search reaches disparity f: every depth down to one baseline
        self._coarse_num = 16 * max(1, math.ceil(intr.f / scale / 16))
        self._coarse = _sgbm(3, self._coarse_num, cfg.uniqueness, 100 // scale)
        self._x_n = ((np.arange(intr.width) - intr.cx) / intr.f).astype(np.float32)
        self._y_n = ((np.arange(intr.height) - intr.cy) / intr.f).astype(np.float32)
        self.last_timing: StereoTiming | None = None
        # (keyframe t_ns, lo, hi [px], baseline [m]) of the last matched pair
        self._last_range: tuple[int, float, float, float] | None = None

    def range_image(self, image_cur: np.ndarray, pose_cur: PoseStamped, image_ref: np.ndarray,
                    pose_ref: PoseStamped) -> RangeImage:
        """Range image on the current camera's pixel grid (NaN where no valid disparity or
        beyond `max_depth_m`); pose and time are pose_cur's."""
        depth, baseline = self.depth_image(image_cur, pose_cur, image_ref, pose_ref)
        noise = self.noise.model_copy(update={"baseline": baseline})
        return range_image_from_depth(depth, pose_cur, self.intr, noise)

    def depth_image(self, image_cur: np.ndarray, pose_cur: PoseStamped, image_ref: np.ndarray,
                    pose_ref: PoseStamped) -> tuple[np.ndarray, float]:
        """(H, W) float32 depth [m] along the current optical axis on the current pixel
        grid (NaN where no valid disparity or beyond `max_depth_m`) and the baseline [m]."""
        t0 = time.perf_counter()
        self._check(image_cur, "image_cur")
        self._check(image_ref, "image_ref")
        rect = rectify(pose_cur.T_world_camera, pose_ref.T_world_camera, self.intr,
                       pad_px=self.cfg.num_disparities)
        if rect is None:
            log.debug("stereo pair t=%d/%d too oblique to rectify", pose_cur.t_ns,
                        pose_ref.t_ns)
            depth = np.full((self.intr.height, self.intr.width), np.nan, np.float32)
            sgm_ms, min_d = 0.0, 0
            baseline = float(np.linalg.norm(pose_ref.position - pose_cur.position))
        else:
            sgm_ms, min_d, depth = self._match(image_cur, image_ref, rect, pose_ref.t_ns)
            baseline = rect.baseline_m
        self.last_timing = StereoTiming(float(np.isfinite(depth).mean()), sgm_ms,
                                        (time.perf_counter() - t0) * 1e3, baseline, min_d,
                                        self.cfg.num_disparities)
        return depth, baseline

    def _check(self, image: np.ndarray, name: str) -> None:
        shape = (self.intr.height, self.intr.width)
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != shape:
            got = (getattr(image, "shape", None), str(getattr(image, "dtype", type(image))))
            raise InvalidInput(name, got, f"must be a {shape} uint8 grayscale array")

    def _match(self, image_cur: np.ndarray, image_ref: np.ndarray, rect: Rectification,
               ref_t_ns: int) -> tuple[float, int, np.ndarray]:
        """SGM time [ms], minDisparity [px] and the (H, W) depth of a rectifiable pair."""
        H_cur = rect.homography(rect.R_rect_cur, self.K)
        H_ref = rect.homography(rect.R_rect_ref, self.K)
        left = cv2.warpPerspective(image_cur, H_cur, rect.size, flags=cv2.INTER_LINEAR)
        right = cv2.warpPerspective(image_ref, H_ref, rect.size, flags=cv2.INTER_LINEAR)
        radius = self.cfg.block_size // 2 + 1
        inside_l, inside_r = self._content(H_cur, rect, radius), self._content(H_ref, rect, radius)
        t0 = time.perf_counter()
        scene = self._predicted_range(ref_t_ns, rect.baseline_m)
        if scene is None:
            scene = self._coarse_range(left, right, inside_l, inside_r, rect)
        min_d = self._window_start(scene, rect)
        self._fine.setMinDisparity(min_d)
        disp16 = self._fine.compute(left, right)
        sgm_ms = (time.perf_counter() - t0) * 1e3
        disp16[~_within(disp16, inside_l, inside_r) | self._textureless(left)] = 0
        self._remember_range(disp16, min_d, ref_t_ns, rect.baseline_m)
        return sgm_ms, min_d, self._depth(disp16, min_d, rect, H_cur)

    def _predicted_range(self, ref_t_ns: int, baseline_m: float) -> tuple[float, float] | None:
        """The scene's disparity range [px] from the last pair with the same keyframe,
        scaled by the baseline (disparity = f B / z; the ground below barely moved between
        two frames); None when there is no such pair."""
        if self._last_range is None or self._last_range[0] != ref_t_ns:
            return None
        _, lo, hi, b = self._last_range
        return lo * baseline_m / b, hi * baseline_m / b

    def _remember_range(self, disp16: np.ndarray, min_d: int, ref_t_ns: int,
                        baseline_m: float) -> None:
        """Keep the matched disparity range (3rd-99th percentile of every 4th pixel) for
        the next frame, unless it touches the search window's ends (the scene may reach
        beyond it: the next frame runs the coarse pass again)."""
        sample = disp16[::4, ::4]
        found = sample[sample > 0]
        self._last_range = None
        if found.size < _MIN_COARSE_VALID:
            return
        lo, hi = np.percentile(found, [3, 99]) / 16.0
        if lo > min_d + 2 and hi < min_d + self.cfg.num_disparities - 3:
            self._last_range = (ref_t_ns, float(lo), float(hi), baseline_m)

    def _textureless(self, image: np.ndarray) -> np.ndarray:
        """(h, w) bool: pixels whose grey-level std over a 2 x block_size window is below
        `cfg.min_texture` (no texture to match: SGM would only propagate its neighbours);
        evaluated on a half-resolution image (the mask is as coarse as SGM's blocks)."""
        half = cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        k = (self.cfg.block_size + 1,) * 2
        img = half.astype(np.float32)
        mean = cv2.boxFilter(img, -1, k)
        var = cv2.boxFilter(img * img, -1, k) - mean * mean
        low = (var < np.float32(self.cfg.min_texture ** 2)).view(np.uint8)
        return cv2.resize(low, image.shape[::-1], interpolation=cv2.INTER_NEAREST) > 0

    def _content(self, H: np.ndarray, rect: Rectification, radius: int) -> np.ndarray:
        """(h, w) bool on the rectified grid: a `radius` px window around the pixel lies
        inside the camera's warped image (the image's corners warped by H: a convex
        quadrilateral, filled, then eroded by the window)."""
        w, h = self.intr.width - 0.5, self.intr.height - 0.5
        corners = np.array([[[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]]], np.float64)
        quad = cv2.perspectiveTransform(corners, H)[0]
        mask = np.zeros(rect.size[::-1], np.uint8)
        cv2.fillConvexPoly(mask, np.round(quad * 16).astype(np.int32), 255, cv2.LINE_8, 4)
        k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
        return cv2.erode(mask, k, borderValue=0) > 0

    def _coarse_range(self, left: np.ndarray, right: np.ndarray, inside_l: np.ndarray,
                      inside_r: np.ndarray, rect: Rectification) -> tuple[float, float] | None:
        """The scene's 3rd-99th percentile disparities [lo, hi] [px] from a full-range
        match on 4x smaller images; None without enough coarse matches."""
        scale = 2 ** _COARSE_LEVELS
        small_l, small_r = left, right
        for _ in range(_COARSE_LEVELS):
            small_l, small_r = cv2.pyrDown(small_l), cv2.pyrDown(small_r)
        disp = self._coarse.compute(small_l, small_r)
        ok = (_within(disp, self._shrink(inside_l, small_l.shape),
                      self._shrink(inside_r, small_l.shape))
              & (disp > 0) & (disp < (self._coarse_num - 1) * 16))
        found = disp[ok]
        if found.size < _MIN_COARSE_VALID:
            return None
        lo, hi = np.percentile(found, [3, 99]) * (scale / 16.0)
        return float(lo), float(hi)

    def _window_start(self, scene: tuple[float, float] | None, rect: Rectification) -> int:
        """minDisparity [px] of the fine search for a scene spanning [lo, hi] (plus a
        margin). The window starts at lo when the whole scene fits (slack on the near
        side, where rocks stand), else at the lowest start still reaching hi while keeping
        every depth within max_depth_m, else it is centred on those. Without a range:
        the disparity of max_depth_m."""
        d_far = float(rect.K_rect[0, 0]) * rect.baseline_m / self.cfg.max_depth_m
        if scene is None:
            return int(d_far)
        lo, hi = scene
        num, m = self.cfg.num_disparities, _RANGE_MARGIN_PX
        start = max(lo - m, hi + m - num)
        wanted_lo = max(lo, d_far)
        if start > wanted_lo - m:
            start = (wanted_lo + hi - num) / 2
        return max(int(np.floor(start)), 0)

    @staticmethod
    def _shrink(inside: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """`inside` on the coarse grid `shape`, less 2 coarse pixels (the coarse block and
        the pyramid's smoothing reach that far)."""
        small = cv2.resize(inside.view(np.uint8), shape[::-1], interpolation=cv2.INTER_AREA)
        return cv2.erode(small, np.ones((5, 5), np.uint8), borderValue=0) == 1

    def _depth(self, disp16: np.ndarray, min_d: int, rect: Rectification,
               H: np.ndarray) -> np.ndarray:
        """(H, W) float32 depth along the current optical axis [m], NaN where invalid.

        Each current pixel reads the rectified disparity at its rectified position
        (nearest: valid and invalid are never blended); the depth along the rectified axis
        f B / d becomes depth along the current axis through the ray's rectified z
        component w = (R_rect_cur K^-1 (u, v, 1))_z.
        """
        top = (min_d + self.cfg.num_disparities - 1) * 16
        disp16[(disp16 <= min_d * 16) | (disp16 >= top)] = 0   # invalid or at a range end
        disp = cv2.warpPerspective(disp16, H, (self.intr.width, self.intr.height),
                                   flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        r = rect.R_rect_cur[2].astype(np.float32)
        w = r[0] * self._x_n[None, :] + r[1] * self._y_n[:, None] + r[2]
        f_b16 = np.float32(16.0 * rect.K_rect[0, 0] * rect.baseline_m)
        with np.errstate(divide="ignore"):  # whole-image ops beat masked gathers here
            depth = f_b16 / cv2.multiply(disp.astype(np.float32), w)
        depth[(disp <= 0) | ~(depth <= self.cfg.max_depth_m)] = np.nan
        return depth


def _within(disp16: np.ndarray, inside_l: np.ndarray, inside_r: np.ndarray) -> np.ndarray:
    """(h, w) bool: the left pixel's window is inside the left image and its match
    x - d inside the right one. The warped right image is convex, so each row's content
    is one interval [first, last]; a match outside it is SGM filling in, not a match."""
    cols = np.arange(disp16.shape[1], dtype=np.float32)
    any_r = inside_r.any(axis=1)
    first = np.where(any_r, inside_r.argmax(axis=1), disp16.shape[1]).astype(np.float32)
    last = (disp16.shape[1] - 1 - inside_r[:, ::-1].argmax(axis=1)).astype(np.float32)
    x_r = cols[None, :] - disp16.astype(np.float32) * np.float32(1 / 16)
    return inside_l & (x_r >= first[:, None]) & (x_r <= last[:, None])
