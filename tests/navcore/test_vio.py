"""Range-VIO: the range-facet model (hand-computed ranges, Jacobians against finite
differences, facet choice) and the estimator on a feature-level simulation (landmarks on a
terrain projected by the true camera, IMU and LRF simulated): hover, constant-velocity
line, IMU gap, image drops, LRF dropouts, invalid input; then rendered images through the
KLT tracker."""

from __future__ import annotations

import itertools

import gtsam
import numpy as np
import pytest

from navcore.config import (
    CameraConfig,
    ImuConfig,
    LrfConfig,
    RenderConfig,
    RockFieldConfig,
    TerrainConfig,
    TrackerConfig,
    UndulationConfig,
    VioConfig,
)
from navcore.errors import InvalidInput
from navcore.estimator.range_facet import (
    facet_range,
    facet_range_jacobians,
    laser_spot_px,
    range_facet_factor,
    select_facet,
)
from navcore.estimator.tracker import FeatureTracker, Tracks
from navcore.estimator.vio import RangeVio, gravity_attitude
from navcore.sim.features import feature_frames
from navcore.geometry import R_BODY_CAMERA, Intrinsics, T_world_camera_from_body
from navcore.sim.flight import TerrainFollower
from navcore.sim.inertial import ImuSimulator, LaserRangeFinder
from navcore.sim.motion import Trajectory
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.render import CameraRenderer
from navcore.sim.terrain import generate_world
from navcore.types import ImuBatch

INTR = Intrinsics.from_config(CameraConfig())
DOWN = np.array([0.0, 0.0, -1.0])
RATE_HZ = 5.0


def rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return gtsam.Rot3.Ypr(yaw, pitch, roll).matrix()


def start_pose(traj: Trajectory) -> np.ndarray:
    """(4, 4) T_world_body at the start of `traj`."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = traj.rotation(np.zeros(1))[0], traj.position(np.zeros(1))[0]
    return T


# --------------------------------------------------------------------------- range facet
def test_facet_range_of_a_level_and_a_tilted_body_over_flat_ground():
    a, b, c = np.array([1.0, 0, 0]), np.array([-1.0, 1, 0]), np.array([-1.0, -1, 0])
    p = np.array([0.0, 0.0, 10.0])
    assert facet_range(np.eye(3), p, DOWN, a, b, c) == pytest.approx(10.0)
    tilted = rot(np.deg2rad(30.0), 0.0, 0.0)
    assert facet_range(tilted, p, DOWN, a, b, c) == pytest.approx(10.0 / np.cos(np.deg2rad(30)))
    # a facet sloping 45° up towards +x, crossed by the vertical ray at height x0 * 1
    a2, b2, c2 = (np.array([x, y, x + 2.0]) for x, y in ((0, 0), (1, 1), (1, -1)))
    assert facet_range(np.eye(3), p, DOWN, a2, b2, c2) == pytest.approx(8.0)
    # the point order does not matter
    assert facet_range(np.eye(3), p, DOWN, c2, a2, b2) == pytest.approx(8.0)


def test_facet_range_jacobians_match_finite_differences():
    rng = np.random.default_rng(3)
    pose = gtsam.Pose3(gtsam.Rot3(rot(0.1, -0.2, 0.7)), np.array([1.0, 2.0, 10.0]))
    pts = [np.array([x, y, z]) for x, y, z in rng.normal(0, 1, (3, 3)) * [3, 3, 0.4]]
    axis = np.array([0.1, 0.05, -1.0]) / np.linalg.norm([0.1, 0.05, -1.0])
    r0, J = facet_range_jacobians(pose.rotation().matrix(), pose.translation(), axis, *pts)
    eps = 1e-6
    num_pose = []
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        T = pose.retract(d)
        num_pose.append((facet_range(T.rotation().matrix(), T.translation(), axis, *pts) - r0) / eps)
    np.testing.assert_allclose(J[0][0], num_pose, rtol=1e-4, atol=1e-5)
    for k in range(3):
        num = []
        for i in range(3):
            moved = [q.copy() for q in pts]
            moved[k][i] += eps
            num.append((facet_range(pose.rotation().matrix(), pose.translation(), axis, *moved)
                        - r0) / eps)
        np.testing.assert_allclose(J[k + 1][0], num, rtol=1e-4, atol=1e-5)


def test_range_facet_factor_error_and_whitened_jacobian_in_gtsam():
    values = gtsam.Values()
    values.insert(0, gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, 10.0])))
    for key, p in zip((1, 2, 3), ([1.0, 0, 0.5], [-1.0, 1, 0.5], [-1.0, -1, 0.5])):
        values.insert(key, gtsam.Point3(*p))
    noise = gtsam.noiseModel.Isotropic.Sigma(1, 0.05)
    factor = range_facet_factor(0, (1, 2, 3), 9.4, DOWN, noise)
    np.testing.assert_allclose(factor.unwhitenedError(values), [0.1], atol=1e-12)  # 9.5 - 9.4
    assert factor.error(values) == pytest.approx(0.5 * (0.1 / 0.05) ** 2)
    A, _ = factor.linearize(values).jacobian()
    assert A.shape == (1, 15)
    # moving the body up by dz (body z = world z here) lengthens the range by dz
    np.testing.assert_allclose(A[0, 5] * 0.05, 1.0, atol=1e-12)
    # lifting all three points by dz shortens it by dz (a third each: centre of the facet)
    np.testing.assert_allclose(A[0, [8, 11, 14]].sum() * 0.05, -1.0, atol=1e-12)


def test_laser_spot_of_a_nadir_and_a_tilted_lrf():
    np.testing.assert_allclose(laser_spot_px(INTR.K(), R_BODY_CAMERA, DOWN), [INTR.cx, INTR.cy])
    forward = np.array([np.sin(0.2), 0.0, -np.cos(0.2)])   # tilted towards body x = image u
    np.testing.assert_allclose(laser_spot_px(INTR.K(), R_BODY_CAMERA, forward),
                               [INTR.cx + INTR.f * np.tan(0.2), INTR.cy])
    with pytest.raises(InvalidInput, match="lrf.axis_body"):
        laser_spot_px(INTR.K(), R_BODY_CAMERA, np.array([0.0, 0.0, 1.0]))


def test_select_facet_takes_the_compact_triangle_around_the_spot():
    spot = np.array([100.0, 100.0])
    ang = np.deg2rad([0.0, 120.0, 240.0])
    tight = spot + 5.0 * np.c_[np.cos(ang), np.sin(ang)]
    wide = spot + 30.0 * np.c_[np.cos(ang + 1.0), np.sin(ang + 1.0)]
    uv = np.vstack([wide, tight, [[120.0, 100.0]]])
    assert sorted(select_facet(uv, spot).tolist()) == [3, 4, 5]
    right = np.array([[105.0, 100.0], [120.0, 100.0], [110.0, 105.0], [101.0, 80.0]])
    assert select_facet(right, spot) is None              # all to the right of the spot
    sliver = np.array([[90.0, 100.0], [110.0, 100.1], [110.0, 99.9]])
    assert select_facet(sliver, spot) is None             # contains the spot, but degenerate
    assert select_facet(tight[:2], spot) is None


def test_gravity_attitude_levels_roll_and_pitch_and_keeps_yaw():
    R_true = rot(np.deg2rad(3.0), np.deg2rad(-2.0), 1.1)
    f_body = R_true.T @ np.array([0.0, 0.0, ImuConfig().gravity])
    np.testing.assert_allclose(gravity_attitude(f_body, 1.1), R_true, atol=1e-12)


# --------------------------------------------------------------------------- estimator
@pytest.fixture(scope="module")
def world():
    return generate_world(TerrainConfig(size=(100.0, 40.0), resolution=0.1,
                                        undulation=UndulationConfig(amplitude=0.4, wavelength=12.0),
                                        seed=2))


def flight(world, waypoints, speed=4.0, hover_s=3.0):
    return Trajectory(np.array(waypoints, float), speed, hover_s, TerrainFollower(world.dem))


def run(world, traj, cfg=None, lrf=None, fault=None, seed=0, visible=150):
    """Runs the VIO over the feature-level flight; `fault(t_s, frame) -> (imu, tracks,
    lrf)` alters the data. Returns per frame: t [s], estimate, position error [m], roll /
    pitch error [deg]."""
    lrf = lrf or LrfConfig()
    vio = RangeVio(cfg or VioConfig(), ImuConfig(), lrf, INTR)
    vio.start(traj.t0_ns, start_pose(traj))
    out = []
    for f in feature_frames(world, traj, ImuConfig(), lrf, INTR, RATE_HZ,
                            np.random.default_rng(seed), visible=visible):
        t_s = (f.t_ns - traj.t0_ns) * 1e-9
        imu, tracks, rng_m = fault(t_s, f) if fault else (f.imu, f.tracks, f.lrf_range_m)
        est = vio.update(f.t_ns, imu, tracks, rng_m)
        err = float(np.linalg.norm(est.T_world_body[:3, 3] - f.p_world_body))
        tilt = np.rad2deg(np.arccos(np.clip(est.T_world_body[:3, 2] @ f.R_world_body[:, 2], -1, 1)))
        out.append((t_s, est, err, tilt))
    np.testing.assert_allclose(vio.pose().T_world_camera, out[-1][1].T_world_camera)
    return out


def test_hover_30_s_holds_position_scale_and_attitude(world):
    traj = flight(world, [[50.0, 20.0, 10.0]], hover_s=30.0)
    out = run(world, traj)
    health = [e.health for _, e, _, _ in out]
    n_init = VioConfig().init_frames
    assert health[:n_init - 1] == ["initialising"] * (n_init - 1)
    assert set(health[n_init:]) == {"nominal"}
    assert max(err for *_, err, _ in out) < 0.03          # no drift, scale held: < 3 cm
    assert max(tilt for *_, tilt in out[n_init:]) < 1.0
    est = out[-1][1]
    np.testing.assert_allclose(est.velocity_world, 0.0, atol=0.02)
    assert est.n_tracks >= VioConfig().min_tracks and est.reason == ""


def test_constant_velocity_line_60_m_within_half_a_percent(world):
    traj = flight(world, [[15.0, 20.0, 12.0], [75.0, 20.0, 12.0]])
    cruise = next(p for p in traj.phases if p.kind == "move")
    v = traj.velocity(np.linspace(cruise.t0_s + 8.5, cruise.t1_s - 8.5, 20))
    np.testing.assert_allclose(v[:, :2], [[4.0, 0.0]] * 20, atol=1e-9)  # cruise: 4 m/s east
    out = run(world, traj)
    _, est, err, _ = out[-1]
    assert err < 0.005 * 60.0
    assert max(tilt for *_, tilt in out[VioConfig().init_frames:]) < 2.0
    assert est.health == "nominal"
    assert np.mean([e.health == "nominal" for _, e, _, _ in out[10:]]) > 0.95


def descent_height_errors(world, xy, seed):
    """Hover 1.5 s at 5 m over `xy`, descend at 0.8 m/s to 1.2 m (320 x 240 camera, 5
    frames/s, landmarks dense enough that new ones keep starting as the image zooms in).
    Returns per frame: height above ground [m], |vertical error| [m], health."""
    intr = Intrinsics.from_config(CameraConfig(width=320, height=240))
    traj = flight(world, [[*xy, 5.0], [*xy, 1.2]], speed=0.8, hover_s=1.5)
    vio = RangeVio(VioConfig(), ImuConfig(), LrfConfig(), intr)
    vio.start(traj.t0_ns, start_pose(traj))
    out = []
    for f in feature_frames(world, traj, ImuConfig(), LrfConfig(), intr, RATE_HZ,
                            np.random.default_rng(seed), visible=1000):
        est = vio.update(f.t_ns, f.imu, f.tracks, f.lrf_range_m)
        height_m = f.p_world_body[2] - world.dem.height_at(*f.p_world_body[:2, None])[0]
        out.append((height_m, abs(est.T_world_body[2, 3] - f.p_world_body[2]), est.health))
    return out


def test_vertical_descent_holds_height_within_5_percent_of_the_height():
    # near the laser spot a descent gives no parallax: a ground plane tilted like the
    # facet there started new landmarks metres off and the height drifted (6-10 %)
    world = generate_world(TerrainConfig(size=(30.0, 30.0), resolution=0.05, seed=2,
                                         undulation=UndulationConfig(amplitude=0.3,
                                                                     wavelength=10.0)))
    for xy, seed in (((15.0, 15.0), 0), ((15.0, 15.0), 1), ((10.0, 20.0), 0)):
        out = descent_height_errors(world, xy, seed)
        heights = [h for h, _, _ in out]
        assert max(heights) > 4.8 and min(heights) < 1.25   # the whole descent was flown
        assert {s for *_, s in out[VioConfig().init_frames:]} == {"nominal"}
        assert max(err / h for h, err, _ in out) < 0.05


def test_imu_gap_and_image_drops_degrade_then_recover(world):
    traj = flight(world, [[20.0, 20.0, 10.0], [45.0, 20.0, 10.0]], speed=2.0, hover_s=2.0)
    gap = (8.0, 8.5)
    drops = set(np.random.default_rng(5).choice(np.arange(10, 120), 12, replace=False).tolist())
    frame = iter(range(10_000))

    def fault(t_s, f):
        k = next(frame)
        s = (f.imu.t_ns - traj.t0_ns) * 1e-9
        keep = (s < gap[0]) | (s > gap[1])
        imu = ImuBatch(f.imu.t_ns[keep], f.imu.accel_mps2[keep], f.imu.gyro_radps[keep])
        return imu, None if k in drops else f.tracks, f.lrf_range_m

    out = run(world, traj, fault=fault)
    by_t = {round(t, 1): e for t, e, _, _ in out}
    assert by_t[8.6].health == "degraded" and "imu gap" in by_t[8.6].reason
    assert by_t[9.6].health == "nominal"
    dropped = [e for k, (_, e, _, _) in enumerate(out) if k in drops]
    assert all(e.health == "degraded" and "image dropped" in e.reason for e in dropped)
    after = [e for k, (_, e, _, _) in enumerate(out) if k - 1 in drops and k not in drops
             and abs(out[k][0] - 8.5) > 1.0]
    assert after and all(e.health == "nominal" for e in after)
    assert out[-1][2] < 0.2                                 # 25 m flown, still on track


def test_a_gap_longer_than_the_window_restarts_and_recovers(world):
    traj = flight(world, [[50.0, 20.0, 10.0]], hover_s=12.0)
    skipped = (4.0, 6.6)                                    # no frame at all for 2.6 s
    vio = RangeVio(VioConfig(), ImuConfig(), LrfConfig(), INTR)
    vio.start(traj.t0_ns, start_pose(traj))
    out, pending = [], []
    for f in feature_frames(world, traj, ImuConfig(), LrfConfig(), INTR, RATE_HZ,
                            np.random.default_rng(1)):
        t_s = (f.t_ns - traj.t0_ns) * 1e-9
        pending.append(f.imu)
        if skipped[0] < t_s < skipped[1]:
            continue
        imu = ImuBatch(*(np.concatenate([getattr(b, k) for b in pending])
                         for k in ("t_ns", "accel_mps2", "gyro_radps")))
        if t_s > 10.0:                                      # corrupt samples are dropped
            imu.accel_mps2[::7] = np.nan
        pending = []
        est = vio.update(f.t_ns, imu, f.tracks, f.lrf_range_m)
        out.append((t_s, est, np.linalg.norm(est.T_world_body[:3, 3] - f.p_world_body)))
    first = next(e for t, e, _ in out if t >= skipped[1])
    assert first.health == "degraded" and "restart" in first.reason
    assert all(e.health == "nominal" for t, e, _ in out if t > skipped[1] + 0.5)
    assert max(err for *_, err in out) < 0.15              # 2.6 s on the IMU alone


def test_lrf_dropouts_complete_and_a_long_one_degrades(world):
    traj = flight(world, [[20.0, 20.0, 10.0], [45.0, 20.0, 10.0]], speed=2.0, hover_s=2.0)
    blackout = (6.0, 7.5)

    def fault(t_s, f):
        lost = blackout[0] <= t_s <= blackout[1]
        return f.imu, f.tracks, float("nan") if lost else f.lrf_range_m

    out = run(world, traj, lrf=LrfConfig(dropout=0.3), fault=fault)
    by_t = {round(t, 1): e for t, e, _, _ in out}
    assert by_t[7.4].health == "degraded" and "no range facet" in by_t[7.4].reason
    after = [e for t, e, _, _ in out if t > blackout[1] + 0.5]
    assert after[0].health == "nominal"
    assert np.mean([e.health == "nominal" for e in after]) > 0.8   # 30 % random dropouts
    assert all("no range facet" in e.reason for e in after if e.health == "degraded")
    assert max(err for *_, err, _ in out) < 0.25


def test_invalid_input_names_the_field():
    vio = RangeVio(VioConfig(), ImuConfig(), LrfConfig(), INTR)
    empty = ImuBatch(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(InvalidInput, match="t_ns"):
        vio.update(1, empty, None, 5.0)                    # before start()
    with pytest.raises(InvalidInput, match="T_world_body_prior"):
        vio.start(0, np.eye(3))
    vio.start(1_000, np.eye(4))
    with pytest.raises(InvalidInput, match="t_ns"):
        vio.update(1_000, empty, None, 5.0)                # time not increasing
    late = ImuBatch(np.array([5_000], np.int64), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(InvalidInput, match="imu.t_ns"):
        vio.update(2_000, late, None, 5.0)                 # a sample after the frame
    bad_uv = Tracks(2_000, np.arange(3, dtype=np.int64), np.zeros((2, 2), np.float32))
    with pytest.raises(InvalidInput, match="tracks.uv"):
        vio.update(2_000, empty, bad_uv, 5.0)
    with pytest.raises(InvalidInput, match="lrf_range_m"):
        vio.update(2_000, empty, None, -1.0)
    est = vio.update(2_000, empty, None, float("nan"))     # no data at all: no exception
    assert est.health == "initialising"


def test_rendered_images_through_the_klt_tracker():
    world = generate_world(TerrainConfig(
        size=(40.0, 30.0), resolution=0.05, seed=4,
        undulation=UndulationConfig(amplitude=0.3, wavelength=10.0),
        rocks=RockFieldConfig(density=0.05, diameter=0.4)))
    caster = HeightfieldCaster(world.dem)
    intr = Intrinsics.from_config(CameraConfig(width=320, height=240))
    rng = np.random.default_rng(0)
    renderer = CameraRenderer(world, caster, intr, RenderConfig(shot_noise=True), rng)
    traj = flight(world, [[10.0, 15.0, 8.0], [28.0, 15.0, 8.0]], speed=1.5, hover_s=2.0)
    imu, lrf = ImuSimulator(ImuConfig(), rng), LaserRangeFinder(LrfConfig(), caster, rng)
    tracker = FeatureTracker(TrackerConfig(), intr)
    vio = RangeVio(VioConfig(), ImuConfig(), LrfConfig(), intr)
    times = traj.frame_times_ns(RATE_HZ).tolist()
    T0 = start_pose(traj)
    vio.start(times[0], T0)
    tracker.track(times[0], renderer.render(T_world_camera_from_body(T0[:3, :3], T0[:3, 3]))[0])
    errors, health = [], []
    for t_prev, t in itertools.pairwise(times):
        s = np.array([(t - traj.t0_ns) * 1e-9])
        R, p = traj.rotation(s)[0], traj.position(s)[0]
        tracks = tracker.track(t, renderer.render(T_world_camera_from_body(R, p))[0])
        est = vio.update(t, imu.measure(traj, t_prev, t), tracks, lrf.measure(R, p))
        errors.append(np.linalg.norm(est.T_world_body[:3, 3] - p))
        health.append(est.health)
    assert set(health[VioConfig().init_frames:]) == {"nominal"}
    assert max(errors) < 0.01 * 18.0                        # 18 m flown: within 1 %
