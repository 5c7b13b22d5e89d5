"""Windowed bundle adjustment: recovers perturbed poses on a synthetic scene with known
truth (with and without wrong matches and LRF ranges), and the pair disparity error on
hand cases."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from navcore.config import CameraConfig, KeyframeConfig
from navcore.errors import InvalidInput
from navcore.estimator.keyframes import Keyframe
from navcore.estimator.refine import pair_disparity_error_px, refine_window
from navcore.geometry import Intrinsics, nadir_pose, project
from navcore.types import PoseStamped

VGA = Intrinsics.from_config(CameraConfig())
IMAGE = np.zeros((VGA.height, VGA.width), np.uint8)
HEIGHT_M = 10.0
XS_M = np.arange(5.0)  # 5 cameras 1 m apart along x at 10 m height
SEEDS = range(12)


def ground_m(x, y):
    """The rough plane's smooth part: a tilted plane [m]."""
    return 0.05 * x + 0.03 * y


def scene(seed: int, outliers: float = 0.0, lrf: bool = True, n: int = 150):
    """True nadir poses, and frames with perturbed priors (5 cm, 0.3° in random directions)
    observing `n` landmarks on a rough plane (5 cm roughness) with 0.5 px noise; a fraction
    `outliers` of the observations replaced by random pixels; LRF ranges to the plane with
    2 cm noise (NaN without LRF)."""
    rng = np.random.default_rng(seed)
    true = [nadir_pose(x, 0.0, HEIGHT_M) for x in XS_M]
    x, y = rng.uniform(XS_M[-1] - 10, XS_M[0] + 10, n), rng.uniform(-7, 7, n)
    landmarks = np.c_[x, y, ground_m(x, y) + rng.normal(0, 0.05, n)]
    frames = []
    for j, T in enumerate(true):
        uv = project(T, VGA, landmarks)[:, :2] + rng.normal(0, 0.5, (n, 2))
        wrong = rng.random(n) < outliers
        uv[wrong] = rng.uniform((0, 0), (VGA.width, VGA.height), (int(wrong.sum()), 2))
        d_m = rng.normal(size=3)
        axis = rng.normal(size=3)
        rotation = cv2.Rodrigues(math.radians(0.3) * axis / np.linalg.norm(axis))[0]
        prior = T.copy()
        prior[:3, :3] = rotation @ T[:3, :3]
        prior[:3, 3] += 0.05 * d_m / np.linalg.norm(d_m)
        lrf_m = HEIGHT_M - ground_m(XS_M[j], 0.0) + rng.normal(0, 0.02) if lrf else math.nan
        t_ns = j * 200_000_000
        frames.append(Keyframe(t_ns, IMAGE, PoseStamped(t_ns, prior), np.arange(n),
                               uv.astype(np.float32), lrf_m))
    return true, frames


def rotation_error_deg(T_true_a, T_true_b, T_a, T_b) -> float:
    E = np.linalg.inv(np.linalg.inv(T_true_a) @ T_true_b) @ (np.linalg.inv(T_a) @ T_b)
    return math.degrees(math.acos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))


def rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def first_last_errors(seeds, **kw):
    """RMS over seeds of the first-last pair's disparity error [px] and relative rotation
    error [deg], before and after refinement, and the results."""
    disp_b, disp_a, rot_b, rot_a, results = [], [], [], [], []
    for seed in seeds:
        true, frames = scene(seed, **kw)
        res = refine_window(frames[:-1], frames[-1], VGA, KeyframeConfig(), pixel_sigma_px=0.5)
        before = (frames[0].pose.T_world_camera, frames[-1].pose.T_world_camera)
        after = (res.poses[0].T_world_camera, res.poses[-1].T_world_camera)
        disp_b.append(pair_disparity_error_px(*before, true[0], true[-1], VGA, HEIGHT_M))
        disp_a.append(pair_disparity_error_px(*after, true[0], true[-1], VGA, HEIGHT_M))
        rot_b.append(rotation_error_deg(true[0], true[-1], *before))
        rot_a.append(rotation_error_deg(true[0], true[-1], *after))
        results.append(res)
    return rms(disp_b), rms(disp_a), rms(rot_b), rms(rot_a), results


def test_refinement_recovers_perturbed_poses():
    disp_b, disp_a, rot_b, rot_a, results = first_last_errors(SEEDS)
    assert disp_a <= disp_b / 3 and rot_a <= rot_b / 3
    assert disp_a < 0.6  # ~0.45 px: the floor of 150 features at 0.5 px noise
    for res in results:
        assert res.ok and res.n_points == 150 and res.n_observations == 750
        # the 2-D residual of 0.5 px noise per axis: sqrt(2) · 0.5 less the fitted dof
        assert 0.5 < res.rms_px_after < 0.7 < res.rms_px_before
        assert 1 <= res.iterations <= KeyframeConfig().max_iterations


def test_wrong_matches_do_not_spoil_the_refinement():
    disp_b, disp_a, rot_b, rot_a, results = first_last_errors(SEEDS, outliers=0.1)
    assert disp_a <= disp_b / 3 and rot_a <= rot_b / 3
    # the LRF facet is local (FACET_RADIUS 8 % of the width, so that curved ground does not
    # bias the scale): on this planar scene a wider facet reaches 0.5 px, this one ~0.64
    assert disp_a < 0.7
    for res in results:
        assert res.ok and res.n_points == 150
        assert res.n_observations < 750 * 0.93  # ~10 % gated out before the optimiser


def test_lrf_ranges_fix_the_scale():
    # features alone leave the scale to the 0.2 m position priors: without the LRF the
    # pair's baseline length is off by a few cm, ~1 px of disparity at 10 m
    _, with_lrf, _, _, _ = first_last_errors(SEEDS)
    _, without, _, _, results = first_last_errors(SEEDS, lrf=False)
    assert with_lrf < 0.6 * without
    assert all(res.ok for res in results)


def test_result_order_and_times():
    true, frames = scene(0)
    res = refine_window(frames[:3], frames[4], VGA, KeyframeConfig(), pixel_sigma_px=0.5)
    assert [p.t_ns for p in res.poses] == [f.t_ns for f in (*frames[:3], frames[4])]
    for pose, T in zip(res.poses, (*true[:3], true[4])):
        assert np.linalg.norm(pose.position - T[:3, 3]) < 0.05


def test_too_few_shared_features_leave_the_priors():
    _, frames = scene(1, n=150)
    for j, kf in enumerate(frames):  # only 10 ids shared, the rest unique per frame
        kf.ids = np.where(np.arange(150) < 10, np.arange(150), 1000 * (j + 1) + np.arange(150))
    res = refine_window(frames[:-1], frames[-1], VGA, KeyframeConfig(min_tracked=20))
    assert not res.ok and res.n_points == 10
    for pose, kf in zip(res.poses, frames):
        np.testing.assert_array_equal(pose.T_world_camera, kf.pose.T_world_camera)


def test_inconsistent_tracks_are_dropped():
    _, frames = scene(2)
    for kf in frames:  # mirrored pixels: negative disparities, points behind the cameras
        kf.uv[:20] = -kf.uv[:20]
    res = refine_window(frames[:-1], frames[-1], VGA, KeyframeConfig(), pixel_sigma_px=0.5)
    assert res.n_points == 150 - 20 and res.ok


@pytest.mark.parametrize("kw", [{"pixel_sigma_px": 0.0}, {"prior_sigma_rot_deg": -1.0},
                                {"prior_sigma_pos_m": math.nan}])
def test_rejects_bad_sigmas(kw):
    _, frames = scene(0, n=20)
    with pytest.raises(InvalidInput, match=next(iter(kw))):
        refine_window(frames[:-1], frames[-1], VGA, KeyframeConfig(), **kw)


# ------------------------------------------------------------- pair disparity error
def test_pair_disparity_error_is_zero_for_identical_and_rigidly_moved_poses():
    ref, cur = nadir_pose(4.0, 0.0, 10.0, 0.2), nadir_pose(0.0, 1.0, 10.5, 0.1)
    assert pair_disparity_error_px(ref, cur, ref, cur, VGA, 10.0) == 0.0
    move = nadir_pose(3.0, -2.0, 1.0, 0.7) @ np.linalg.inv(nadir_pose(0, 0, 0))
    err = pair_disparity_error_px(move @ ref, move @ cur, ref, cur, VGA, 10.0)
    assert err == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("dx_m, depth_m", [(0.01, 10.0), (0.05, 8.0)])
def test_pair_disparity_error_of_a_translation_error(dx_m, depth_m):
    # reference 4 m along x at the same height: every point shifts by f dx / z in the image
    cur = nadir_pose(0.0, 0.0, depth_m)
    ref_true, ref_est = nadir_pose(4.0, 0.0, depth_m), nadir_pose(4.0 + dx_m, 0.0, depth_m)
    err = pair_disparity_error_px(ref_est, cur, ref_true, cur, VGA, depth_m)
    assert err == pytest.approx(VGA.f * dx_m / depth_m, rel=1e-9)


def test_pair_disparity_error_rejects_bad_depth():
    T = nadir_pose(0, 0, 10.0)
    with pytest.raises(InvalidInput, match="depth_m"):
        pair_disparity_error_px(T, T, T, T, VGA, 0.0)
