"""The body of a rotorcraft flying after the closed loop's kinematic vehicle: a smooth 6-DoF
motion from which the IMU, the camera and the LRF are simulated (stereo mode).

Position follows the vehicle through a critically damped third-order filter
(jerk = w³ (u - p) - 3 w² v - 3 w a, u the vehicle position, linear between vehicle steps:
jerk, hence the angular rate, stays continuous), yaw through a second-order one; attitude
along the thrust a + g e_z with body x towards the yaw. Integrated (RK4) on the IMU clock;
specific force and angular rate are analytic at every sample, so the IMU agrees with the
poses.
"""

from __future__ import annotations

import numpy as np

from navcore.geometry import T_world_camera_from_body

FOLLOW_W_RADPS = 6.0   # natural frequency of the position filter (lag 3 / w = 0.5 s)
YAW_W_RADPS = 3.0      # natural frequency of the yaw filter


def _jerk(s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(3,) jerk of the position filter in state s (p, v, a, ...) with input u."""
    w = FOLLOW_W_RADPS
    return w ** 3 * (u - s[:3]) - 3 * w * w * s[3:6] - 3 * w * s[6:9]


class FollowingBody:
    """Samples (t0_ns + k / rate_hz) of the body following the vehicle; `advance` extends
    them to a new vehicle state. Quacks like `navcore.sim.motion.Trajectory` for
    `ImuSimulator` (t0_ns, gravity_mps2, specific_force_body, angular_velocity_body)."""

    def __init__(self, p0_world: np.ndarray, yaw0_rad: float, rate_hz: float,
                 gravity_mps2: float, t0_ns: int = 0):
        self.t0_ns = int(t0_ns)
        self.gravity_mps2 = float(gravity_mps2)
        self.dt_s = 1.0 / rate_hz
        self._u = np.asarray(p0_world, float).copy()
        self._yaw_u = float(yaw0_rad)
        # p, v, a, yaw, yaw rate
        self._state = np.concatenate([self._u, np.zeros(6), [yaw0_rad, 0.0]])
        self._k = 0
        self._rows = np.zeros((1024, 14))  # grown by doubling; row k is time k * dt_s
        self._rows[0] = self._row(self._state)

    # ----------------------------------------------------------------- integration
    def _deriv(self, s: np.ndarray, u: np.ndarray, yaw_u: float) -> np.ndarray:
        wy = YAW_W_RADPS
        yaw_acc = wy * wy * (yaw_u - s[9]) - 2 * wy * s[10]
        return np.concatenate([s[3:6], s[6:9], _jerk(s, u), [s[10], yaw_acc]])

    def _row(self, s: np.ndarray) -> np.ndarray:
        """One sample: p, v, a, jerk, yaw, yaw rate (14,)."""
        return np.concatenate([s[:9], _jerk(s, self._u), s[9:11]])

    def advance(self, p_world: np.ndarray, yaw_rad: float, t_ns: int) -> None:
        """Follow the vehicle, now at (3,) `p_world` and `yaw_rad`, up to time `t_ns`: the
        vehicle position is linear from the previous one, its yaw a step (unwrapped)."""
        p_new = np.asarray(p_world, float)
        yaw_new = self._yaw_u + (float(yaw_rad) - self._yaw_u + np.pi) % (2 * np.pi) - np.pi
        k_end = int(np.floor((t_ns - self.t0_ns) * 1e-9 / self.dt_s + 1e-9))
        n = k_end - self._k
        if n <= 0:
            return
        u0, u_dot = self._u, (p_new - self._u) / (n * self.dt_s)
        h = self.dt_s
        if k_end >= len(self._rows):
            self._rows = np.concatenate([self._rows, np.zeros((max(len(self._rows), n), 14))])
        for i in range(n):
            ua, um, ub = u0 + u_dot * h * i, u0 + u_dot * h * (i + 0.5), u0 + u_dot * h * (i + 1)
            s = self._state
            k1 = self._deriv(s, ua, yaw_new)
            k2 = self._deriv(s + 0.5 * h * k1, um, yaw_new)
            k3 = self._deriv(s + 0.5 * h * k2, um, yaw_new)
            k4 = self._deriv(s + h * k3, ub, yaw_new)
            self._state = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            self._u = ub
            self._rows[self._k + i + 1] = self._row(self._state)
        self._k = k_end
        self._yaw_u = yaw_new

    # ----------------------------------------------------------------- sampling
    def _at(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 14) samples at times t_s [s] (the nearest sample of the IMU clock)."""
        k = np.clip(np.rint(np.asarray(t_s) / self.dt_s).astype(int), 0, self._k)
        return self._rows[k]

    @property
    def t_end_ns(self) -> int:
        return self.t0_ns + round(self._k * self.dt_s * 1e9)

    def _frames(self, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        """Rotation (N, 3, 3) and the axes' time derivatives of the samples."""
        a, j, yaw, yaw_rate = rows[:, 6:9], rows[:, 9:12], rows[:, 12], rows[:, 13]
        f = a + np.array([0.0, 0.0, self.gravity_mps2])
        nf = np.linalg.norm(f, axis=1, keepdims=True)
        z = f / nf
        z_dot = (j - z * np.sum(z * j, axis=1, keepdims=True)) / nf
        h = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        h_dot = yaw_rate[:, None] * np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], 1)
        hz = np.sum(h * z, axis=1, keepdims=True)
        w = h - hz * z
        nw = np.linalg.norm(w, axis=1, keepdims=True)
        x = w / nw
        w_dot = h_dot - (np.sum(h_dot * z, 1, keepdims=True) + np.sum(h * z_dot, 1, keepdims=True)) * z \
            - hz * z_dot
        x_dot = (w_dot - x * np.sum(x * w_dot, axis=1, keepdims=True)) / nw
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=2), x_dot, z_dot, f

    def rotation(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3, 3) R_world_body."""
        return self._frames(self._at(t_s))[0]

    def position(self, t_s: np.ndarray) -> np.ndarray:
        return self._at(t_s)[:, :3]

    def specific_force_body(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) R^T (a + g e_z) [m/s²]."""
        R, _, _, f = self._frames(self._at(t_s))
        return np.einsum("nji,nj->ni", R, f)

    def angular_velocity_body(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) [rad/s]: world rate z x z' + (x' . y) z, in the body frame."""
        R, x_dot, z_dot, _ = self._frames(self._at(t_s))
        y, z = R[:, :, 1], R[:, :, 2]
        w_world = np.cross(z, z_dot) + np.sum(x_dot * y, axis=1, keepdims=True) * z
        return np.einsum("nji,nj->ni", R, w_world)

    def T_world_camera(self, t_s: float) -> np.ndarray:
        """(4, 4) camera pose at t_s [s]."""
        rows = self._at(np.array([t_s]))
        return T_world_camera_from_body(self._frames(rows)[0][0], rows[0, :3])
