"""Dense stereo with known answers: a rectified pair with a known disparity, renders of a
textured plane from known poses (baseline along image x, y, diagonal, with rotation),
rectification geometry, and pair selection by the baseline band."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from navcore.config import CameraConfig, StereoConfig, StereoNoiseConfig
from navcore.errors import InvalidInput
from navcore.geometry import Intrinsics, nadir_pose, pixel_rays, project
from navcore.stereo import StereoMatcher, rectify, select_pair
from navcore.types import PoseStamped

INTR = Intrinsics.from_config(CameraConfig(width=320, height=240, hfov_deg=100.0))
CFG = StereoConfig(num_disparities=64)
NOISE = StereoNoiseConfig(disparity_sigma_px=0.25, baseline=4.8)
TEX_RES_M, TEX_ORIGIN, TEX_SIZE = 0.02, (-10.0, -10.0), 1000


def texture(seed: int = 0, size: int = TEX_SIZE) -> np.ndarray:
    """(size, size) uint8 ground albedo: fine band-limited noise (3 cm) modulated by a
    coarse one (30 cm)."""
    rng = np.random.default_rng(seed)
    fine = cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (0, 0), 1.5)
    coarse = cv2.resize(rng.random((size // 16, size // 16)).astype(np.float32), (size, size),
                        interpolation=cv2.INTER_CUBIC)
    return cv2.normalize(fine * (0.5 + coarse), None, 10, 245, cv2.NORM_MINMAX).astype(np.uint8)


TEXTURE = texture()


def render_plane(T_world_camera: np.ndarray, normal=(0.0, 0.0, 1.0), offset_m: float = 0.0):
    """Image (H, W) uint8, depth (H, W) [m] along the optical axis and world points
    (H, W, 3) of the textured plane n . X = offset_m seen from T_world_camera."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    dirs = pixel_rays(INTR) @ T_world_camera[:3, :3].T            # z = 1 in the camera
    origin = T_world_camera[:3, 3]
    depth = (offset_m - n @ origin) / (dirs @ n)
    points = origin + depth[..., None] * dirs
    col = ((points[..., 0] - TEX_ORIGIN[0]) / TEX_RES_M).astype(np.float32)
    row = ((points[..., 1] - TEX_ORIGIN[1]) / TEX_RES_M).astype(np.float32)
    return cv2.remap(TEXTURE, col, row, cv2.INTER_LINEAR), depth, points


def seen_by(T_world_camera: np.ndarray, points: np.ndarray, margin_px: float = 0.0):
    """(H, W) bool, points (H, W, 3) that project inside the image of T_world_camera."""
    uvz = project(T_world_camera, INTR, points.reshape(-1, 3)).reshape(points.shape)
    u, v, z = uvz[..., 0], uvz[..., 1], uvz[..., 2]
    return ((z > 0) & (u >= margin_px) & (u <= INTR.width - 1 - margin_px)
            & (v >= margin_px) & (v <= INTR.height - 1 - margin_px))


def depth_of(image, T_world_camera: np.ndarray) -> np.ndarray:
    """(H, W) depth along the optical axis of a range image's points."""
    return (image.points_world - T_world_camera[:3, 3]) @ T_world_camera[:3, 2]


def rotation(axis, deg: float) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.deg2rad(deg) * np.asarray(axis, float) / np.linalg.norm(axis))
    return R


@pytest.mark.parametrize("disparity_px", [13.25, 24.0, 40.5])
def test_rectified_pair_with_known_disparity_gives_f_b_over_d(disparity_px):
    """Same orientation, keyframe 1 m along image x: content moves d px to the left. SGBM's
    sub-pixel fit locks towards whole and half pixels by up to 1/4 px."""
    pad = 8
    canvas = TEXTURE[300:300 + INTR.height, 300:300 + INTR.width + 64]
    cur = np.ascontiguousarray(canvas[:, pad:pad + INTR.width])
    M = np.float32([[1, 0, -(pad + disparity_px)], [0, 1, 0]])  # ref(x) = canvas(x + pad + d)
    ref = cv2.warpAffine(canvas, M, (INTR.width, INTR.height), flags=cv2.INTER_LINEAR)
    T_cur, T_ref = nadir_pose(0.0, 0.0, 10.0), nadir_pose(1.0, 0.0, 10.0)
    image = StereoMatcher(CFG, INTR, NOISE).range_image(cur, PoseStamped(7, T_cur), ref,
                                                       PoseStamped(3, T_ref))
    depth = depth_of(image, T_cur)
    overlap = np.zeros(depth.shape, bool)
    overlap[:, int(np.ceil(disparity_px)):] = True
    valid = np.isfinite(depth)
    assert (valid & overlap).sum() >= 0.8 * overlap.sum()
    measured_px = INTR.f * 1.0 / np.median(depth[valid])            # d = f B / z
    assert measured_px == pytest.approx(disparity_px, abs=0.3)
    assert image.t_ns == 7 and image.pose.T_world_camera is T_cur


CASES = {
    "along image x": (nadir_pose(1.5, 0.0, 5.0), (0.0, 0.0, 1.0)),
    "along image y": (nadir_pose(0.0, -1.5, 5.0), (0.0, 0.0, 1.0)),
    "diagonal": (nadir_pose(-1.1, 1.0, 5.0), (0.0, 0.0, 1.0)),
    "rotated, tilted plane": (nadir_pose(1.2, 0.8, 5.3, np.deg2rad(8.0)),
                              (np.sin(np.deg2rad(10.0)), 0.0, np.cos(np.deg2rad(10.0)))),
}


@pytest.mark.parametrize("name", list(CASES))
def test_plane_renders_give_true_depth_over_the_overlap(name):
    T_ref, normal = CASES[name]
    T_cur = nadir_pose(0.0, 0.0, 5.0)
    if name.startswith("rotated"):
        T_cur = T_cur.copy()
        T_cur[:3, :3] = rotation((1.0, 0.3, 0.0), 3.0) @ T_cur[:3, :3]
    img_cur, true_depth, points = render_plane(T_cur, normal)
    img_ref, _, _ = render_plane(T_ref, normal)
    matcher = StereoMatcher(CFG, INTR, NOISE)
    image = matcher.range_image(img_cur, PoseStamped(2, T_cur), img_ref, PoseStamped(1, T_ref))
    depth = depth_of(image, T_cur)
    valid = image.valid
    overlap = seen_by(T_ref, points)
    err = np.abs(depth[valid] - true_depth[valid]) / true_depth[valid]
    assert (valid & overlap).sum() >= 0.8 * overlap.sum()
    assert np.median(err) < 0.005
    assert (err > 0.05).mean() < 0.002          # gross outliers
    # matches for ground the keyframe never saw: only stray pixels at the overlap edge
    assert (valid & ~seen_by(T_ref, points, margin_px=-5.0)).sum() <= 0.001 * valid.sum()
    assert matcher.last_timing.valid_fraction == pytest.approx(valid.mean())
    B = np.linalg.norm(T_ref[:3, 3] - T_cur[:3, 3])
    assert matcher.last_timing.baseline_m == pytest.approx(B)


def test_range_image_variance_and_footprint_use_the_actual_baseline():
    T_cur, T_ref = nadir_pose(0.0, 0.0, 5.0), nadir_pose(2.0, 0.0, 5.0)
    img_cur, _, _ = render_plane(T_cur)
    img_ref, _, _ = render_plane(T_ref)
    image = StereoMatcher(CFG, INTR, NOISE).range_image(img_cur, PoseStamped(0, T_cur),
                                                       img_ref, PoseStamped(1, T_ref))
    z = depth_of(image, T_cur)
    v = image.valid
    assert image.points_world.dtype == np.float32 and image.points_world.shape == (240, 320, 3)
    # nadir camera: a ray's world z per unit depth is -1, so var = (z² sigma_d / (f B))²
    expected_var = (z[v] ** 2 * 0.25 / (INTR.f * 2.0)) ** 2
    np.testing.assert_allclose(image.height_var_m2[v], expected_var, rtol=1e-3)
    np.testing.assert_allclose(image.footprint_m[v], z[v] / INTR.f, rtol=1e-5)
    assert np.isnan(image.points_world[~v]).all()


def test_depths_beyond_max_depth_are_rejected():
    """A plane tilted 25 deg about the image y axis: depth 3.5-8 m across the image."""
    normal = (np.sin(np.deg2rad(25.0)), 0.0, np.cos(np.deg2rad(25.0)))
    T_cur, T_ref = nadir_pose(0.0, 0.0, 5.0), nadir_pose(0.0, 1.2, 5.0)
    img_cur, true_depth, points = render_plane(T_cur, normal)
    img_ref, _, _ = render_plane(T_ref, normal)
    near_only = StereoMatcher(StereoConfig(num_disparities=64, max_depth_m=5.0), INTR, NOISE)
    image = near_only.range_image(img_cur, PoseStamped(0, T_cur), img_ref, PoseStamped(1, T_ref))
    depth = depth_of(image, T_cur)
    valid = image.valid
    near = seen_by(T_ref, points) & (true_depth < 4.9)
    assert near.sum() > 0.2 * near.size
    assert (depth[valid] <= 5.0 + 1e-4).all()
    assert (valid & near).sum() >= 0.8 * near.sum()
    err = np.abs(depth[valid & near] / true_depth[valid & near] - 1)
    assert np.median(err) < 0.005


@pytest.mark.parametrize("T_ref", [nadir_pose(1.7, 0.4, 5.6),                 # 19 deg tilt
                                   nadir_pose(-0.5, 2.0, 4.6, np.deg2rad(20.0))])
def test_rectification_puts_the_baseline_on_x_and_matches_on_one_row(T_ref):
    T_cur = nadir_pose(0.0, 0.0, 5.0)
    rect = rectify(T_cur, T_ref, INTR, pad_px=64)
    b_rect = rect.R_rect_cur @ T_cur[:3, :3].T @ (T_ref[:3, 3] - T_cur[:3, 3])
    np.testing.assert_allclose(b_rect, [rect.baseline_m, 0.0, 0.0], atol=1e-9)
    # ground points: same rectified row in both cameras, positive disparity f B / z_rect
    _, _, points = render_plane(T_cur)
    pts = points[::40, ::40].reshape(-1, 3)
    K = INTR.K()
    rows, disparity = [], []
    for T, R_rect in ((T_cur, rect.R_rect_cur), (T_ref, rect.R_rect_ref)):
        pc = (pts - T[:3, 3]) @ T[:3, :3]                       # camera frame
        uvw = (rect.homography(R_rect, K) @ K @ (pc / pc[:, 2:]).T).T
        rows.append(uvw[:, 1] / uvw[:, 2])
        disparity.append(uvw[:, 0] / uvw[:, 2])
    np.testing.assert_allclose(rows[0], rows[1], atol=1e-6)
    z_rect = (pts - T_cur[:3, 3]) @ (T_cur[:3, :3] @ rect.R_rect_cur.T)[:, 2]
    np.testing.assert_allclose(disparity[0] - disparity[1],
                               INTR.f * rect.baseline_m / z_rect, rtol=1e-9)


def test_baseline_along_the_optical_axis_gives_an_empty_range_image():
    T_cur, T_ref = nadir_pose(0.0, 0.0, 5.0), nadir_pose(0.0, 0.0, 7.0)   # a climb
    img, _, _ = render_plane(T_cur)
    matcher = StereoMatcher(CFG, INTR, NOISE)
    image = matcher.range_image(img, PoseStamped(0, T_cur), img, PoseStamped(1, T_ref))
    assert not image.valid.any() and matcher.last_timing.valid_fraction == 0.0
    assert rectify(T_cur, T_ref, INTR) is None


def test_invalid_images_and_zero_baseline_are_invalid_input():
    T = nadir_pose(0.0, 0.0, 5.0)
    img, _, _ = render_plane(T)
    matcher = StereoMatcher(CFG, INTR, NOISE)
    with pytest.raises(InvalidInput, match="image_ref"):
        matcher.range_image(img, PoseStamped(0, T), img[:100], PoseStamped(1, T))
    with pytest.raises(InvalidInput, match="image_cur"):
        matcher.range_image(img.astype(np.float32), PoseStamped(0, T), img, PoseStamped(1, T))
    with pytest.raises(InvalidInput, match="pose_ref"):
        matcher.range_image(img, PoseStamped(0, T), img, PoseStamped(1, T))


def kf(x: float, y: float, z: float = 5.0, t_ns: int = 0) -> PoseStamped:
    return PoseStamped(t_ns, nadir_pose(x, y, z))


def test_select_pair_takes_the_largest_baseline_inside_the_band():
    # height 5 m, band [0.5, 2.5] m
    current = kf(10.0, 0.0)
    keyframes = [kf(6.0, 0.0), kf(7.6, 0.0), kf(8.0, 0.5), kf(9.0, 0.0), kf(9.7, 0.0)]
    # baselines: 4.0 (too long), 2.4, 2.06, 1.0, 0.3 (too short)
    assert select_pair(keyframes, current, 5.0, StereoConfig()) == 1
    assert select_pair(keyframes[2:], current, 5.0, StereoConfig()) == 0
    assert select_pair([keyframes[0], keyframes[4]], current, 5.0, StereoConfig()) is None
    assert select_pair([], current, 5.0, StereoConfig()) is None
    # a higher flight widens the band: 4.0 m fits at 10 m (band [1, 5] m)
    assert select_pair(keyframes, current, 10.0, StereoConfig()) == 0


def test_select_pair_rejects_climbs_and_prefers_the_latest_of_equal_baselines():
    current = kf(0.0, 0.0, 5.0)
    climb = kf(0.5, 0.0, 3.0)       # 2.06 m, 76 deg out of the image plane
    east, west = kf(2.0, 0.0), kf(-2.0, 0.0)
    assert select_pair([climb], current, 5.0, StereoConfig()) is None
    assert select_pair([east, climb, west], current, 5.0, StereoConfig()) == 2
    assert select_pair([climb], current, 5.0, StereoConfig(max_baseline_tilt_deg=80.0)) == 0


@pytest.mark.parametrize("height", [0.0, -1.0, float("nan")])
def test_select_pair_needs_a_positive_height(height):
    with pytest.raises(InvalidInput, match="height_m"):
        select_pair([kf(1.0, 0.0)], kf(0.0, 0.0), height, StereoConfig())


def test_no_depth_beyond_the_edge_of_the_terrain():
    """A pair near the edge of a simulated terrain, baseline across the edge: beyond it the
    images are black, and SGM alone smears the terrain's disparities over the void (points
    in the air beyond the edge); the texture test leaves the void without depth."""
    from navcore.config import RenderConfig, RockFieldConfig, TerrainConfig
    from navcore.sim.raycast import HeightfieldCaster
    from navcore.sim.render import CameraRenderer
    from navcore.sim.terrain import generate_world

    world = generate_world(TerrainConfig(size=(12.0, 12.0), resolution=0.02, seed=1,
                                         rocks=RockFieldConfig(density=0.1, diameter=0.3)))
    renderer = CameraRenderer(world, HeightfieldCaster(world.dem), INTR, RenderConfig(),
                              np.random.default_rng(0))
    T_cur, T_ref = nadir_pose(10.0, 6.0, 5.0), nadir_pose(8.5, 6.0, 5.0)
    img_cur, depth_true = renderer.render(T_cur)
    img_ref, _ = renderer.render(T_ref)
    for min_texture, beyond_max in ((0.0, None), (StereoConfig().min_texture, 0)):
        matcher = StereoMatcher(StereoConfig(min_texture=min_texture), INTR, NOISE)
        image = matcher.range_image(img_cur, PoseStamped(2, T_cur), img_ref, PoseStamped(1, T_ref))
        beyond = int((image.points_world[..., 0] > 12.3).sum())  # 0.3 m past the edge
        if beyond_max is None:
            assert beyond > 1000  # the failure the texture test exists for
        else:
            assert beyond == beyond_max
            on_terrain = np.isfinite(depth_true)
            assert image.valid[on_terrain].mean() > 0.5


def test_next_pair_with_the_same_keyframe_reuses_the_disparity_range():
    """The second frame paired with a keyframe skips the coarse pass (its range comes from
    the last pair, scaled by the baseline) and matches as well as the first."""
    T_ref = nadir_pose(0.0, 0.0, 5.0)
    T_a, T_b = nadir_pose(1.0, 0.0, 5.0), nadir_pose(1.2, 0.0, 5.0)
    img_ref, _, _ = render_plane(T_ref)
    matcher = StereoMatcher(CFG, INTR, NOISE)
    coarse_calls = []
    compute = matcher._coarse.compute

    class Counting:
        def compute(self, left, right):
            coarse_calls.append(1)
            return compute(left, right)

    matcher._coarse = Counting()
    results = []
    for k, T_cur in enumerate((T_a, T_b)):
        img_cur, true_depth, points = render_plane(T_cur)
        image = matcher.range_image(img_cur, PoseStamped(2 + k, T_cur), img_ref,
                                    PoseStamped(1, T_ref))
        ok = image.valid
        results.append((ok.mean(), np.median(np.abs(depth_of(image, T_cur)[ok] - true_depth[ok])
                                             / true_depth[ok])))
    assert len(coarse_calls) == 1
    assert results[1][0] >= 0.98 * results[0][0]
    assert results[1][1] < 0.005
