"""Behaviour study (navcore.eval_behaviour): draws, aggregation math, short seeded runs."""

from __future__ import annotations

import argparse
import json

import pytest

from navcore import eval as evaluation
from navcore.errors import InvalidInput
from navcore.eval_behaviour import (
    aggregate_behaviour,
    behaviour_draws,
    behaviour_tasks,
    format_behaviour,
    mean_p95,
    run_behaviour,
)


def _row(index, nominal=True, end="touchdown", case="target", safe=True, time_s=20.0,
         energy=2.0, failed=None, reported=False):
    return {"index": index, "nominal": nominal, "end": end, "case": case,
            "touchdown_safe": safe if end == "touchdown" else None, "time_s": time_s,
            "energy_used_wh": energy, "emergency_failed": failed,
            "emergency_reason": None if failed is None else "operator emergency command",
            "emergency_reported": reported}


def test_draws_are_reproducible_and_independent_per_index():
    assert behaviour_draws(3, 5) == behaviour_draws(3, 5)
    assert behaviour_draws(3, 5) != behaviour_draws(3, 6)
    assert behaviour_draws(3, 5) != behaviour_draws(4, 5)
    assert [t.mission for t in behaviour_tasks(4, seed=2)] == \
        [t.mission for t in behaviour_tasks(4, seed=2)]


def test_draws_stay_in_their_ranges():
    for i in range(50):
        d = behaviour_draws(0, i, emergency_fraction=0.5, boulder_fraction=0.5)
        x, y, r = d["target"]
        assert 1.5 <= r <= 3.0 and 0 < x - r and x + r < 30 and 0 < y - r and y + r < 20
        assert 0 <= d["slope_deg"] <= 8
        assert 2 <= len(d["waypoints"]) <= 3
        assert all(5.0 <= w[2] <= 6.0 for w in d["waypoints"])
        if d["fault"] is not None:
            assert d["fault"]["kind"] in ("battery_drop", "emergency")
    assert all(behaviour_draws(0, i, emergency_fraction=0.0)["fault"] is None for i in range(20))
    assert all(behaviour_draws(0, i, emergency_fraction=1.0)["fault"] for i in range(20))


def test_boulder_patch_covers_the_target():
    d = behaviour_draws(1, 0, boulder_fraction=1.0)
    m = behaviour_tasks(1, seed=1, boulder_fraction=1.0)[0].mission
    assert d["boulders"] and len(m.terrain.rocks) == 2
    x0, y0, x1, y1 = m.terrain.rocks[1].region
    assert x0 < m.landing.x < x1 and y0 < m.landing.y < y1


def test_mean_p95():
    assert mean_p95([]) == {"mean": None, "p95": None}
    assert mean_p95(list(range(1, 21))) == {"mean": 10.5, "p95": 19.05}


def test_aggregation_on_hand_made_rows():
    rows = [_row(0), _row(1, case="fallback", time_s=30.0, energy=3.0),
            _row(2, safe=False), _row(3, end="timeout", case="target"),
            _row(4, nominal=False, case="emergency", failed=["slope", "roughness"],
                 reported=True, safe=False),
            _row(5, nominal=False, case="emergency", failed=[], reported=True),
            _row(6, nominal=False, end="battery_empty", case="emergency", failed=["slope"],
                 reported=True)]
    agg = aggregate_behaviour(rows)
    assert agg["runs"] == 7
    assert agg["ends"] == {"touchdown": 5, "timeout": 1, "battery_empty": 1}
    assert agg["cases"] == {"target": 3, "fallback": 1, "emergency": 3, "none": 0}
    nom = agg["nominal"]
    assert (nom["runs"], nom["touchdowns"], nom["safe"], nom["hazard"]) == (4, 3, 2, 1)
    assert nom["safe_rate"] == 0.5
    em = agg["emergency"]
    assert (em["landings"], em["safe"], em["hazard"], em["reported"]) == (2, 1, 1, 2)
    assert em["failed_criteria"] == {"roughness": 1, "slope": 1}
    assert em["site_failed_any"] == 1
    assert agg["hazard_runs"] == [2, 4] and agg["not_landed_runs"] == [3, 6]
    assert agg["targets"] == {"nominal_safe_ge_99pct": False, "nominal_no_hazard": False,
                              "emergency_all_reported": True}
    assert "FAIL" in format_behaviour(agg)


def test_aggregation_targets_pass():
    rows = [_row(i) for i in range(100)] + [
        _row(100, nominal=False, case="emergency", failed=[], reported=True)]
    agg = aggregate_behaviour(rows)
    assert agg["nominal"]["safe_rate"] == 1.0
    assert all(agg["targets"].values())
    assert agg["time_s"] == {"mean": 20.0, "p95": 20.0}


def test_short_runs_are_reproducible():
    tasks = behaviour_tasks(2, seed=0)
    rows = [run_behaviour(t) for t in tasks]
    again = run_behaviour(behaviour_tasks(1, seed=0)[0])
    for r in rows:
        assert r["end"] in ("touchdown", "timeout", "battery_empty")
        assert r["case"] in ("target", "fallback", "emergency")
    def strip(r):
        return {k: v for k, v in r.items() if k != "wall_s"}

    assert strip(again) == strip(rows[0])


def _args(tmp_path, **kw):
    p = argparse.ArgumentParser()
    evaluation.add_arguments(p)
    argv = ["behaviour", "--out", str(tmp_path), "--workers", "1", "--quiet"]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return p.parse_args(argv)


def test_cli_writes_behaviour_json(tmp_path, capsys):
    args = _args(tmp_path, runs=2, seed=1, emergency_fraction=1.0)
    assert evaluation.main(args) == 0
    data = json.loads((tmp_path / "behaviour.json").read_text())
    assert data["study"] == "behaviour" and len(data["rows"]) == 2
    assert all(r["fault"] is not None for r in data["rows"])
    em = data["aggregate"]["emergency"]
    assert em["reported"] == em["landings"]
    assert "emergency landings" in capsys.readouterr().out


def test_cli_rejects_bad_values(tmp_path):
    with pytest.raises(InvalidInput):
        evaluation.main(_args(tmp_path, runs=0))
    with pytest.raises(InvalidInput):
        evaluation.main(_args(tmp_path, runs=1, emergency_fraction=1.5))
