"""Stereo-chain benchmarks (`python -m navcore bench --only render|vision`): rendering per
VGA frame, and the whole chain (tracker -> VIO -> BA -> SGM -> map -> detector) on
pre-rendered sensor frames of a stereo mission, with its per-stage CPU times, frames per
second and the ratio of the whole chain to bare semi-global matching on the same pairs."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import cv2
import numpy as np

from navcore.bench import _emit
from navcore.config import Mission, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def bench_render(repeat: int) -> None:
    """CPU ms per rendered VGA frame (ray cast + texture + shading)."""
    from navcore.sim.render import bench_render as run

    figures = run(frames=repeat)
    for key, value in figures.items():
        _emit(f"render_{key}", value, "ms/frame")


class TimedSgm:
    """The matcher's fine semi-global matcher, timing every `compute` [ms, CPU]: the bare
    SGM cost of the same rectified pairs."""

    def __init__(self, sgbm):
        self._sgbm = sgbm
        self.ms: list[float] = []

    def compute(self, left, right):
        t0 = time.process_time()
        out = self._sgbm.compute(left, right)
        self.ms.append((time.process_time() - t0) * 1e3)
        return out

    def __getattr__(self, name):
        return getattr(self._sgbm, name)


def bench_chain(mission: Mission, max_frames: int) -> dict:
    """The whole chain on the first `max_frames` sensor frames (rendered beforehand, so
    the simulator's cost is not counted); CPU time per stage."""
    from navcore.depth import range_image
    from navcore.pipeline import Pipeline
    from navcore.sim.source import SimulatedFlight
    from navcore.timing import StageTimer
    from navcore.vision import StereoDepthChain

    flight = SimulatedFlight(mission)
    frames = list(itertools.islice(flight.visual.frames(), max_frames))
    T0, v0 = flight.visual.initial_state()
    chain = StereoDepthChain(mission, flight.intrinsics, int(flight.visual.times_ns[0]), T0, v0)
    pipe = Pipeline(mission)
    chain.timer = pipe.timer = timer = StageTimer(clock=time.process_time)
    sgm = chain.matcher._fine = TimedSgm(chain.matcher._fine)
    t0 = time.process_time()
    for frame in frames:
        depth = chain.process(frame)
        with timer.stage("range_image"):
            image = range_image(depth, mission.stereo_noise)
        pipe.feed(image)
    # the truth scores are evaluation, not pipeline: their time is reported, not counted
    summary = timer.summary()
    total_ms = (time.process_time() - t0) * 1e3 - summary.get("score", {}).get("total_ms", 0.0)
    n = len(frames)
    stages = {k: round(v["total_ms"] / n, 3) for k, v in summary.items() if k != "score"}
    sgm_total = float(np.sum(sgm.ms))
    return {"mission": mission.name, "frames": n, "stereo_pairs": len(sgm.ms),
            "frames_per_s": n / (total_ms / 1e3), "total_ms_per_frame": total_ms / n,
            "stage_ms_per_frame": stages,
            "evaluation_ms_per_frame": round(summary.get("score", {}).get("total_ms", 0.0) / n, 3),
            "untimed_ms_per_frame": round(total_ms / n - sum(stages.values()), 3),
            "sgm_ms_per_pair": sgm_total / max(len(sgm.ms), 1),
            "chain_over_sgm": total_ms / sgm_total if sgm_total else None,
            "perception": chain.summary()}


def bench_vision(repeat: int, mission_path: Path | None = None, frames: int = 120) -> None:
    """Whole-chain figures on a stereo mission (default missions/stereo_rockfield.yaml)."""
    mission = load_mission(mission_path or MISSIONS / "stereo_rockfield.yaml")
    r = bench_chain(mission, frames)
    p = r.pop("perception")
    _emit("stereo_chain_frames_per_s", r["frames_per_s"], "frames/s", mission=r["mission"],
          frames=r["frames"], stereo_pairs=r["stereo_pairs"])
    _emit("stereo_chain_ms_per_frame", r["total_ms_per_frame"], "ms/frame",
          stages=r["stage_ms_per_frame"], untimed=r["untimed_ms_per_frame"],
          not_counted_truth_scoring=r["evaluation_ms_per_frame"])
    _emit("sgm_ms_per_pair", r["sgm_ms_per_pair"], "ms/pair")
    _emit("chain_over_bare_sgm", r["chain_over_sgm"] or float("nan"), "ratio")
    _emit("stereo_depth_error_median", (p["depth_error_rel"] or {}).get("median", float("nan")),
          "fraction of range", valid_fraction=p["valid_fraction_of_overlap"])
    _emit("pair_disparity_error_px", (p["pair_disparity_error_px"]["refined"] or {}).get(
        "median", float("nan")), "px", vio_only=p["pair_disparity_error_px"]["vio"])
    _emit("vio_drift", p["trajectory"].get("drift_pct_of_distance") or float("nan"),
          "% of distance", **{k: p["trajectory"][k] for k in ("distance_m", "roll_pitch_error_deg")})


def bench_vio(missions: tuple[str, ...] = ("vio_hover", "vio_line", "vio_lawnmower"),
              seed: int = 0) -> None:
    """Range-VIO alone on feature-level flights of the vio_* missions (60 s hover, 200 m
    line at 4 m/s, lawnmower): errors and CPU per update."""
    for name in missions:
        figures = simulate_feature_flight(load_mission(MISSIONS / f"{name}.yaml"), seed)
        extra = {k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()
                 if v == v}  # NaN (the % of a hover's zero distance) is no JSON
        if figures["distance_m"] > 1.0:
            _emit(f"{name}_error_pct_of_distance", figures["final_error_pct"], "%", **extra)
        else:
            _emit(f"{name}_max_error_m", figures["max_error_m"], "m", **extra)


def _tilt_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    """Roll/pitch error [deg]: the angle between the estimated and the true body z axes."""
    return float(np.rad2deg(np.arccos(np.clip(R_est[:, 2] @ R_true[:, 2], -1.0, 1.0))))


def simulate_feature_flight(mission, seed: int = 0) -> dict[str, float]:
    """Range-VIO over `feature_frames` of `mission` (a navcore.config.Mission: terrain,
    flight, camera, IMU, LRF, VIO configs). Returns the figures: distance flown [m], final
    and max position error [m], final error in % of the distance, max and 3-sigma
    roll/pitch error [deg] (frames whose true body z points down are not scored and
    counted), CPU per update [ms] (mean, p95, first and last minute), fraction of nominal
    frames after initialisation."""
    from navcore.estimator.vio import RangeVio
    from navcore.geometry import Intrinsics
    from navcore.sim.features import feature_frames
    from navcore.sim.flight import TerrainFollower
    from navcore.sim.motion import Trajectory
    from navcore.sim.terrain import load_world

    world = load_world(mission.terrain, Path(mission.base_dir))
    intr = Intrinsics.from_config(mission.camera)
    traj = Trajectory.from_flight(mission.flight, TerrainFollower(world.dem),
                                  gravity_mps2=mission.imu.gravity)
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = traj.rotation(np.zeros(1))[0], traj.position(np.zeros(1))[0]
    vio = RangeVio(mission.vio, mission.imu, mission.lrf, intr)
    vio.start(traj.t0_ns, T0)
    cpu, err, tilt, nominal, t_s = [], [], [], [], []
    for f in feature_frames(world, traj, mission.imu, mission.lrf, intr,
                            mission.flight.frame_rate, np.random.default_rng(seed)):
        c0 = time.process_time()
        est = vio.update(f.t_ns, f.imu, f.tracks, f.lrf_range_m)
        cpu.append(time.process_time() - c0)
        if est.health != "initialising":
            t_s.append((f.t_ns - traj.t0_ns) * 1e-9)
            err.append(np.linalg.norm(est.T_world_body[:3, 3] - f.p_world_body))
            nominal.append(est.health == "nominal")
            # a truth with body z pointing down (terrain following that dives faster than
            # gravity) is no attitude a rotorcraft can hold: not scored
            R = f.R_world_body
            tilt.append(_tilt_deg(est.T_world_body[:3, :3], R) if R[2, 2] > 0 else np.nan)
    path = traj.position(np.linspace(0.0, traj.duration_s, 2000))
    dist = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    cpu_ms, t_s, tilt = np.array(cpu) * 1e3, np.array(t_s), np.array(tilt)
    scored = cpu_ms[-len(t_s):]
    minute = min(60.0, t_s[-1] / 2)
    return {"distance_m": dist, "frames": len(cpu), "final_error_m": err[-1],
            "max_error_m": max(err),
            "final_error_pct": 100 * err[-1] / dist if dist > 1.0 else float("nan"),
            "tilt_max_deg": float(np.nanmax(tilt)),
            "tilt_3sigma_deg": 3 * float(np.sqrt(np.nanmean(tilt ** 2))),
            "truth_flipped_frames": int(np.isnan(tilt).sum()),
            "cpu_mean_ms": float(cpu_ms.mean()), "cpu_p95_ms": float(np.percentile(cpu_ms, 95)),
            "cpu_first_minute_ms": float(scored[t_s < minute].mean()),
            "cpu_last_minute_ms": float(scored[t_s > t_s[-1] - minute].mean()),
            "nominal_fraction": float(np.mean(nominal))}


def main(args) -> None:
    cv2.setNumThreads(1)
    if args.only in (None, "render"):
        bench_render(args.repeat)
    if args.only in (None, "vio"):
        bench_vio()
    if args.only in (None, "vision"):
        bench_vision(args.repeat, Path(args.mission) if args.mission else None, args.frames)
