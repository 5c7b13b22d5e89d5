"""Command line: `python -m navcore {run,query,detect,eval,bench} ...`."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from navcore.config import load_detector_config, load_mission
from navcore.errors import InvalidInput, NavcoreError

log = logging.getLogger("navcore")


def _source(args: argparse.Namespace):
    """(mission, frames, count, flight) of a simulated flight (flight None: a recorded log)."""
    from navcore import logio
    from navcore.config import Mission
    from navcore.sim.source import SimulatedFlight

    if args.log:
        mission = Mission.model_validate_json(logio.read_mission(args.log))
        frames = logio.iter_frames(args.log, allow_truncated=True)
        return mission, frames, logio.frame_count(args.log, allow_truncated=True), None
    if not args.mission:
        raise InvalidInput("mission", None, "give a mission file or --log FILE.mcap")
    mission = load_mission(args.mission)
    flight = SimulatedFlight(mission)
    return mission, flight.depth_frames(), len(flight.poses), flight


def cmd_run(args: argparse.Namespace) -> int:
    """Fly a mission in the simulator (or replay a log) and write its products."""
    from tqdm import tqdm

    from navcore import logio
    from navcore.depth import range_image
    from navcore.pipeline import Pipeline
    from navcore.products import write_products

    t0 = time.perf_counter()
    mission, frames, total, flight = _source(args)
    rocks = None if flight is None else len(flight.world.rocks_xyd)
    setup_s = time.perf_counter() - t0
    pipe = Pipeline(mission)
    recorder = logio.LogWriter(args.record, mission.model_dump_json(), {"source": "cli"}) \
        if args.record else None
    try:
        for _ in tqdm(range(total), desc=mission.name, unit="frame",
                      disable=args.quiet or not sys.stderr.isatty()):
            with pipe.timer.stage("sense"):
                frame = next(frames, None)
                if frame is None:
                    break
                image = range_image(frame, mission.stereo_noise)
            detected = pipe.feed(image)
            if recorder:
                recorder.write_frame(frame)
                if detected:
                    recorder.write_landing(frame.t_ns, pipe.landing)
        lmap = pipe.detect()
        if recorder:
            recorder.write_landing(pipe.t_ns, lmap)
    finally:
        if recorder:
            recorder.close()
    wall = time.perf_counter() - t0
    summary = {
        "mission": mission.name, "source": "log" if args.log else "sim", "frames": pipe.map.frames,
        "points_fused": pipe.map.points_fused, "points_rejected": pipe.map.points_rejected,
        "rocks": rocks, "setup_s": round(setup_s, 3),
        "wall_s": round(wall, 3), "frames_per_s": round(pipe.map.frames / max(wall, 1e-9), 2),
        "labels": {name: int((lmap.label == v).sum()) for v, name in
                   enumerate(("unobserved", "safe", "hazard", "not_evaluated"))},
        "sites_current": len(lmap.sites), "sites_remembered": len(pipe.memory.sites),
        "timings": pipe.timer.summary(), "detector_ms": lmap.timings_ms,
    }
    out = Path(args.out)
    write_products(out, pipe, summary)
    if flight is not None and flight.chain is not None:
        from navcore.perception import write_perception

        write_perception(out, flight.chain)
    print(json.dumps({"out": str(out), **{k: summary[k] for k in
                      ("frames", "wall_s", "sites_current", "sites_remembered", "labels")}}))
    return 0


def cmd_land(args: argparse.Namespace) -> int:
    """Fly a mission's landing behaviour in closed loop and report where it touched down."""
    from navcore.closed_loop import fly_closed_loop

    result = fly_closed_loop(load_mission(args.mission), max_time_s=args.max_time)
    out = result.to_dict()
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "landing_result.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out if args.events else {k: v for k, v in out.items() if k != "events"}))
    return 0


def cmd_feed(args: argparse.Namespace) -> int:
    """Play a recorded log into a live run's ingest WebSocket at real time x speed."""
    from navcore.feed import feed

    sent = feed(args.log, args.url, args.speed)
    print(json.dumps({"frames_sent": sent}))
    return 0


def cmd_query(args: argparse.Namespace) -> int:
    """Answer a landing-circle query from a run directory."""
    from navcore.products import load_pipeline

    pipe = load_pipeline(Path(args.run_dir))
    result = pipe.query(args.x, args.y, args.radius, emergency=args.emergency)
    print(json.dumps(result.to_dict(), indent=1))
    return 0


def cmd_detect(args: argparse.Namespace) -> int:
    """Re-run detection on a run directory's map with other thresholds."""
    from navcore.detect import Detector
    from navcore.products import write_landing

    from navcore.products import load_pipeline

    run_dir = Path(args.run_dir)
    pipe = load_pipeline(run_dir)
    detector_cfg = load_detector_config(args.config)
    lmap = Detector(detector_cfg).run(pipe.map, pipe.t_ns)
    out = Path(args.out) if args.out else run_dir
    out.mkdir(parents=True, exist_ok=True)
    pipe.memory.update(lmap, pipe.mission.query.merge_distance)
    write_landing(out, lmap, pipe.memory)
    counts = np.bincount(lmap.label.ravel(), minlength=4)
    print(json.dumps({"out": str(out), "sites": len(lmap.sites),
                      "detector": detector_cfg.model_dump(),
                      "labels": dict(zip(("unobserved", "safe", "hazard", "not_evaluated"),
                                         map(int, counts)))}))
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from navcore import eval as evaluation

    return evaluation.main(args)


def cmd_bench(args: argparse.Namespace) -> int:
    from navcore import bench

    return bench.main(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="navcore", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="fly a mission in the simulator (or replay a log), write products")
    r.add_argument("mission", nargs="?", help="mission YAML file")
    r.add_argument("--log", help="replay this mcap log instead of simulating")
    r.add_argument("--record", help="record the run to this mcap file")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    q = sub.add_parser("query", help="landing sites in a circle of a finished run")
    q.add_argument("run_dir")
    q.add_argument("--x", type=float, required=True, help="circle centre x [m]")
    q.add_argument("--y", type=float, required=True, help="circle centre y [m]")
    q.add_argument("--radius", type=float, required=True, help="circle radius [m]")
    q.add_argument("--emergency", action="store_true", help="best site even if it fails")
    q.set_defaults(func=cmd_query)

    d = sub.add_parser("detect", help="re-run detection with other thresholds")
    d.add_argument("run_dir")
    d.add_argument("--config", required=True, help="YAML with a detector block")
    d.add_argument("--out", help="write here instead of into run_dir")
    d.set_defaults(func=cmd_detect)

    la = sub.add_parser("land", help="fly a mission's landing behaviour in closed loop")
    la.add_argument("mission", help="mission YAML file with a 'landing' block")
    la.add_argument("--out", help="write landing_result.json (with every event) here")
    la.add_argument("--events", action="store_true", help="print the events too")
    la.add_argument("--max-time", type=float, default=600.0, help="give up after this [s]")
    la.set_defaults(func=cmd_land)

    f = sub.add_parser("feed", help="play a log into a live run, emulating a vehicle")
    f.add_argument("log", help="mcap log")
    f.add_argument("--url", required=True, help="ws://HOST:PORT/api/v1/runs/ID/ingest?token=T")
    f.add_argument("--speed", type=float, default=1.0, help="time factor (default 1: real time)")
    f.set_defaults(func=cmd_feed)

    e = sub.add_parser("eval", help="the paper's Monte-Carlo evaluation")
    from navcore import eval as evaluation

    evaluation.add_arguments(e)
    e.set_defaults(func=cmd_eval)

    b = sub.add_parser("bench", help="print benchmark figures as JSON lines")
    from navcore import bench

    bench.add_arguments(b)
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except NavcoreError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
