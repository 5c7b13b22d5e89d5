"""Smooth 6-DoF trajectory: hover, turn and leg phases, exact cruise, limits, derivatives
consistent with positions and rotations, attitude along the thrust."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navcore.config import FlightConfig, LinePattern
from navcore.errors import InvalidInput
from navcore.geometry import T_world_camera_from_body
from navcore.sim.flight import TerrainFollower
from navcore.sim.motion import Trajectory
from navcore.sim.terrain import Dem

G = 3.721


def terrain(slope=0.0, bump=0.0, res=0.1, size_m=40.0, origin=(-10.0, -10.0)) -> TerrainFollower:
    """A plane z = slope · x plus sinusoidal bumps of amplitude `bump` [m]."""
    n = round(size_m / res) + 1
    xs = origin[0] + np.arange(n) * res
    ys = origin[1] + np.arange(n) * res
    h = slope * xs[None, :] + bump * np.sin(xs[None, :] / 1.3) * np.cos(ys[:, None] / 1.7)
    return TerrainFollower(Dem(h.astype(np.float32), res, origin))


def phases(traj, kind):
    return [p for p in traj.phases if p.kind == kind]


L_PATH = np.array([[0.0, 0.0, 5.0], [8.0, 0.0, 5.0], [8.0, 6.0, 4.0]])


def test_hover_at_every_waypoint_then_turn_then_leg():
    follower = terrain(slope=0.05, bump=0.3)
    traj = Trajectory(L_PATH, speed=1.0, hover_s=1.5, follower=follower)
    assert [p.kind for p in traj.phases] == ["hover", "move", "hover", "turn", "move", "hover"]
    hovers = phases(traj, "hover")
    assert all(p.t1_s - p.t0_s == pytest.approx(1.5) for p in hovers)
    assert traj.duration_s == pytest.approx(traj.phases[-1].t1_s)
    for wp, p in zip(L_PATH, hovers):
        t = np.linspace(p.t0_s, p.t1_s, 7)
        ground = follower.ground(np.array([wp[0]]), np.array([wp[1]]))[0]
        expected = np.tile([wp[0], wp[1], ground + wp[2]], (7, 1))
        np.testing.assert_allclose(traj.position(t), expected, atol=1e-9)
        np.testing.assert_allclose(np.ptp(traj.position(t), axis=0), 0.0, atol=1e-12)
        np.testing.assert_allclose(traj.velocity(t), 0.0, atol=1e-12)
        np.testing.assert_allclose(traj.acceleration(t), 0.0, atol=1e-12)


def test_single_waypoint_is_a_pure_hover():
    traj = Trajectory(np.array([[1.0, 2.0, 3.0]]), 1.0, hover_s=4.0, follower=terrain(slope=0.1))
    assert traj.duration_s == pytest.approx(4.0)
    t = np.linspace(-1.0, 5.0, 13)
    np.testing.assert_allclose(traj.position(t), np.tile([1.0, 2.0, 3.1], (13, 1)), atol=1e-5)
    np.testing.assert_allclose(traj.specific_force_body(t), np.tile([0.0, 0.0, G], (13, 1)))
    np.testing.assert_allclose(traj.angular_velocity_body(t), 0.0)


def test_cruise_is_exactly_constant_velocity_along_the_leg():
    heading = np.deg2rad(30.0)
    u = np.array([np.cos(heading), np.sin(heading)])
    wp = np.array([[0.0, 0.0, 5.0], [*(12.0 * u), 5.0]])
    traj = Trajectory(wp, speed=1.5, hover_s=0.0, follower=terrain(slope=0.05, bump=0.3),
                      max_accel_mps2=0.75)
    (move,) = phases(traj, "move")
    ramp_s = 2 * 1.5 / 0.75                     # a = A sin²: mean A / 2 over the ramp
    assert move.t1_s - move.t0_s == pytest.approx(2 * ramp_s + (12.0 - 2 * 1.5 ** 2 / 0.75) / 1.5)
    t = np.linspace(move.t0_s + ramp_s, move.t1_s - ramp_s, 50)
    v, a, p = traj.velocity(t), traj.acceleration(t), traj.position(t)
    np.testing.assert_allclose(v[:, :2], np.tile(1.5 * u, (50, 1)), atol=1e-12)
    np.testing.assert_allclose(a[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(p[:, :2] - p[:1, :2], 1.5 * (t - t[0])[:, None] * u, atol=1e-9)
    assert np.abs(v[:, 2]).max() > 0.01        # terrain following still moves vertically
    # cruise distance: the ramp covers v² / A
    np.testing.assert_allclose(p[0, :2], 1.5 ** 2 / 0.75 * u, atol=1e-9)


def test_speed_and_acceleration_limits_everywhere():
    follower = terrain(bump=0.3)
    traj = Trajectory(L_PATH, speed=1.6, hover_s=0.5, follower=follower, max_accel_mps2=0.8)
    t = np.linspace(-1.0, traj.duration_s + 1.0, 40001)
    v, a = traj.velocity(t), traj.acceleration(t)
    speed, accel = np.hypot(v[:, 0], v[:, 1]), np.hypot(a[:, 0], a[:, 1])
    assert speed.max() == pytest.approx(1.6, abs=1e-6) and speed.max() <= 1.6 + 1e-12
    assert accel.max() == pytest.approx(0.8, abs=1e-5) and accel.max() <= 0.8 + 1e-12
    # continuous acceleration: no jumps between samples 0.5 ms apart
    assert np.abs(np.diff(a, axis=0)).max() < 5e-3
    # a short leg never reaches cruise speed: peak sqrt(L A / 2)
    short = Trajectory(np.array([[0.0, 0.0, 5.0], [0.5, 0.0, 5.0]]), 2.0, 0.0, follower, 0.8)
    peak = np.hypot(*short.velocity(np.linspace(0, short.duration_s, 2001))[:, :2].T).max()
    assert peak == pytest.approx(np.sqrt(0.5 * 0.8 / 2), rel=1e-4)
    assert short.position(np.array([short.duration_s]))[0, 0] == pytest.approx(0.5, abs=1e-12)


def test_derivatives_match_finite_differences():
    traj = Trajectory(L_PATH, 1.0, 0.5, terrain(slope=0.05, bump=0.3))
    t = np.linspace(0.1, traj.duration_s - 0.1, 997)
    d = 1e-4
    fd = lambda f: (f(t + d) - f(t - d)) / (2 * d)
    np.testing.assert_allclose(fd(traj.position), traj.velocity(t), atol=1e-7)
    np.testing.assert_allclose(fd(traj.velocity), traj.acceleration(t), atol=1e-6)


def test_angular_velocity_is_the_derivative_of_rotation():
    traj = Trajectory(L_PATH, 1.0, 0.5, terrain(slope=0.05, bump=0.3))
    t = np.linspace(0.1, traj.duration_s - 0.1, 1001)
    d = 1e-5
    R0, R1 = traj.rotation(t - d), traj.rotation(t + d)
    fd = Rotation.from_matrix(np.einsum("nki,nkj->nij", R0, R1)).as_rotvec() / (2 * d)
    omega = traj.angular_velocity_body(t)
    np.testing.assert_allclose(fd, omega, atol=1e-5)
    assert np.abs(omega[:, 1:]).max(axis=0).min() > 0.1   # pitch and yaw both exercised


def test_attitude_along_thrust_and_heading():
    traj = Trajectory(L_PATH, 1.0, 0.5, terrain())       # flat: no vertical acceleration
    t = np.linspace(0.0, traj.duration_s, 801)
    R, a = traj.rotation(t), traj.acceleration(t)
    np.testing.assert_allclose(np.einsum("nki,nkj->nij", R, R), np.tile(np.eye(3), (801, 1, 1)),
                               atol=1e-12)
    thrust = a + [0.0, 0.0, G]
    np.testing.assert_allclose(R[:, :, 2], thrust / np.linalg.norm(thrust, axis=1)[:, None],
                               atol=1e-12)
    f_body = traj.specific_force_body(t)
    np.testing.assert_allclose(f_body[:, :2], 0.0, atol=1e-12)   # thrust along body z only
    np.testing.assert_allclose(f_body[:, 2], np.linalg.norm(thrust, axis=1))
    # on the level first leg, the peak acceleration 1 m/s² pitches the body by atan(1 / g)
    legs = phases(traj, "move")
    t1 = np.linspace(legs[0].t0_s, legs[0].t1_s, 2001)
    pitch = np.arcsin(-traj.rotation(t1)[:, 2, 0])          # body x below the horizon: -
    assert pitch.min() == pytest.approx(-np.arctan(1.0 / G), abs=1e-6)
    assert pitch.max() == pytest.approx(np.arctan(1.0 / G), abs=1e-6)
    for leg, heading in zip(legs, (0.0, np.pi / 2)):
        mid = traj.rotation(np.array([(leg.t0_s + leg.t1_s) / 2]))[0]
        np.testing.assert_allclose(mid[:, 0], [np.cos(heading), np.sin(heading), 0.0], atol=1e-6)


def test_turn_is_smooth_and_at_least_one_second():
    traj = Trajectory(L_PATH, 1.0, 0.0, terrain(), max_yaw_rate_dps=45.0)
    (turn,) = phases(traj, "turn")
    assert turn.t1_s - turn.t0_s == pytest.approx(1.875 * 90.0 / 45.0)
    t = np.linspace(turn.t0_s, turn.t1_s, 201)
    rate = traj.angular_velocity_body(t)
    np.testing.assert_allclose(rate[:, :2], 0.0, atol=1e-12)   # hovering: pure yaw
    np.testing.assert_allclose(rate[[0, -1], 2], 0.0, atol=1e-12)
    assert rate[:, 2].max() == pytest.approx(np.deg2rad(45.0), rel=1e-3)
    assert np.trapezoid(rate[:, 2], t) == pytest.approx(np.pi / 2, rel=1e-4)
    small = Trajectory(np.array([[0, 0, 5.0], [5, 0, 5], [10, 0.4, 5]]), 1.0, 0.0, terrain())
    (turn,) = phases(small, "turn")
    assert turn.t1_s - turn.t0_s == pytest.approx(1.0)


def test_camera_pose_and_frame_times():
    t0 = 3_000_000_000
    traj = Trajectory(L_PATH, 1.0, 1.0, terrain(), t0_ns=t0)
    pose = traj.pose(t0 + 500_000_000)                      # hovering at the first waypoint
    assert pose.t_ns == t0 + 500_000_000
    np.testing.assert_allclose(pose.T_world_camera[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(pose.position, [0.0, 0.0, 5.0], atol=1e-4)
    t = 5.3
    R, p = traj.rotation(np.array([t]))[0], traj.position(np.array([t]))[0]
    np.testing.assert_allclose(traj.T_world_camera(t), T_world_camera_from_body(R, p))
    frames = traj.frame_times_ns(4.0)
    assert frames.dtype == np.int64 and frames[0] == t0
    assert len(frames) == int(np.floor(traj.duration_s * 4.0 + 1e-9)) + 1
    np.testing.assert_array_equal(np.diff(frames), 250_000_000)


def test_from_flight_follows_the_plan():
    cfg = FlightConfig(pattern=LinePattern(kind="line", center=(5.0, 5.0), length=6.0,
                                           heading_deg=90.0, height=4.0), speed=0.5, hover_s=2.0)
    traj = Trajectory.from_flight(cfg, terrain(), max_accel_mps2=0.5)
    assert [p.kind for p in traj.phases] == ["hover", "move", "hover"]
    ends = traj.position(np.array([0.0, traj.duration_s]))
    np.testing.assert_allclose(ends, [[5.0, 2.0, 4.0], [5.0, 8.0, 4.0]], atol=1e-6)
    assert traj.duration_s == pytest.approx(2.0 + 2 * 2.0 + (6.0 - 2 * 0.5) / 0.5 + 2.0)


def test_invalid_input_names_the_field():
    with pytest.raises(InvalidInput, match="max_accel_mps2"):
        Trajectory(L_PATH, 1.0, 0.0, terrain(), max_accel_mps2=0.0)
    with pytest.raises(InvalidInput, match="waypoints"):
        Trajectory(np.zeros((2, 2)), 1.0, 0.0, terrain())
    with pytest.raises(InvalidInput, match="frame_rate"):
        Trajectory(L_PATH, 1.0, 0.0, terrain()).frame_times_ns(0.0)


def test_terrain_following_over_a_crater_never_asks_for_more_than_gravity():
    """4 m/s across a 3 m deep crater: the height profile is smoothed over 1.5 s of flight,
    so the vertical acceleration stays well below g and the body never tips over (unsmoothed
    terrain following asked for 6.5 m/s² downwards there: the true body flipped)."""
    from navcore.config import CraterConfig, FlightConfig, TerrainConfig
    from navcore.sim.flight import TerrainFollower
    from navcore.sim.motion import Trajectory
    from navcore.sim.terrain import generate_world

    world = generate_world(TerrainConfig(size=(80.0, 30.0), resolution=0.1, craters=[
        CraterConfig(x=40.0, y=15.0, radius=8.0, depth=3.0, rim_height=0.8, rim_width=2.0)]))
    flight = FlightConfig(waypoints=[(5.0, 15.0, 10.0), (75.0, 15.0, 10.0)], speed=4.0)
    traj = Trajectory.from_flight(flight, TerrainFollower(world.dem))
    t = np.linspace(0.0, traj.duration_s, 4000)
    assert np.abs(traj.acceleration(t)[:, 2]).max() < 0.3 * 3.721
    assert traj.rotation(t)[:, 2, 2].min() > 0.95  # body z stays within ~18° of up
