"""Simulated range sensor: points on the terrain, the stereo depth-noise model, height
variance and pixel footprint."""

from __future__ import annotations

import numpy as np
import pytest

from navcore.config import CameraConfig, StereoNoiseConfig
from navcore.geometry import Intrinsics, nadir_pose, project
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.sensors import SimulatedRangeSensor, depth_sigma
from navcore.sim.terrain import Dem
from navcore.types import PoseStamped


def flat(height=0.0, size_m=20.0, res=0.05):
    n = int(round(size_m / res)) + 1
    return Dem(np.full((n, n), height, np.float32), res, (0.0, 0.0))


def sensor(dem, cam=CameraConfig(width=64, height=48, hfov_deg=90.0), sigma_px=0.25,
           baseline=4.8, seed=0):
    intr = Intrinsics.from_config(cam)
    noise = StereoNoiseConfig(disparity_sigma_px=sigma_px, baseline=baseline)
    return SimulatedRangeSensor(HeightfieldCaster(dem), intr, noise,
                                np.random.default_rng(seed)), intr


def pose(x, y, z, yaw=0.0, t_ns=0):
    return PoseStamped(t_ns, nadir_pose(x, y, z, yaw))


def test_depth_sigma_formula():
    noise = StereoNoiseConfig(disparity_sigma_px=0.25, baseline=0.5)
    # 5² · 0.25 / (100 · 0.5) = 0.125
    assert depth_sigma(np.float32(5.0), 100.0, noise) == pytest.approx(0.125, rel=1e-6)
    assert depth_sigma(np.float32(10.0), 100.0, noise) == pytest.approx(0.5, rel=1e-6)


def test_noise_free_points_lie_on_the_terrain_and_reproject_to_their_pixel():
    dem = Dem((0.1 * np.arange(401)[None, :] * 0.05 + np.zeros((401, 1))).astype(np.float32),
              0.05, (0.0, 0.0))   # z = 0.1·x
    s, intr = sensor(dem, sigma_px=0.0)
    p = pose(10.0, 10.0, 6.0, yaw=0.7)
    img = s.measure(p)
    pts = img.points_world.astype(np.float64)
    assert img.valid.all()
    np.testing.assert_allclose(pts[..., 2], 0.1 * pts[..., 0], atol=2e-4)
    uvz = project(p.T_world_camera, intr, pts.reshape(-1, 3))
    u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    np.testing.assert_allclose(uvz[:, 0], u.ravel(), atol=2e-3)
    np.testing.assert_allclose(uvz[:, 1], v.ravel(), atol=2e-3)
    # depth along the optical axis, and the footprint is depth / f
    np.testing.assert_allclose(img.footprint_m * intr.f, uvz[:, 2].reshape(img.footprint_m.shape),
                               rtol=1e-4)


def test_nadir_camera_over_flat_ground_sees_the_expected_rectangle():
    s, intr = sensor(flat(1.0), sigma_px=0.0)
    img = s.measure(pose(10.0, 10.0, 6.0))
    pts = img.points_world
    np.testing.assert_allclose(pts[..., 2], 1.0, atol=1e-4)
    # 90° hfov, 5 m above ground: 10 m wide, 7.5 m high footprint, image x = east,
    # image rows = south (row 0 is the northern edge)
    half_w = 5.0 * (intr.width - 1) / 2 / intr.f
    assert pts[..., 0].min() == pytest.approx(10.0 - half_w, abs=1e-3)
    assert pts[..., 0].max() == pytest.approx(10.0 + half_w, abs=1e-3)
    assert pts[0, 0, 1] > pts[-1, 0, 1]
    assert pts[0, 0, 0] < pts[0, -1, 0]
    np.testing.assert_allclose(img.footprint_m, 5.0 / intr.f, rtol=1e-5)
    np.testing.assert_allclose(img.height_var_m2, 0.0)


def test_depth_noise_matches_the_stereo_model_on_a_flat_plane():
    """sigma_z = z² σd / (f B): z = 5 m, σd = 0.25 px, f = 80 px (hfov 90°, 160 px),
    B = 4.8 m -> 0.0163 m. Over 5 frames x 19200 pixels the empirical std is within 3 %."""
    cam = CameraConfig(width=160, height=120, hfov_deg=90.0)
    s, intr = sensor(flat(0.0), cam=cam, seed=42)
    assert intr.f == pytest.approx(80.0)
    expected = 25.0 * 0.25 / (80.0 * 4.8)
    errs = []
    for k in range(5):
        img = s.measure(pose(8.0 + 0.5 * k, 10.0, 5.0, yaw=0.3 * k))
        noisy_depth = 5.0 - img.points_world[..., 2].astype(np.float64)  # nadir: depth = dz
        errs.append((noisy_depth - 5.0).ravel())
        # footprint follows the measured depth; height variance is sigma_z² of the measured
        # depth (all a stereo camera knows; nadir: d_z = -1), about sigma_z(5 m)²
        np.testing.assert_allclose(img.footprint_m * intr.f, noisy_depth, atol=1e-4)
        measured_sigma = noisy_depth**2 * 0.25 / (80.0 * 4.8)
        np.testing.assert_allclose(img.height_var_m2, measured_sigma**2, rtol=1e-3)
        assert img.height_var_m2.mean() == pytest.approx(expected**2, rel=0.01)
    e = np.concatenate(errs)
    assert e.size == 5 * 160 * 120
    assert e.std() == pytest.approx(expected, rel=0.03)
    assert abs(e.mean()) < 4 * expected / np.sqrt(e.size)
    # noise moves points along their rays: x, y shift by depth error times the ray slope
    img = s.measure(pose(10.0, 10.0, 5.0))
    clean, _ = sensor(flat(0.0), cam=cam, sigma_px=0.0)
    ref = clean.measure(pose(10.0, 10.0, 5.0)).points_world
    dz = img.points_world[..., 2] - ref[..., 2]
    rays = (img.points_world - np.array([10.0, 10.0, 5.0], np.float32))
    np.testing.assert_allclose(img.points_world[..., 0] - ref[..., 0],
                               dz * rays[..., 0] / rays[..., 2], atol=1e-4)


def test_noise_scales_with_depth_squared():
    cam = CameraConfig(width=160, height=120, hfov_deg=90.0)
    stds = []
    for z in (2.5, 5.0):
        s, _ = sensor(flat(0.0), cam=cam, seed=1, baseline=2.0)
        img = s.measure(pose(10.0, 10.0, z))
        stds.append(np.std(img.points_world[..., 2]))
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.05)


def test_height_variance_of_oblique_pixels_is_scaled_by_ray_z():
    """Height variance = (sigma_z · d_z)² with d_z the world z of the ray scaled to unit
    camera depth; for a nadir camera d_z = -1 for every pixel, so var = sigma_z²; over a
    tilted terrain the depth differs per pixel and the variance follows it (z⁴)."""
    dem = Dem((0.2 * np.arange(401)[None, :] * 0.05 + np.zeros((401, 1))).astype(np.float32),
              0.05, (0.0, 0.0))
    s, intr = sensor(dem, sigma_px=0.5)
    img = s.measure(pose(10.0, 10.0, 8.0))
    depth = img.footprint_m * intr.f                       # the measured depth
    sigma = depth**2 * 0.5 / (intr.f * 4.8)
    np.testing.assert_allclose(img.height_var_m2, sigma**2, rtol=1e-3)
    assert depth.max() - depth.min() > 1.0
    west, east = img.height_var_m2[:, :5].mean(), img.height_var_m2[:, -5:].mean()
    d_w, d_e = depth[:, :5].mean(), depth[:, -5:].mean()   # ground rises to the east
    assert west / east == pytest.approx((d_w / d_e) ** 4, rel=0.02)


def test_same_seed_same_measurements():
    a, _ = sensor(flat(0.0), seed=7)
    b, _ = sensor(flat(0.0), seed=7)
    c, _ = sensor(flat(0.0), seed=8)
    p = pose(10.0, 10.0, 5.0)
    pa, pb, pc = (x.measure(p).points_world for x in (a, b, c))
    np.testing.assert_array_equal(pa, pb)
    assert not np.array_equal(pa, pc)


def test_pixels_beyond_the_terrain_are_invalid():
    s, intr = sensor(flat(0.0, size_m=10.0), sigma_px=0.25)
    img = s.measure(pose(0.0, 5.0, 3.0))   # west half of the image beyond x = 0
    x_ground = img.pose.position[0] + (np.arange(intr.width) - intr.cx) / intr.f * 3.0
    west = x_ground < -0.01
    assert west.sum() > 10
    assert (~img.valid[:, west]).all()
    assert np.isnan(img.points_world[:, west]).all()
    assert img.t_ns == img.pose.t_ns == 0
