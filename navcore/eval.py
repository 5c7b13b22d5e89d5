"""Monte-Carlo evaluation (paper Section 7, Figures 10 and 11).

Two studies, each a set of simulated flights scored against the terrain's ground truth:

- `rocks` (Figure 10): random half-sphere rock fields on a 5° plane, one rock size per
  flight, straight flights in random directions at 5-6 m; detection, false positive and
  recall rates per rock size in finest map cells.
- `cellsize` (Figure 11): rocks 14-46 cm tall, 5 m altitude, the same terrains and flights
  mapped with several finest cell sizes; detection rate per rock-height group and the
  accumulated rates per cell size.

Metrics (defined in docs/evaluation.md) are kept as counts per flight so that rates are
aggregated by summing counts over flights. Flights run in worker processes; flight `i` of a
study draws all its randomness from `numpy.random.default_rng([seed, i])`.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from navcore.config import (
    DetectorConfig,
    FlightConfig,
    LinePattern,
    MapConfig,
    Mission,
    PipelineConfig,
    PlaneConfig,
    RockFieldConfig,
    SizeFrequencyConfig,
    TerrainConfig,
    format_validation_error,
)
from navcore.detect import HAZARD, SAFE, LandingMap, disk, plane_fit
from navcore.errors import InvalidInput
from navcore.sim.terrain import World

log = logging.getLogger(__name__)

COUNT_KEYS = ("rocks_visible", "rocks_detected", "fp_cells", "hazard_cells",
              "safe_labelled_true_safe", "true_safe_cells")

# Study defaults (documented in docs/evaluation.md).
TERRAIN_SIZE_M = 24.0
PLANE_SLOPE_DEG = 5.0
FLIGHT_LENGTH_M = (16.0, 20.0)
ROCK_SIZES_CELLS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
ROCKS_CELL_M = 0.06
ROCKS_DETECTOR = DetectorConfig(safety_radius=0.7, keep_out_radius=0.5, slope_max_deg=10.0,
                                rock_radius=0.25, roughness_max=0.025, min_confidence=1.0)
CELL_SIZES_M = (0.03, 0.05, 0.075, 0.10, 0.125, 0.15, 0.20, 0.25, 0.30)
ROCK_HEIGHT_EDGES_M = (0.14, 0.22, 0.30, 0.38, 0.46)
CELLSIZE_DETECTOR = DetectorConfig(safety_radius=0.5, keep_out_radius=0.3, slope_max_deg=10.0,
                                   rock_radius=0.5, roughness_max=0.1, min_confidence=1.0)


# =========================================================================== ground truth
def hazard_rocks(rocks_xyd: np.ndarray, roughness_max: float) -> np.ndarray:
    """(N,) bool: rocks taller (diameter / 2) than `roughness_max` [m] are landing hazards."""
    return np.asarray(rocks_xyd, float).reshape(-1, 3)[:, 2] / 2 > roughness_max


def _rock_windows(rocks_xyd: np.ndarray, reach_m: float, lmap: LandingMap):
    """A square window of map cells around every rock centre.

    rocks_xyd : (N, 3) float64; reach_m: the window covers every cell within this distance
    of a rock centre. Returns rows, cols (N, w, w) int64 (possibly outside the grid), the
    offsets dx, dy (N, w, w) [m] of each cell centre from its rock centre, and `inside`
    (N, w, w) bool, the cells that lie on the (n, n) grid.
    """
    res = lmap.resolution
    half = int(np.ceil(reach_m / res)) + 1
    offs = np.arange(-half, half + 1)
    x, y = rocks_xyd[:, 0], rocks_xyd[:, 1]
    c0 = np.floor((x - lmap.origin[0]) / res + 0.5).astype(np.int64)
    r0 = np.floor((y - lmap.origin[1]) / res + 0.5).astype(np.int64)
    rows = np.broadcast_to(r0[:, None, None] + offs[None, :, None], (len(x), offs.size, offs.size))
    cols = np.broadcast_to(c0[:, None, None] + offs[None, None, :], rows.shape)
    cx, cy = lmap.world_of(rows, cols)
    n_rows, n_cols = lmap.label.shape
    inside = (rows >= 0) & (rows < n_rows) & (cols >= 0) & (cols < n_cols)
    return rows, cols, cx - x[:, None, None], cy - y[:, None, None], inside


def true_slope_deg(world: World, lmap: LandingMap, keep_out_radius: float) -> np.ndarray:
    """(n, n) float32 true slope [deg] of each map cell: a plane fitted over the keep-out
    disk to the rock-free terrain `world.base` sampled at the map's cell centres.

    NaN where the cell centre lies off the terrain or the fit has too little terrain.
    """
    rows, cols = np.indices(lmap.label.shape)
    x, y = lmap.world_of(rows, cols)
    z = world.base.height_at(x, y).astype(np.float32)
    weight = np.isfinite(z).astype(np.float32)
    a, b, _, _ = plane_fit(np.nan_to_num(z), weight, disk(keep_out_radius / lmap.resolution))
    slope = np.degrees(np.arctan(np.hypot(a, b) / np.float32(lmap.resolution)))
    return np.where(np.isfinite(z), slope, np.nan).astype(np.float32)


def truth_unsafe(world: World, lmap: LandingMap, detector_cfg: DetectorConfig) -> np.ndarray:
    """(n, n) bool ground truth on the landing map's grid: True where landing is unsafe.

    A cell is unsafe when the perimeter of a hazard rock (taller than `roughness_max`) lies
    within `keep_out_radius` of its centre (centre-to-rock-centre distance <= keep_out
    + rock radius), when the true slope (`true_slope_deg`) exceeds `slope_max_deg`, or
    when its centre is off the terrain (NaN slope).
    """
    slope = true_slope_deg(world, lmap, detector_cfg.keep_out_radius)
    unsafe = ~(slope <= detector_cfg.slope_max_deg)
    rocks = np.asarray(world.rocks_xyd, float).reshape(-1, 3)
    rocks = rocks[hazard_rocks(rocks, detector_cfg.roughness_max)]
    if len(rocks) == 0:
        return unsafe
    reach = detector_cfg.keep_out_radius + rocks[:, 2] / 2            # (N,)
    rows, cols, dx, dy, inside = _rock_windows(rocks, float(reach.max()), lmap)
    hit = inside & (dx * dx + dy * dy <= (reach * reach)[:, None, None] + 1e-12)
    unsafe[rows[hit], cols[hit]] = True
    return unsafe


def rock_outcomes(world: World, lmap: LandingMap,
                  detector_cfg: DetectorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per hazard rock: visible and detected, after the paper's definition.

    A rock's footprint is every map cell that contains part of the rock or of a margin of
    half the keep-out radius around its perimeter (cell squares that intersect the disk of
    radius rock radius + keep_out_radius / 2). The rock is visible when every footprint cell
    lies on the map and was evaluated (label safe or hazard), and detected when it is visible
    and every footprint cell is labelled hazard.

    Returns diameters, visible and detected, each (M,) for the M hazard rocks.
    """
    rocks = np.asarray(world.rocks_xyd, float).reshape(-1, 3)
    rocks = rocks[hazard_rocks(rocks, detector_cfg.roughness_max)]
    if len(rocks) == 0:
        return np.zeros(0), np.zeros(0, bool), np.zeros(0, bool)
    reach = rocks[:, 2] / 2 + detector_cfg.keep_out_radius / 2          # (M,)
    half_cell = lmap.resolution / 2
    rows, cols, dx, dy, inside = _rock_windows(rocks, float(reach.max()) + half_cell, lmap)
    gap_x = np.maximum(np.abs(dx) - half_cell, 0.0)
    gap_y = np.maximum(np.abs(dy) - half_cell, 0.0)
    foot = gap_x * gap_x + gap_y * gap_y < (reach * reach)[:, None, None]
    n_rows, n_cols = lmap.label.shape
    label = np.where(inside, lmap.label[np.clip(rows, 0, n_rows - 1), np.clip(cols, 0, n_cols - 1)],
                     0)
    evaluated = (label == SAFE) | (label == HAZARD)
    visible = np.all(~foot | evaluated, axis=(1, 2))
    detected = visible & np.all(~foot | (label == HAZARD), axis=(1, 2))
    return rocks[:, 2], visible, detected


def score_flight(world: World, lmap: LandingMap, detector_cfg: DetectorConfig) -> dict[str, int]:
    """The paper's metrics of one flight as counts (sum them to aggregate flights).

    rocks_visible, rocks_detected: hazard rocks (see `rock_outcomes`);
    hazard_cells: evaluated cells (label safe or hazard) that are truly unsafe;
    fp_cells: of those, the cells labelled safe (false positives);
    true_safe_cells: evaluated cells that are truly safe;
    safe_labelled_true_safe: of those, the cells labelled safe.
    Rates: detection = rocks_detected / rocks_visible, false positive rate = fp_cells /
    hazard_cells, recall = safe_labelled_true_safe / true_safe_cells.
    """
    unsafe = truth_unsafe(world, lmap, detector_cfg)
    _, visible, detected = rock_outcomes(world, lmap, detector_cfg)
    safe = lmap.label == SAFE
    evaluated = safe | (lmap.label == HAZARD)
    return {
        "rocks_visible": int(visible.sum()),
        "rocks_detected": int(detected.sum()),
        "fp_cells": int(np.count_nonzero(safe & unsafe)),
        "hazard_cells": int(np.count_nonzero(evaluated & unsafe)),
        "safe_labelled_true_safe": int(np.count_nonzero(safe & ~unsafe)),
        "true_safe_cells": int(np.count_nonzero(evaluated & ~unsafe)),
    }


def rates(counts: dict[str, int]) -> dict[str, float | None]:
    """Detection, false positive and recall rates of summed counts (None when undefined)."""
    def ratio(a: str, b: str) -> float | None:
        return counts[a] / counts[b] if counts[b] else None

    return {"detection": ratio("rocks_detected", "rocks_visible"),
            "false_positive": ratio("fp_cells", "hazard_cells"),
            "recall": ratio("safe_labelled_true_safe", "true_safe_cells")}


def group_by_height(diameters_m: np.ndarray, visible: np.ndarray, detected: np.ndarray,
                    edges_m: Iterable[float]) -> dict[str, list[int]]:
    """Visible and detected rock counts per rock-height bin (height = diameter / 2).

    edges_m : (B + 1,) bin edges [m]; a rock on the last edge falls in the last bin and rocks
    outside all bins are dropped. Returns {"visible": (B,), "detected": (B,)} as lists.
    """
    edges = np.asarray(list(edges_m), float)
    idx = np.searchsorted(edges, diameters_m / 2, side="right") - 1
    idx = np.where(np.isclose(diameters_m / 2, edges[-1]), len(edges) - 2, idx)
    ok = (idx >= 0) & (idx < len(edges) - 1)
    nb = len(edges) - 1
    return {"visible": np.bincount(idx[ok & visible], minlength=nb).tolist(),
            "detected": np.bincount(idx[ok & detected], minlength=nb).tolist()}


# =========================================================================== flights
@dataclass(frozen=True)
class FlightTask:
    """One simulated flight of a study: its mission and the tags it is aggregated by."""

    index: int
    mission: Mission
    tags: dict = field(default_factory=dict)
    height_edges_m: tuple[float, ...] | None = None


@dataclass(frozen=True)
class StudyParams:
    """Settings shared by all flights of a study (see `add_arguments`)."""

    seed: int = 0
    dem_resolution: float = 0.02
    terrain_size: float = TERRAIN_SIZE_M
    density: float = 0.1
    slope_deg: float = PLANE_SLOPE_DEG
    depth: str = "simulated"  # or "stereo": rendered images through the real chain


def flight_draws(seed: int, index: int) -> dict[str, float | int]:
    """The random choices of flight `index` of a study seeded `seed` (reproducible).

    Returns terrain_seed, flight_seed (heading), noise_seed (range noise), aspect_deg of the
    plane, length_m of the line in FLIGHT_LENGTH_M and u_height in [0, 1).
    """
    rng = np.random.default_rng([seed, index])
    terrain_seed, flight_seed, noise_seed = (int(s) for s in rng.integers(0, 2**31, 3))
    return {"terrain_seed": terrain_seed, "flight_seed": flight_seed, "noise_seed": noise_seed,
            "aspect_deg": float(rng.uniform(0, 360)),
            "length_m": float(rng.uniform(*FLIGHT_LENGTH_M)),
            "u_height": float(rng.uniform())}


def map_size_cells(length_m: float, height_m: float, resolution: float, layers: int) -> int:
    """Finest cells per side of a window that holds the whole flight wherever the vehicle is:
    half a side covers the line length plus the camera's ground reach (1.5 x height, the
    image corner of a 100° camera) plus 1 m; rounded up to a multiple of 2**(layers-1)."""
    step = 2 ** (layers - 1)
    side = 2 * (length_m + 1.5 * height_m + 1.0) / resolution
    return int(np.ceil(side / step) * step)


def study_mission(p: StudyParams, draws: dict, rocks: RockFieldConfig, height_m: float,
                  cell_m: float, detector: DetectorConfig, name: str) -> Mission:
    """A line flight through the centre of a square rock field on a tilted plane."""
    size = p.terrain_size
    plane = PlaneConfig(slope_deg=p.slope_deg, aspect_deg=draws["aspect_deg"])
    terrain = TerrainConfig(size=(size, size), resolution=p.dem_resolution, plane=plane,
                            rocks=rocks, seed=draws["terrain_seed"])
    line = LinePattern(kind="line", center=(size / 2, size / 2), length=draws["length_m"],
                       height=height_m)
    if p.depth == "stereo":  # the VIO tracks at 5 frames/s and levels itself in a 1 s hover
        flight = FlightConfig(pattern=line, speed=1.0, frame_rate=5.0, hover_s=1.0,
                              seed=draws["flight_seed"])
    else:
        flight = FlightConfig(pattern=line, speed=1.0, frame_rate=2.0, seed=draws["flight_seed"])
    layers = 3
    mmap = MapConfig(layers=layers, resolution=cell_m,
                     size=map_size_cells(draws["length_m"], height_m, cell_m, layers))
    return Mission(name=name, terrain=terrain, flight=flight, map=mmap, detector=detector,
                   pipeline=PipelineConfig(detect_period=1e6), seed=draws["noise_seed"],
                   depth=p.depth)


def rocks_tasks(n_flights: int, p: StudyParams, sizes_cells: Iterable[float],
                detector: DetectorConfig, cell_m: float = ROCKS_CELL_M) -> list[FlightTask]:
    """Figure 10: flight i has rocks of sizes_cells[i % len] finest cells, height U[5, 6] m."""
    sizes = list(sizes_cells)
    tasks = []
    for i in range(n_flights):
        d = flight_draws(p.seed, i)
        diameter = sizes[i % len(sizes)] * cell_m
        height = 5.0 + d["u_height"]
        m = study_mission(p, d, RockFieldConfig(density=p.density, diameter=diameter), height,
                          cell_m, detector, f"rocks-{i}")
        tasks.append(FlightTask(i, m, {"size_cells": sizes[i % len(sizes)],
                                       "diameter_m": round(diameter, 4),
                                       "height_m": round(height, 3)}))
    return tasks


def cellsize_tasks(n_flights: int, p: StudyParams, cells_m: Iterable[float],
                   detector: DetectorConfig,
                   height_edges_m: tuple[float, ...] = ROCK_HEIGHT_EDGES_M) -> list[FlightTask]:
    """Figure 11: `n_flights` terrains with rocks of heights height_edges_m[0]..[-1] at 5 m,
    each flown once per cell size (same terrain, trajectory and noise seed)."""
    cells = list(cells_m)
    lo, hi = 2 * height_edges_m[0], 2 * height_edges_m[-1]
    rocks = RockFieldConfig(density=p.density, sfd=SizeFrequencyConfig(d_min=lo, d_max=hi,
                                                                       exponent=0.5))
    tasks = []
    for j in range(n_flights):
        d = flight_draws(p.seed, j)
        for k, cell in enumerate(cells):
            m = study_mission(p, d, rocks, 5.0, cell, detector, f"cellsize-{j}-{cell}")
            tasks.append(FlightTask(j * len(cells) + k, m,
                                    {"flight": j, "cell_m": cell, "height_m": 5.0},
                                    tuple(height_edges_m)))
    return tasks


def run_flight(task: FlightTask) -> dict:
    """Fly one task through the pipeline and score its final landing map (one row)."""
    from navcore.pipeline import Pipeline
    from navcore.sim.source import SimulatedFlight
    from navcore.sim.terrain import generate_world

    t0 = time.perf_counter()
    mission = task.mission
    world = generate_world(mission.terrain)
    flight = SimulatedFlight(mission, world)
    pipe = Pipeline(mission)
    for image in flight.frames():
        pipe.feed(image)
    lmap = pipe.detect()
    counts = score_flight(world, lmap, mission.detector)
    row = {"index": task.index, **task.tags, "frames": len(flight.poses),
           "rocks": int(len(world.rocks_xyd)), "map_size": mission.map.size,
           "length_m": round(mission.flight.pattern.length, 3), **counts}
    if task.height_edges_m is not None:
        diam, vis, det = rock_outcomes(world, lmap, mission.detector)
        row["by_height"] = group_by_height(diam, vis, det, task.height_edges_m)
    if flight.chain is not None:
        perception = flight.chain.summary()
        row["drift_pct"] = perception["trajectory"].get("drift_pct_of_distance")
        row["depth_error_median"] = (perception["depth_error_rel"] or {}).get("median")
        row["health"] = perception["health"]
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def _init_worker() -> None:
    """One OpenCV thread per worker process: the parallelism is across flights."""
    import cv2

    cv2.setNumThreads(1)


def run_tasks(tasks: list[FlightTask], workers: int, progress: bool = True,
              runner: Callable[[FlightTask], dict] = run_flight) -> list[dict]:
    """Rows of all tasks, sorted by index; `workers` processes (1: in this process)."""
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), unit="flight", desc="eval", disable=not progress)
    rows = []
    try:
        if workers <= 1:
            for task in tasks:
                rows.append(runner(task))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker) as pool:
                futures = [pool.submit(runner, t) for t in tasks]
                for fut in as_completed(futures):
                    rows.append(fut.result())
                    bar.update()
    finally:
        bar.close()
    return sorted(rows, key=lambda r: r["index"])


# =========================================================================== aggregation
def aggregate(rows: list[dict], key: str) -> list[dict]:
    """One table row per distinct `key` value: flights, summed counts, rates, the number of
    flights with any false positive and, where rows carry `by_height`, summed height groups."""
    table = []
    for value in sorted({r[key] for r in rows}):
        group = [r for r in rows if r[key] == value]
        counts = {k: int(sum(r[k] for r in group)) for k in COUNT_KEYS}
        entry = {key: value, "flights": len(group), **counts, **rates(counts),
                 "flights_with_fp": sum(r["fp_cells"] > 0 for r in group)}
        if "by_height" in group[0]:
            vis = np.sum([r["by_height"]["visible"] for r in group], axis=0)
            det = np.sum([r["by_height"]["detected"] for r in group], axis=0)
            entry["by_height"] = {"visible": vis.tolist(), "detected": det.tolist(),
                                  "detection": [float(d / v) if v else None
                                                for d, v in zip(det, vis)]}
        table.append(entry)
    return table


def format_table(table: list[dict], key: str, header: str) -> str:
    """A fixed-width text table of an aggregated study."""
    def pct(v: float | None, digits: int = 1) -> str:
        return "   -  " if v is None else f"{100 * v:6.{digits}f}"

    lines = [f"{header:>9} {'flights':>7} {'rocks':>6} {'detect':>6} {'det%':>6} "
             f"{'fp cells':>8} {'hazard':>8} {'fp%':>7} {'fp flt':>6} {'recall%':>7}"]
    for e in table:
        lines.append(f"{e[key]:>9} {e['flights']:>7} {e['rocks_visible']:>6} "
                     f"{e['rocks_detected']:>6} {pct(e['detection'])} {e['fp_cells']:>8} "
                     f"{e['hazard_cells']:>8} {pct(e['false_positive'], 2):>7} "
                     f"{e['flights_with_fp']:>6} {pct(e['recall']):>7}")
    return "\n".join(lines)


def format_height_table(table: list[dict], edges_m: tuple[float, ...]) -> str:
    """Detection rate [%] per rock-height group (columns) and cell size (rows)."""
    names = [f"{100 * a:.0f}-{100 * b:.0f}cm" for a, b in zip(edges_m[:-1], edges_m[1:])]
    lines = [f"{'cell_m':>9} " + " ".join(f"{n:>12}" for n in names)]
    for e in table:
        h = e["by_height"]
        cells = [f"{'-' if r is None else f'{100 * r:.1f}'} ({d}/{v})".rjust(12)
                 for r, d, v in zip(h["detection"], h["detected"], h["visible"])]
        lines.append(f"{e['cell_m']:>9} " + " ".join(cells))
    return "\n".join(lines)


# =========================================================================== plots
def _axes(n: int, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4.2), squeeze=False)
    fig.suptitle(title)
    return plt, fig, axes[0]


def _pct(values: list[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else 100 * v for v in values])


def plot_rocks(table: list[dict], cell_m: float, path: Path) -> None:
    """Detection, false positive and recall rate [%] against rock diameter [finest cells]."""
    plt, fig, (ax_d, ax_f, ax_r) = _axes(3, f"Rock study (finest cell {100 * cell_m:.0f} cm)")
    x = np.array([e["size_cells"] for e in table], float)
    for ax, k, name in ((ax_d, "detection", "detection rate"),
                        (ax_f, "false_positive", "false positive rate"),
                        (ax_r, "recall", "recall rate")):
        ax.plot(x, _pct([e[k] for e in table]), "o-")
        ax.set_xlabel("rock diameter [finest cells]")
        ax.set_ylabel(f"{name} [%]")
        ax.set_xticks(x)
        ax.grid(True, alpha=0.3)
    ax_d.set_ylim(0, 102)
    ax_r.set_ylim(0, 102)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_cellsize(table: list[dict], edges_m: tuple[float, ...], path: Path) -> None:
    """Left: detection rate per rock-height group; right: accumulated rates; vs cell size."""
    plt, fig, (ax_g, ax_a) = _axes(2, "Cell-size study (5 m altitude)")
    x = np.array([100 * e["cell_m"] for e in table])
    for g, (a, b) in enumerate(zip(edges_m[:-1], edges_m[1:])):
        ax_g.plot(x, _pct([e["by_height"]["detection"][g] for e in table]), "o-",
                  label=f"{100 * a:.0f}-{100 * b:.0f} cm")
    ax_g.set_ylabel("detection rate [%]")
    ax_g.legend(title="rock height")
    for k, name in (("recall", "recall"), ("detection", "detection"),
                    ("false_positive", "false positive")):
        ax_a.plot(x, _pct([e[k] for e in table]), "o-", label=name)
    ax_a.set_ylabel("rate [%]")
    ax_a.legend()
    for ax in (ax_g, ax_a):
        ax.set_xlabel("finest cell size [cm]")
        ax.set_ylim(-2, 102)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# =========================================================================== command line
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", choices=["rocks", "cellsize", "behaviour"],
                   help="rocks: Figure 10 (rates per rock size); cellsize: Figure 11; "
                        "behaviour: closed-loop landings (navcore.eval_behaviour)")
    p.add_argument("--flights", type=int, default=None,
                   help="rocks: flights in all (default 140); cellsize: terrains, each flown "
                        "at every cell size (default 20)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="worker processes (default: CPU count; 1 runs in-process)")
    p.add_argument("--out", required=True, help="output directory (results.json, PNG plots)")
    p.add_argument("--seed", type=int, default=0, help="study seed")
    p.add_argument("--dem-resolution", type=float, default=0.02,
                   help="terrain DEM cell size [m] (default 0.02)")
    p.add_argument("--density", type=float, default=None,
                   help="rocks per m² (default: rocks 0.1, cellsize 0.08)")
    p.add_argument("--sizes", type=float, nargs="+", default=list(ROCK_SIZES_CELLS),
                   help="rocks: rock diameters in finest cells")
    p.add_argument("--cell-sizes", type=float, nargs="+", default=list(CELL_SIZES_M),
                   help="cellsize: finest cell sizes [m]")
    p.add_argument("--roughness-max", type=float, default=None,
                   help="detector roughness_max [m] (default: rocks 0.02, cellsize 0.1)")
    p.add_argument("--min-confidence", type=float, default=None,
                   help="detector min_confidence (default 1.0: every cell of the safe landing "
                        "area confidently observed)")
    p.add_argument("--runs", type=int, default=None,
                   help="behaviour: closed-loop runs (default 60)")
    p.add_argument("--emergency-fraction", type=float, default=None,
                   help="behaviour: fraction of runs with an emergency fault (default 0.25)")
    p.add_argument("--depth", choices=["simulated", "stereo"], default="simulated",
                   help="rocks / cellsize: simulated depth (the paper's Monte-Carlo mode) or the "
                        "real stereo chain on rendered images")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _check_args(args: argparse.Namespace) -> None:
    for name in ("flights", "workers"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise InvalidInput(f"--{name}", v, "must be at least 1")
    for name, values in (("sizes", args.sizes), ("cell-sizes", args.cell_sizes)):
        if min(values) <= 0:
            raise InvalidInput(f"--{name}", values, "must all be positive")
    if args.dem_resolution <= 0:
        raise InvalidInput("--dem-resolution", args.dem_resolution, "must be positive")


def _detector(args: argparse.Namespace, default: DetectorConfig) -> DetectorConfig:
    """The study's detector with the command line's overrides (validated)."""
    update = {k: v for k, v in (("roughness_max", args.roughness_max),
                                 ("min_confidence", args.min_confidence)) if v is not None}
    try:
        return DetectorConfig.model_validate({**default.model_dump(), **update})
    except ValidationError as err:
        raise InvalidInput("detector", update, "; ".join(format_validation_error(err))) from None


def main(args: argparse.Namespace) -> int:
    """Run a study, write DIR/results.json and plots, print the aggregated table."""
    if args.study == "behaviour":
        from navcore import eval_behaviour

        return eval_behaviour.main(args)
    _check_args(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rocks = args.study == "rocks"
    params = StudyParams(seed=args.seed, dem_resolution=args.dem_resolution, depth=args.depth,
                         density=args.density if args.density is not None
                         else (0.1 if rocks else 0.08))
    if rocks:
        detector = _detector(args, ROCKS_DETECTOR)
        tasks = rocks_tasks(args.flights or 140, params, args.sizes, detector)
        key, header = "size_cells", "size_cel"
    else:
        detector = _detector(args, CELLSIZE_DETECTOR)
        tasks = cellsize_tasks(args.flights or 20, params, sorted(args.cell_sizes), detector)
        key, header = "cell_m", "cell_m"
    log.info("%s study: %d flights on %d workers, detector %s", args.study, len(tasks),
             args.workers, detector.model_dump())
    t0 = time.perf_counter()
    rows = run_tasks(tasks, args.workers, progress=not args.quiet)
    wall = time.perf_counter() - t0
    table = aggregate(rows, key)
    results = {"study": args.study, "command": " ".join(["python -m navcore", *sys.argv[1:]]),
               "wall_s": round(wall, 1), "workers": args.workers,
               "params": params.__dict__, "detector": detector.model_dump(),
               "map": {"layers": tasks[0].mission.map.layers,
                       "resolution": sorted({t.mission.map.resolution for t in tasks})},
               "table": table, "rows": rows}
    if not rocks:
        results["height_edges_m"] = list(ROCK_HEIGHT_EDGES_M)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    if rocks:
        plot_rocks(table, ROCKS_CELL_M, out / "rates_vs_rock_size.png")
    else:
        plot_cellsize(table, ROCK_HEIGHT_EDGES_M, out / "rates_vs_cell_size.png")
    print(format_table(table, key, header))
    if not rocks:
        print(format_height_table(table, ROCK_HEIGHT_EDGES_M))
    print(f"{len(rows)} flights in {wall:.1f} s; results in {out}")
    return 0
