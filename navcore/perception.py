"""Scores of the stereo depth chain against the simulated truth, and TUM trajectories.

TUM format: one line per pose, `t x y z qx qy qz qw`, seconds and metres, world frame,
camera pose (T_world_camera).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from navcore.geometry import R_BODY_CAMERA
from navcore.types import PoseStamped


def write_tum(path: Path, poses: list[PoseStamped]) -> None:
    """Write camera poses in TUM format."""
    lines = []
    for p in poses:
        q = Rotation.from_matrix(p.T_world_camera[:3, :3]).as_quat()  # x, y, z, w
        x, y, z = p.position
        lines.append(f"{p.t_ns / 1e9:.9f} {x:.6f} {y:.6f} {z:.6f} "
                     f"{q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
    path.write_text("\n".join(lines) + "\n")


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N,) times [s] and (N, 4, 4) poses of a TUM file."""
    rows = np.loadtxt(path, ndmin=2)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(rows[:, 4:8]).as_matrix()
    T[:, :3, 3] = rows[:, 1:4]
    return rows[:, 0], T


def roll_pitch_yaw_deg(T_world_camera: np.ndarray) -> np.ndarray:
    """(N, 3) body roll, pitch, yaw [deg] of camera poses (N, 4, 4) (ZYX Euler angles)."""
    R_wb = T_world_camera[:, :3, :3] @ R_BODY_CAMERA.T
    return Rotation.from_matrix(R_wb).as_euler("ZYX", degrees=True)[:, ::-1]


def trajectory_errors(est: list[PoseStamped], truth: list[PoseStamped]) -> dict:
    """Drift as % of distance travelled and attitude errors of matched poses."""
    if not est or len(est) != len(truth):
        return {}
    p_est = np.array([p.position for p in est])
    p_true = np.array([p.position for p in truth])
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p_true, axis=0), axis=1))])
    err = np.linalg.norm(p_est - p_true, axis=1)
    d_att = roll_pitch_yaw_deg(np.array([p.T_world_camera for p in est])) - \
        roll_pitch_yaw_deg(np.array([p.T_world_camera for p in truth]))
    d_att = (d_att + 180.0) % 360.0 - 180.0
    far = dist > 0.25 * dist[-1]
    return {
        "distance_m": round(float(dist[-1]), 3),
        "final_error_m": round(float(err[-1]), 4),
        "max_error_m": round(float(err.max()), 4),
        "rmse_m": round(float(np.sqrt(np.mean(err ** 2))), 4),
        "drift_pct_of_distance": _pct(err[-1], dist[-1]),
        "max_drift_pct_after_quarter": _pct(float(np.max(err[far] / dist[far])), 1.0)
        if far.any() and dist[-1] > 0 else None,
        "roll_pitch_error_deg": {"max": round(float(np.abs(d_att[:, :2]).max()), 3),
                                 "three_sigma": round(float(3 * np.sqrt(np.mean(d_att[:, :2] ** 2))), 3)},
        "yaw_error_deg": {"max": round(float(np.abs(d_att[:, 2]).max()), 3)},
    }


def _pct(num: float, den: float) -> float | None:
    return round(100.0 * float(num) / den, 4) if den > 0 else None


def _stat(values: list[float]) -> dict | None:
    a = np.asarray([v for v in values if math.isfinite(v)])
    if not a.size:
        return None
    return {"frames": int(a.size), "median": round(float(np.median(a)), 5),
            "mean": round(float(a.mean()), 5), "p90": round(float(np.percentile(a, 90)), 5)}


def perception_summary(chain) -> dict:
    """perception.json of a `navcore.vision.StereoDepthChain` after a flight."""
    reports = chain.reports
    return {
        "frames": len(reports),
        "health": dict(Counter(chain.health)),
        "keyframes": int(sum(r.keyframe for r in reports)),
        "stereo_frames": int(sum(math.isfinite(r.baseline_m) for r in reports)),
        "trajectory": trajectory_errors(chain.estimates, chain.truths),
        "depth_error_rel": _stat([r.depth_error_rel for r in reports]),
        "valid_fraction_of_overlap": _stat([r.valid_fraction for r in reports]),
        "baseline_m": _stat([r.baseline_m for r in reports]),
        "ba_rms_px": {"before": _stat([r.ba_rms_before_px for r in reports]),
                      "after": _stat([r.ba_rms_after_px for r in reports])},
        "pair_disparity_error_px": {"vio": _stat([r.pair_error_vio_px for r in reports]),
                                    "refined": _stat([r.pair_error_refined_px for r in reports])},
        "timings": chain.timer.summary(),
    }


def write_perception(out: Path, chain) -> None:
    """trajectory_estimate.tum (VIO), trajectory_truth.tum and perception.json of a
    stereo-mode flight into `out`."""
    write_tum(out / "trajectory_estimate.tum", chain.estimates)
    if chain.truths:
        write_tum(out / "trajectory_truth.tum", chain.truths)
    (out / "perception.json").write_text(json.dumps(perception_summary(chain), indent=1))
