"""Camera pose refinement (paper Section 4): a windowed bundle adjustment over the keyframes
of the window and the current image, with the VIO poses as priors.

gtsam's Pose3 is the camera pose T_world_camera here (camera x right, y down, z forward, as
gtsam's pinhole model)."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from navcore.config import KeyframeConfig
from navcore.errors import InvalidInput
from navcore.estimator.keyframes import Keyframe
from navcore.geometry import Intrinsics, pixel_rays, project
from navcore.types import PoseStamped

log = logging.getLogger(__name__)

HUBER_K = 1.345  # Huber threshold on the whitened residual (95 % efficiency)
FACET_POINTS = 8  # landmarks nearest the image centre that carry an LRF range
FACET_RADIUS = 0.08  # ... within this fraction of the image width of the principal point
# stop when an iteration lowers the error by less than this fraction: the last steps of
# the default 1e-5 change chi² by << 1 (no visible pose change) and cost half the time
RELATIVE_ERROR_TOL = 1e-3


@dataclass(frozen=True)
class RefineResult:
    """Outcome of `refine_window`.

    poses : refined camera poses, the window keyframes then the current image (the priors
        unchanged when not `ok`)
    rms_px_before, rms_px_after : RMS reprojection error [px] of the observations in the
        graph at the initial and at the refined values
    n_points, n_observations : landmarks and projection factors in the graph
    iterations : Levenberg-Marquardt iterations run
    ok : enough landmarks (>= cfg.min_tracked) and the optimiser neither raised nor
        increased the error
    """

    poses: list[PoseStamped]
    rms_px_before: float
    rms_px_after: float
    n_points: int
    n_observations: int
    iterations: int
    ok: bool


@dataclass(frozen=True)
class _Observations:
    """Feature observations of the frames: point index (M,), frame index (M,), uv (M, 2)."""

    point: np.ndarray
    frame: np.ndarray
    uv: np.ndarray
    n_points: int


def _gather(frames: Sequence[Keyframe]) -> _Observations:
    """Observations of the features seen in >= 2 frames (one per frame and id)."""
    ids, frame, uv = [], [], []
    for j, kf in enumerate(frames):
        if kf.ids.shape[0] != kf.uv.shape[0]:
            raise InvalidInput("uv", kf.uv.shape, f"frame {kf.t_ns} has {kf.ids.shape[0]} ids")
        kf_ids, first = np.unique(kf.ids, return_index=True)
        ids.append(kf_ids)
        frame.append(np.full(kf_ids.shape, j))
        uv.append(np.asarray(kf.uv, np.float64)[first])
    ids, frame, uv = np.concatenate(ids), np.concatenate(frame), np.concatenate(uv)
    _, point, counts = np.unique(ids, return_inverse=True, return_counts=True)
    keep = counts[point] >= 2
    remap = np.cumsum(counts >= 2) - 1
    return _Observations(remap[point[keep]], frame[keep], uv[keep], int(np.sum(counts >= 2)))


def _camera_from_world(T_world_camera: np.ndarray) -> np.ndarray:
    """(F, 3, 4) [R | t] mapping world into camera coordinates, from (F, 4, 4) poses."""
    R = T_world_camera[:, :3, :3].transpose(0, 2, 1)
    t = -R @ T_world_camera[:, :3, 3, None]
    return np.concatenate([R, t], axis=2)


def _dlt_terms(obs: _Observations, Rt: np.ndarray, intr: Intrinsics,
               centre: np.ndarray) -> np.ndarray:
    """(M, 4, 4) contribution AᵀA of each observation's two linear DLT rows (normalised
    image coordinates, world shifted by `centre` (3,) for conditioning)."""
    xn = (obs.uv - (intr.cx, intr.cy)) / intr.f
    P = Rt[obs.frame].copy()  # (M, 3, 4)
    P[:, :, 3] += P[:, :, :3] @ centre
    rows = np.stack([xn[:, :1] * P[:, 2] - P[:, 0], xn[:, 1:] * P[:, 2] - P[:, 1]], axis=1)
    return np.einsum("mri,mrj->mij", rows, rows)


def _triangulate(obs: _Observations, terms: np.ndarray, centre: np.ndarray,
                 use: np.ndarray) -> np.ndarray:
    """(P, 3) world points by linear DLT over the observations marked `use` (M,) bool, all
    points at once (NaN where fewer than two are used)."""
    normal = np.zeros((obs.n_points, 4, 4))
    np.add.at(normal, obs.point[use], terms[use])
    X = np.linalg.eigh(normal)[1][:, :, 0]  # eigenvector of the smallest eigenvalue
    n_used = np.bincount(obs.point, weights=use, minlength=obs.n_points)
    with np.errstate(divide="ignore", invalid="ignore"):
        points = X[:, :3] / X[:, 3:] + centre
    points[n_used < 2] = np.nan
    return points


def _reprojection(obs: _Observations, Rt: np.ndarray, intr: Intrinsics,
                  points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reprojection error (M,) [px] and depth (M,) [m] of every observation."""
    pc = np.einsum("mij,mj->mi", Rt[obs.frame, :, :3], points[obs.point]) + Rt[obs.frame, :, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = intr.f * pc[:, :2] / pc[:, 2:] + (intr.cx, intr.cy)
    return np.linalg.norm(uv - obs.uv, axis=1), pc[:, 2]


def _parallax_deg(obs: _Observations, centres: np.ndarray, points: np.ndarray,
                  use: np.ndarray) -> np.ndarray:
    """(P,) largest angle [deg] between the rays of a point's used observations."""
    rays = np.zeros((obs.n_points, centres.shape[0], 3))
    d = points[obs.point] - centres[obs.frame]
    rays[obs.point, obs.frame] = use[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True)
    dots = np.einsum("pik,pjk->pij", rays, rays)
    present = np.any(rays != 0, axis=2)
    dots[~(present[:, :, None] & present[:, None, :])] = 1.0
    return np.degrees(np.arccos(np.clip(dots.min(axis=(1, 2)), -1.0, 1.0)))


def _inliers(obs: _Observations, Rt: np.ndarray, intr: Intrinsics, points: np.ndarray,
             max_reproj_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Observations (M,) bool that reproject within `max_reproj_px` in front of the camera,
    and their error (M,) [px] (inf for the others)."""
    err, depth = _reprojection(obs, Rt, intr, points)
    inlier = (err <= max_reproj_px) & (depth > 0)
    return inlier, np.where(inlier, err, np.inf)


def _initial_points(obs: _Observations, T_world_camera: np.ndarray, intr: Intrinsics,
                    cfg: KeyframeConfig) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated points (P, 3) and the observations kept (M,) bool.

    Each pair of frames proposes every point it sees by two-view DLT; a point keeps the
    proposal with the most observations reprojecting within cfg.max_reproj_px (ties: the
    smallest error sum), is triangulated again from those, and is dropped when left with
    fewer than two, or seen under less than cfg.min_parallax_deg of parallax."""
    n_frames = T_world_camera.shape[0]
    Rt = _camera_from_world(T_world_camera)
    centre = T_world_camera[:, :3, 3].mean(axis=0)
    terms = _dlt_terms(obs, Rt, intr, centre)
    best = np.full((obs.n_points, 3), np.nan)
    best_score = np.full(obs.n_points, -np.inf)
    for a in range(n_frames):
        for b in range(a + 1, n_frames):
            points = _triangulate(obs, terms, centre, (obs.frame == a) | (obs.frame == b))
            inlier, err = _inliers(obs, Rt, intr, points, cfg.max_reproj_px)
            count = np.bincount(obs.point, weights=inlier, minlength=obs.n_points)
            err_sum = np.bincount(obs.point, weights=np.where(inlier, err, 0.0),
                                  minlength=obs.n_points)
            score = count - err_sum / (err_sum + 1.0)  # error only breaks ties of count
            better = score > best_score
            best[better], best_score[better] = points[better], score[better]
    use, _ = _inliers(obs, Rt, intr, best, cfg.max_reproj_px)
    points = _triangulate(obs, terms, centre, use)
    use, _ = _inliers(obs, Rt, intr, points, cfg.max_reproj_px)
    n_used = np.bincount(obs.point, weights=use, minlength=obs.n_points)
    parallax = _parallax_deg(obs, T_world_camera[:, :3, 3], points, use)
    good = (n_used >= 2) & (parallax >= cfg.min_parallax_deg)
    return points, use & good[obs.point]


def _lrf_ranges(obs: _Observations, use: np.ndarray, T_world_camera: np.ndarray,
                points: np.ndarray, intr: Intrinsics, ranges_m: np.ndarray
                ) -> list[tuple[int, int, float, float]]:
    """LRF range constraints (frame, point, range to the point [m], weight share).

    The LRF (along the optical axis) measures the depth of the terrain at the principal
    point. In each frame with a finite range the landmarks nearest the image centre form a
    facet: the plane 1/z = a + b x/z + c y/z fitted to them in the initial structure gives
    the centre depth 1/a, and each landmark's range is the LRF range scaled by its
    distance over that depth (a ratio the scale of the structure leaves unchanged). The
    weight share |p| sqrt(n) / z_centre scales the sigma so that one reading spread over n
    landmarks counts once."""
    Rt = _camera_from_world(T_world_camera)
    constraints = []
    for j in np.flatnonzero(np.isfinite(ranges_m) & (ranges_m > 0)):
        sel = np.flatnonzero(use & (obs.frame == j))
        r_px = np.linalg.norm(obs.uv[sel] - (intr.cx, intr.cy), axis=1)
        near = r_px <= FACET_RADIUS * intr.width
        sel = sel[near][np.argsort(r_px[near])][:FACET_POINTS]
        pc = points[obs.point[sel]] @ Rt[j, :, :3].T + Rt[j, :, 3]
        A = np.c_[np.ones(len(sel)), pc[:, :2] / pc[:, 2:]]
        if len(sel) < 3 or np.linalg.matrix_rank(A, tol=1e-3) < 3:
            continue
        a = np.linalg.lstsq(A, 1.0 / pc[:, 2], rcond=None)[0][0]
        if not a > 0:
            continue
        ratio = np.linalg.norm(pc, axis=1) * a
        share = ratio * math.sqrt(len(sel))
        constraints += [(int(j), int(p), float(ranges_m[j] * q), float(w))
                        for p, q, w in zip(obs.point[sel], ratio, share)]
    return constraints


def _robust(sigma: float, dim: int) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(HUBER_K),
                                          gtsam.noiseModel.Isotropic.Sigma(dim, sigma))


def _graph(obs: _Observations, use: np.ndarray, priors: np.ndarray, points: np.ndarray,
           intr: Intrinsics, pixel_sigma_px: float, prior_sigmas: np.ndarray,
           ranges: list[tuple[int, int, float, float]], lrf_sigma_m: float
           ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """A pose prior per frame, projection factors of the used observations and range
    factors of the LRF constraints (both under a Huber loss)."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    K = gtsam.Cal3_S2(intr.f, intr.f, 0.0, intr.cx, intr.cy)
    pixel_noise = _robust(pixel_sigma_px, 2)
    prior_noise = gtsam.noiseModel.Diagonal.Sigmas(prior_sigmas)
    for j, T in enumerate(priors):
        pose = gtsam.Pose3(T)
        graph.add(gtsam.PriorFactorPose3(gtsam.symbol("x", j), pose, prior_noise))
        values.insert(gtsam.symbol("x", j), pose)
    for p in np.unique(obs.point[use]).tolist():
        values.insert(gtsam.symbol("l", p), points[p])
    for p, j, uv in zip(obs.point[use].tolist(), obs.frame[use].tolist(), obs.uv[use]):
        graph.add(gtsam.GenericProjectionFactorCal3_S2(
            uv, pixel_noise, gtsam.symbol("x", j), gtsam.symbol("l", p), K, False, False))
    for j, p, range_m, share in ranges:
        graph.add(gtsam.RangeFactor3D(gtsam.symbol("x", j), gtsam.symbol("l", p), range_m,
                                      _robust(lrf_sigma_m * share, 1)))
    return graph, values


def _rms_px(obs: _Observations, use: np.ndarray, T_world_camera: np.ndarray,
            points: np.ndarray, intr: Intrinsics) -> float:
    err, _ = _reprojection(obs, _camera_from_world(T_world_camera), intr, points)
    return float(np.sqrt(np.mean(err[use] ** 2))) if use.any() else math.nan


def _optimise(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
              max_iterations: int) -> tuple[gtsam.Values, int] | None:
    """Levenberg-Marquardt result and its iterations; None when it raises or the error grew."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(RELATIVE_ERROR_TOL)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    try:
        result = optimizer.optimize()
    except RuntimeError as exc:  # an indeterminate system or a cheirality failure
        log.warning("refine: optimiser failed (%s)", exc)
        return None
    if not graph.error(result) <= graph.error(values):
        return None
    return result, int(optimizer.iterations())


def _check_sigmas(**sigmas: float) -> None:
    for name, value in sigmas.items():
        if not (math.isfinite(value) and value > 0):
            raise InvalidInput(name, value, "must be a finite sigma > 0")


def refine_window(keyframes: Sequence[Keyframe], current: Keyframe, intr: Intrinsics,
                  cfg: KeyframeConfig, pixel_sigma_px: float = 1.0,
                  prior_sigma_rot_deg: float = 1.0,
                  prior_sigma_pos_m: float = 0.2) -> RefineResult:
    """Bundle-adjust the camera poses of `keyframes` and `current` with the features seen in
    at least two of them; each VIO pose is a prior (sigmas [deg], [m] per axis), each
    observation a projection factor with `pixel_sigma_px` [px] noise and each finite LRF
    range a few range factors (`_lrf_ranges`), all but the priors under a Huber loss."""
    _check_sigmas(pixel_sigma_px=pixel_sigma_px, prior_sigma_rot_deg=prior_sigma_rot_deg,
                  prior_sigma_pos_m=prior_sigma_pos_m)
    frames = [*keyframes, current]
    priors = np.stack([kf.pose.T_world_camera for kf in frames]).astype(np.float64)
    obs = _gather(frames)
    points, use = _initial_points(obs, priors, intr, cfg)
    kept = np.unique(obs.point[use])
    rms_before = _rms_px(obs, use, priors, points, intr)
    failed = RefineResult([kf.pose for kf in frames], rms_before, rms_before, kept.size,
                          int(use.sum()), 0, False)
    if kept.size < cfg.min_tracked:
        log.debug("refine: %d landmarks < %d, poses unchanged", kept.size, cfg.min_tracked)
        return failed
    sigmas = np.r_[np.full(3, math.radians(prior_sigma_rot_deg)), np.full(3, prior_sigma_pos_m)]
    ranges = _lrf_ranges(obs, use, priors, points, intr,
                         np.array([kf.lrf_range_m for kf in frames], float))
    graph, values = _graph(obs, use, priors, points, intr, pixel_sigma_px, sigmas, ranges,
                           cfg.lrf_sigma_m)
    optimised = _optimise(graph, values, cfg.max_iterations)
    if optimised is None:
        return failed
    result, iterations = optimised
    refined = np.stack([result.atPose3(gtsam.symbol("x", j)).matrix()
                        for j in range(len(frames))])
    points = points.copy()
    for p in kept.tolist():
        points[p] = result.atPoint3(gtsam.symbol("l", p))
    return RefineResult([PoseStamped(kf.t_ns, T) for kf, T in zip(frames, refined)],
                        rms_before, _rms_px(obs, use, refined, points, intr), kept.size,
                        int(use.sum()), iterations, True)


def pair_disparity_error_px(T_w_ref_est: np.ndarray, T_w_cur_est: np.ndarray,
                            T_w_ref_true: np.ndarray, T_w_cur_true: np.ndarray,
                            intr: Intrinsics, depth_m: float) -> float:
    """RMS image error [px] that the estimated relative pose of a stereo pair adds: points on
    the fronto-parallel plane `depth_m` [m] in front of the current camera (a grid over its
    image, every 8th pixel) are projected into the reference camera with the true and with
    the estimated relative pose; the RMS of the 2-D differences over the points that land in
    front of both and, with the true pose, inside the reference image (NaN when none)."""
    if not (math.isfinite(depth_m) and depth_m > 0):
        raise InvalidInput("depth_m", depth_m, "must be a finite depth > 0")
    points_cur = depth_m * pixel_rays(intr)[::8, ::8].reshape(-1, 3)
    uvz_true = project(np.linalg.inv(T_w_cur_true) @ T_w_ref_true, intr, points_cur)
    uvz_est = project(np.linalg.inv(T_w_cur_est) @ T_w_ref_est, intr, points_cur)
    inside = ((uvz_true[:, 2] > 0) & (uvz_est[:, 2] > 0)
              & (uvz_true[:, 0] >= -0.5) & (uvz_true[:, 0] <= intr.width - 0.5)
              & (uvz_true[:, 1] >= -0.5) & (uvz_true[:, 1] <= intr.height - 0.5))
    if not inside.any():
        return math.nan
    diff = uvz_true[inside, :2] - uvz_est[inside, :2]
    return float(np.sqrt(np.mean(np.sum(diff ** 2, axis=1))))
