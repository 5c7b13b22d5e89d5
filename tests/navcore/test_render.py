"""Camera renderer and terrain albedo: depth equal to the caster's, hand-computed shading
(uniform ground, Lambert's cosine on a tilted plane, a lit rock), world-fixed texture seen
from two poses, band limit and contrast of the albedo, poor texture, shot noise, seeds, and
whether KLT corners and semi-global matching find what they need in VGA images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from navcore.config import (
    CameraConfig,
    RenderConfig,
    RockFieldConfig,
    SizeFrequencyConfig,
    TerrainConfig,
    UndulationConfig,
)
from navcore.errors import InvalidInput
from navcore.geometry import Intrinsics, nadir_pose, pixel_rays, project
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.render import CameraRenderer
from navcore.sim.terrain import Dem, World, generate_world, stamp_rocks
from navcore.sim.texture import Albedo

SMALL = CameraConfig(width=160, height=120, hfov_deg=100.0)


def world_of(height_m: np.ndarray, res: float = 0.05) -> World:
    dem = Dem(height_m.astype(np.float32), res, (0.0, 0.0))
    return World(dem=dem, base=dem, rocks_xyd=np.zeros((0, 3)))


def flat(size_m: float = 30.0, res: float = 0.05) -> World:
    n = round(size_m / res) + 1
    return world_of(np.zeros((n, n)), res)


def renderer(world: World, cam: CameraConfig = SMALL, seed: int = 0,
             **render) -> CameraRenderer:
    return CameraRenderer(world, HeightfieldCaster(world.dem), Intrinsics.from_config(cam),
                          RenderConfig(**render), np.random.default_rng(seed))


@pytest.fixture(scope="module")
def rough():
    """60 x 40 m, 5 cm cells, undulation and a rock field like the rockfield mission's."""
    return generate_world(TerrainConfig(
        size=(60.0, 40.0), resolution=0.05, seed=3,
        undulation=UndulationConfig(amplitude=0.5, wavelength=20.0),
        rocks=RockFieldConfig(density=0.1, sfd=SizeFrequencyConfig(d_min=0.12, d_max=0.6))))


# --------------------------------------------------------------------------- geometry
def test_depth_is_the_casters_bit_for_bit(rough):
    r = renderer(rough)
    T = nadir_pose(30.0, 20.0, 6.0, 0.7)
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.2, -0.1, 0.0]))[0]   # tilted
    image, depth = r.render(T)
    R = T[:3, :3].astype(np.float32)
    expected = HeightfieldCaster(rough.dem).cast(
        T[:3, 3], pixel_rays(Intrinsics.from_config(SMALL)).astype(np.float32) @ R.T)
    np.testing.assert_array_equal(depth, expected)
    assert image.dtype == np.uint8 and image.shape == (120, 160)
    assert depth.dtype == np.float32 and depth.shape == (120, 160)


def test_pixels_without_terrain_are_black_and_the_others_lit():
    r = renderer(flat(10.0))
    image, depth = r.render(nadir_pose(9.0, 5.0, 4.0))     # the view runs off the DEM
    hole = np.isnan(depth)
    assert 0.2 < hole.mean() < 0.8
    assert (image[hole] == 0).all()
    assert (image[~hole] > 0).all()


def test_bad_pose_and_foreign_caster_are_rejected():
    with pytest.raises(InvalidInput, match="caster"):
        CameraRenderer(flat(10.0), HeightfieldCaster(flat(12.0).dem),
                       Intrinsics.from_config(SMALL), RenderConfig(), np.random.default_rng(0))
    r = renderer(flat(10.0))
    with pytest.raises(InvalidInput, match="T_world_camera"):
        r.render(np.eye(3))
    bad = nadir_pose(5.0, 5.0, 4.0)
    bad[0, 3] = np.nan
    with pytest.raises(InvalidInput, match="T_world_camera"):
        r.render(bad)


# --------------------------------------------------------------------------- shading
@pytest.mark.parametrize("elevation, ambient, expected", [
    (90.0, 0.25, 153),      # 255 · 0.6 · 1
    (30.0, 0.25, 96),       # 255 · 0.6 · (0.25 + 0.75 · sin 30°) = 95.6
    (30.0, 0.1, 84),        # 255 · 0.6 · (0.1 + 0.9 · sin 30°) = 84.2
])
def test_flat_ground_without_texture_is_uniform(elevation, ambient, expected):
    r = renderer(flat(), albedo_contrast=0.0, albedo_mean=0.6, sun_elevation_deg=elevation,
                 ambient=ambient, sun_azimuth_deg=20.0)
    image, _ = r.render(nadir_pose(15.0, 15.0, 5.0, 0.4))
    assert (image == expected).all()


def test_tilted_plane_follows_lamberts_cosine():
    # z = -tan 20° · x falls towards +x; a sun at elevation 45° on the downhill side (az 0)
    # meets the normal at 90° - 65°, on the uphill side (az 180) at 90° - 25°
    n, res = 401, 0.1
    slope = np.tan(np.deg2rad(20.0))
    world = world_of(np.broadcast_to(-slope * np.arange(n) * res, (n, n)), res)
    means = []
    for azimuth in (0.0, 180.0):
        r = renderer(world, albedo_contrast=0.0, albedo_mean=0.8, ambient=0.0,
                     sun_elevation_deg=45.0, sun_azimuth_deg=azimuth)
        image, depth = r.render(nadir_pose(20.0, 20.0, 5.0 - slope * 20.0))
        assert np.isfinite(depth).all()
        means.append(image.astype(float).mean())
    lit, grazed = means
    assert lit == pytest.approx(255 * 0.8 * np.sin(np.deg2rad(65.0)), abs=0.6)
    assert grazed == pytest.approx(255 * 0.8 * np.sin(np.deg2rad(25.0)), abs=0.6)
    assert lit / grazed == pytest.approx(np.sin(np.deg2rad(65.0)) / np.sin(np.deg2rad(25.0)),
                                         rel=0.01)


def test_a_rock_is_shaded_by_the_sun_as_a_sphere():
    # a half-sphere rock (radius 0.5 m) on flat ground, sun towards +x at 30°: each pixel
    # that sees the rock shows 255 · albedo · max(0, n · sun), n the sphere's normal
    radius, c = 0.5, np.array([5.0, 5.0, 0.0])
    world = world_of(stamp_rocks(flat(10.0, res=0.01).dem, np.array([[5.0, 5.0, 1.0]])), 0.01)
    r = renderer(world, albedo_contrast=0.0, albedo_mean=0.8, ambient=0.0,
                 sun_elevation_deg=30.0, sun_azimuth_deg=0.0)
    T = nadir_pose(5.0, 5.0, 4.0)
    image, _ = r.render(T)
    dirs = pixel_rays(r.intr) @ T[:3, :3].T                # camera z = 1
    oc = T[:3, 3] - c                                      # ray-sphere: |oc + t·d| = r
    a, b = np.sum(dirs * dirs, -1), np.sum(dirs * oc, -1)
    disc = b * b - a * (oc @ oc - radius**2)
    t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    normal = (oc + t[..., None] * dirs) / radius
    on_rock = (disc > 0) & (normal[..., 2] > np.cos(np.deg2rad(70.0)))   # away from the rim
    sun = np.array([np.cos(np.deg2rad(30.0)), 0.0, np.sin(np.deg2rad(30.0))])
    expected = 255 * 0.8 * np.maximum(normal @ sun, 0)
    error = np.abs(image - expected)[on_rock]
    assert on_rock.sum() > 150
    assert np.median(error) < 1.0 and error.max() < 6.0
    assert expected[on_rock].max() > 190 and expected[on_rock].min() == 0   # lit and dark


# --------------------------------------------------------------------------- texture
def test_the_same_ground_point_looks_the_same_from_two_poses():
    # flat ground 6 m below: a pixel is 6 / f metres wide; a second camera turned by 90°
    # and moved by whole pixels sees each ground point exactly at another pixel centre
    r = renderer(flat())
    f = r.intr.f
    T1 = nadir_pose(15.0, 15.0, 6.0, 0.3)
    T2 = nadir_pose(15.0, 15.0, 6.0, 0.3 + np.pi / 2)
    T2[:3, 3] += (7 * T1[:3, 0] - 4 * T1[:3, 1]) * 6.0 / f
    im1, d1 = r.render(T1)
    im2, _ = r.render(T2)
    v, u = np.mgrid[20:100:7, 30:130:9]
    dirs = (pixel_rays(r.intr)[v, u] @ T1[:3, :3].T)
    pts = T1[:3, 3] + d1[v, u][..., None] * dirs
    uvz = project(T2, r.intr, pts.reshape(-1, 3))
    u2, v2 = np.rint(uvz[:, 0]).astype(int), np.rint(uvz[:, 1]).astype(int)
    np.testing.assert_allclose(uvz[:, :2], np.stack([u2, v2], 1), atol=1e-3)
    assert np.abs(im1[v, u].ravel().astype(int) - im2[v2, u2].astype(int)).max() <= 1
    assert im1[v, u].std() > 10                            # and there is texture to compare


def test_albedo_contrast_and_band_limit_have_their_hand_computed_rms():
    # 4 octaves of 2, 4, 8, 16 cm (one lattice, period 1.7 m) sampled over 40 m; octave k
    # has weight clip(log2(λ_k / p) - 1.5, 0, 1): footprint p = 1 cm gives (0, 0.5, 1, 1),
    # RMS relative contrast 0.2 · √((0.5² + 1 + 1) / 4); p = 10 m leaves the mean only
    cfg = RenderConfig(albedo_contrast=0.2, albedo_mean=0.5, texture_octaves=4,
                       texture_min_wavelength_m=0.02)
    albedo = Albedo(cfg)
    rng = np.random.default_rng(1)
    x, y = rng.uniform(0, 40, (2, 200_000))
    fine = albedo.sample(x, y, 1e-4)
    assert fine.mean() == pytest.approx(0.5, rel=0.01)
    assert fine.std() / fine.mean() == pytest.approx(0.2, rel=0.02)
    partial = albedo.sample(x, y, 0.01)
    expected = 0.2 * np.sqrt((0.5**2 + 1 + 1) / 4)
    assert partial.std() / partial.mean() == pytest.approx(expected, rel=0.02)
    np.testing.assert_array_equal(albedo.sample(x[:100], y[:100], 10.0), np.float32(0.5))


@pytest.mark.parametrize("height", [3.0, 6.0, 11.0])
def test_images_hold_almost_no_detail_finer_than_three_pixels(height):
    # band limited by the footprint, wavelengths below 2.86 px (|f| > 0.35 cycles/px along
    # x or y) carry < 2% of the image variance; all octaves unattenuated would put ~20% there
    image, _ = renderer(flat(60.0, 0.1), sun_elevation_deg=90.0).render(
        nadir_pose(30.0, 30.0, height, 0.3))
    power = np.abs(np.fft.fft2(image - image.mean())) ** 2
    fy, fx = np.fft.fftfreq(120)[:, None], np.fft.fftfreq(160)[None, :]
    assert power[np.maximum(np.abs(fx), np.abs(fy)) > 0.35].sum() < 0.02 * power.sum()


def test_albedo_rejects_bad_input():
    albedo = Albedo(RenderConfig())
    with pytest.raises(InvalidInput, match="footprint_m"):
        albedo.sample([0.0, 1.0], [0.0, 1.0], 0.0)
    with pytest.raises(InvalidInput, match="x_m"):
        albedo.sample([0.0, np.nan], [0.0, 1.0], 0.01)
    with pytest.raises(InvalidInput, match="x_m"):
        albedo.sample([0.0, 1000.0], [0.0, 0.0], 0.01)


def test_poor_texture_scales_the_contrast_by_its_factor():
    # the poor rectangle covers the western half of the view; with the sun at the zenith
    # the image is 255 · albedo, so there the deviations from the mean shrink by the factor
    world, T = flat(), nadir_pose(15.0, 15.0, 5.0, 0.2)
    rich, depth = renderer(world, sun_elevation_deg=90.0).render(T)
    poor, _ = renderer(world, sun_elevation_deg=90.0, poor_texture=[(0.0, 0.0, 15.0, 30.0)],
                       poor_texture_factor=0.1).render(T)
    x = T[0, 3] + depth * (pixel_rays(Intrinsics.from_config(SMALL)) @ T[:3, :3].T)[..., 0]
    west, east = x < 14.95, x > 15.05
    assert west.mean() > 0.4 and east.mean() > 0.4
    np.testing.assert_array_equal(poor[east], rich[east])
    assert poor[west].std() / rich[west].std() == pytest.approx(0.1, rel=0.05)


def test_shot_noise_has_the_poisson_std():
    r = renderer(flat(), albedo_contrast=0.0, albedo_mean=0.5, sun_elevation_deg=90.0,
                 shot_noise=True, full_well_e=400.0)
    image, _ = r.render(nadir_pose(15.0, 15.0, 5.0))
    sigma = 255 * np.sqrt(0.5 * 400.0) / 400.0             # 9.0 grey levels
    assert image.std() == pytest.approx(sigma, rel=0.05)
    assert image.mean() == pytest.approx(127.5, abs=0.3)


def test_blur_is_applied_before_rounding():
    r = renderer(flat(), blur_sigma_px=1.5)
    T = nadir_pose(15.0, 15.0, 5.0)
    image, depth = r.render(T)
    expected = cv2.GaussianBlur(r.intensity(depth, T), (0, 0), 1.5,
                                borderType=cv2.BORDER_REPLICATE) * 255
    assert np.abs(image - expected).max() <= 0.5 + 1e-3
    sharp, _ = renderer(flat()).render(T)
    assert cv2.Laplacian(image, cv2.CV_32F).std() < 0.5 * cv2.Laplacian(sharp, cv2.CV_32F).std()


def test_same_seed_same_image_other_seed_other_image():
    world, T = flat(), nadir_pose(12.0, 14.0, 5.0, 1.0)
    a, _ = renderer(world, texture_seed=4).render(T)
    b, _ = renderer(world, texture_seed=4).render(T)
    c, _ = renderer(world, texture_seed=5).render(T)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 10
    noisy = [renderer(world, seed=s, shot_noise=True).render(T)[0] for s in (1, 1, 2)]
    np.testing.assert_array_equal(noisy[0], noisy[1])
    assert (noisy[0] != noisy[2]).any()


# --------------------------------------------------------------------------- usefulness
@pytest.mark.parametrize("height", [5.0, 15.0])
def test_klt_corners_cover_the_image(rough, height):
    r = renderer(rough, cam=CameraConfig())
    image, _ = r.render(nadir_pose(30.0, 20.0, float(rough.dem.height_at(30.0, 20.0)) + height,
                                   0.4))
    corners = cv2.goodFeaturesToTrack(image, 300, 0.01, 20).reshape(-1, 2)
    cells, _, _ = np.histogram2d(corners[:, 1], corners[:, 0], bins=(3, 4),
                                 range=((0, 480), (0, 640)))
    assert len(corners) >= 150
    assert cells.min() >= 8


def test_semi_global_matching_is_dense_and_right(rough):
    # two nadir cameras 2 m apart along image x at 10 m: a rectified pair, d = f · B / z
    r = renderer(rough, cam=CameraConfig())
    z = float(rough.dem.height_at(30.0, 20.0)) + 10.0
    left, depth = r.render(nadir_pose(29.0, 20.0, z))
    right, _ = r.render(nadir_pose(31.0, 20.0, z))
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=96, blockSize=5, P1=200,
                                 P2=800, uniquenessRatio=10)
    disparity = sgbm.compute(left, right).astype(np.float32) / 16
    truth = r.intr.f * 2.0 / depth
    seen = np.zeros(left.shape, bool)
    seen[:, 100:] = True                                   # columns the right image also sees
    found = disparity > 0
    assert found[seen].mean() > 0.95
    error = np.abs(disparity - truth)[found & seen]
    assert np.median(error) < 0.3
    assert (error > 1.0).mean() < 0.01
