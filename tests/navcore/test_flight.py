"""Flight plans and trajectories: frame spacing, terrain following, yaw, lawnmower and line
patterns."""

from __future__ import annotations

import numpy as np
import pytest

from navcore.config import FlightConfig, LawnmowerPattern, LinePattern
from navcore.errors import InvalidInput
from navcore.sim.flight import (TerrainFollower, lawnmower_waypoints, line_waypoints,
                                plan_waypoints, sample_trajectory)
from navcore.sim.terrain import Dem


def plane(a=0.0, b=0.0, c=0.0, size_m=30.0, res=0.05, origin=(-5.0, -5.0)):
    n = int(round(size_m / res)) + 1
    xs = origin[0] + np.arange(n) * res
    ys = origin[1] + np.arange(n) * res
    return Dem((a * xs[None, :] + b * ys[:, None] + c).astype(np.float32), res, origin)


def positions(poses):
    return np.array([p.position for p in poses])


# --------------------------------------------------------------------------- trajectories
def test_frame_spacing_is_speed_over_frame_rate():
    wp = np.array([[0.0, 0.0, 5.0], [10.0, 0.0, 5.0]])
    poses = sample_trajectory(wp, speed=2.0, frame_rate=4.0, follower=TerrainFollower(plane(c=2.0)))
    assert len(poses) == 21                       # 10 m at 0.5 m per frame, both ends
    p = positions(poses)
    np.testing.assert_allclose(np.diff(p[:, 0]), 0.5, atol=1e-9)
    np.testing.assert_allclose(p[:, 1], 0.0)
    np.testing.assert_allclose(p[:, 2], 7.0, atol=1e-4)   # 5 m above ground at 2 m
    assert p[-1] == pytest.approx([10.0, 0.0, 7.0], abs=1e-4)
    t = np.array([q.t_ns for q in poses])
    np.testing.assert_array_equal(np.diff(t), 250_000_000)
    assert t[0] == 0


def test_t0_and_uneven_length():
    wp = np.array([[0.0, 0.0, 3.0], [0.0, 3.3, 3.0]])
    poses = sample_trajectory(wp, 1.0, 2.0, TerrainFollower(plane()), t0_ns=5_000)
    assert len(poses) == 7                        # 0, 0.5, ..., 3.0 (3.3 not reached)
    assert poses[0].t_ns == 5_000 and poses[-1].t_ns == 5_000 + 3_000_000_000
    assert positions(poses)[-1, 1] == pytest.approx(3.0)


def test_spacing_is_along_the_path_through_corners():
    wp = np.array([[0.0, 0.0, 4.0], [4.0, 0.0, 4.0], [4.0, 3.0, 6.0]])
    poses = sample_trajectory(wp, 1.0, 2.0, TerrainFollower(plane()))
    assert len(poses) == 15                       # 7 m of path, 0.5 m apart
    p = positions(poses)
    assert p[8] == pytest.approx([4.0, 0.0, 4.0], abs=1e-4)    # the corner at s = 4 m
    assert p[10] == pytest.approx([4.0, 1.0, 4.0 + 2.0 / 3.0], abs=1e-4)  # h interpolated
    assert p[-1] == pytest.approx([4.0, 3.0, 6.0], abs=1e-4)
    # yaw along the direction of flight: image x axis along the leg's direction
    east, north = poses[3].T_world_camera, poses[12].T_world_camera
    assert east[:3, 0] == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)
    assert north[:3, 0] == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)
    for q in poses:   # always nadir
        assert q.T_world_camera[:3, 2] == pytest.approx([0.0, 0.0, -1.0])
        np.testing.assert_allclose(q.T_world_camera[:3, :3] @ q.T_world_camera[:3, :3].T,
                                   np.eye(3), atol=1e-12)


def test_terrain_following_keeps_height_above_a_slope():
    dem = plane(a=0.2, b=-0.1, c=1.0)              # an 12.6° slope
    wp = np.array([[2.0, 3.0, 5.5], [18.0, 15.0, 5.5]])
    poses = sample_trajectory(wp, 1.5, 3.0, TerrainFollower(dem))
    p = positions(poses)
    ground = 0.2 * p[:, 0] - 0.1 * p[:, 1] + 1.0
    np.testing.assert_allclose(p[:, 2] - ground, 5.5, atol=2e-3)


def test_terrain_following_smooths_a_rock_away():
    h = np.zeros((401, 401), np.float32)
    h[195:206, 195:206] = 0.5                     # a 0.5 m box 0.5 m wide at (10, 10)
    dem = Dem(h, 0.05, (0.0, 0.0))
    poses = sample_trajectory(np.array([[2.0, 10.0, 5.0], [18.0, 10.0, 5.0]]), 1.0, 4.0,
                              TerrainFollower(dem))
    z = positions(poses)[:, 2]
    assert z.max() - 5.0 < 0.1                    # follows the smoothed terrain, not the rock
    assert z.max() > 5.0                          # ... which the rock still raises a little
    np.testing.assert_allclose(z[:8], 5.0, atol=1e-3)


def test_following_clamps_to_the_terrain_edge():
    dem = plane(a=0.1, size_m=10.0, origin=(0.0, 0.0))
    f = TerrainFollower(dem)
    # beyond the east edge the ground is the edge value (smoothed block mean near the edge)
    assert f.ground(np.array([30.0]), np.array([5.0]))[0] == pytest.approx(
        f.ground(np.array([10.0]), np.array([5.0]))[0], abs=1e-6)
    assert np.isfinite(f.ground(np.array([-100.0]), np.array([100.0]))).all()


def test_single_waypoint_gives_one_pose():
    poses = sample_trajectory(np.array([[3.0, 4.0, 5.0]]), 1.0, 2.0, TerrainFollower(plane()))
    assert len(poses) == 1
    assert poses[0].position == pytest.approx([3.0, 4.0, 5.0], abs=1e-4)


# --------------------------------------------------------------------------- lawnmower
def segments(wp):
    return [(wp[i, :2], wp[i + 1, :2]) for i in range(0, len(wp) - 1, 2)]


def dist_to_lines(pts, wp):
    """Distance of points (N, 2) to the nearest survey line (segments wp[0]-wp[1], ...)."""
    best = np.full(len(pts), np.inf)
    for a, b in segments(wp):
        ab = b - a
        t = np.clip(((pts - a) @ ab) / (ab @ ab), 0, 1)
        best = np.minimum(best, np.linalg.norm(pts - (a + t[:, None] * ab), axis=1))
    return best


def test_lawnmower_over_a_rectangle_hand_computed():
    p = LawnmowerPattern(kind="lawnmower", rect=(0.0, 0.0, 10.0, 6.0), spacing=2.0, height=4.0)
    wp = lawnmower_waypoints(p)
    expect = [[0, 1], [10, 1], [10, 3], [0, 3], [0, 5], [10, 5]]   # 3 lines centred, boustrophedon
    np.testing.assert_allclose(wp[:, :2], expect, atol=1e-9)
    np.testing.assert_allclose(wp[:, 2], 4.0)


@pytest.mark.parametrize("heading", [0.0, 30.0, 90.0, 135.0])
def test_lawnmower_covers_the_rectangle_at_its_spacing(heading):
    rect = (2.0, -3.0, 14.0, 5.0)
    p = LawnmowerPattern(kind="lawnmower", rect=rect, spacing=1.5, heading_deg=heading)
    wp = lawnmower_waypoints(p)
    assert len(wp) % 2 == 0
    xy = wp[:, :2]
    assert (xy[:, 0] >= rect[0] - 1e-9).all() and (xy[:, 0] <= rect[2] + 1e-9).all()
    assert (xy[:, 1] >= rect[1] - 1e-9).all() and (xy[:, 1] <= rect[3] + 1e-9).all()
    direction = np.array([np.cos(np.deg2rad(heading)), np.sin(np.deg2rad(heading))])
    normal = np.array([-direction[1], direction[0]])
    offsets = []
    for k, (a, b) in enumerate(segments(wp)):
        ab = b - a
        # each line runs along the heading, alternating direction
        assert abs(ab @ normal) < 1e-9
        assert np.sign(ab @ direction) == (1 if k % 2 == 0 else -1)
        offsets.append(a @ normal)
    np.testing.assert_allclose(np.abs(np.diff(offsets)), 1.5, atol=1e-9)
    # each line is a full chord: both ends on the rectangle's border
    on_x = np.isclose(xy[:, 0], rect[0]) | np.isclose(xy[:, 0], rect[2])
    on_y = np.isclose(xy[:, 1], rect[1]) | np.isclose(xy[:, 1], rect[3])
    assert (on_x | on_y).all()
    # every point of the rectangle is within spacing/2 across-track of a line
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(rect[0], rect[2], 4000), rng.uniform(rect[1], rect[3], 4000)]
    across = np.min(np.abs((pts @ normal)[:, None] - np.array(offsets)[None, :]), axis=1)
    assert across.max() <= 0.75 + 1e-6
    if heading in (0.0, 90.0):   # axis-aligned: also within spacing/2 of a line itself
        assert dist_to_lines(pts, wp).max() <= 0.75 + 1e-6


def test_lawnmower_over_a_circle():
    cx, cy, r = 5.0, 5.0, 4.0
    p = LawnmowerPattern(kind="lawnmower", circle=(cx, cy, r), spacing=2.0, height=6.0)
    wp = lawnmower_waypoints(p)
    # 4 lines at y = 2, 4, 6, 8, chords of the circle, boustrophedon
    ys = wp[::2, 1]
    np.testing.assert_allclose(ys, [2.0, 4.0, 6.0, 8.0])
    np.testing.assert_allclose(np.hypot(wp[:, 0] - cx, wp[:, 1] - cy), r, atol=1e-9)
    half = np.sqrt(r * r - (ys - cy) ** 2)
    np.testing.assert_allclose(wp[0::4, 0], cx - half[0::2])      # west to east
    np.testing.assert_allclose(wp[2::4, 0], cx + half[1::2])      # east to west
    # every point in the circle lies within spacing/2 of a line's offset
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 2 * np.pi, 3000)
    rr = r * np.sqrt(rng.uniform(0, 1, 3000))
    py = cy + rr * np.sin(a)
    assert np.min(np.abs(py[:, None] - ys[None, :]), axis=1).max() <= 1.0 + 1e-9


def test_lawnmower_that_covers_no_line_is_invalid():
    p = LawnmowerPattern(kind="lawnmower", rect=(0.0, 0.0, 0.0, 0.0), spacing=1.0)
    with pytest.raises(InvalidInput) as info:
        lawnmower_waypoints(p)
    assert "flight.pattern" in str(info.value)


# --------------------------------------------------------------------------- line
def test_line_with_heading():
    p = LinePattern(kind="line", center=(3.0, 4.0), length=10.0, heading_deg=90.0, height=5.0)
    wp = line_waypoints(p, np.random.default_rng(0))
    np.testing.assert_allclose(wp, [[3.0, -1.0, 5.0], [3.0, 9.0, 5.0]], atol=1e-9)


def test_line_with_random_heading_is_reproducible_by_seed():
    pattern = LinePattern(kind="line", center=(10.0, -2.0), length=8.0)
    a = plan_waypoints(FlightConfig(pattern=pattern, seed=3))
    b = plan_waypoints(FlightConfig(pattern=pattern, seed=3))
    c = plan_waypoints(FlightConfig(pattern=pattern, seed=4))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    for wp in (a, c):
        assert np.linalg.norm(wp[1, :2] - wp[0, :2]) == pytest.approx(8.0)
        assert wp.mean(axis=0)[:2] == pytest.approx([10.0, -2.0])
        np.testing.assert_allclose(wp[:, 2], 5.5)


def test_random_headings_are_spread_over_the_circle():
    pattern = LinePattern(kind="line", center=(0.0, 0.0), length=2.0)
    headings = []
    for seed in range(200):
        wp = plan_waypoints(FlightConfig(pattern=pattern, seed=seed))
        d = wp[1] - wp[0]
        headings.append(np.arctan2(d[1], d[0]))
    counts, _ = np.histogram(headings, bins=4, range=(-np.pi, np.pi))
    assert counts.min() > 30


def test_plan_waypoints_passes_waypoints_through():
    wp = plan_waypoints(FlightConfig(waypoints=[(1, 2, 3), (4, 5, 6)]))
    np.testing.assert_array_equal(wp, [[1, 2, 3], [4, 5, 6]])
    lm = plan_waypoints(FlightConfig(pattern=LawnmowerPattern(kind="lawnmower",
                                                              rect=(0, 0, 10, 6), spacing=2)))
    assert lm.shape == (6, 3)
