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


def bench_vio() -> None:
    """Range-VIO alone on feature-level flights of the vio_* missions (CPU per update)."""
    from navcore.estimator.vio import bench_vio as run

    for name, figures in run().items():
        extra = {k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()
                 if v == v}  # NaN (the % of a hover's zero distance) is no JSON
        if figures["distance_m"] > 1.0:
            _emit(f"{name}_error_pct_of_distance", figures["final_error_pct"], "%", **extra)
        else:
            _emit(f"{name}_max_error_m", figures["max_error_m"], "m", **extra)


def main(args) -> None:
    cv2.setNumThreads(1)
    if args.only in (None, "render"):
        bench_render(args.repeat)
    if args.only in (None, "vio"):
        bench_vio()
    if args.only in (None, "vision"):
        bench_vision(args.repeat, Path(args.mission) if args.mission else None, args.frames)
