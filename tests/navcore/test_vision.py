"""The whole stereo chain on rendered flights (navcore.vision): hover, a constant-velocity
line and a lawnmower hold metric scale and drift little; sensor faults degrade the health
where they happen and never put NaN into the map; `depth: stereo` runs from the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from navcore.config import Mission, mission_from_dict
from navcore.depth import range_image
from navcore.perception import read_tum
from navcore.pipeline import Pipeline
from navcore.sim.source import SimulatedFlight

REPO = Path(__file__).resolve().parents[2]


def stereo_mission(flight: dict, faults: list | None = None, render: dict | None = None,
                   **extra) -> Mission:
    """A QVGA stereo-mode mission over a 60 m x 30 m undulating rock field (5 cm cells)."""
    data = {
        "name": "vision-test",
        "terrain": {"size": [60.0, 30.0], "resolution": 0.05,
                    "undulation": {"amplitude": 0.3, "wavelength": 10.0, "octaves": 3},
                    "rocks": {"density": 0.05, "sfd": {"d_min": 0.2, "d_max": 0.8}}, "seed": 3},
        "flight": {"speed": 2.0, "frame_rate": 8.0, "hover_s": 1.5, **flight},
        "depth": "stereo",
        "camera": {"width": 320, "height": 240, "hfov_deg": 100},
        "map": {"layers": 3, "resolution": 0.1, "size": 256},
        "detector": {"safety_radius": 1.0, "keep_out_radius": 0.7, "slope_max_deg": 15,
                     "rock_radius": 0.35, "roughness_max": 0.15},
        "faults": faults or [],
        "render": render or {},
        "seed": 2, **extra,
    }
    return mission_from_dict(data)


def fly(mission: Mission) -> tuple[SimulatedFlight, Pipeline]:
    flight = SimulatedFlight(mission)
    pipe = Pipeline(mission)
    for frame in flight.depth_frames():
        pipe.feed(range_image(frame, mission.stereo_noise))
    return flight, pipe


def errors_m(chain) -> np.ndarray:
    est = np.array([p.position for p in chain.estimates])
    true = np.array([p.position for p in chain.truths])
    return np.linalg.norm(est - true, axis=1)


@pytest.fixture(scope="module")
def line_flight():
    """30 m straight line at 8 m above ground, 2 m/s: constant velocity between the ramps."""
    return fly(stereo_mission({"waypoints": [[10.0, 15.0, 8.0], [40.0, 15.0, 8.0]]}))


def test_line_holds_scale_and_drifts_under_half_a_percent(line_flight):
    flight, pipe = line_flight
    chain = flight.chain
    summary = chain.summary()
    traj = summary["trajectory"]
    assert traj["distance_m"] == pytest.approx(30.0, abs=0.5)
    assert traj["drift_pct_of_distance"] < 0.5, traj
    assert traj["roll_pitch_error_deg"]["max"] < 2.0, traj
    # scale: the distance the estimate travelled matches the true distance within 0.5 %
    est = np.array([p.position for p in chain.estimates])
    true = np.array([p.position for p in chain.truths])
    ratio = np.linalg.norm(est[-1] - est[0]) / np.linalg.norm(true[-1] - true[0])
    assert ratio == pytest.approx(1.0, abs=0.005)
    assert summary["health"].get("nominal", 0) > 0.8 * summary["frames"]


def test_line_stereo_depth_is_dense_and_within_one_percent(line_flight):
    flight, pipe = line_flight
    s = flight.chain.summary()
    assert s["stereo_frames"] > 0.5 * s["frames"]
    assert s["valid_fraction_of_overlap"]["median"] >= 0.8, s["valid_fraction_of_overlap"]
    assert s["depth_error_rel"]["median"] <= 0.01, s["depth_error_rel"]
    # the map built from stereo depth holds no NaN height where it says observed
    lmap = pipe.detect()
    assert np.isfinite(lmap.elevation[lmap.label > 0]).all()
    assert (lmap.label == 1).any(), "no safe cell found over a mostly flat field"


def test_hover_holds_position_and_scale():
    flight, _ = fly(stereo_mission({"waypoints": [[30.0, 15.0, 8.0]], "hover_s": 20.0}))
    chain = flight.chain
    err = errors_m(chain)
    nominal = np.array([h == "nominal" for h in chain.health])
    assert nominal[len(nominal) // 2:].all()
    assert err.max() < 0.10, err.max()
    # height above ground (the metric scale in hover) held within 1 %
    z_est = np.array([p.position[2] for p in chain.estimates])
    z_true = np.array([p.position[2] for p in chain.truths])
    assert np.abs(z_est - z_true).max() < 0.01 * 8.0
    assert chain.summary()["stereo_frames"] == 0  # no baseline, no stereo pair


def test_lawnmower_drift_and_attitude():
    """Two 20 m lines 6 m apart with their turns (yaw and cross-track motion)."""
    flight, _ = fly(stereo_mission({"pattern": {"kind": "lawnmower", "rect": [20, 9, 40, 21],
                                                "spacing": 6.0, "height": 8.0},
                                    "hover_s": 1.0, "speed": 2.5}))
    traj = flight.chain.summary()["trajectory"]
    assert traj["distance_m"] > 40
    assert traj["drift_pct_of_distance"] < 0.5, traj
    assert traj["roll_pitch_error_deg"]["max"] < 2.0, traj


def test_faults_degrade_health_where_they_happen_and_keep_nan_out():
    faults = [{"t_s": 4.0, "duration_s": 3.0, "kind": "image_drop", "fraction": 0.1},
              {"t_s": 8.0, "kind": "imu_gap", "duration_s": 0.5},
              {"t_s": 10.0, "duration_s": 2.0, "kind": "lrf_dropout", "fraction": 0.7}]
    m = stereo_mission({"waypoints": [[10.0, 15.0, 8.0], [40.0, 15.0, 8.0]]}, faults,
                       render={"poor_texture": [[24.0, 0.0, 28.0, 30.0]]})
    flight, pipe = fly(m)
    chain = flight.chain
    t_s = np.array([r.t_ns for r in chain.reports]) / 1e9
    health = np.array(chain.health)
    gap = (t_s >= 8.0) & (t_s < 8.6)
    assert (health[gap] == "degraded").any(), "the IMU gap did not show in the health"
    assert (health[t_s > t_s[-1] - 2.0] == "nominal").all(), "did not recover"
    assert len(chain.reports) == len(flight.poses)
    # nothing entered the map while degraded, and the map holds no NaN where observed
    for rep in chain.reports:
        if rep.health != "nominal":
            assert not math.isfinite(rep.baseline_m)
    lmap = pipe.detect()
    assert np.isfinite(lmap.elevation[lmap.label > 0]).all()
    assert chain.summary()["trajectory"]["drift_pct_of_distance"] < 1.0


def test_cli_run_writes_trajectories_and_perception(tmp_path):
    m = stereo_mission({"waypoints": [[20.0, 15.0, 8.0], [30.0, 15.0, 8.0]]})
    path = tmp_path / "m.yaml"
    import yaml

    path.write_text(yaml.safe_dump(json.loads(m.model_dump_json())))
    from navcore.__main__ import main

    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    out = tmp_path / "out"
    t_est, T_est = read_tum(out / "trajectory_estimate.tum")
    t_true, T_true = read_tum(out / "trajectory_truth.tum")
    assert len(t_est) == len(t_true) > 10
    np.testing.assert_allclose(t_est, t_true)
    assert np.allclose(np.linalg.det(T_est[:, :3, :3]), 1.0, atol=1e-6)
    perception = json.loads((out / "perception.json").read_text())
    for key in ("trajectory", "depth_error_rel", "valid_fraction_of_overlap", "ba_rms_px",
                "timings", "health"):
        assert key in perception
    for stage in ("track", "vio"):
        assert stage in perception["timings"]


def test_bundle_adjustment_runs_on_keyframes_and_every_few_frames(line_flight):
    """`keyframes.refine_every` (5): the window is adjusted when a keyframe joins it and at
    least every 5th frame; frames between take the last correction, so the stereo pairs keep
    the refined accuracy (pair disparity error not above the VIO's)."""
    flight, _ = line_flight
    chain = flight.chain
    s = chain.summary()
    refinements = len(chain.timer.samples["refine"])
    every = flight.mission.keyframes.refine_every
    assert 0 < refinements <= s["frames"] / every + s["keyframes"] + 1
    pair = s["pair_disparity_error_px"]
    assert pair["refined"]["median"] <= pair["vio"]["median"]
