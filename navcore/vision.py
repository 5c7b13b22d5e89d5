"""The stereo depth chain (paper Section 4) turning sensor frames into depth frames:
KLT tracker -> range-VIO -> keyframe buffer + windowed bundle adjustment -> stereo pair
selection -> rectification + semi-global matching -> range image.

A frame whose estimate is not nominal, or that has no image or no stereo partner, gives a
depth frame without depth (all zeros): the pose still moves, nothing enters the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from navcore.config import Mission
from navcore.depth import to_depth_frame
from navcore.estimator.keyframes import Keyframe, KeyframeBuffer
from navcore.estimator.refine import pair_disparity_error_px, refine_window
from navcore.estimator.tracker import FeatureTracker
from navcore.estimator.vio import RangeVio
from navcore.geometry import Intrinsics, pixel_rays, project
from navcore.stereo import StereoMatcher, select_pair
from navcore.timing import StageTimer
from navcore.types import DepthFrame, PoseStamped, SensorFrame


SCORE_STRIDE = 4  # the truth scores sample every 4th pixel of each axis


@dataclass
class FrameReport:
    """What the chain did with one frame (NaN where it does not apply)."""

    t_ns: int
    health: str
    n_tracks: int
    keyframe: bool
    baseline_m: float = math.nan
    valid_fraction: float = math.nan      # of the pair's true overlap
    depth_error_rel: float = math.nan     # median |z - z_true| / z_true
    ba_rms_before_px: float = math.nan
    ba_rms_after_px: float = math.nan
    pair_error_vio_px: float = math.nan      # disparity error the pair's pose error adds,
    pair_error_refined_px: float = math.nan  # with VIO poses and with the refined poses


class StereoDepthChain:
    """One mission's tracker, VIO, keyframes and matcher; `process` one frame at a time."""

    def __init__(self, mission: Mission, intr: Intrinsics, t0_ns: int,
                 T_world_body0: np.ndarray, velocity0_world: np.ndarray):
        self.mission = mission
        self.intr = intr
        self.tracker = FeatureTracker(mission.tracker, intr)
        self.vio = RangeVio(mission.vio, mission.imu, mission.lrf, intr)
        self.vio.start(t0_ns, T_world_body0, velocity0_world)
        self._t0_ns = t0_ns
        self.keyframes = KeyframeBuffer(mission.keyframes, intr)
        self.matcher = StereoMatcher(mission.stereo, intr, mission.stereo_noise)
        self.timer = StageTimer()
        self.reports: list[FrameReport] = []
        self.estimates: list[PoseStamped] = []   # VIO camera poses (navigation)
        self.truths: list[PoseStamped] = []
        self.health: list[str] = []
        self._height_m = math.nan
        self._correction: np.ndarray | None = None  # refined pose @ VIO pose^-1, last BA
        self._window_newest = -1
        self._since_refine = 0
        self._vio_by_t: dict[int, np.ndarray] = {}    # of the keyframes and the last frame
        self._truth_by_t: dict[int, np.ndarray] = {}

    def process(self, frame: SensorFrame) -> DepthFrame:
        """The depth frame of one sensor frame, posed by the refined estimate."""
        with self.timer.stage("track"):
            tracks = self.tracker.track(frame.t_ns, frame.image)
        if frame.t_ns == self._t0_ns:  # the take-off frame: the state the VIO started from
            est = self.vio.estimate
        else:
            with self.timer.stage("vio"):
                est = self.vio.update(frame.t_ns, frame.imu,
                                      None if frame.image is None else tracks, frame.lrf_range_m)
        if math.isfinite(frame.lrf_range_m):
            self._height_m = frame.lrf_range_m
        pose = PoseStamped(frame.t_ns, est.T_world_camera)
        self.estimates.append(pose)
        report = FrameReport(frame.t_ns, est.health, len(tracks.ids), False)
        depth = None
        if est.health == "nominal" and frame.image is not None:
            pose, depth = self._stereo(frame, pose, tracks, report)
        self.reports.append(report)
        self.health.append(est.health)
        if frame.truth is not None:
            self.truths.append(frame.truth)
        self._remember(frame, est.T_world_camera)
        baseline = report.baseline_m if math.isfinite(report.baseline_m) else None
        with self.timer.stage("depth_frame"):
            return self._depth_frame(frame, pose, depth, baseline)

    def _stereo(self, frame: SensorFrame, pose: PoseStamped, tracks, report: FrameReport):
        """Refine the pose with the keyframe window, pair with a keyframe and match."""
        current = Keyframe(frame.t_ns, frame.image, pose, tracks.ids, tracks.uv,
                           frame.lrf_range_m)
        window = self.keyframes.window(current)
        if window and self._refine_due(window):
            with self.timer.stage("refine"):
                ba = refine_window(window, current, self.intr, self.mission.keyframes,
                                   self.mission.vio.pixel_sigma_px)
            if ba.ok:
                self.keyframes.update_poses(ba.poses[:-1])
                self._correction = ba.poses[-1].T_world_camera @ np.linalg.inv(pose.T_world_camera)
                pose = current.pose = ba.poses[-1]
                report.ba_rms_before_px, report.ba_rms_after_px = ba.rms_px_before, ba.rms_px_after
        elif window and self._correction is not None:
            # between refinements: the VIO pose with the last refinement's correction
            pose = current.pose = PoseStamped(pose.t_ns, self._correction @ pose.T_world_camera)
        depth = None
        kfs = self.keyframes.keyframes
        idx = select_pair([k.pose for k in kfs], pose, self._height_m, self.mission.stereo) \
            if kfs and math.isfinite(self._height_m) else None
        if idx is not None:
            ref = kfs[idx]
            with self.timer.stage("stereo"):
                depth, report.baseline_m = self.matcher.depth_image(frame.image, pose,
                                                                    ref.image, ref.pose)
            with self.timer.stage("score"):
                self._score(frame, pose, ref, depth, report)
        with self.timer.stage("keyframes"):
            report.keyframe = self.keyframes.consider(current)
        return pose, depth

    def _remember(self, frame: SensorFrame, T_vio: np.ndarray) -> None:
        """VIO and true poses by time, for scoring pairs; only the keyframes' are kept."""
        keep = {k.t_ns for k in self.keyframes.keyframes} | {frame.t_ns}
        self._vio_by_t = {t: T for t, T in self._vio_by_t.items() if t in keep}
        self._truth_by_t = {t: T for t, T in self._truth_by_t.items() if t in keep}
        self._vio_by_t[frame.t_ns] = T_vio
        if frame.truth is not None:
            self._truth_by_t[frame.t_ns] = frame.truth.T_world_camera

    def _refine_due(self, window: list[Keyframe]) -> bool:
        """Bundle adjustment every `keyframes.refine_every` frames, and whenever the
        window's newest keyframe changed."""
        newest = window[-1].t_ns
        self._since_refine += 1
        if newest != self._window_newest or self._since_refine >= self.mission.keyframes.refine_every:
            self._window_newest, self._since_refine = newest, 0
            return True
        return False

    def _score(self, frame: SensorFrame, pose: PoseStamped, ref: Keyframe, depth: np.ndarray,
               report: FrameReport) -> None:
        """Against the truth (evaluation only): the disparity error the pair's pose error
        adds (VIO and refined poses), and the valid fraction of the true overlap and median
        relative depth error on every `SCORE_STRIDE`-th pixel of each axis."""
        if frame.truth_depth_m is None or frame.truth is None:
            return
        truth_ref = self._truth_by_t[ref.t_ns]
        if math.isfinite(self._height_m):
            report.pair_error_vio_px = pair_disparity_error_px(
                self._vio_by_t[ref.t_ns], self.estimates[-1].T_world_camera, truth_ref,
                frame.truth.T_world_camera, self.intr, self._height_m)
            report.pair_error_refined_px = pair_disparity_error_px(
                ref.pose.T_world_camera, pose.T_world_camera, truth_ref,
                frame.truth.T_world_camera, self.intr, self._height_m)
        s = SCORE_STRIDE
        truth, depth = frame.truth_depth_m[::s, ::s], depth[::s, ::s]
        overlap = true_overlap(frame.truth, frame.truth_depth_m,
                               PoseStamped(ref.t_ns, truth_ref), self.intr, s)
        valid = np.isfinite(depth) & overlap
        report.valid_fraction = float(valid.sum() / max(overlap.sum(), 1))
        if valid.any():
            err = np.abs(depth[valid] - truth[valid]) / truth[valid]
            report.depth_error_rel = float(np.median(err))

    def _depth_frame(self, frame: SensorFrame, pose: PoseStamped, depth: np.ndarray | None,
                     baseline_m: float | None) -> DepthFrame:
        shape = (self.intr.height, self.intr.width)
        d = np.full(shape, np.nan, np.float32) if depth is None else depth
        return to_depth_frame(d, pose, self.intr, truth=frame.truth, baseline_m=baseline_m)

    def summary(self) -> dict:
        """perception.json: drift, attitude error, depth error, valid fraction, BA residuals
        and per-stage timings."""
        from navcore.perception import perception_summary

        return perception_summary(self)


def true_overlap(truth_cur: PoseStamped, depth_true: np.ndarray, truth_ref: PoseStamped,
                 intr: Intrinsics, stride: int = 1) -> np.ndarray:
    """(H // stride, W // stride) bool (rounded up): current pixels [::stride, ::stride]
    whose true terrain point the reference camera sees."""
    rays = pixel_rays(intr)[::stride, ::stride] @ truth_cur.T_world_camera[:3, :3].T
    depth_true = depth_true[::stride, ::stride]
    pts = truth_cur.position + depth_true[..., None] * rays
    uvz = project(truth_ref.T_world_camera, intr, pts.reshape(-1, 3)).reshape(*depth_true.shape, 3)
    u, v, z = uvz[..., 0], uvz[..., 1], uvz[..., 2]
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth_true) & (z > 0) & (u >= 0) & (u <= intr.width - 1) \
            & (v >= 0) & (v <= intr.height - 1)
