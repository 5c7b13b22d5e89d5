"""Command line: a tiny simulated run end to end, its products, query and detect; errors
exit 2 with a message naming the field, never a traceback."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from navcore.__main__ import main
from navcore.config import load_mission
from navcore.sim.terrain import generate_world

REPO = Path(__file__).resolve().parents[2]

TINY = {
    "name": "tiny",
    "terrain": {"size": [20.0, 20.0], "resolution": 0.05, "seed": 3,
                "rocks": {"density": 0.05, "diameter": 0.4}},
    "flight": {"waypoints": [[6.0, 10.0, 5.0], [10.0, 10.0, 5.0], [14.0, 10.0, 5.0]],
               "speed": 1.0, "frame_rate": 1.0},
    "camera": {"width": 160, "height": 120, "hfov_deg": 100.0},
    "map": {"layers": 3, "resolution": 0.1, "size": 128},
    "seed": 1,
}


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "navcore", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    base = tmp_path_factory.mktemp("cli")
    mission = base / "tiny.yaml"
    mission.write_text(yaml.safe_dump(TINY))
    out = base / "out"
    assert main(["run", str(mission), "--out", str(out), "--quiet"]) == 0
    return mission, out


# --------------------------------------------------------------------------- errors
def test_run_with_a_bad_mission_exits_2_naming_the_field(tmp_path):
    bad = dict(TINY, detector={"safety_radius": -1.0})
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(bad))
    r = cli("run", path, "--out", tmp_path / "out")
    assert r.returncode == 2
    assert "detector.safety_radius" in r.stderr and "-1.0" in r.stderr
    assert "bad.yaml" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_run_with_a_missing_mission_file_exits_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "nope.yaml" in err and err.startswith("error:")


def test_run_with_unknown_key_and_wrong_type(tmp_path, capsys):
    bad = json.loads(json.dumps(TINY))
    bad["terrain"]["colour"] = "red"
    bad["flight"]["speed"] = "fast"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(bad))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "terrain.colour" in err and "flight.speed" in err and "'fast'" in err


def test_run_with_a_bad_dem_exits_2_naming_terrain_dem(tmp_path):
    np.save(tmp_path / "holes.npy", np.full((20, 20), np.nan, np.float32))
    mission = json.loads(json.dumps(TINY))
    mission["terrain"] = {"dem": "holes.npy", "resolution": 0.05}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(mission))
    r = cli("run", tmp_path / "m.yaml", "--out", tmp_path / "o")
    assert r.returncode == 2
    assert "terrain.dem" in r.stderr and "holes.npy" in r.stderr
    assert "Traceback" not in r.stderr


def test_query_on_a_directory_that_is_no_run_exits_2(tmp_path, capsys):
    assert main(["query", str(tmp_path), "--x", "0", "--y", "0", "--radius", "1"]) == 2
    assert "run_dir" in capsys.readouterr().err


# --------------------------------------------------------------------------- a tiny run
def test_run_writes_every_product(run_dir):
    _, out = run_dir
    for name in ("elevation.npy", "landing.npy", "map.json", "sites.json", "landing.png",
                 "summary.json", "state.npz", "mission.json"):
        assert (out / name).is_file(), name
    elev = np.load(out / "elevation.npy")
    label = np.load(out / "landing.npy")
    assert elev.dtype == np.float32 and elev.shape == (128, 128)
    assert label.dtype == np.uint8 and label.shape == (128, 128)
    assert set(np.unique(label)) <= {0, 1, 2, 3}
    assert {1, 2} <= set(np.unique(label))       # safe ground and the rocks' hazards
    np.testing.assert_array_equal(label == 0, np.isnan(elev))
    assert 0.3 < np.isfinite(elev).mean() < 1.0    # the swath, not the whole window
    png = cv2.imread(str(out / "landing.png"))
    assert png is not None and png.shape == (256, 256, 3)


def test_map_json_places_the_window_under_the_last_pose(run_dir):
    _, out = run_dir
    meta = json.loads((out / "map.json").read_text())
    assert meta["resolution"] == pytest.approx(0.1)
    assert meta["shape"] == [128, 128]
    # last pose at (14, 10): window start = floor(140) - 64 = 76, floor(100) - 64 = 36 cells
    assert meta["origin"] == pytest.approx([7.65, 3.65])
    assert [layer["resolution"] for layer in meta["layers"]] == pytest.approx([0.4, 0.2, 0.1])


def test_elevation_matches_the_simulated_terrain(run_dir):
    mission, out = run_dir
    world = generate_world(load_mission(mission).terrain)
    elev = np.load(out / "elevation.npy")
    meta = json.loads((out / "map.json").read_text())
    rows, cols = np.indices(elev.shape)
    x = meta["origin"][0] + cols * meta["resolution"]
    y = meta["origin"][1] + rows * meta["resolution"]
    truth = world.dem.height_at(x, y)
    seen = np.isfinite(elev) & np.isfinite(truth)
    err = np.abs(elev[seen] - truth[seen])
    assert np.median(err) < 0.01
    assert np.percentile(err, 95) < 0.08
    # the rocks are in the map: the highest observed cells stand on rocks
    on_rock = np.zeros(elev.shape, bool)
    for rx, ry, d in world.rocks_xyd:
        on_rock |= np.hypot(x - rx, y - ry) < d / 2
    top = seen & (elev > 0.1)
    assert top.sum() > 0 and on_rock[top].mean() > 0.9


def test_summary_and_sites_are_consistent(run_dir):
    mission, out = run_dir
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 9                  # 8 m at 1 m/s, 1 frame/s, both ends
    world = generate_world(load_mission(mission).terrain)
    assert summary["rocks"] == len(world.rocks_xyd) == 20
    label = np.load(out / "landing.npy")
    counts = np.bincount(label.ravel(), minlength=4)
    assert summary["labels"] == dict(zip(("unobserved", "safe", "hazard", "not_evaluated"),
                                         counts.tolist()))
    sites = json.loads((out / "sites.json").read_text())
    assert summary["sites_current"] == len(sites["current"]) > 0
    meta = json.loads((out / "map.json").read_text())
    for s in sites["current"]:
        r = round((s["y"] - meta["origin"][1]) / 0.1)
        c = round((s["x"] - meta["origin"][0]) / 0.1)
        assert label[r, c] == 1, s
        assert s["failed"] == [] and 0 <= s["score"] <= 1
        # clear of every rock by more than the rock radius
        assert all(math.hypot(s["x"] - rx, s["y"] - ry) > d / 2 for rx, ry, d in world.rocks_xyd)


def test_query_prints_sites_nearest_first(run_dir):
    _, out = run_dir
    r = cli("query", out, "--x", "10", "--y", "10", "--radius", "4")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["status"] == "ok"
    assert (res["x"], res["y"], res["radius"]) == (10.0, 10.0, 4.0)
    d = [math.hypot(s["x"] - 10, s["y"] - 10) for s in res["sites"]]
    assert d == sorted(d) and max(d) <= 4.0


def test_query_outside_the_flown_area(run_dir, capsys):
    _, out = run_dir
    assert main(["query", str(out), "--x", "100", "--y", "100", "--radius", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["status"] == "insufficient_data" and res["sites"] == []
    assert main(["query", str(out), "--x", "100", "--y", "100", "--radius", "2",
                 "--emergency"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["emergency"] and res["sites"][0]["failed"] == ["unobserved"]


def test_query_with_a_negative_radius_exits_2(run_dir, capsys):
    _, out = run_dir
    assert main(["query", str(out), "--x", "10", "--y", "10", "--radius", "-1"]) == 2
    err = capsys.readouterr().err
    assert "radius" in err and "-1.0" in err


def test_detect_with_a_stricter_roughness_adds_hazards(run_dir, tmp_path, capsys):
    _, out = run_dir
    before = json.loads((out / "summary.json").read_text())["labels"]
    strict = tmp_path / "strict.yaml"
    strict.write_text("detector:\n  roughness_max: 0.01\n")
    dest = tmp_path / "strict_out"
    assert main(["detect", str(out), "--config", str(strict), "--out", str(dest)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["detector"]["roughness_max"] == 0.01
    assert res["labels"]["hazard"] > before["hazard"]
    assert res["labels"]["unobserved"] == before["unobserved"]   # same map
    label = np.load(dest / "landing.npy")
    assert int((label == 2).sum()) == res["labels"]["hazard"]
    # the run directory itself is untouched
    assert int((np.load(out / "landing.npy") == 2).sum()) == before["hazard"]
    # the same thresholds as the run reproduce its labels
    same = tmp_path / "same.yaml"
    same.write_text("detector: {}\n")
    assert main(["detect", str(out), "--config", str(same), "--out", str(tmp_path / "s")]) == 0
    capsys.readouterr()
    np.testing.assert_array_equal(np.load(tmp_path / "s" / "landing.npy"),
                                  np.load(out / "landing.npy"))


def test_detect_with_a_bad_config_exits_2(run_dir, tmp_path):
    _, out = run_dir
    bad = tmp_path / "bad.yaml"
    bad.write_text("roughness_max: -0.1\n")
    r = cli("detect", out, "--config", bad)
    assert r.returncode == 2
    assert "detector.roughness_max" in r.stderr and "Traceback" not in r.stderr
