"""Monte-Carlo study of the closed-loop landing behaviour (`python -m navcore eval behaviour`).

Run `i` of a study seeded `seed` draws all its randomness from
`numpy.random.default_rng([seed, i])` (reproducible, independent of the worker count):

- terrain (30 m x 20 m, 2 cm DEM): a plane of 0-8° in a random direction, undulation, a
  background field of mixed-size rocks (12-40 cm, random density) and, in a fraction of
  runs, a dense boulder patch (50-90 cm) over the target;
- target circle (x, y, radius) in the eastern half, flight plan from a take-off point in
  the western third through one or two waypoints at 5-6 m;
- in a fraction of runs an emergency fault: `battery_drop` (78-88 % of the capacity) at a
  random time, or the operator's `emergency` command at a random time.

Each run is flown with `navcore.closed_loop.fly_closed_loop`; a row keeps its outcome (end,
case, touchdown, ground-truth safety of the touchdown cell, time, energy) and, for
emergency landings, the criteria the chosen site failed (the `emergency` event's
data["failed"]). Rows that end anywhere but on truly safe ground also keep their mission
dump and events so that they can be replayed.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from navcore.config import Mission
from navcore.errors import InvalidInput

log = logging.getLogger(__name__)

TERRAIN_SIZE_M = (30.0, 20.0)
DEFAULT_RUNS = 60
EMERGENCY_FRACTION = 0.25
BOULDER_FRACTION = 0.25
MAX_TIME_S = 300.0
NOMINAL_SAFE_TARGET = 0.99
ENDS = ("touchdown", "timeout", "battery_empty")
CASES = ("target", "fallback", "emergency")


@dataclass(frozen=True)
class BehaviourTask:
    """One closed-loop run: its index, mission and the draws it is tagged with."""

    index: int
    mission: Mission
    tags: dict


def behaviour_draws(seed: int, index: int, emergency_fraction: float = EMERGENCY_FRACTION,
                    boulder_fraction: float = BOULDER_FRACTION) -> dict:
    """The random choices of run `index` of a study seeded `seed` (JSON-ready)."""
    rng = np.random.default_rng([seed, index])
    sx, sy = TERRAIN_SIZE_M
    terrain_seed, noise_seed = (int(s) for s in rng.integers(0, 2**31, 2))
    radius = float(rng.uniform(1.5, 3.0))
    target = (float(rng.uniform(16.0, sx - radius - 2.0)),
              float(rng.uniform(radius + 2.0, sy - radius - 2.0)))
    takeoff = (float(rng.uniform(2.0, 6.0)), float(rng.uniform(3.0, sy - 3.0)))
    n_wp = int(rng.integers(1, 3))
    height = float(rng.uniform(5.0, 6.0))
    xs = np.sort(rng.uniform(8.0, 16.0, n_wp))
    waypoints = [[takeoff[0], takeoff[1], height]] + [
        [float(x), float(rng.uniform(3.0, sy - 3.0)), height] for x in xs]
    d = {"terrain_seed": terrain_seed, "noise_seed": noise_seed,
         "slope_deg": float(rng.uniform(0.0, 8.0)), "aspect_deg": float(rng.uniform(0, 360)),
         "undulation_m": float(rng.uniform(0.02, 0.12)),
         "wavelength_m": float(rng.uniform(8.0, 16.0)),
         "rock_density": float(rng.uniform(0.01, 0.12)),
         "boulders": bool(rng.uniform() < boulder_fraction),
         "boulder_density": float(rng.uniform(0.6, 1.2)),
         "target": [target[0], target[1], radius], "waypoints": waypoints,
         "fault": None}
    u_fault, kind_u, t_u, frac_u = rng.uniform(size=4)
    if u_fault < emergency_fraction:
        if kind_u < 0.5:
            d["fault"] = {"t_s": round(4.0 + 16.0 * t_u, 2), "kind": "battery_drop",
                          "fraction": round(0.78 + 0.10 * frac_u, 3)}
        else:
            d["fault"] = {"t_s": round(3.0 + 17.0 * t_u, 2), "kind": "emergency"}
    return d


def behaviour_mission(d: dict, name: str = "behaviour") -> Mission:
    """The closed-loop mission of one run's draws (same stages as missions/land_*.yaml)."""
    sx, sy = TERRAIN_SIZE_M
    tx, ty, radius = d["target"]
    rocks = [{"density": d["rock_density"], "sfd": {"d_min": 0.12, "d_max": 0.4,
                                                    "exponent": 2.5}}]
    if d["boulders"]:
        half = radius + 1.5
        rocks.append({"density": d["boulder_density"],
                      "sfd": {"d_min": 0.5, "d_max": 0.9, "exponent": 1.5},
                      "region": [tx - half, ty - half, tx + half, ty + half]})
    data = {
        "name": name,
        "terrain": {"size": [sx, sy], "resolution": 0.02,
                    "plane": {"slope_deg": d["slope_deg"], "aspect_deg": d["aspect_deg"]},
                    "undulation": {"amplitude": d["undulation_m"],
                                   "wavelength": d["wavelength_m"], "octaves": 2},
                    "rocks": rocks, "seed": d["terrain_seed"]},
        "flight": {"waypoints": d["waypoints"], "frame_rate": 2.0},
        "camera": {"width": 320, "height": 240, "hfov_deg": 100},
        "map": {"layers": 3, "resolution": 0.06, "size": 256},
        "detector": {"safety_radius": 0.7, "keep_out_radius": 0.5, "slope_max_deg": 10,
                     "rock_radius": 0.25, "roughness_max": 0.05},
        "vehicle": {"max_speed": 2.0, "max_accel": 1.0, "battery_wh": 40.0,
                    "reserve_fraction": 0.2},
        "landing": {"x": tx, "y": ty, "radius": radius, "survey_height": 4.0, "overlap": 0.3,
                    "fallback_radius": 25.0, "reevaluate_distance": 3.0, "cruise_height": 5.0},
        "faults": [d["fault"]] if d["fault"] else [],
        "seed": d["noise_seed"],
    }
    return Mission.model_validate(data)


def behaviour_tasks(n_runs: int, seed: int = 0, emergency_fraction: float = EMERGENCY_FRACTION,
                    boulder_fraction: float = BOULDER_FRACTION) -> list[BehaviourTask]:
    """`n_runs` seeded runs; run i depends only on (seed, i)."""
    tasks = []
    for i in range(n_runs):
        d = behaviour_draws(seed, i, emergency_fraction, boulder_fraction)
        tags = {"slope_deg": round(d["slope_deg"], 2), "boulders": d["boulders"],
                "rock_density": round(d["rock_density"], 4),
                "target": [round(v, 3) for v in d["target"]],
                "waypoints": len(d["waypoints"]) - 1, "fault": d["fault"]}
        tasks.append(BehaviourTask(i, behaviour_mission(d, f"behaviour-{seed}-{i}"), tags))
    return tasks


def run_behaviour(task: BehaviourTask, max_time_s: float = MAX_TIME_S) -> dict:
    """Fly one run in closed loop; one JSON-ready row."""
    from navcore.closed_loop import fly_closed_loop

    t0 = time.perf_counter()
    res = fly_closed_loop(task.mission, max_time_s=max_time_s)
    emergency = next((e for e in res.events if e.kind == "emergency"), None)
    row = {"index": task.index, **task.tags,
           "nominal": task.tags["fault"] is None,
           "end": res.end, "case": res.case,
           "touchdown_xy": None if res.touchdown_xy is None
           else [round(v, 3) for v in res.touchdown_xy],
           "touchdown_safe": res.touchdown_safe,
           "time_s": round(res.time_s, 2), "energy_used_wh": round(res.energy_used_wh, 3),
           "remaining_wh": round(res.remaining_wh, 3), "frames": res.frames,
           "event_kinds": [e.kind for e in res.events],
           "emergency_reason": None if emergency is None else emergency.data.get("reason"),
           "emergency_failed": None if emergency is None
           else list(emergency.data.get("failed", [])),
           "emergency_reported": emergency is not None and "failed" in emergency.data}
    if not (res.end == "touchdown" and res.touchdown_safe is True):
        row["mission"] = task.mission.model_dump(mode="json")
        row["events"] = [e.to_dict() for e in res.events]
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


# =========================================================================== aggregation
def mean_p95(values: list[float]) -> dict[str, float | None]:
    """Mean and 95th percentile (linear interpolation); None for no values."""
    if not values:
        return {"mean": None, "p95": None}
    v = np.asarray(values, float)
    return {"mean": round(float(v.mean()), 3), "p95": round(float(np.percentile(v, 95)), 3)}


def _landing_counts(rows: list[dict]) -> dict:
    touch = [r for r in rows if r["end"] == "touchdown"]
    safe = sum(r["touchdown_safe"] is True for r in touch)
    hazard = sum(r["touchdown_safe"] is False for r in touch)
    return {"runs": len(rows), "touchdowns": len(touch), "safe": safe, "hazard": hazard,
            "unknown": len(touch) - safe - hazard,
            "safe_rate": round(safe / len(rows), 4) if rows else None}


def aggregate_behaviour(rows: list[dict]) -> dict:
    """Aggregates of a behaviour study's rows (see docs/evaluation.md, "Landing behaviour").

    Landing success = touchdown on a truly safe cell; its rate is over all runs of a group
    (a run that times out or empties its battery counts as a failure). `nominal` are runs
    without an injected fault; `emergency` are runs whose behaviour took the emergency case.
    """
    nominal = [r for r in rows if r["nominal"]]
    faulted = [r for r in rows if not r["nominal"]]
    em_landings = [r for r in rows if r["case"] == "emergency" and r["end"] == "touchdown"]
    failed = Counter(c for r in em_landings for c in (r["emergency_failed"] or []))
    nom = _landing_counts(nominal)
    agg = {
        "runs": len(rows),
        "ends": {k: sum(r["end"] == k for r in rows) for k in ENDS},
        "cases": {**{k: sum(r["case"] == k for r in rows) for k in CASES},
                  "none": sum(r["case"] is None for r in rows)},
        "all": _landing_counts(rows),
        "nominal": {**nom, "cases": {k: sum(r["case"] == k for r in nominal) for k in CASES}},
        "faulted": _landing_counts(faulted),
        "emergency": {
            "landings": len(em_landings),
            "safe": sum(r["touchdown_safe"] is True for r in em_landings),
            "hazard": sum(r["touchdown_safe"] is False for r in em_landings),
            "reported": sum(bool(r["emergency_reported"]) for r in em_landings),
            "site_failed_any": sum(bool(r["emergency_failed"]) for r in em_landings),
            "failed_criteria": dict(sorted(failed.items())),
            "unsafe_but_no_criterion_failed": sum(
                r["touchdown_safe"] is False and not r["emergency_failed"] for r in em_landings),
            "by_run": [{"index": r["index"], "reason": r["emergency_reason"],
                        "failed": r["emergency_failed"], "touchdown_safe": r["touchdown_safe"]}
                       for r in em_landings]},
        "time_s": mean_p95([r["time_s"] for r in rows]),
        "energy_used_wh": mean_p95([r["energy_used_wh"] for r in rows]),
        "hazard_runs": [r["index"] for r in rows if r["touchdown_safe"] is False],
        "not_landed_runs": [r["index"] for r in rows if r["end"] != "touchdown"],
    }
    agg["targets"] = {
        "nominal_safe_ge_99pct": (nom["safe_rate"] is not None
                                  and nom["safe_rate"] >= NOMINAL_SAFE_TARGET),
        "nominal_no_hazard": nom["hazard"] == 0,
        "emergency_all_reported": agg["emergency"]["reported"] == len(em_landings),
    }
    return agg


def format_behaviour(agg: dict) -> str:
    """A compact text table of the aggregates."""
    def rate(g: dict) -> str:
        return "   -  " if g["safe_rate"] is None else f"{100 * g['safe_rate']:6.1f}"

    lines = [(f"{'group':<10} {'runs':>5} {'landed':>6} {'safe':>5} {'hazard':>6} "
              f"{'unknown':>7} {'safe%':>6}")]
    for name in ("nominal", "faulted", "all"):
        g = agg[name]
        lines.append(f"{name:<10} {g['runs']:>5} {g['touchdowns']:>6} {g['safe']:>5} "
                     f"{g['hazard']:>6} {g['unknown']:>7} {rate(g)}")
    lines.append("cases: " + ", ".join(f"{k} {v}" for k, v in agg["cases"].items())
                 + " | ends: " + ", ".join(f"{k} {v}" for k, v in agg["ends"].items()))
    t, e = agg["time_s"], agg["energy_used_wh"]
    lines.append(f"time [s]: mean {t['mean']}, p95 {t['p95']} | energy [Wh]: mean {e['mean']},"
                 f" p95 {e['p95']}")
    em = agg["emergency"]
    crit = ", ".join(f"{k} {v}" for k, v in em["failed_criteria"].items()) or "none"
    lines.append(f"emergency landings: {em['landings']} ({em['reported']} reported, "
                 f"{em['safe']} safe, {em['hazard']} hazard); site failed criteria: {crit}")
    for r in em["by_run"]:  # all of them are in behaviour.json; print the exceptions
        if not r["failed"] and r["touchdown_safe"] is True:
            continue
        lines.append(f"  run {r['index']:>4}: {r['reason']}; failed: "
                     f"{', '.join(r['failed'] or []) or 'none'}; truly safe: {r['touchdown_safe']}")
    tg = agg["targets"]
    lines.append("targets: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in tg.items()))
    if agg["hazard_runs"] or agg["not_landed_runs"]:
        lines.append(f"hazard landings: {agg['hazard_runs']}; not landed: "
                     f"{agg['not_landed_runs']}")
    return "\n".join(lines)


# =========================================================================== command line
def main(args: argparse.Namespace) -> int:
    """Run the behaviour study; write DIR/behaviour.json and print the table."""
    from pathlib import Path

    from navcore.eval import run_tasks

    runs = getattr(args, "runs", None)
    runs = DEFAULT_RUNS if runs is None else runs
    frac = getattr(args, "emergency_fraction", None)
    frac = EMERGENCY_FRACTION if frac is None else frac
    if runs < 1:
        raise InvalidInput("--runs", runs, "must be at least 1")
    if args.workers < 1:
        raise InvalidInput("--workers", args.workers, "must be at least 1")
    if not 0 <= frac <= 1:
        raise InvalidInput("--emergency-fraction", frac, "must lie in [0, 1]")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = behaviour_tasks(runs, args.seed, frac)
    log.info("behaviour study: %d runs on %d workers", runs, args.workers)
    t0 = time.perf_counter()
    rows = run_tasks(tasks, args.workers, progress=not args.quiet, runner=run_behaviour)
    wall = time.perf_counter() - t0
    agg = aggregate_behaviour(rows)
    results = {"study": "behaviour",
               "command": " ".join(["python -m navcore", *sys.argv[1:]]),
               "wall_s": round(wall, 1), "workers": args.workers, "seed": args.seed,
               "params": {"runs": runs, "emergency_fraction": frac,
                          "boulder_fraction": BOULDER_FRACTION, "max_time_s": MAX_TIME_S,
                          "terrain_size_m": list(TERRAIN_SIZE_M)},
               "aggregate": agg, "rows": rows}
    (out / "behaviour.json").write_text(json.dumps(results, indent=1))
    print(format_behaviour(agg))
    print(f"{len(rows)} runs in {wall:.1f} s; results in {out / 'behaviour.json'}")
    return 0
