"""Range-VIO (paper Section 4, xVIO): IMU, feature tracks and a laser range finder fused in
a gtsam fixed-lag smoother.

States at every camera frame k: X(k) body pose (Pose3, world from body), V(k) velocity in
world [m/s], B(k) IMU biases; CombinedImuFactor between frames (Mars gravity). Features are
explicit landmarks L(s) with Huber-robust projection factors (camera at the body origin,
looking down body -z). A new landmark starts on the ground plane (through the laser point,
its normal fitted to the landmarks in view; no parallax needed) with a weak range prior, so
hover is not singular. The LRF range constrains the distance from the body, along the LRF
axis, to the facet through three landmarks around the laser spot (`range_facet`): metric
scale in hover and in constant-velocity flight.
Landmarks carry the time of their last observation, so the smoother keeps every landmark
still in view and marginalises what left the window: the cost per frame does not grow
with the length of the flight.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, L, V, X

from navcore.config import ImuConfig, LrfConfig, VioConfig
from navcore.errors import InvalidInput
from navcore.estimator.range_facet import (
    laser_spot_px,
    range_facet_factor,
    select_facet,
)
from navcore.geometry import R_BODY_CAMERA, Intrinsics, T_world_camera_from_body
from navcore.types import ImuBatch, PoseStamped

if TYPE_CHECKING:
    from navcore.estimator.tracker import Tracks

log = logging.getLogger(__name__)

Health = Literal["initialising", "nominal", "degraded"]

_HUBER_K = 1.345          # Huber threshold on whitened residuals
_BRIDGE_ACCEL = 0.5       # IMU noise densities over an IMU gap: m/s²/√Hz, rad/s/√Hz
_BRIDGE_GYRO = 0.05
# integration uncertainty [m²/s]: caps the position information of one IMU factor (~1e6
# per frame at 10 Hz); with the exact 1e-8 the pivots span ~1e12 and gtsam's Cholesky
# rejects the window as indeterminate once the vehicle slows to a stop
_INTEGRATION_VAR = 1e-5
_SPOT_NEAREST = 16        # facet candidates: the features nearest the laser spot
_GRID = 4                 # new landmarks are spread over a _GRID x _GRID grid of the image
_PLANE_TRIM = 3.0         # ground-plane fit: outliers beyond 3 robust sigmas
_PLANE_SPREAD = 3.0       # ... and a plane needs its second spread 3 x its thickness
_EPS_S = 1e-6             # margin on the smoother's marginalisation time [s]
# prior sigmas of the first state: roll/pitch come from gravity (sigma from the accel bias),
# yaw and position are given; restart after a failure: looser
_YAW_SIGMA_RAD = np.deg2rad(0.1)
_POS_SIGMA_M = 0.01
_VEL_SIGMA_MPS = 0.05
_RESTART_SIGMAS = (np.deg2rad(2.0), 0.5, 0.5)  # rotation [rad], position [m], velocity [m/s]


@dataclass(frozen=True)
class VioEstimate:
    """State at one camera frame.

    T_world_camera, T_world_body : (4, 4) float64 poses
    velocity_world : (3,) [m/s]; bias_accel : (3,) [m/s²]; bias_gyro : (3,) [rad/s]
    n_tracks : landmarks observed in this frame; reason : why not nominal ("" if nominal)
    """

    t_ns: int
    T_world_camera: np.ndarray
    T_world_body: np.ndarray
    velocity_world: np.ndarray
    bias_accel: np.ndarray
    bias_gyro: np.ndarray
    health: Health
    n_tracks: int
    reason: str


@dataclass
class _Landmark:
    serial: int       # key L(serial) in the smoother
    last_s: float     # time of the last observation [s since start]


@dataclass
class _State:
    pose: gtsam.Pose3
    velocity: np.ndarray
    bias: gtsam.imuBias.ConstantBias


def _preint_params(imu: ImuConfig, accel_density: float, gyro_density: float):
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(imu.gravity)
    eye = np.eye(3)
    p.setAccelerometerCovariance(eye * accel_density**2)
    p.setGyroscopeCovariance(eye * gyro_density**2)
    p.setIntegrationCovariance(eye * _INTEGRATION_VAR)
    p.setBiasAccCovariance(eye * imu.accel_bias_rw**2)
    p.setBiasOmegaCovariance(eye * imu.gyro_bias_rw**2)
    return p


def gravity_attitude(accel_mean_mps2: np.ndarray, yaw_rad: float) -> np.ndarray:
    """(3, 3) R_world_body with the given yaw whose roll and pitch align the mean specific
    force (3,) [m/s²] of a body at rest with world up."""
    fx, fy, fz = accel_mean_mps2
    roll = np.arctan2(fy, fz)
    pitch = np.arctan2(-fx, np.hypot(fy, fz))
    return gtsam.Rot3.Ypr(yaw_rad, pitch, roll).matrix()


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


class RangeVio:
    """Range-VIO over a fixed-lag window of `cfg.lag_s` seconds; `start` once, then `update`
    at every camera frame."""

    def __init__(self, cfg: VioConfig, imu: ImuConfig, lrf: LrfConfig, intr: Intrinsics):
        self.cfg, self.imu_cfg, self.lrf_cfg, self.intr = cfg, imu, lrf, intr
        self._axis_body = np.asarray(lrf.axis_body, dtype=float)
        self._spot_px = laser_spot_px(intr.K(), R_BODY_CAMERA, self._axis_body)
        self._K = gtsam.Cal3_S2(intr.f, intr.f, 0.0, intr.cx, intr.cy)
        self._body_P_camera = gtsam.Pose3(gtsam.Rot3(R_BODY_CAMERA), np.zeros(3))
        self._params = _preint_params(imu, imu.accel_noise_density, imu.gyro_noise_density)
        self._bridge_params = _preint_params(imu, max(_BRIDGE_ACCEL, imu.accel_noise_density),
                                             max(_BRIDGE_GYRO, imu.gyro_noise_density))
        self._huber = gtsam.noiseModel.mEstimator.Huber.Create(_HUBER_K)
        self._pixel_noise = gtsam.noiseModel.Robust.Create(
            self._huber, gtsam.noiseModel.Isotropic.Sigma(2, cfg.pixel_sigma_px))
        self._t_ns: int | None = None

    # ------------------------------------------------------------------ public
    def start(self, t_ns: int, T_world_body_prior: np.ndarray,
              velocity_world: np.ndarray | None = None) -> None:
        """Begin at `t_ns` with the known take-off pose (position and yaw used; roll and
        pitch are estimated from gravity during the first `cfg.init_frames` frames) and
        velocity (3,) [m/s] (None: at rest)."""
        T = np.asarray(T_world_body_prior, dtype=float)
        v = np.zeros(3) if velocity_world is None else np.asarray(velocity_world, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InvalidInput("T_world_body_prior", T.shape, "must be a finite (4, 4) pose")
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise InvalidInput("velocity_world", v.shape, "must be a finite (3,) vector")
        self._t0_ns, self._t_ns = int(t_ns), int(t_ns)
        self._prior_T, self._prior_v = T, v
        self._init_accel: list[np.ndarray] | None = []
        self._init_gyro: list[np.ndarray] = []
        self._init_count = 0
        self._state = _State(gtsam.Pose3(T), v.copy(), gtsam.imuBias.ConstantBias())
        self._landmarks: dict[int, _Landmark] = {}
        self._rejected: set[int] = set()
        self._serial = 0
        self._k = -1
        self._last_sample: tuple[int, np.ndarray, np.ndarray] | None = None
        self._last_range_s = 0.0   # time of the last range facet [s]
        self._range_misses = 0     # frames since
        self._plane: tuple[np.ndarray, np.ndarray] | None = None
        self._smoother: gtsam.IncrementalFixedLagSmoother | None = None
        self._estimate = self._make_estimate(int(t_ns), "initialising", 0, "not started")

    def update(self, t_ns: int, imu: ImuBatch, tracks: Tracks | None,
               lrf_range_m: float) -> VioEstimate:
        """Fuse one camera frame: IMU samples in (previous frame, t_ns], the tracks of the
        image (None: image dropped) and the LRF range [m] (NaN: dropout)."""
        self._validate(t_ns, imu, tracks, lrf_range_m)
        imu = _finite_samples(imu)
        reasons: list[str] = []
        if self._init_accel is not None and not self._gravity_ready(imu):
            self._t_ns = int(t_ns)
            self._store_last_sample(imu)
            n = len(tracks.ids) if tracks is not None else 0
            self._estimate = self._make_estimate(
                int(t_ns), "initialising", n,
                f"levelling from gravity ({self._init_count}/{self.cfg.init_frames} frames)")
            return self._estimate
        graph, values, stamps = self._new_state(int(t_ns), imu, reasons)
        t_s = self._seconds(t_ns)
        self._t_ns = int(t_ns)
        self._update_plane(lrf_range_m, values.atPose3(X(self._k)), t_s)
        obs_ids, obs_uv, facet = np.zeros(0, np.int64), np.zeros((0, 2)), False
        if tracks is None:
            reasons.append("image dropped")
        else:
            obs_ids, obs_uv = self._add_tracks(graph, values, stamps, tracks, t_s)
            facet = self._add_facet(graph, obs_ids, obs_uv, lrf_range_m, t_s)
        n_used = 0
        if self._solve(graph, values, stamps, reasons):
            n_used = len(obs_ids) - self._reject_outliers(obs_ids, obs_uv)
            self._fit_plane(obs_ids)
        if n_used < self.cfg.min_tracks:
            reasons.append(f"few tracks ({n_used} < {self.cfg.min_tracks})")
        self._range_misses = 0 if facet else self._range_misses + 1
        if self._range_misses >= 2 and t_s - self._last_range_s > self.cfg.max_gap_s:
            reasons.append(f"no range facet for {t_s - self._last_range_s:.2f} s")
        self._estimate = self._make_estimate(int(t_ns), "degraded" if reasons else "nominal",
                                             n_used, "; ".join(reasons))
        return self._estimate

    @property
    def estimate(self) -> VioEstimate:
        """The latest estimate (after `start`: the take-off state, initialising)."""
        return self._estimate

    def pose(self) -> PoseStamped:
        """The latest camera pose."""
        return PoseStamped(self._estimate.t_ns, self._estimate.T_world_camera)

    # ------------------------------------------------------------------ input
    def _validate(self, t_ns: int, imu: ImuBatch, tracks: Tracks | None, lrf: float) -> None:
        if self._t_ns is None:
            raise InvalidInput("t_ns", t_ns, "call start() before update()")
        if t_ns <= self._t_ns:
            raise InvalidInput("t_ns", t_ns, f"must increase (previous frame {self._t_ns})")
        t = np.asarray(imu.t_ns)
        n = t.shape[0]
        if imu.accel_mps2.shape != (n, 3) or imu.gyro_radps.shape != (n, 3):
            raise InvalidInput("imu", (imu.accel_mps2.shape, imu.gyro_radps.shape),
                               f"accel and gyro must be ({n}, 3)")
        if n and (np.any(np.diff(t) <= 0) or t[0] <= self._t_ns or t[-1] > t_ns):
            raise InvalidInput("imu.t_ns", (int(t[0]), int(t[-1])),
                               f"must increase within ({self._t_ns}, {t_ns}]")
        if tracks is not None and np.asarray(tracks.uv).shape != (len(tracks.ids), 2):
            raise InvalidInput("tracks.uv", np.asarray(tracks.uv).shape,
                               f"must be ({len(tracks.ids)}, 2)")
        if lrf < 0:
            raise InvalidInput("lrf_range_m", lrf, "must be >= 0 or NaN")

    def _seconds(self, t_ns: int) -> float:
        return (int(t_ns) - self._t0_ns) * 1e-9

    # ------------------------------------------------------------------ initialisation
    def _gravity_ready(self, imu: ImuBatch) -> bool:
        """Collects the frame's samples; True once `cfg.init_frames` frames are in."""
        self._init_accel.append(imu.accel_mps2)
        self._init_gyro.append(imu.gyro_radps)
        self._init_count += 1
        n_samples = sum(len(a) for a in self._init_accel)
        return self._init_count >= self.cfg.init_frames and n_samples >= 2

    def _initial_state(self, t_ns: int) -> _State:
        accel = np.concatenate(self._init_accel).mean(axis=0)
        gyro = np.concatenate(self._init_gyro).mean(axis=0)
        self._init_accel = None
        R = gravity_attitude(accel, _yaw(self._prior_T[:3, :3]))
        p = self._prior_T[:3, 3] + self._prior_v * self._seconds(t_ns)
        return _State(gtsam.Pose3(gtsam.Rot3(R), p), self._prior_v.copy(),
                      gtsam.imuBias.ConstantBias(np.zeros(3), gyro))

    # ------------------------------------------------------------------ IMU
    def _store_last_sample(self, imu: ImuBatch) -> None:
        if len(imu):
            self._last_sample = (int(imu.t_ns[-1]), imu.accel_mps2[-1], imu.gyro_radps[-1])

    def _preintegrate(self, t_ns: int, imu: ImuBatch):
        """Preintegrated measurements from the previous frame to t_ns (midpoint rule,
        the last sample held to the frame time) and the longest gap between samples [s]."""
        prev = self._last_sample
        t = np.concatenate([[prev[0] if prev else self._t_ns], imu.t_ns, [t_ns]]).astype(np.int64)
        acc = np.vstack([prev[1] if prev else np.zeros(3), imu.accel_mps2])
        gyr = np.vstack([prev[2] if prev else np.zeros(3), imu.gyro_radps])
        if prev is None:  # nothing before the first sample: hold it backwards
            acc[0], gyr[0] = acc[min(1, len(acc) - 1)], gyr[min(1, len(gyr) - 1)]
        gap_s = float(np.diff(t).max()) * 1e-9
        params = self._bridge_params if gap_s > self.cfg.max_gap_s else self._params
        pim = gtsam.PreintegratedCombinedMeasurements(params, self._state.bias)
        t[0] = max(t[0], self._t_ns)  # integrate from the previous frame on
        acc_mid = np.vstack([0.5 * (acc[:-1] + acc[1:]), acc[-1:]])
        gyr_mid = np.vstack([0.5 * (gyr[:-1] + gyr[1:]), gyr[-1:]])
        for dt_ns, a, w in zip(np.diff(t), acc_mid, gyr_mid):
            if dt_ns > 0:
                pim.integrateMeasurement(a, w, dt_ns * 1e-9)
        self._store_last_sample(imu)
        return pim, gap_s

    def _new_state(self, t_ns: int, imu: ImuBatch, reasons: list[str]):
        """Factors and initial values of the state at this frame: an IMU factor from the
        previous state, or priors when the smoother (re)starts."""
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        t_s = self._seconds(t_ns)
        if self._smoother is None:
            state = self._initial_state(t_ns)
            self._store_last_sample(imu)
            self._last_range_s = t_s
            sigmas = (self.imu_cfg.accel_bias_sigma / self.imu_cfg.gravity, _POS_SIGMA_M,
                      _VEL_SIGMA_MPS)
            self._begin(graph, state, sigmas, yaw_sigma=_YAW_SIGMA_RAD)
        else:
            pim, gap_s = self._preintegrate(t_ns, imu)
            if gap_s > self.cfg.max_gap_s:
                reasons.append(f"imu gap {gap_s:.2f} s")
            nav = pim.predict(gtsam.NavState(self._state.pose, self._state.velocity),
                              self._state.bias)
            state = _State(nav.pose(), nav.velocity(), self._state.bias)
            if t_s - self._seconds(self._t_ns) >= self.cfg.lag_s - _EPS_S:
                reasons.append("restart after a gap longer than the window")
                self._begin(graph, state, _RESTART_SIGMAS, yaw_sigma=_RESTART_SIGMAS[0])
            else:
                self._k += 1
                k = self._k
                graph.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1),
                                                  B(k), pim))
        k = self._k
        values.insert(X(k), state.pose)
        values.insert(V(k), state.velocity)
        values.insert(B(k), state.bias)
        stamps = {X(k): t_s, V(k): t_s, B(k): t_s}
        self._state = state
        return graph, values, stamps

    def _begin(self, graph: gtsam.NonlinearFactorGraph, state: _State,
               sigmas: tuple[float, float, float], yaw_sigma: float) -> None:
        """A fresh smoother whose first state is `state` with prior sigmas (tilt [rad],
        position [m], velocity [m/s]); landmarks start afresh."""
        self._smoother = self._new_smoother()
        self._landmarks.clear()
        self._k += 1
        k = self._k
        tilt, pos, vel = sigmas
        pose_sigmas = np.array([tilt, tilt, yaw_sigma, pos, pos, pos])
        graph.add(gtsam.PriorFactorPose3(X(k), state.pose,
                                         gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas)))
        graph.add(gtsam.PriorFactorVector(V(k), state.velocity,
                                          gtsam.noiseModel.Isotropic.Sigma(3, vel)))
        bias_sigmas = np.r_[np.full(3, self.imu_cfg.accel_bias_sigma),
                            np.full(3, self.imu_cfg.gyro_bias_sigma)]
        graph.add(gtsam.PriorFactorConstantBias(B(k), state.bias,
                                                gtsam.noiseModel.Diagonal.Sigmas(bias_sigmas)))

    # ------------------------------------------------------------------ vision and range
    def _update_plane(self, lrf_range_m: float, pose: gtsam.Pose3, t_s: float) -> None:
        """Ground plane at the laser point (normal: world up, or the last fitted one)."""
        if not np.isfinite(lrf_range_m) or lrf_range_m > self.lrf_cfg.max_range_m:
            return
        point = pose.translation() + lrf_range_m * (pose.rotation().matrix() @ self._axis_body)
        normal = self._plane[1] if self._plane is not None else np.array([0.0, 0.0, 1.0])
        self._plane = (point, normal)

    def _add_tracks(self, graph, values, stamps, tracks: Tracks,
                    t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Projection factors for the tracks at this frame; new landmarks on the ground
        plane with a weak range prior. Returns the ids (M,) and pixels (M, 2) [px] of the
        landmarks observed."""
        horizon = t_s - self.cfg.lag_s + _EPS_S
        for tid in [tid for tid, lm in self._landmarks.items() if lm.last_s < horizon]:
            del self._landmarks[tid]  # marginalised (or about to be) by the smoother
        ids = np.asarray(tracks.ids, dtype=np.int64)
        uv = np.asarray(tracks.uv, dtype=np.float64)
        self._rejected.intersection_update(ids.tolist())
        keep = np.isfinite(uv).all(axis=1) & ~np.isin(ids, list(self._rejected))
        known = keep & np.isin(ids, list(self._landmarks))
        new = self._spread(uv, known, np.flatnonzero(keep & ~known),
                           self.cfg.max_landmarks - int(known.sum()))
        new = np.union1d(new, self._near_spot(uv, keep, known))
        self._create_landmarks(graph, values, ids[new], uv[new])
        used = keep & np.isin(ids, list(self._landmarks))
        k = self._k
        for tid, m in zip(ids[used].tolist(), uv[used]):
            lm = self._landmarks[tid]
            graph.add(gtsam.GenericProjectionFactorCal3_S2(
                m, self._pixel_noise, X(k), L(lm.serial), self._K, self._body_P_camera))
            lm.last_s = t_s
            stamps[L(lm.serial)] = t_s
        return ids[used], uv[used]

    def _spread(self, uv: np.ndarray, used: np.ndarray, candidates: np.ndarray,
                room: int) -> np.ndarray:
        """Up to `room` of the candidate rows (M,) of pixels uv (N, 2) [px], taken where a
        4 x 4 grid of the image holds the fewest `used` (N,) bool features; within a cell
        the ones nearest the laser spot first."""
        if room <= 0 or not len(candidates):
            return candidates[:0]
        cols = np.clip((uv[:, 0] * _GRID // self.intr.width).astype(int), 0, _GRID - 1)
        rows = np.clip((uv[:, 1] * _GRID // self.intr.height).astype(int), 0, _GRID - 1)
        cell = rows * _GRID + cols
        occupancy = np.bincount(cell[used], minlength=_GRID * _GRID)
        spot_dist = np.hypot(*(uv[candidates] - self._spot_px).T)
        order = np.lexsort((spot_dist, cell[candidates]))
        c = cell[candidates][order]
        rank = np.arange(len(c)) - np.searchsorted(c, c)  # position within the cell
        return candidates[order[np.argsort(occupancy[c] + rank, kind="stable")][:room]]

    def _near_spot(self, uv: np.ndarray, usable: np.ndarray, known: np.ndarray) -> np.ndarray:
        """Rows of the new features among the `_SPOT_NEAREST` usable ones (N,) bool nearest
        the laser spot: landmarks beyond `max_landmarks`, so that the range facet stays
        small."""
        rows = np.flatnonzero(usable)
        nearest = rows[np.argsort(np.hypot(*(uv[rows] - self._spot_px).T))[:_SPOT_NEAREST]]
        return nearest[~known[nearest]]

    def _create_landmarks(self, graph, values, ids: np.ndarray, uv: np.ndarray) -> None:
        """New landmarks where the feature rays (N,) meet the ground plane."""
        if not len(ids) or self._plane is None:
            return
        pose = values.atPose3(X(self._k))
        R_wc = pose.rotation().matrix() @ R_BODY_CAMERA
        c = pose.translation()
        rays = np.column_stack([(uv - [self.intr.cx, self.intr.cy]) / self.intr.f,
                                np.ones(len(uv))]) @ R_wc.T
        p0, n = self._plane
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = ((p0 - c) @ n) / (rays @ n)
        rng = lam * np.linalg.norm(rays, axis=1)
        ok = np.isfinite(rng) & (rng > 0) & (rng < 2 * self.lrf_cfg.max_range_m)
        points = c + lam[:, None] * rays
        for tid, p, r in zip(ids[ok].tolist(), points[ok], rng[ok]):
            s = self._serial
            self._serial += 1
            values.insert(L(s), gtsam.Point3(p))
            noise = gtsam.noiseModel.Isotropic.Sigma(1, self.cfg.depth_prior_ratio * r)
            graph.add(gtsam.RangeFactor3D(X(self._k), L(s), float(r), noise))
            self._landmarks[tid] = _Landmark(s, -np.inf)

    def _add_facet(self, graph, obs_ids: np.ndarray, obs_uv: np.ndarray, lrf_range_m: float,
                   t_s: float) -> bool:
        """The range factor on the smallest facet around the laser spot, its sigma grown by
        the facet's size; returns whether there was one (False: no range or no facet)."""
        if not np.isfinite(lrf_range_m) or lrf_range_m > self.lrf_cfg.max_range_m:
            return False
        pick = select_facet(obs_uv, self._spot_px, nearest=_SPOT_NEAREST)
        if pick is None:
            return False
        keys = tuple(L(self._landmarks[t].serial) for t in obs_ids[pick].tolist())
        # the plane misses a curved terrain by ~ curvature * reach² at the spot
        reach_m = np.hypot(*(obs_uv[pick] - self._spot_px).T).max() * lrf_range_m / self.intr.f
        sigma = np.hypot(self.cfg.range_sigma_m, self.cfg.facet_curvature_per_m * reach_m**2)
        noise = gtsam.noiseModel.Robust.Create(self._huber,
                                               gtsam.noiseModel.Isotropic.Sigma(1, sigma))
        graph.add(range_facet_factor(X(self._k), keys, float(lrf_range_m), self._axis_body,
                                     noise))
        self._last_range_s = t_s
        return True

    def _fit_plane(self, obs_ids: np.ndarray) -> None:
        """The ground plane takes the normal of the least-squares plane through the solved
        landmarks observed now (N,), refitted without those farther than
        `_PLANE_TRIM` x 1.4826 x the median distance; kept when fewer than
        `cfg.min_tracks` remain, their spread is no plane, or the fit is steeper than 60°.
        Not the facet's normal: near the laser spot a descent or a hover gives no parallax,
        so the facet's tilt is unobserved and would start new landmarks metres off."""
        ids = [t for t in obs_ids.tolist() if t in self._landmarks]
        if self._plane is None or len(ids) < self.cfg.min_tracks:
            return
        pts = np.array([self._values.atPoint3(L(self._landmarks[t].serial)) for t in ids])
        centre, _, n = _plane_fit(pts)
        dist = np.abs((pts - centre) @ n)
        pts = pts[dist <= _PLANE_TRIM * 1.4826 * np.median(dist) + 1e-9]
        if len(pts) < self.cfg.min_tracks:
            return
        _, spread, n = _plane_fit(pts)
        if spread[1] >= _PLANE_SPREAD * spread[2] and n[2] >= 0.5:
            self._plane = (self._plane[0], n)

    # ------------------------------------------------------------------ solve
    def _new_smoother(self) -> gtsam.IncrementalFixedLagSmoother:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(0.01)
        params.relinearizeSkip = 1
        params.findUnusedFactorSlots = True
        return gtsam.IncrementalFixedLagSmoother(self.cfg.lag_s, params)

    def _solve(self, graph, values, stamps, reasons: list[str]) -> bool:
        """One smoother update; on a solver failure, a restart at the predicted state."""
        try:
            self._smoother.update(graph, values, stamps)
            est = self._smoother.calculateEstimate()
        except RuntimeError as err:
            log.warning("smoother failed (%s); restarting at the predicted state",
                        str(err).split("\n", 1)[0])
            reasons.append("restart after a solver failure")
            self._restart_here()
            return False
        k = self._k
        self._state = _State(est.atPose3(X(k)), est.atVector(V(k)), est.atConstantBias(B(k)))
        self._values = est
        return True

    def _restart_here(self) -> None:
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        state = self._state
        self._begin(graph, state, _RESTART_SIGMAS, yaw_sigma=_RESTART_SIGMAS[0])
        k = self._k
        values.insert(X(k), state.pose)
        values.insert(V(k), state.velocity)
        values.insert(B(k), state.bias)
        t_s = self._seconds(self._t_ns)
        self._smoother.update(graph, values, {X(k): t_s, V(k): t_s, B(k): t_s})
        self._values = self._smoother.calculateEstimate()

    def _reject_outliers(self, obs_ids: np.ndarray, obs_uv: np.ndarray) -> int:
        """Drops landmarks observed now whose reprojection error exceeds `cfg.outlier_px`
        or that lie behind the camera; returns how many."""
        if not len(obs_ids):
            return 0
        pts = np.array([self._values.atPoint3(L(self._landmarks[t].serial))
                        for t in obs_ids.tolist()])
        T_cw = np.linalg.inv(T_world_camera_from_body(self._state.pose.rotation().matrix(),
                                                       self._state.pose.translation()))
        pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            pred = self.intr.f * pc[:, :2] / pc[:, 2:3] + [self.intr.cx, self.intr.cy]
        bad = ~(np.hypot(*(pred - obs_uv).T) <= self.cfg.outlier_px) | (pc[:, 2] <= 0)
        for tid in obs_ids[bad].tolist():
            del self._landmarks[tid]
            self._rejected.add(tid)
        return int(bad.sum())

    # ------------------------------------------------------------------ output
    def _make_estimate(self, t_ns: int, health: Health, n_tracks: int, reason: str) -> VioEstimate:
        if health == "initialising":
            T_wb = self._prior_T.copy()
            T_wb[:3, 3] = self._prior_T[:3, 3] + self._prior_v * self._seconds(t_ns)
        else:
            T_wb = self._state.pose.matrix()
        bias = self._state.bias
        return VioEstimate(t_ns, T_world_camera_from_body(T_wb[:3, :3], T_wb[:3, 3]), T_wb,
                           np.array(self._state.velocity, dtype=float),
                           np.array(bias.accelerometer()), np.array(bias.gyroscope()),
                           health, n_tracks, reason)


def _plane_fit(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares plane of points (N, 3) [m]: centroid (3,) [m], rms spreads (3,) [m]
    along its principal axes (the last one across the plane), unit normal (3,) pointing up."""
    centre = points.mean(axis=0)
    _, sv, vt = np.linalg.svd(points - centre, full_matrices=False)
    return centre, sv / np.sqrt(len(points)), vt[2] * np.sign(vt[2][2] or 1.0)


def _finite_samples(imu: ImuBatch) -> ImuBatch:
    """The batch without samples holding NaN or inf (treated as missing)."""
    ok = np.isfinite(imu.accel_mps2).all(axis=1) & np.isfinite(imu.gyro_radps).all(axis=1)
    if ok.all():
        return imu
    log.debug("dropping %d non-finite IMU samples", int((~ok).sum()))
    return ImuBatch(np.asarray(imu.t_ns)[ok], imu.accel_mps2[ok], imu.gyro_radps[ok])
