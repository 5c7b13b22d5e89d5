"""Simulated IMU (gtsam preintegration reproduces the truth, clock, noise and bias
statistics) and laser range finder (flat-plane known answers, dropout, range limit)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from navcore.config import ImuConfig, LrfConfig
from navcore.errors import InvalidInput
from navcore.sim.flight import TerrainFollower
from navcore.sim.inertial import ImuSimulator, LaserRangeFinder
from navcore.sim.motion import Trajectory
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.terrain import Dem

G = ImuConfig().gravity
QUIET = {"accel_noise_density": 0.0, "gyro_noise_density": 0.0, "accel_bias_rw": 0.0,
         "gyro_bias_rw": 0.0, "accel_bias_sigma": 0.0, "gyro_bias_sigma": 0.0}


def dem(slope=0.0, bump=0.0, res=0.1, size_m=40.0, origin=(-10.0, -10.0)) -> Dem:
    n = round(size_m / res) + 1
    xs = origin[0] + np.arange(n) * res
    ys = origin[1] + np.arange(n) * res
    h = slope * xs[None, :] + bump * np.sin(xs[None, :] / 1.3) * np.cos(ys[:, None] / 1.7)
    return Dem(h.astype(np.float32), res, origin)


def l_path(hover_s=0.0, t0_ns=0) -> Trajectory:
    wp = np.array([[0.0, 0.0, 5.0], [8.0, 0.0, 5.0], [8.0, 6.0, 4.0]])
    return Trajectory(wp, 1.0, hover_s, TerrainFollower(dem(0.05, 0.3)), t0_ns=t0_ns)


def hover(seconds: float, t0_ns: int = 0) -> Trajectory:
    return Trajectory(np.array([[0.0, 0.0, 5.0]]), 1.0, seconds, TerrainFollower(dem()),
                      t0_ns=t0_ns)


def ns(t_s: float) -> int:
    return round(t_s * 1e9)


# --------------------------------------------------------------------------- IMU
def test_noise_free_imu_preintegrated_by_gtsam_reproduces_the_trajectory():
    t0_ns = 7_000_000_000
    traj = l_path(t0_ns=t0_ns)
    turn = next(p for p in traj.phases if p.kind == "turn")
    t_a, t_b = turn.t1_s - 1.0, turn.t1_s + 1.0          # end of the turn, start of the leg
    imu = ImuSimulator(ImuConfig(**QUIET), np.random.default_rng(0))
    dt_ns = ns(1 / imu.cfg.rate_hz)
    batch = imu.measure(traj, t0_ns + ns(t_a) - dt_ns, t0_ns + ns(t_b))
    assert len(batch) == 401 and batch.t_ns[0] == t0_ns + ns(t_a)
    params = gtsam.PreintegrationCombinedParams.MakeSharedU(G)
    for setter in (params.setAccelerometerCovariance, params.setGyroscopeCovariance,
                   params.setIntegrationCovariance, params.setBiasAccCovariance,
                   params.setBiasOmegaCovariance):
        setter(np.eye(3) * 1e-10)
    pim = gtsam.PreintegratedCombinedMeasurements(params, gtsam.imuBias.ConstantBias())
    # gtsam holds a measurement constant over dt: feed the mean of consecutive samples
    acc = 0.5 * (batch.accel_mps2[1:] + batch.accel_mps2[:-1])
    gyr = 0.5 * (batch.gyro_radps[1:] + batch.gyro_radps[:-1])
    for a, w in zip(acc, gyr):
        pim.integrateMeasurement(a, w, dt_ns * 1e-9)
    t = np.array([t_a, t_b])
    R, p, v = traj.rotation(t), traj.position(t), traj.velocity(t)
    assert np.abs(v[1]).max() > 0.2 and np.abs(p[1] - p[0]).max() > 0.1   # it did move
    state = pim.predict(gtsam.NavState(gtsam.Rot3(R[0]), p[0], v[0]), gtsam.imuBias.ConstantBias())
    assert np.linalg.norm(state.position() - p[1]) < 5e-3
    rot_err = gtsam.Rot3.Logmap(gtsam.Rot3(R[1]).between(state.attitude()))
    assert np.degrees(np.linalg.norm(rot_err)) < 0.05
    yaw = lambda m: np.arctan2(m[1, 0], m[0, 0])
    assert np.degrees(yaw(R[1]) - yaw(R[0])) > 5.0                       # the turn is in


def test_hover_reads_gravity_and_no_rotation():
    imu = ImuSimulator(ImuConfig(**QUIET), np.random.default_rng(1))
    batch = imu.measure(hover(3.0), 0, ns(2.0))
    np.testing.assert_allclose(batch.accel_mps2, np.tile([0.0, 0.0, G], (len(batch), 1)))
    np.testing.assert_allclose(batch.gyro_radps, 0.0)


def test_samples_follow_the_imu_clock_in_time_order():
    t0_ns = 1_000_001_234
    traj = hover(10.0, t0_ns=t0_ns)
    imu = ImuSimulator(ImuConfig(rate_hz=300.0, **QUIET), np.random.default_rng(2))
    batches = [imu.measure(traj, t0_ns + a, t0_ns + b)
               for a, b in ((-ns(0.1), ns(0.5)), (ns(0.5), ns(1.0)), (ns(2.0), ns(3.0)))]
    t = np.concatenate([b.t_ns for b in batches])
    k = (t - t0_ns) * 300 / 1e9
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)    # multiples of 1 / rate from t0
    assert t[0] == t0_ns                                      # (t0 - 0.1 s, ...] holds t0
    assert np.all(np.diff(t) > 0) and len(batches[1]) == 150 and len(batches[2]) == 300
    assert all(b.t_ns[-1] <= t0_ns + e for b, e in zip(batches, (ns(0.5), ns(1.0), ns(3.0))))
    assert len(imu.measure(traj, t0_ns + ns(4.0), t0_ns + ns(4.0))) == 0
    with pytest.raises(InvalidInput, match="t0_ns"):
        imu.measure(traj, t0_ns + ns(2.5), t0_ns + ns(5.0))


def test_white_noise_std_is_density_times_root_rate():
    cfg = ImuConfig(**{**QUIET, "accel_noise_density": 2e-3, "gyro_noise_density": 1.7e-4})
    imu = ImuSimulator(cfg, np.random.default_rng(3))
    batch = imu.measure(hover(100.0), 0, ns(100.0))
    assert len(batch) == 20000
    np.testing.assert_allclose(batch.accel_mps2.std(axis=0), 2e-3 * np.sqrt(200), rtol=0.03)
    np.testing.assert_allclose(batch.gyro_radps.std(axis=0), 1.7e-4 * np.sqrt(200), rtol=0.03)
    np.testing.assert_allclose(batch.accel_mps2.mean(axis=0), [0, 0, G], atol=1e-3)


def test_bias_random_walk_variance_grows_linearly():
    cfg = ImuConfig(**{**QUIET, "accel_bias_rw": 3e-3, "gyro_bias_rw": 2e-5})
    imu = ImuSimulator(cfg, np.random.default_rng(4))
    traj = hover(120.0)
    batch = imu.measure(traj, 0, ns(120.0))
    t_s = batch.t_ns * 1e-9
    b_a = batch.accel_mps2 - traj.specific_force_body(t_s)        # noise-free: the bias
    b_g = batch.gyro_radps - traj.angular_velocity_body(t_s)
    np.testing.assert_allclose(b_a[-1], imu.bias_accel)
    np.testing.assert_allclose(b_g[-1], imu.bias_gyro)
    for lag in (1, 20, 200):                 # increments over `lag` steps: var = rw² lag / rate
        inc_a = (b_a[lag::lag] - b_a[:-lag:lag]).ravel()
        inc_g = (b_g[lag::lag] - b_g[:-lag:lag]).ravel()
        assert inc_a.var() == pytest.approx(3e-3 ** 2 * lag / 200, rel=0.15)
        assert inc_g.var() == pytest.approx(2e-5 ** 2 * lag / 200, rel=0.15)
    # a gap between calls walks the bias over the skipped steps too
    before = imu.bias_accel.copy()
    jumps = []
    for k in range(300):
        imu.measure(traj, ns(120.0 + 10.0 * k + 9.995), ns(120.0 + 10.0 * (k + 1)))
        jumps.append(imu.bias_accel - before)
        before = imu.bias_accel.copy()
    assert np.var(jumps) == pytest.approx(3e-3 ** 2 * 10.0, rel=0.15)


def test_initial_biases_spread_by_bias_sigma():
    cfg = ImuConfig(accel_bias_sigma=0.02, gyro_bias_sigma=5e-4)
    rng = np.random.default_rng(5)
    sims = [ImuSimulator(cfg, rng) for _ in range(2000)]
    assert np.std([s.bias_accel for s in sims]) == pytest.approx(0.02, rel=0.05)
    assert np.std([s.bias_gyro for s in sims]) == pytest.approx(5e-4, rel=0.05)


def test_gravity_mismatch_is_refused():
    imu = ImuSimulator(ImuConfig(gravity=9.81), np.random.default_rng(6))
    with pytest.raises(InvalidInput, match="gravity"):
        imu.measure(hover(1.0), 0, ns(1.0))


# --------------------------------------------------------------------------- LRF
def rot_x(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


@pytest.fixture(scope="module")
def flat_caster() -> HeightfieldCaster:
    return HeightfieldCaster(Dem(np.full((401, 401), 1.5, np.float32), 0.1, (-20.0, -20.0)))


def test_lrf_reads_height_straight_down_and_slant_range_tilted(flat_caster):
    lrf = LaserRangeFinder(LrfConfig(sigma_m=0.0), flat_caster, np.random.default_rng(7))
    p = np.array([2.0, -3.0, 1.5 + 5.5])
    assert lrf.true_range(np.eye(3), p) == pytest.approx(5.5, abs=1e-4)
    assert lrf.measure(np.eye(3), p) == pytest.approx(5.5, abs=1e-4)
    slant = 5.5 / np.cos(np.radians(20))
    for deg in (20.0, -20.0):
        assert lrf.true_range(rot_x(deg), p) == pytest.approx(slant, abs=1e-4)
    forward = LaserRangeFinder(LrfConfig(axis_body=(0.6, 0.0, -0.8), sigma_m=0.0), flat_caster,
                               np.random.default_rng(7))
    assert forward.true_range(np.eye(3), p) == pytest.approx(5.5 / 0.8, abs=1e-4)
    assert np.isnan(lrf.true_range(rot_x(180.0), p))                  # pointing at the sky


def test_lrf_on_a_slope():
    caster = HeightfieldCaster(dem(slope=0.2))                        # z = 0.2 x
    lrf = LaserRangeFinder(LrfConfig(sigma_m=0.0), caster, np.random.default_rng(8))
    assert lrf.true_range(np.eye(3), np.array([5.0, 0.0, 6.0])) == pytest.approx(5.0, abs=1e-4)


def test_lrf_noise_dropout_and_range_limit(flat_caster):
    p = np.array([0.0, 0.0, 7.0])
    noisy = LaserRangeFinder(LrfConfig(sigma_m=0.05, dropout=0.3), flat_caster,
                             np.random.default_rng(9))
    r = np.array([noisy.measure(np.eye(3), p) for _ in range(2000)])
    assert np.isnan(r).mean() == pytest.approx(0.3, abs=0.04)
    ok = r[np.isfinite(r)]
    assert ok.mean() == pytest.approx(5.5, abs=0.01) and ok.std() == pytest.approx(0.05, rel=0.1)
    short = LaserRangeFinder(LrfConfig(max_range_m=5.0), flat_caster, np.random.default_rng(10))
    assert np.isnan(short.measure(np.eye(3), p))
    assert np.isfinite(short.measure(np.eye(3), np.array([0.0, 0.0, 6.0])))
