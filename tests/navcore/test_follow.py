"""navcore.sim.follow: the body following the kinematic vehicle is smooth and its IMU
(specific force, angular rate) integrates back to its own poses."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from navcore.sim.follow import FollowingBody

G = 3.721


def flown_body() -> FollowingBody:
    """A vehicle that steps (20 Hz) east at 2 m/s, turns north with a yaw step, climbs."""
    body = FollowingBody(np.array([0.0, 0.0, 5.0]), 0.0, 200.0, G)
    p, yaw = np.array([0.0, 0.0, 5.0]), 0.0
    for k in range(1, 121):
        v = np.array([2.0, 0.0, 0.0]) if k < 60 else np.array([0.0, 2.0, 0.5])
        yaw = 0.0 if k < 60 else np.pi / 2
        p = p + v * 0.05
        body.advance(p, yaw, k * 50_000_000)
    return body


def test_hover_reads_gravity_and_no_rotation():
    body = FollowingBody(np.array([1.0, 2.0, 5.0]), 0.3, 200.0, G)
    for k in range(1, 20):
        body.advance(np.array([1.0, 2.0, 5.0]), 0.3, k * 50_000_000)
    t = np.linspace(0, 0.9, 10)
    np.testing.assert_allclose(body.specific_force_body(t), [[0, 0, G]] * 10, atol=1e-12)
    np.testing.assert_allclose(body.angular_velocity_body(t), 0.0, atol=1e-12)
    R = body.rotation(t)[0]
    assert R[0, 0] == pytest.approx(np.cos(0.3)) and R[1, 0] == pytest.approx(np.sin(0.3))


def test_follows_the_vehicle_with_a_short_lag():
    body = flown_body()
    # cruising east at 2 m/s: the filter lags 3 / w = 0.5 s behind the vehicle's position
    p = body.position(np.array([2.5]))[0]
    assert p[0] == pytest.approx(2.0 * (2.5 - 0.5), abs=0.05)
    assert p[2] == pytest.approx(5.0, abs=1e-9)


def test_angular_rate_matches_the_rotation_finite_difference():
    body = flown_body()
    t = np.arange(2.6, 5.5, 0.25)  # away from the command change at 3 s (a jerk step)
    h = 1 / 200.0
    R0, R1 = body.rotation(t - h), body.rotation(t + h)
    fd = np.array([gtsam.Rot3.Logmap(gtsam.Rot3(a.T @ b)) / (2 * h) for a, b in zip(R0, R1)])
    np.testing.assert_allclose(body.angular_velocity_body(t), fd, atol=2e-3)


def test_noise_free_imu_preintegrates_to_the_body_poses():
    body = flown_body()
    params = gtsam.PreintegrationCombinedParams.MakeSharedU(G)
    for name in ("setAccelerometerCovariance", "setGyroscopeCovariance",
                 "setIntegrationCovariance"):
        getattr(params, name)(np.eye(3) * 1e-10)
    pim = gtsam.PreintegratedCombinedMeasurements(params, gtsam.imuBias.ConstantBias())
    t0, t1, dt = 2.0, 5.0, 1 / 200.0
    t = np.linspace(t0, t1, round((t1 - t0) / dt) + 1)  # the body's own clock
    f, w = body.specific_force_body(t), body.angular_velocity_body(t)
    for k in range(len(t) - 1):  # gtsam holds a sample over dt: give it the interval's mean
        pim.integrateMeasurement((f[k] + f[k + 1]) / 2, (w[k] + w[k + 1]) / 2, dt)
    v0 = (body.position(np.array([t0 + dt])) - body.position(np.array([t0 - dt])))[0] / (2 * dt)
    start = gtsam.NavState(gtsam.Rot3(body.rotation(np.array([t0]))[0]),
                           gtsam.Point3(body.position(np.array([t0]))[0]), v0)
    end = pim.predict(start, gtsam.imuBias.ConstantBias())
    p_true = body.position(np.array([t1]))[0]
    R_true = body.rotation(np.array([t1]))[0]
    assert np.linalg.norm(end.position() - p_true) < 0.01
    angle = np.degrees(np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(R_true.T @ end.attitude().matrix()))))
    assert angle < 0.1
