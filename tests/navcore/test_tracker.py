"""KLT tracker on synthetic images with known motion: sub-pixel flow, persistent ids,
dropped frames, outlier rejection (homography and fundamental-matrix paths), replenishment."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from navcore.config import CameraConfig, TrackerConfig
from navcore.errors import InvalidInput
from navcore.estimator.tracker import FeatureTracker, Tracks, consistent_motion
from navcore.geometry import Intrinsics

INTR = Intrinsics.from_config(CameraConfig(width=320, height=240, hfov_deg=100.0))
CFG = TrackerConfig(max_features=120, min_features=60)
BORDER = CFG.window_px // 2 + 1  # tracks closer to the edge are dropped


PAD = 16  # the images are crops of a larger texture, so shifts bring in real content


def texture(seed: int, shape=(240, 320), sigma_px: float = 2.0) -> np.ndarray:
    """(H + 2 PAD, W + 2 PAD) uint8 band-limited noise, full contrast."""
    size = (shape[0] + 2 * PAD, shape[1] + 2 * PAD)
    noise = np.random.default_rng(seed).random(size).astype(np.float32)
    blurred = cv2.GaussianBlur(noise, (0, 0), sigma_px)
    return cv2.normalize(blurred, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def view(canvas: np.ndarray, du: float = 0.0, dv: float = 0.0) -> np.ndarray:
    """(H, W) image of `canvas` translated by (du, dv) [px]: content at (u, v) moves to
    (u + du, v + dv)."""
    M = np.float32([[1, 0, du - PAD], [0, 1, dv - PAD]])
    size = (canvas.shape[1] - 2 * PAD, canvas.shape[0] - 2 * PAD)
    return cv2.warpAffine(canvas, M, size, flags=cv2.INTER_LINEAR)


def near_edges(uv: np.ndarray, edges_u=(), edges_v=(), box=None) -> np.ndarray:
    """(N,) bool, features whose tracking window crosses a motion boundary: a vertical
    line u = c, a horizontal line v = r, or the outline of `box` (r0, r1, c0, c1)."""
    half = CFG.window_px // 2 + 2
    u, v = uv[:, 0], uv[:, 1]
    hit = np.zeros(len(uv), bool)
    for c in edges_u:
        hit |= np.abs(u - c) < half
    for r in edges_v:
        hit |= np.abs(v - r) < half
    if box is not None:
        r0, r1, c0, c1 = box
        grown = (u > c0 - half) & (u < c1 + half) & (v > r0 - half) & (v < r1 + half)
        shrunk = (u > c0 + half) & (u < c1 - half) & (v > r0 + half) & (v < r1 - half)
        hit |= grown & ~shrunk
    return hit


def stays(uv: np.ndarray, du: float, dv: float) -> np.ndarray:
    """(N,) bool, features still `BORDER` px inside the image after moving by (du, dv),
    with half a pixel to spare."""
    lo, u, v = BORDER + 0.5, uv[:, 0] + du, uv[:, 1] + dv
    return (u >= lo) & (u <= INTR.width - 1 - lo) & (v >= lo) & (v <= INTR.height - 1 - lo)


def flow(a: Tracks, b: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """Ids seen in both, and their displacement (M, 2) [px] from a to b."""
    common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    return common, b.uv[ib] - a.uv[ia]


def test_subpixel_translation_recovered_for_every_track():
    tracker = FeatureTracker(CFG, INTR)
    canvas = texture(0)
    first = tracker.track(0, view(canvas))
    second = tracker.track(1, view(canvas, 0.37, -0.62))
    common, d = flow(first, second)
    assert len(first) >= CFG.min_features
    assert np.isin(first.ids[stays(first.uv, 0.37, -0.62)], common).all()
    np.testing.assert_allclose(d, np.broadcast_to([0.37, -0.62], d.shape), atol=0.05)


def test_ids_persist_and_positions_accumulate_over_frames():
    tracker = FeatureTracker(CFG, INTR)
    canvas = texture(1)
    first = tracker.track(0, view(canvas))
    for k in range(1, 5):
        last = tracker.track(k, view(canvas, 1.3 * k, 0.8 * k))
    common, d = flow(first, last)
    assert np.isin(first.ids[stays(first.uv, 5.2, 3.2)], common).mean() >= 0.95
    np.testing.assert_allclose(d, np.broadcast_to([5.2, 3.2], d.shape), atol=0.05)
    assert last.t_ns == 4 and last.ids.dtype == np.int64 and last.uv.dtype == np.float32
    assert len(np.unique(last.ids)) == len(last)


def test_dropped_frame_returns_empty_and_next_image_tracks_from_last_good():
    tracker = FeatureTracker(CFG, INTR)
    canvas = texture(2)
    first = tracker.track(0, view(canvas))
    dropped = tracker.track(1, None)
    assert dropped.t_ns == 1 and len(dropped) == 0 and dropped.uv.shape == (0, 2)
    after = tracker.track(2, view(canvas, -2.5, 1.75))
    common, d = flow(first, after)
    assert np.isin(first.ids[stays(first.uv, -2.5, 1.75)], common).all()
    np.testing.assert_allclose(d, np.broadcast_to([-2.5, 1.75], d.shape), atol=0.05)


def test_patch_moving_differently_is_rejected_by_the_homography():
    tracker = FeatureTracker(CFG, INTR)
    canvas = texture(3)
    first = tracker.track(0, view(canvas))
    moved = view(canvas, 1.0, 0.5)
    box = r0, r1, c0, c1 = 80, 160, 120, 200  # this patch moves by (-3, 2.5) instead
    moved[r0:r1, c0:c1] = view(canvas, -3.0, 2.5)[r0:r1, c0:c1]
    second = tracker.track(1, moved)
    u, v = first.uv[:, 0], first.uv[:, 1]
    in_patch = (u > c0) & (u < c1) & (v > r0) & (v < r1) & ~near_edges(first.uv, box=box)
    assert in_patch.sum() >= 3
    assert not np.isin(first.ids[in_patch], second.ids).any()
    common, d = flow(first, second)
    err_px = np.linalg.norm(d - [1.0, 0.5], axis=1)
    # even windows straddling the patch outline: within ransac_px of the fitted homography
    assert (err_px < CFG.ransac_px + 0.1).all()
    clear = ~near_edges(first.uv, box=box) & ~in_patch & stays(first.uv, 1.0, 0.5)
    assert np.isin(first.ids[clear], second.ids).mean() >= 0.95
    assert (err_px[np.isin(common, first.ids[clear])] < 0.05).all()


def test_parallax_between_two_planes_is_kept():
    """Camera translating along image x over two planes: the far half moves 6 px, the
    near half 10 px. No homography explains both; the fundamental matrix does."""
    tracker = FeatureTracker(CFG, INTR)
    canvas = texture(4)
    first = tracker.track(0, view(canvas))
    moved = view(canvas, 6.0, 0.0)
    moved[:, 160:] = view(canvas, 10.0, 0.0)[:, 160:]
    second = tracker.track(1, moved)
    u = first.uv[:, 0]
    clear = ~near_edges(first.uv, edges_u=[160])
    near = (u > 160) & stays(first.uv, 10.0, 0.0) & clear
    far = (u < 160) & stays(first.uv, 6.0, 0.0) & clear
    assert near.sum() >= 0.3 * len(first) and far.sum() >= 0.3 * len(first)
    assert np.isin(first.ids[near], second.ids).mean() >= 0.95
    assert np.isin(first.ids[far], second.ids).mean() >= 0.95


def scene_flow(seed: int, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of points at `depth_m` (N,) seen from a camera, and in a second camera
    0.5 m along x (2 deg rotation), with 0.1 px noise."""
    rng = np.random.default_rng(seed)
    n = len(depth_m)
    intr = Intrinsics.from_config(CameraConfig())
    uv0 = rng.uniform([20, 20], [620, 460], (n, 2))
    pc = np.c_[(uv0 - [intr.cx, intr.cy]) / intr.f, np.ones(n)] * depth_m[:, None]
    R, _ = cv2.Rodrigues(np.deg2rad(2.0) * np.array([0.3, -0.5, 0.81]))
    q = pc @ R.T + [0.5, 0.05, 0.02]
    uv1 = q[:, :2] / q[:, 2:] * intr.f + [intr.cx, intr.cy] + rng.normal(0, 0.1, (n, 2))
    return uv0.astype(np.float32), uv1.astype(np.float32)


@pytest.mark.parametrize("seed", range(5))
def test_fundamental_matrix_rejects_off_epipolar_tracks_in_a_3d_scene(seed):
    """Depths 4.5-6.5 m: parallax up to 9 px, so the fundamental matrix is fitted; tracks
    moved 3-8 px across their (near-horizontal) epipolar lines are all rejected."""
    rng = np.random.default_rng(100 + seed)
    p0, p1 = scene_flow(seed, rng.uniform(4.5, 6.5, 150))
    bad = rng.random(150) < 0.1
    p1[bad, 1] += rng.choice([-1.0, 1.0], bad.sum()) * rng.uniform(3, 8, bad.sum())
    ok = consistent_motion(p0, p1, CFG)
    assert bad.sum() >= 5 and not ok[bad].any()
    assert ok[~bad].mean() >= 0.95


@pytest.mark.parametrize("seed", range(5))
def test_homography_rejects_a_coherent_patch_over_flat_ground(seed):
    """Flat ground (depth 5 m): the fundamental matrix is degenerate and would accept a
    patch of tracks moving together the wrong way; the homography rejects it."""
    p0, p1 = scene_flow(seed, np.full(150, 5.0))
    patch = (p0[:, 0] < 200) & (p0[:, 1] < 180)
    p1[patch] += [4.0, -3.0]
    ok = consistent_motion(p0, p1, CFG)
    assert 5 <= patch.sum() < CFG.min_parallax_fraction * 150
    assert not ok[patch].any() and ok[~patch].all()


def test_replenishment_fills_empty_cells_with_new_ids_away_from_tracks():
    cfg = CFG
    tracker = FeatureTracker(cfg, INTR)
    first = tracker.track(0, view(texture(5)))
    moved = view(texture(5), 3.0, 0.0)
    moved[:, 160:] = view(texture(6))[:, 160:]  # the right half shows new ground
    second = tracker.track(1, moved)
    g = cfg.grid
    cells = (np.clip(second.uv[:, 1] * g // INTR.height, 0, g - 1) * g
             + np.clip(second.uv[:, 0] * g // INTR.width, 0, g - 1)).astype(int)
    assert len(second) >= cfg.min_features
    assert set(cells) == set(range(g * g))
    old = np.isin(second.ids, first.ids)
    right = second.uv[:, 0] > 160 + cfg.window_px
    assert (~old[right]).mean() >= 0.9 and second.ids[~old].min() > first.ids.max()
    gaps = np.linalg.norm(second.uv[:, None] - second.uv[None], axis=2)
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() >= cfg.min_distance_px - 1.0


def test_reset_starts_fresh_ids_and_first_frame_is_spread_over_the_grid():
    tracker = FeatureTracker(CFG, INTR)
    first = tracker.track(0, view(texture(7)))
    tracker.reset()
    again = tracker.track(1, view(texture(7)))
    assert len(again) == len(first) and again.ids.min() > first.ids.max()
    np.testing.assert_array_equal(again.uv, first.uv)
    assert (first.uv >= BORDER).all() and (first.uv[:, 0] < INTR.width - BORDER).all()
    assert (first.uv[:, 1] < INTR.height - BORDER).all()


@pytest.mark.parametrize("image", [np.zeros((240, 320, 3), np.uint8),
                                   np.zeros((240, 320), np.float32),
                                   np.zeros((120, 160), np.uint8)])
def test_wrong_image_is_invalid_input(image):
    with pytest.raises(InvalidInput, match="image"):
        FeatureTracker(CFG, INTR).track(0, image)


def test_min_features_above_max_is_rejected():
    with pytest.raises(ValueError, match="min_features"):
        TrackerConfig(max_features=50, min_features=60)
