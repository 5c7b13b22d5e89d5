"""Stereo-chain benchmarks (`python -m navcore bench --only render|vision`): rendering per
VGA frame, and the whole chain (tracker -> VIO -> BA -> SGM -> map -> detector) on
pre-rendered sensor frames of a stereo mission, with its per-stage CPU times, frames per
second and the ratio of the whole chain to bare semi-global matching on the same pairs."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from navcore.bench import _emit
from navcore.config import Mission, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


class CpuStages:
    """CPU time [ms] per stage (time.process_time: one core, insensitive to other load)."""

    def __init__(self):
        self.ms: dict[str, float] = {}

    def run(self, name: str, fn, *args):
        t0 = time.process_time()
        out = fn(*args)
        self.ms[name] = self.ms.get(name, 0.0) + (time.process_time() - t0) * 1e3
        return out


def bench_render(repeat: int) -> None:
    """CPU ms per rendered VGA frame (ray cast + texture + shading)."""
    from navcore.sim.render import bench_render as run

    figures = run(frames=repeat)
    for key, value in figures.items():
        _emit(f"render_{key}", value, "ms/frame")


def _instrument(chain, stages: CpuStages) -> list[float]:
    """Wrap the chain's stages so each call's CPU time lands in `stages`; returns the list
    that collects the bare SGM CPU time of every matched pair [ms]."""
    sgm_ms: list[float] = []
    for obj, attr, name in ((chain.tracker, "track", "track"), (chain.vio, "update", "vio"),
                            (chain.matcher, "range_image", "stereo")):
        fn = getattr(obj, attr)
        setattr(obj, attr, lambda *a, _fn=fn, _n=name: stages.run(_n, _fn, *a))
    fine = chain.matcher._fine

    class TimedSgm:
        def compute(self, left, right):
            t0 = time.process_time()
            out = fine.compute(left, right)
            sgm_ms.append((time.process_time() - t0) * 1e3)
            return out

        def __getattr__(self, name):
            return getattr(fine, name)

    chain.matcher._fine = TimedSgm()
    return sgm_ms


def bench_chain(mission: Mission, max_frames: int) -> dict:
    """The whole chain on the first `max_frames` sensor frames (rendered beforehand)."""
    from navcore.depth import range_image
    from navcore.pipeline import Pipeline
    from navcore.sim.source import SimulatedFlight
    from navcore.vision import StereoDepthChain

    flight = SimulatedFlight(mission)
    frames = []
    for frame in flight.visual.frames():
        frames.append(frame)
        if len(frames) >= max_frames:
            break
    T0, v0 = flight.visual.initial_state()
    chain = StereoDepthChain(mission, flight.intrinsics, int(flight.visual.times_ns[0]), T0, v0)
    pipe = Pipeline(mission)
    stages = CpuStages()
    sgm_ms = _instrument(chain, stages)
    t0 = time.process_time()
    for frame in frames:
        depth = chain.process(frame)
        stages.run("map+detect", pipe.feed, range_image(depth, mission.stereo_noise))
    total_ms = (time.process_time() - t0) * 1e3
    stages.ms["refine+select+score"] = total_ms - sum(stages.ms.values())
    n = len(frames)
    sgm_total = float(np.sum(sgm_ms))
    return {"mission": mission.name, "frames": n, "stereo_pairs": len(sgm_ms),
            "frames_per_s": n / (total_ms / 1e3), "total_ms_per_frame": total_ms / n,
            "stage_ms_per_frame": {k: round(v / n, 3) for k, v in stages.ms.items()},
            "sgm_ms_per_pair": sgm_total / max(len(sgm_ms), 1),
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
          stages=r["stage_ms_per_frame"])
    _emit("sgm_ms_per_pair", r["sgm_ms_per_pair"], "ms/pair")
    _emit("chain_over_bare_sgm", r["chain_over_sgm"] or float("nan"), "ratio")
    _emit("stereo_depth_error_median", (p["depth_error_rel"] or {}).get("median", float("nan")),
          "fraction of range", valid_fraction=p["valid_fraction_of_overlap"])
    _emit("vio_drift", p["trajectory"].get("drift_pct_of_distance") or float("nan"),
          "% of distance", **{k: p["trajectory"][k] for k in ("distance_m", "roll_pitch_error_deg")})


def main(args) -> None:
    cv2.setNumThreads(1)
    if args.only in (None, "render"):
        bench_render(args.repeat)
    if args.only in (None, "vision"):
        bench_vision(args.repeat, Path(args.mission) if args.mission else None, args.frames)
