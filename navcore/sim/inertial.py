"""Simulated IMU and laser range finder on a `Trajectory`.

IMU: accel = R^T (a + g e_z) + b_a + n_a, gyro = ω_body + b_g + n_g on the IMU clock
(t0 + k / rate_hz). Discrete white noise sigma = density · sqrt(rate); biases start at
N(0, bias_sigma) and random-walk with sigma = rw · sqrt(1 / rate) per sample step.
LRF: one ray cast along R_world_body @ axis_body, Gaussian noise, NaN on a miss, beyond
max_range_m or on dropout.
"""

from __future__ import annotations

import numpy as np

from navcore.config import ImuConfig, LrfConfig
from navcore.errors import InvalidInput
from navcore.sim.motion import Trajectory
from navcore.sim.raycast import HeightfieldCaster
from navcore.types import ImuBatch


class ImuSimulator:
    """Noisy IMU samples along a trajectory; calls must come in time order."""

    def __init__(self, cfg: ImuConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.bias_accel = rng.normal(0.0, cfg.accel_bias_sigma, 3)
        self.bias_gyro = rng.normal(0.0, cfg.gyro_bias_sigma, 3)
        self._last_k: int | None = None     # clock index of the last sample delivered

    def _clock(self, traj: Trajectory, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Clock indices k (M,) int64 and times (M,) int64 [ns] in (t0_ns, t1_ns]."""
        period_ns = 1e9 / self.cfg.rate_hz
        lo = max(int(np.floor((t0_ns - traj.t0_ns) / period_ns)) - 1, 0)
        hi = int(np.ceil((t1_ns - traj.t0_ns) / period_ns)) + 1
        k = np.arange(lo, max(hi + 1, lo), dtype=np.int64)
        t = traj.t0_ns + np.round(k * period_ns).astype(np.int64)
        keep = (t > t0_ns) & (t <= t1_ns)
        return k[keep], t[keep]

    def _walk(self, bias: np.ndarray, steps: np.ndarray, rw: float) -> np.ndarray:
        """(M, 3) bias after each of `steps` (M,) clock steps, starting from `bias`."""
        sigma = rw * np.sqrt(steps / self.cfg.rate_hz)[:, None]
        return bias + np.cumsum(sigma * self.rng.standard_normal((steps.size, 3)), axis=0)

    def measure(self, traj: Trajectory, t0_ns: int, t1_ns: int) -> ImuBatch:
        """All IMU samples in (t0_ns, t1_ns] [ns]; empty when t1_ns <= t0_ns."""
        if abs(traj.gravity_mps2 - self.cfg.gravity) > 1e-9:
            raise InvalidInput("imu.gravity", self.cfg.gravity,
                               f"differs from the trajectory's gravity {traj.gravity_mps2}")
        k, t_ns = self._clock(traj, int(t0_ns), int(t1_ns))
        if self._last_k is not None and k.size and k[0] <= self._last_k:
            raise InvalidInput("t0_ns", t0_ns, "before the last IMU sample already measured")
        if not k.size:
            return ImuBatch(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
        steps = np.diff(np.concatenate([[k[0] if self._last_k is None else self._last_k], k]))
        b_a = self._walk(self.bias_accel, steps, self.cfg.accel_bias_rw)
        b_g = self._walk(self.bias_gyro, steps, self.cfg.gyro_bias_rw)
        self.bias_accel, self.bias_gyro, self._last_k = b_a[-1].copy(), b_g[-1].copy(), int(k[-1])
        t_s = (t_ns - traj.t0_ns) * 1e-9
        root_rate = np.sqrt(self.cfg.rate_hz)
        accel = (traj.specific_force_body(t_s) + b_a
                 + self.cfg.accel_noise_density * root_rate * self.rng.standard_normal((k.size, 3)))
        gyro = (traj.angular_velocity_body(t_s) + b_g
                + self.cfg.gyro_noise_density * root_rate * self.rng.standard_normal((k.size, 3)))
        return ImuBatch(t_ns, accel, gyro)


class LaserRangeFinder:
    """Range along the body axis `cfg.axis_body` to the terrain of `caster`."""

    def __init__(self, cfg: LrfConfig, caster: HeightfieldCaster, rng: np.random.Generator):
        self.cfg = cfg
        self.caster = caster
        self.rng = rng
        self.axis_body = np.asarray(cfg.axis_body, dtype=float)
        self.axis_body /= np.linalg.norm(self.axis_body)

    def true_range(self, R_world_body: np.ndarray, p_world: np.ndarray) -> float:
        """Distance [m] from p_world (3,) along R_world_body (3, 3) @ axis to the first
        terrain hit; NaN when the ray misses."""
        d = np.asarray(R_world_body, dtype=float) @ self.axis_body
        return float(self.caster.cast(np.asarray(p_world, dtype=float), d.reshape(1, 1, 3))[0, 0])

    def measure(self, R_world_body: np.ndarray, p_world: np.ndarray) -> float:
        """A noisy range [m]; NaN on a miss, beyond max_range_m or on a dropout."""
        noise, u = self.rng.standard_normal(), self.rng.random()
        r = self.true_range(R_world_body, p_world)
        if not r <= self.cfg.max_range_m or u < self.cfg.dropout:
            return float("nan")
        return r + self.cfg.sigma_m * noise
