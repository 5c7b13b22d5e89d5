"""Ray casting against height fields: analytic planes, one half-sphere rock against a
brute-force march, misses.

`cast(origin, dirs)` returns t with the hit at origin + t · dirs. Both code paths are
exercised: a flat list of rays (N, 3) and a camera image of rays (H, W, 3).
"""

from __future__ import annotations

import numpy as np
import pytest

from navcore.config import CameraConfig
from navcore.geometry import Intrinsics, nadir_pose, pixel_rays
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.terrain import Dem, stamp_rocks


def plane_dem(a, b, c, size_m=10.0, res=0.05):
    """z = a·x + b·y + c on [0, size]²."""
    n = int(round(size_m / res)) + 1
    xs = np.arange(n) * res
    h = a * xs[None, :] + b * xs[:, None] + c
    return Dem(h.astype(np.float32), res, (0.0, 0.0))


def plane_t(o, d, a, b, c):
    """Analytic t of o + t·d on z = a·x + b·y + c."""
    return (a * o[0] + b * o[1] + c - o[2]) / (d[..., 2] - a * d[..., 0] - b * d[..., 1])


def camera_rays(x, y, z, yaw=0.0, width=64, height=48, hfov=90.0):
    intr = Intrinsics.from_config(CameraConfig(width=width, height=height, hfov_deg=hfov))
    T = nadir_pose(x, y, z, yaw)
    return T[:3, 3].copy(), (pixel_rays(intr) @ T[:3, :3].T).astype(np.float32)


# --------------------------------------------------------------------------- planes
def test_flat_plane_nadir_and_oblique_rays_single():
    caster = HeightfieldCaster(plane_dem(0, 0, 1.0))
    o = np.array([5.0, 5.0, 6.0])
    d = np.array([[0.0, 0.0, -1.0],        # nadir: t = 5
                  [0.0, 0.0, -2.0],        # scaled: t = 2.5
                  [0.3, -0.2, -1.0],       # oblique, z-scaled: t = 5
                  [0.8, 0.6, -1.0],        # 45° off nadir
                  [-0.6, 0.4, -2.0]])
    t = caster.cast(o, d)
    np.testing.assert_allclose(t, [5.0, 2.5, 5.0, 5.0, 2.5], atol=1e-4)
    hits = o + t[:, None] * d
    np.testing.assert_allclose(hits[:, 2], 1.0, atol=1e-4)


def test_flat_plane_camera_image_exact_depth():
    caster = HeightfieldCaster(plane_dem(0, 0, -0.5))
    o, dirs = camera_rays(5.0, 5.0, 3.0, yaw=0.4)   # footprint 7 x 5.25 m, inside the DEM
    t = caster.cast(o, dirs)
    assert t.shape == dirs.shape[:2]
    np.testing.assert_allclose(t, 3.5, atol=1e-4)   # z-scaled rays: t = height above ground


@pytest.mark.parametrize("a, b", [(0.2, 0.0), (-0.15, 0.3), (0.36, -0.36)])
def test_tilted_plane_matches_analytic_intersection(a, b):
    c = 1.0 - 5 * a - 5 * b   # z = 1 at the centre
    caster = HeightfieldCaster(plane_dem(a, b, c))
    rng = np.random.default_rng(0)
    o = np.array([5.0, 5.0, 5.0])
    d = np.c_[rng.uniform(-0.9, 0.9, (300, 2)), -np.ones(300)]
    expect = plane_t(o, d, a, b, c)
    hit = o + expect[:, None] * d
    d = d[(np.abs(hit[:, :2] - 5.0) < 4.8).all(axis=1)]   # analytic hit on the DEM
    assert len(d) > 250
    t = caster.cast(o, d)
    np.testing.assert_allclose(t, plane_t(o, d, a, b, c), atol=2e-4)
    # and as an image (its rays whose analytic hit lies 0.6 m or more inside the DEM)
    o2, dirs = camera_rays(5.0, 5.0, 3.0, yaw=1.0)
    t2 = caster.cast(o2, dirs)
    expect2 = plane_t(o2, dirs.astype(np.float64), a, b, c)
    hit2 = o2 + expect2[..., None] * dirs
    on = (np.abs(hit2[..., :2] - 5.0) < 4.4).all(axis=-1)
    assert on.mean() > 0.8
    np.testing.assert_allclose(t2[on], expect2[on], atol=2e-4)


# --------------------------------------------------------------------------- one rock
def rock_world(diameter=0.6, res=0.02, size_m=6.0):
    n = int(round(size_m / res)) + 1
    base = Dem(np.zeros((n, n), np.float32), res, (0.0, 0.0))
    centre = size_m / 2
    dem = Dem(stamp_rocks(base, np.array([[centre, centre, diameter]])), res, (0.0, 0.0))
    return dem, centre


def brute_force_t(dem, o, d, t_max, n=4000, chunk=128):
    """First t where the ray is at or below the bilinear DEM: march, then bisect."""
    ts = np.linspace(0.0, t_max, n)
    out = np.full(len(d), np.nan)
    for s in range(0, len(d), chunk):
        dd = d[s:s + chunk]
        p = o[None, None, :] + ts[None, :, None] * dd[:, None, :]
        under = p[..., 2] <= dem.height_at(p[..., 0], p[..., 1])
        first = np.argmax(under, axis=1)
        hit = under[np.arange(len(dd)), first]
        lo, hi = ts[np.maximum(first - 1, 0)], ts[first]
        for _ in range(40):
            m = (lo + hi) / 2
            pm = o[None, :] + m[:, None] * dd
            u = pm[:, 2] <= dem.height_at(pm[:, 0], pm[:, 1])
            hi, lo = np.where(u, m, hi), np.where(u, lo, m)
        out[s:s + chunk] = np.where(hit, hi, np.nan)
    return out


def penetration_before(dem, o, d, t, n=3000):
    """Largest depth [m] the ray goes below the DEM before t (what a cast would skip)."""
    f = np.linspace(0.0, 1.0, n)[None, :] * t[:, None]
    p = o[None, None, :] + f[..., None] * d[:, None, :]
    return np.nanmax(dem.height_at(p[..., 0], p[..., 1]) - p[..., 2], axis=1)


def check_against_brute_force(dem, o, d, t, t_max, tol=5e-3, sliver=3e-3):
    """Every ray agrees with the brute force to `tol` [m] along the ray, or it grazes the
    surface: the caster's point lies within `sliver` [m] of the DEM height and the ray goes
    no deeper than `sliver` below the DEM before it (a thin sliver of rock skipped)."""
    tb = brute_force_t(dem, o, d, t_max)
    assert np.array_equal(np.isnan(t), np.isnan(tb))
    length = np.linalg.norm(d, axis=1)
    err = np.abs(t - tb) * length
    off = err > tol
    if off.any():
        skipped = penetration_before(dem, o, d[off], np.nan_to_num(t[off]))
        p = o + t[off][:, None] * d[off]
        on_surface = np.abs(p[:, 2] - dem.height_at(p[:, 0], p[:, 1])) < sliver
        bad = ~(on_surface & (skipped < sliver))
        assert not bad.any(), (
            f"{bad.sum()} of {len(d)} rays off by up to {err[off][bad].max():.3f} m "
            f"(skipping rock {skipped[bad].max():.3f} m deep); e.g. dir {d[off][bad][0]}")
    return tb


@pytest.mark.parametrize("height, offset", [(1.0, 1.2), (2.0, 2.0), (3.0, 2.5), (5.5, 0.0)])
def test_rock_random_rays_match_brute_force(height, offset):
    """A 0.6 m rock (the largest of the default size-frequency law) seen by rays up to 56°
    off nadir (the corner of a 100° camera) from the side and from above."""
    dem, cx = rock_world()
    caster = HeightfieldCaster(dem)
    rng = np.random.default_rng(int(height * 10))
    o = np.array([cx - offset, cx + 0.05, height])
    tx = rng.uniform(cx - 0.3, cx + 0.9, 600)
    ty = rng.uniform(cx - 0.36, cx + 0.36, 600)
    d = np.c_[tx - o[0], ty - o[1], np.full(600, -height)]
    d = d[np.hypot(d[:, 0], d[:, 1]) <= height * np.tan(np.deg2rad(56))]
    assert len(d) > 250
    t = caster.cast(o, d)
    tb = check_against_brute_force(dem, o, d, t, t_max=1.05)
    on_rock = (o[2] + tb * d[:, 2]) > 0.01
    assert on_rock.sum() > 50, "many rays hit the rock itself"


def test_rock_camera_image_matches_brute_force():
    dem, cx = rock_world(size_m=10.0)   # the whole footprint on the DEM
    caster = HeightfieldCaster(dem)
    o, dirs = camera_rays(cx - 1.2, cx + 0.1, 1.8, yaw=0.3, hfov=100.0)
    t = caster.cast(o, dirs).reshape(-1)
    d = dirs.reshape(-1, 3).astype(np.float64)
    tb = check_against_brute_force(dem, o, d, t, t_max=1.8 * 1.05)  # z-scaled: t ~ height
    assert ((o[2] + tb * d[:, 2]) > 0.01).sum() > 40, "the rock fills part of the image"


@pytest.mark.parametrize("height, distance", [(2.0, 2.0), (3.0, 3.0), (1.2, 1.5)])
def test_ray_over_the_rock_top_hits_the_rock_not_the_ground_behind(height, distance):
    """Rays aimed through points 2 cm below the rock's top profile must stop on the rock;
    rays 2 cm above it pass and land on the ground behind (or on the rock's far side, as
    the brute force says)."""
    dem, cx = rock_world()
    r = 0.3
    caster = HeightfieldCaster(dem)
    o = np.array([cx - distance, cx, height])
    lat = np.array([-0.12, -0.06, 0.0, 0.06, 0.12])
    top = np.sqrt(r * r - lat**2)
    for dz, expect_rock in ((-0.02, True), (0.02, False)):
        target = np.c_[np.full(5, cx), cx + lat, top + dz]
        d = target - o
        t = caster.cast(o, d)
        t_ground = height / -d[:, 2]
        tb = brute_force_t(dem, o, d, 1.2)
        np.testing.assert_allclose(t, tb, atol=5e-3)
        if expect_rock:
            assert (t < 1.0).all() and (t < t_ground - 0.05).all()
            hit = o + t[:, None] * d
            assert (hit[:, 2] > top - 0.1).all()
        else:
            assert (t > 1.0).all()


def test_large_rock_shallow_rays_match_brute_force():
    """A 1 m rock seen by shallow rays (50°-66° off nadir, a wide-angle camera or a low
    pass): the first hit must still be the first crossing (occlusion)."""
    dem, cx = rock_world(diameter=1.0, res=0.02)
    caster = HeightfieldCaster(dem)
    rng = np.random.default_rng(11)
    o = np.array([cx - 2.0, cx, 1.5])
    tx = rng.uniform(cx - 0.5, cx + 1.5, 800)
    ty = rng.uniform(cx - 0.6, cx + 0.6, 800)
    d = np.c_[tx - o[0], ty - o[1], np.full(800, -1.5)]
    check_against_brute_force(dem, o, d, caster.cast(o, d), t_max=1.05)


# --------------------------------------------------------------------------- misses
def test_rays_that_miss_the_dem_are_nan():
    caster = HeightfieldCaster(plane_dem(0, 0, 0.0))
    o = np.array([5.0, 5.0, 2.0])
    d = np.array([[1.0, 0.0, -0.01],     # would meet z = 0 at x = 205
                  [0.0, -1.0, -0.1],     # y = -15
                  [0.0, 0.0, -1.0]])     # nadir: hits
    t = caster.cast(o, d)
    assert np.isnan(t[:2]).all()
    assert t[2] == pytest.approx(2.0, abs=1e-4)
    # from outside the terrain, looking further away
    t_out = caster.cast(np.array([-3.0, 5.0, 2.0]), np.array([[-0.5, 0.0, -1.0],
                                                               [0.0, 0.0, -1.0]]))
    assert np.isnan(t_out).all()


def test_camera_partly_off_the_dem():
    """An image half beyond the DEM edge: rays landing beyond it are NaN, rays landing on
    it (at least two cells inside) get the exact depth."""
    dem = plane_dem(0, 0, 1.0)
    caster = HeightfieldCaster(dem)
    for x in (1.0, 9.5):
        o, dirs = camera_rays(x, 5.0, 4.0)
        t = caster.cast(o, dirs)
        ground = o + 3.0 * dirs.astype(np.float64)      # analytic hit at t = 3
        margin = 2 * dem.resolution
        inside = ((ground[..., 0] >= margin) & (ground[..., 0] <= 10 - margin)
                  & (ground[..., 1] >= margin) & (ground[..., 1] <= 10 - margin))
        outside = (ground[..., 0] < 0) | (ground[..., 0] > 10)
        assert outside.sum() > 100
        assert np.isnan(t[outside]).all()
        assert np.isfinite(t[inside]).all(), (
            f"camera at x={x}: {np.isnan(t[inside]).sum()} of {inside.sum()} rays landing on "
            f"the DEM are NaN, at ground x {np.unique(ground[inside & np.isnan(t)][:, 0].round(2))}")
        np.testing.assert_allclose(t[inside], 3.0, atol=1e-4)


def test_ray_from_below_the_terrain_is_nan_or_behind():
    caster = HeightfieldCaster(plane_dem(0, 0, 1.0))
    t = caster.cast(np.array([5.0, 5.0, 0.5]), np.array([[0.0, 0.0, -1.0]]))
    assert not (t > 0).any()
