"""A smooth 6-DoF body trajectory through a flight plan, flown like a multirotor.

Timeline: at every waypoint the vehicle hovers `hover_s`, turns its yaw to the next leg
(quintic smoothstep, at least 1 s), then flies the leg: acceleration a_max · sin²(π τ / T_a)
up to the leg's peak speed, cruise at exactly constant horizontal velocity, the mirror-image
deceleration to a stop; it hovers `hover_s` at the last waypoint. Horizontal position is
linear in the leg progress s [m]; height is a quintic spline over the path progress of
(terrain below + h), so acceleration and jerk are continuous. Attitude: body z along the
thrust a + g e_z, body x towards the yaw heading. Outside [0, duration] the vehicle hovers
at the first / last state.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.interpolate import make_interp_spline

from navcore.config import FlightConfig, ImuConfig
from navcore.errors import InvalidInput
from navcore.geometry import T_world_camera_from_body
from navcore.sim.flight import plan_waypoints
from navcore.types import PoseStamped

log = logging.getLogger(__name__)

MIN_TURN_S = 1.0       # shortest turn phase [s]
MIN_LEG_M = 1e-3       # consecutive waypoints closer than this are merged [m]
HEIGHT_SAMPLE_M = 0.25  # spacing of the height samples the spline interpolates [m]
FOLLOW_HORIZON_S = 1.5  # terrain following smooths the height over this much flight [s]


class Ground(Protocol):
    def ground(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Phase:
    """One stretch of the timeline: `kind` is "hover", "turn" or "move"; times [s] since t0."""

    kind: str
    t0_s: float
    t1_s: float


@dataclass(frozen=True)
class _Kinematics:
    """Per-sample position and its derivatives (N, 3), yaw and yaw rate (N,)."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray


def _ramp(tau: np.ndarray, T: float | np.ndarray, A: float) -> tuple[np.ndarray, ...]:
    """Distance, speed, acceleration and jerk at tau of the ramp a = A sin²(π tau / T)."""
    w = 2 * np.pi / T
    s = 0.5 * A * (0.5 * tau ** 2 + (np.cos(w * tau) - 1) / w ** 2)
    v = 0.5 * A * (tau - np.sin(w * tau) / w)
    a = 0.5 * A * (1 - np.cos(w * tau))
    j = 0.5 * A * w * np.sin(w * tau)
    return s, v, a, j


def _smooth_profile(z: np.ndarray, s: np.ndarray, sigma_samples: float) -> np.ndarray:
    """(N,) heights z over progress s, Gaussian-smoothed by `sigma_samples`, with a linear
    correction that keeps both end values exact."""
    from scipy.ndimage import gaussian_filter1d

    smooth = gaussian_filter1d(z, sigma_samples, mode="nearest")
    w = (s - s[0]) / max(s[-1] - s[0], 1e-12)
    return smooth + (1 - w) * (z[0] - smooth[0]) + w * (z[-1] - smooth[-1])


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / n, n


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ni,ni->n", a, b)[:, None]


class Trajectory:
    """Body trajectory through waypoints [x, y, h] (h above `follower.ground`).

    waypoints : (N, 3) float64 [m]; speed [m/s]; hover_s [s] at every waypoint;
    max_accel_mps2 horizontal acceleration limit [m/s²]; gravity_mps2 [m/s²];
    max_yaw_rate_dps peak yaw rate of a turn [deg/s]; t0_ns start time [ns].
    """

    def __init__(self, waypoints: np.ndarray, speed: float, hover_s: float, follower: Ground,
                 max_accel_mps2: float = 1.0, t0_ns: int = 0,
                 gravity_mps2: float = ImuConfig().gravity, max_yaw_rate_dps: float = 45.0):
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 3 or len(wp) < 1 or not np.isfinite(wp).all():
            raise InvalidInput("waypoints", wp.shape, "need (N >= 1, 3) finite [x, y, h]")
        for name, value in (("speed", speed), ("max_accel_mps2", max_accel_mps2),
                            ("gravity_mps2", gravity_mps2), ("max_yaw_rate_dps", max_yaw_rate_dps)):
            if not (np.isfinite(value) and value > 0):
                raise InvalidInput(name, value, "must be a positive number")
        if not (np.isfinite(hover_s) and hover_s >= 0):
            raise InvalidInput("hover_s", hover_s, "must be >= 0 seconds")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(wp, axis=0), axis=1) >= MIN_LEG_M])
        self.waypoints = wp[keep]
        self.t0_ns = int(t0_ns)
        self.gravity_mps2 = float(gravity_mps2)
        self._a_max = float(max_accel_mps2)
        self._follower = follower
        self._schedule(float(speed), float(hover_s), np.deg2rad(max_yaw_rate_dps))
        self._fit_height()
        log.debug("trajectory: %d waypoints, %.1f s", len(self.waypoints), self.duration_s)

    @classmethod
    def from_flight(cls, cfg: FlightConfig, follower: Ground, max_accel_mps2: float = 1.0,
                    t0_ns: int = 0, gravity_mps2: float = ImuConfig().gravity) -> Trajectory:
        """The trajectory of a mission's flight plan (`plan_waypoints`, speed, hover_s)."""
        return cls(plan_waypoints(cfg), cfg.speed, cfg.hover_s, follower, max_accel_mps2,
                   t0_ns, gravity_mps2)

    # ----------------------------------------------------------------- construction
    def _schedule(self, speed: float, hover_s: float, yaw_rate: float) -> None:
        """Phases, per-leg motion parameters and per-leg turns."""
        d = np.diff(self.waypoints, axis=0)
        self._delta = d
        self._length = np.linalg.norm(d, axis=1)
        horizontal = np.hypot(d[:, 0], d[:, 1]) >= MIN_LEG_M
        headings = np.arctan2(d[:, 1], d[:, 0])
        yaw = float(headings[horizontal][0]) if horizontal.any() else 0.0
        self.phases: list[Phase] = []
        t = self._add("hover", 0.0, hover_s)
        legs, turns = [], []
        for k, length in enumerate(self._length):
            delta = _wrap(headings[k] - yaw) if horizontal[k] else 0.0
            turn_s = max(MIN_TURN_S, 1.875 * abs(delta) / yaw_rate) if delta else 0.0
            turns.append((t, turn_s, yaw, delta))
            t = self._add("turn", t, turn_s)
            yaw += delta
            v_peak = min(speed, np.sqrt(length * self._a_max / 2))
            ramp_s = 2 * v_peak / self._a_max
            cruise_s = (length - 2 * v_peak ** 2 / self._a_max) / v_peak
            legs.append((t, ramp_s, max(cruise_s, 0.0), v_peak))
            t = self._add("move", t, 2 * ramp_s + max(cruise_s, 0.0))
            if k < len(self._length) - 1:
                t = self._add("hover", t, hover_s)
        self._add("hover", t, hover_s if len(self._length) else 0.0)
        self._legs = np.array(legs, dtype=float).reshape(-1, 4).T       # t_start, T_a, T_c, v
        self._turns = np.array(turns, dtype=float).reshape(-1, 4).T     # t_start, T, yaw, delta
        self._duration_s = self.phases[-1].t1_s if self.phases else 0.0

    def _add(self, kind: str, t: float, length_s: float) -> float:
        if length_s > 0:
            self.phases.append(Phase(kind, float(t), float(t + length_s)))
        return float(t + length_s)

    def _fit_height(self) -> None:
        """Per leg, a quintic spline over the leg progress s [m] of terrain below + h (the
        vehicle stops at the waypoints, so its height is smooth in time across them).
        The profile is smoothed along the leg over `FOLLOW_HORIZON_S` of flight at the
        leg's peak speed, so that terrain following never asks for a vertical acceleration
        near gravity (which would tip a multirotor over); its ends keep the exact heights."""
        x, y, h = self.waypoints[0]
        self._z_const = float(self._follower.ground(np.array([x]), np.array([y]))[0] + h)
        self._z = []
        for start, delta, length, v in zip(self.waypoints, self._delta, self._length,
                                           self._legs[3]):
            s = np.linspace(0.0, length, max(int(np.ceil(length / HEIGHT_SAMPLE_M)), 5) + 1)
            x, y, h = (start + (s / length)[:, None] * delta).T
            z = _smooth_profile(self._follower.ground(x, y) + h, s,
                                max(1.0, FOLLOW_HORIZON_S * v) / (s[1] - s[0]))
            spline = make_interp_spline(s, z, k=5)
            self._z.append([spline] + [spline.derivative(n) for n in (1, 2, 3)])

    # ----------------------------------------------------------------- evaluation
    @property
    def duration_s(self) -> float:
        """Time from t0 to the end of the final hover [s]."""
        return self._duration_s

    def _progress(self, t: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """Leg index (N,) and progress along it s, ṡ, s̈, s⃛ (N,) each."""
        t_start, ramp, cruise, v_peak = self._legs
        i = np.clip(np.searchsorted(t_start, t, side="right") - 1, 0, len(t_start) - 1)
        Ta, Tc, vp = ramp[i], cruise[i], v_peak[i]
        total = 2 * Ta + Tc
        tau = np.clip(t - t_start[i], 0.0, total)
        down = tau > Ta + Tc
        mirrored = np.minimum(np.where(down, total - tau, tau), Ta)
        s_r, v_r, a_r, j_r = _ramp(mirrored, Ta, self._a_max)
        cruising = (tau > Ta) & ~down
        s = np.where(down, self._length[i] - s_r, np.where(cruising, vp ** 2 / self._a_max
                                                           + vp * (tau - Ta), s_r))
        v = np.where(cruising, vp, v_r)
        a = np.where(cruising, 0.0, np.where(down, -a_r, a_r))
        j = np.where(cruising, 0.0, j_r)
        return i, [s, v, a, j]

    def _yaw(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Yaw [rad] and yaw rate [rad/s] (N,)."""
        if not self._turns.shape[1]:
            return np.zeros(t.shape), np.zeros(t.shape)     # a single waypoint
        t_start, length, yaw0, delta = self._turns
        k = np.clip(np.searchsorted(t_start, t, side="right") - 1, 0, len(t_start) - 1)
        T = np.where(length[k] > 0, length[k], 1.0)
        u = np.clip((t - t_start[k]) / T, 0.0, 1.0)
        u = np.where(length[k] > 0, u, 1.0)
        yaw = yaw0[k] + delta[k] * u ** 3 * (10 - 15 * u + 6 * u ** 2)
        rate = delta[k] * 30 * u ** 2 * (1 - u) ** 2 / T
        return yaw, rate

    def _height(self, leg: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(4, N) height spline and its first three derivatives over s, leg by leg."""
        out = np.empty((4, s.size))
        for k in np.unique(leg):
            m = leg == k
            out[:, m] = [f(s[m]) for f in self._z[k]]
        return out

    def _kinematics(self, t_s: np.ndarray) -> _Kinematics:
        t = np.asarray(t_s, dtype=float).reshape(-1)
        yaw, yaw_rate = self._yaw(t)
        zero = np.zeros((t.size, 3))
        if not len(self._length):
            p = np.broadcast_to(np.array([*self.waypoints[0, :2], self._z_const]), (t.size, 3))
            return _Kinematics(p.copy(), zero, zero.copy(), zero.copy(), yaw, yaw_rate)
        i, s = self._progress(t)
        direction = self._delta[i] / self._length[i][:, None]
        derivs = [self.waypoints[i] + s[0][:, None] * direction if n == 0
                  else s[n][:, None] * direction for n in range(4)]
        z0, z1, z2, z3 = self._height(i, s[0])
        z_derivs = [z0, z1 * s[1], z2 * s[1] ** 2 + z1 * s[2],
                    z3 * s[1] ** 3 + 3 * z2 * s[1] * s[2] + z1 * s[3]]
        for d, z in zip(derivs, z_derivs):
            d[:, 2] = z
        return _Kinematics(*derivs, yaw, yaw_rate)

    def _attitude(self, k: _Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """R_world_body (N, 3, 3) and its time derivative (N, 3, 3)."""
        f = k.a + np.array([0.0, 0.0, self.gravity_mps2])
        z, nf = _unit(f)
        zd = (k.j - z * _dot(z, k.j)) / nf
        c, s = np.cos(k.yaw), np.sin(k.yaw)
        head = np.stack([c, s, np.zeros_like(c)], axis=1)
        head_d = k.yaw_rate[:, None] * np.stack([-s, c, np.zeros_like(c)], axis=1)
        hz = _dot(head, z)
        w = head - hz * z
        wd = head_d - (_dot(head_d, z) + _dot(head, zd)) * z - hz * zd
        x, nw = _unit(w)
        xd = (wd - x * _dot(x, wd)) / nw
        y = np.cross(z, x)
        yd = np.cross(zd, x) + np.cross(z, xd)
        return np.stack([x, y, z], axis=2), np.stack([xd, yd, zd], axis=2)

    def position(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) body position in world [m] at t_s (N,) [s since t0]."""
        return self._kinematics(t_s).p

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) velocity in world [m/s]."""
        return self._kinematics(t_s).v

    def acceleration(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) acceleration in world [m/s²]."""
        return self._kinematics(t_s).a

    def rotation(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3, 3) R_world_body."""
        return self._attitude(self._kinematics(t_s))[0]

    def angular_velocity_body(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) angular rate in the body frame [rad/s] (analytic: R^T dR/dt)."""
        R, Rd = self._attitude(self._kinematics(t_s))
        omega = np.einsum("nki,nkj->nij", R, Rd)
        return np.stack([omega[:, 2, 1], omega[:, 0, 2], omega[:, 1, 0]], axis=1)

    def specific_force_body(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 3) specific force R^T (a + g e_z) in the body frame [m/s²]."""
        k = self._kinematics(t_s)
        R = self._attitude(k)[0]
        f = k.a + np.array([0.0, 0.0, self.gravity_mps2])
        return np.einsum("nki,nk->ni", R, f)

    def T_world_camera(self, t_s: float) -> np.ndarray:
        """(4, 4) camera pose at t_s [s since t0]."""
        k = self._kinematics(np.array([float(t_s)]))
        return T_world_camera_from_body(self._attitude(k)[0][0], k.p[0])

    def pose(self, t_ns: int) -> PoseStamped:
        """The camera pose at absolute time t_ns [ns]."""
        return PoseStamped(int(t_ns), self.T_world_camera((int(t_ns) - self.t0_ns) * 1e-9))

    def frame_times_ns(self, frame_rate: float) -> np.ndarray:
        """(K,) int64 absolute camera times [ns] every 1 / frame_rate from t0 to the end."""
        if not (np.isfinite(frame_rate) and frame_rate > 0):
            raise InvalidInput("frame_rate", frame_rate, "must be a positive rate [1/s]")
        n = int(np.floor(self.duration_s * frame_rate + 1e-9)) + 1
        return self.t0_ns + np.round(np.arange(n) * (1e9 / frame_rate)).astype(np.int64)
