"""Evaluation metrics on hand-made maps with known answers, plus one short seeded flight."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from navcore import eval as ev
from navcore.config import DetectorConfig, RockFieldConfig
from navcore.detect import HAZARD, NOT_EVALUATED, SAFE, UNOBSERVED, LandingMap
from navcore.errors import InvalidInput
from navcore.sim.terrain import Dem, World, plane_height

RES = 0.1          # map cell [m]
N = 21             # map cells per side; cell centres at 0.0, 0.1, ..., 2.0 m
ROCK = (1.0, 1.0, 0.22)   # centre of cell (10, 10); radius 0.11 m, height 0.11 m
CFG = DetectorConfig(safety_radius=0.5, keep_out_radius=0.3, roughness_max=0.05)


def make_world(rocks=(ROCK,), slope_deg: float = 0.0) -> World:
    """A 4 m x 4 m terrain around the map (DEM 0.05 m), on a plane of `slope_deg`."""
    x = -1.0 + np.arange(81) * 0.05
    h = plane_height(x[None, :], x[:, None], slope_deg, 0.0, (1.0, 1.0)).astype(np.float32)
    base = Dem(h, 0.05, (-1.0, -1.0))
    return World(dem=base, base=base, rocks_xyd=np.array(rocks, float).reshape(-1, 3))


def make_map(label: np.ndarray) -> LandingMap:
    nan = np.full(label.shape, np.nan, np.float32)
    return LandingMap(label=label.astype(np.uint8), fail=np.zeros(label.shape, np.uint8),
                      slope_deg=nan, roughness_m=nan, confidence=nan,
                      clearance_m=np.zeros(label.shape, np.float32), elevation=nan,
                      origin=(0.0, 0.0), resolution=RES)


def offsets() -> tuple[np.ndarray, np.ndarray]:
    """Row and column offsets (N, N) of every cell from the rock's cell (10, 10)."""
    r, c = np.indices((N, N))
    return r - 10, c - 10


def footprint_by_hand() -> np.ndarray:
    """The 37 cells that contain part of the rock or of its 0.15 m margin (radius 0.26 m):
    7 cells in rows 0 and ±1, 5 in rows ±2, 3 in rows ±3 (offsets from the rock's cell)."""
    dr, dc = offsets()
    half_width = {0: 3, 1: 3, 2: 2, 3: 1}
    foot = np.zeros((N, N), bool)
    for row_off, w in half_width.items():
        for sign in (1, -1):
            foot |= (dr == sign * row_off) & (np.abs(dc) <= w)
    assert foot.sum() == 37
    return foot


# --------------------------------------------------------------------------- ground truth
def test_truth_unsafe_flags_keep_out_disk_around_one_rock():
    unsafe = ev.truth_unsafe(make_world(), make_map(np.full((N, N), SAFE)), CFG)
    dr, dc = offsets()
    # unsafe within keep_out + radius = 0.41 m of the rock centre: offsets with di²+dj² <= 16
    assert np.array_equal(unsafe, dr**2 + dc**2 <= 16)
    assert unsafe.sum() == 49
    assert unsafe[10, 14] and unsafe[12, 13] and not unsafe[10, 15] and not unsafe[13, 13]


def test_truth_unsafe_ignores_rocks_below_roughness_max():
    small = (1.0, 1.0, 0.08)  # 4 cm tall < 5 cm
    unsafe = ev.truth_unsafe(make_world([small]), make_map(np.full((N, N), SAFE)), CFG)
    assert not unsafe.any()


def test_truth_unsafe_by_slope():
    lmap = make_map(np.full((N, N), SAFE))
    assert not ev.truth_unsafe(make_world([], slope_deg=5.0), lmap, CFG).any()
    assert ev.truth_unsafe(make_world([], slope_deg=12.0), lmap, CFG).all()
    slope = ev.true_slope_deg(make_world([], slope_deg=5.0), lmap, CFG.keep_out_radius)
    np.testing.assert_allclose(slope, 5.0, atol=0.01)


def test_truth_unsafe_off_terrain():
    world = make_world([])
    lmap = make_map(np.full((N, N), SAFE))
    lmap.origin = (2.45, 0.0)  # columns 0-5 at x = 2.45-2.95 m; the terrain ends at 3.0 m
    unsafe = ev.truth_unsafe(world, lmap, CFG)
    assert not unsafe[:, :6].any() and unsafe[:, 6:].all()


# --------------------------------------------------------------------------- rock outcomes
def test_rock_labelled_all_hazard_counts_as_detected():
    label = np.where(footprint_by_hand(), HAZARD, SAFE)
    _, visible, detected = ev.rock_outcomes(make_world(), make_map(label), CFG)
    assert visible.tolist() == [True] and detected.tolist() == [True]


def test_rock_with_one_safe_cell_is_missed_and_a_false_positive():
    label = np.where(footprint_by_hand(), HAZARD, SAFE)
    label[10, 13] = SAFE                      # edge of the footprint, inside the keep-out
    world, lmap = make_world(), make_map(label)
    _, visible, detected = ev.rock_outcomes(world, lmap, CFG)
    assert visible.tolist() == [True] and detected.tolist() == [False]
    counts = ev.score_flight(world, lmap, CFG)
    assert counts["rocks_detected"] == 0 and counts["rocks_visible"] == 1
    # the other 49 - 37 truly unsafe cells are safe-labelled too: 13 false positives
    assert counts["fp_cells"] == 49 - 37 + 1 and counts["hazard_cells"] == 49


def test_cell_outside_footprint_does_not_matter_for_detection():
    label = np.where(footprint_by_hand(), HAZARD, SAFE)
    label[10, 14] = SAFE                      # outside the footprint (already safe) ...
    label[0, 0] = UNOBSERVED                  # ... and far away
    _, visible, detected = ev.rock_outcomes(make_world(), make_map(label), CFG)
    assert detected.tolist() == [True]


@pytest.mark.parametrize("code", [UNOBSERVED, NOT_EVALUATED])
def test_rock_with_unevaluated_cell_is_not_visible(code):
    label = np.where(footprint_by_hand(), HAZARD, SAFE)
    label[13, 10] = code
    _, visible, detected = ev.rock_outcomes(make_world(), make_map(label), CFG)
    assert visible.tolist() == [False] and detected.tolist() == [False]


def test_rock_partly_off_the_map_is_not_visible():
    world = make_world([(0.05, 1.0, 0.22)])   # footprint reaches x < -0.05
    label = np.full((N, N), HAZARD)
    _, visible, _ = ev.rock_outcomes(world, make_map(label), CFG)
    assert visible.tolist() == [False]


def test_score_flight_perfect_map():
    world = make_world()
    lmap = make_map(np.full((N, N), SAFE))
    unsafe = ev.truth_unsafe(world, lmap, CFG)
    lmap.label = np.where(unsafe, HAZARD, SAFE).astype(np.uint8)
    lmap.label[0, :] = NOT_EVALUATED          # 21 cells left out of every rate
    counts = ev.score_flight(world, lmap, CFG)
    assert counts == {"rocks_visible": 1, "rocks_detected": 1, "fp_cells": 0,
                      "hazard_cells": 49, "safe_labelled_true_safe": N * N - 49 - N,
                      "true_safe_cells": N * N - 49 - N}
    assert ev.rates(counts) == {"detection": 1.0, "false_positive": 0.0, "recall": 1.0}


def test_score_flight_counts_hazard_labelled_safe_ground_against_recall():
    world = make_world()
    lmap = make_map(np.full((N, N), HAZARD))
    counts = ev.score_flight(world, lmap, CFG)
    assert counts["safe_labelled_true_safe"] == 0 and counts["true_safe_cells"] == N * N - 49
    assert ev.rates(counts)["recall"] == 0.0


def test_no_rocks_gives_undefined_detection():
    counts = ev.score_flight(make_world([]), make_map(np.full((N, N), SAFE)), CFG)
    assert counts["rocks_visible"] == 0 and ev.rates(counts)["detection"] is None


# --------------------------------------------------------------------------- aggregation
def test_group_by_height():
    diam = np.array([0.28, 0.44, 0.60, 0.92, 0.20, 1.0])
    vis = np.array([True, True, True, True, True, True])
    det = np.array([True, False, True, True, True, True])
    g = ev.group_by_height(diam, vis, det, (0.14, 0.22, 0.30, 0.38, 0.46))
    # heights 0.14, 0.22, 0.30, 0.46 (last edge, last bin); 0.10 and 0.50 outside
    assert g == {"visible": [1, 1, 1, 1], "detected": [1, 0, 1, 1]}


def test_aggregate_sums_counts_before_rates():
    rows = [{"size_cells": 2.0, "rocks_visible": 10, "rocks_detected": 9, "fp_cells": 0,
             "hazard_cells": 100, "safe_labelled_true_safe": 80, "true_safe_cells": 100},
            {"size_cells": 2.0, "rocks_visible": 30, "rocks_detected": 30, "fp_cells": 2,
             "hazard_cells": 300, "safe_labelled_true_safe": 10, "true_safe_cells": 100},
            {"size_cells": 3.0, "rocks_visible": 0, "rocks_detected": 0, "fp_cells": 0,
             "hazard_cells": 0, "safe_labelled_true_safe": 0, "true_safe_cells": 0}]
    two, three = ev.aggregate(rows, "size_cells")
    assert two["flights"] == 2 and two["flights_with_fp"] == 1
    assert two["detection"] == pytest.approx(39 / 40)
    assert two["false_positive"] == pytest.approx(2 / 400)
    assert two["recall"] == pytest.approx(90 / 200)
    assert three["detection"] is None and three["recall"] is None


def test_flight_draws_reproducible_and_distinct():
    assert ev.flight_draws(3, 7) == ev.flight_draws(3, 7)
    assert ev.flight_draws(3, 7) != ev.flight_draws(3, 8)
    assert ev.flight_draws(3, 7) != ev.flight_draws(4, 7)


def test_rocks_tasks_distribute_sizes_and_heights():
    tasks = ev.rocks_tasks(14, ev.StudyParams(), ev.ROCK_SIZES_CELLS, ev.ROCKS_DETECTOR)
    sizes = [t.tags["size_cells"] for t in tasks]
    assert sorted(set(sizes)) == list(ev.ROCK_SIZES_CELLS) and sizes.count(2.0) == 2
    for t in tasks:
        assert 5.0 <= t.mission.flight.pattern.height <= 6.0
        assert t.mission.terrain.rocks.diameter == pytest.approx(0.06 * t.tags["size_cells"])
        assert t.mission.map.size * t.mission.map.resolution >= 2 * 20.0


def test_cellsize_tasks_share_terrain_across_cell_sizes():
    tasks = ev.cellsize_tasks(2, ev.StudyParams(), (0.05, 0.1), ev.CELLSIZE_DETECTOR)
    assert [t.tags["cell_m"] for t in tasks] == [0.05, 0.1, 0.05, 0.1]
    assert tasks[0].mission.terrain == tasks[1].mission.terrain
    assert tasks[0].mission.terrain != tasks[2].mission.terrain
    assert tasks[1].mission.map.resolution == 0.1 and tasks[1].mission.map.size % 4 == 0


# --------------------------------------------------------------------------- scenario
def short_task(seed: int, diameter: float) -> ev.FlightTask:
    """A 6 m flight at 5.5 m over a 12 m rock field on a 5° plane."""
    params = ev.StudyParams(seed=seed, terrain_size=12.0, density=0.12)
    draws = {**ev.flight_draws(seed, 0), "length_m": 6.0}
    m = ev.study_mission(params, draws, RockFieldConfig(density=0.12, diameter=diameter), 5.5,
                         0.06, ev.ROCKS_DETECTOR, "short")
    return ev.FlightTask(0, m, {"size_cells": diameter / 0.06})


def test_scenario_short_flights_detect_every_rock_without_false_positives():
    rows = [ev.run_flight(short_task(seed, d)) for seed, d in ((1, 0.18), (2, 0.24))]
    counts = {k: sum(r[k] for r in rows) for k in ev.COUNT_KEYS}
    rates = ev.rates(counts)
    assert counts["rocks_visible"] >= 5
    assert rates["detection"] == 1.0
    assert counts["fp_cells"] == 0 and counts["hazard_cells"] > 0
    assert rates["recall"] > 0.5


def test_cli_writes_results_and_plot(tmp_path, monkeypatch):
    calls = []

    def fake(task):
        calls.append(task.index)
        return {"index": task.index, **task.tags, "rocks_visible": 4, "rocks_detected": 4,
                "fp_cells": 0, "hazard_cells": 10, "safe_labelled_true_safe": 9,
                "true_safe_cells": 10}

    monkeypatch.setattr(ev, "run_tasks",
                        lambda tasks, workers, progress=True: [fake(t) for t in tasks])
    p = argparse.ArgumentParser()
    ev.add_arguments(p)
    args = p.parse_args(["rocks", "--flights", "4", "--sizes", "2", "4", "--workers", "1",
                         "--out", str(tmp_path), "--quiet"])
    assert ev.main(args) == 0
    assert calls == [0, 1, 2, 3]
    res = json.loads((tmp_path / "results.json").read_text())
    assert [e["size_cells"] for e in res["table"]] == [2.0, 4.0]
    assert res["table"][0]["recall"] == pytest.approx(0.9)
    assert (tmp_path / "rates_vs_rock_size.png").stat().st_size > 1000


def test_cli_rejects_bad_arguments(tmp_path):
    p = argparse.ArgumentParser()
    ev.add_arguments(p)
    with pytest.raises(InvalidInput, match="--flights"):
        ev.main(p.parse_args(["rocks", "--flights", "0", "--out", str(tmp_path)]))
    with pytest.raises(InvalidInput, match="roughness_max"):
        ev.main(p.parse_args(["rocks", "--roughness-max", "-1", "--out", str(tmp_path)]))
