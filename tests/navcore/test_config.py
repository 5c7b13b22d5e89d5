"""Mission and stage configs: validation errors name the dotted field and the bad value."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from navcore.config import (CameraConfig, DetectorConfig, LawnmowerPattern, MapConfig, Mission,
                            RockFieldConfig, SizeFrequencyConfig, TerrainConfig,
                            load_detector_config, load_mission, mission_from_dict)
from navcore.errors import MissionError, NavcoreError

REPO = Path(__file__).resolve().parents[2]


def minimal(**over):
    m = {"terrain": {"size": [10.0, 10.0], "resolution": 0.05},
         "flight": {"waypoints": [[1.0, 1.0, 5.0], [9.0, 1.0, 5.0]]}}
    for dotted, value in over.items():
        node = m
        keys = dotted.split(".")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return m


def problems(data) -> list[str]:
    with pytest.raises(MissionError) as info:
        mission_from_dict(data, "m.yaml")
    err = info.value
    assert isinstance(err, NavcoreError)
    assert err.path == "m.yaml"
    for p in err.problems:                       # every problem is in the message
        assert p in str(err)
    return err.problems


def test_minimal_mission_gets_the_paper_defaults():
    m = mission_from_dict(minimal())
    assert m.depth == "simulated"
    assert m.camera == CameraConfig(width=640, height=480, hfov_deg=100.0)
    assert m.stereo_noise.disparity_sigma_px == 0.25 and m.stereo_noise.baseline == 4.8
    assert m.map.layers == 3
    assert m.detector.safety_radius == 0.7 and m.detector.slope_max_deg == 10.0
    assert m.flight.waypoints == [(1.0, 1.0, 5.0), (9.0, 1.0, 5.0)]


def test_missing_field_is_named():
    data = minimal()
    del data["terrain"]
    assert problems(data) == ["terrain: Field required"]
    data = minimal(**{"terrain.craters": [{"x": 1.0, "radius": 2.0}]})
    assert problems(data) == ["terrain.craters.0.y: Field required"]


def test_wrong_type_names_field_and_value():
    (p,) = problems(minimal(**{"flight.speed": "fast"}))
    assert p.startswith("flight.speed: ") and "(got 'fast')" in p
    (p,) = problems(minimal(**{"camera.width": 64.5}))
    assert p.startswith("camera.width: ") and "64.5" in p


def test_unknown_key_is_named():
    (p,) = problems(minimal(**{"terrain.colour": "red"}))
    assert p.startswith("terrain.colour: ") and "'red'" in p
    (p,) = problems(minimal(**{"detectr": {"safety_radius": 1.0}}))
    assert p.startswith("detectr: ")


@pytest.mark.parametrize("dotted, value, field", [
    ("detector.safety_radius", -1.0, "detector.safety_radius"),
    ("detector.rock_radius", -0.25, "detector.rock_radius"),
    ("terrain.craters", [{"x": 1.0, "y": 2.0, "radius": -2.0}], "terrain.craters.0.radius"),
    ("flight.pattern", {"kind": "lawnmower", "circle": [0.0, 0.0, -3.0]},
     "flight.pattern.lawnmower.circle.2"),
])
def test_negative_radius_names_field_and_value(dotted, value, field):
    data = minimal(**{dotted: value})
    if dotted == "flight.pattern":
        del data["flight"]["waypoints"]
    (p,) = problems(data)
    assert p.startswith(field + ": ")
    assert "greater than 0" in p
    bad = value if not isinstance(value, (list, dict)) else -2.0 if "craters" in dotted else -3.0
    assert f"(got {bad!r})" in p


def test_all_problems_are_listed_at_once():
    data = minimal(**{"flight.speed": 0, "map.layers": 9, "terrain.seed": "x"})
    got = problems(data)
    assert {p.split(":")[0] for p in got} == {"flight.speed", "map.layers", "terrain.seed"}


@pytest.mark.parametrize("data, field, words", [
    (minimal(**{"map.size": 100, "map.layers": 4}), "map", "multiple of 2**(layers-1) = 8"),
    (minimal(**{"detector.keep_out_radius": 0.9}), "detector", "keep_out_radius (0.9)"),
    (minimal(depth="stereo"), "<root>", "flight.hover_s (0 s) must be >= vio.init_frames"),
    (minimal(**{"faults": [{"t_s": 1.0, "kind": "imu_gap"}]}), "faults.0", "needs 'duration_s'"),
    (minimal(**{"faults": [{"t_s": 1.0, "kind": "image_drop"}]}), "faults.0", "needs 'fraction'"),
    (minimal(**{"lrf": {"axis_body": [0.0, 0.0, -2.0]}}), "lrf", "unit vector"),
    (minimal(**{"keyframes": {"min_overlap": 0.9, "max_overlap": 0.5}}), "keyframes",
     "min_overlap (0.9) must be < max_overlap"),
    (minimal(**{"terrain.dem": "x.npy"}), "terrain", "not both"),
    (minimal(**{"terrain.size": [0.0, 5.0]}), "terrain", "size must be positive"),
    (minimal(**{"flight.pattern": {"kind": "line", "center": [0, 0], "length": 3}}), "flight",
     "exactly one of 'waypoints' or 'pattern'"),
    (minimal(**{"terrain.rocks": {"diameter": 0.3, "sfd": {"d_min": 0.1}}}), "terrain.rocks",
     "either 'diameter' or 'sfd'"),
    (minimal(**{"terrain.rocks": {"sfd": {"d_min": 0.5, "d_max": 0.2}}}), "terrain.rocks",
     "d_max (0.2) must be >= d_min (0.5)"),
])
def test_cross_field_rules_name_their_block(data, field, words):
    got = problems(data)
    assert any(p.startswith(field) and words in p for p in got), got


def test_non_mapping_mission_is_an_error():
    assert problems([1, 2, 3]) == ["<root>: expected a mapping (got list)"]


def test_config_objects_are_frozen_and_strict():
    cfg = DetectorConfig()
    with pytest.raises(Exception):
        cfg.safety_radius = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        MapConfig(size=30, layers=3)
    with pytest.raises(ValueError):
        LawnmowerPattern(kind="lawnmower", rect=(0, 0, 1, 1), circle=(0, 0, 1))


def test_rock_field_size_defaults():
    assert RockFieldConfig().diameter == 0.3
    sfd = RockFieldConfig(sfd=SizeFrequencyConfig())
    assert sfd.diameter is None and sfd.sfd.d_min == 0.1
    t = TerrainConfig(size=(5, 5), rocks=[{"diameter": 0.2}, {"sfd": {"d_max": 0.4}}])
    assert isinstance(t.rocks, list) and t.rocks[0].diameter == 0.2


# --------------------------------------------------------------------------- files
def test_load_mission_resolves_paths_against_its_folder(tmp_path):
    sub = tmp_path / "m"
    sub.mkdir()
    (sub / "a.yaml").write_text(yaml.safe_dump(minimal(**{"name": "alpha"})))
    m = load_mission(sub / "a.yaml")
    assert m.name == "alpha"
    assert m.resolve("terrains/x.npy") == sub / "terrains" / "x.npy"
    assert m.resolve("/abs/x.npy") == Path("/abs/x.npy")
    assert "base_dir" not in m.model_dump()


def test_load_mission_reports_file_and_yaml_problems(tmp_path):
    with pytest.raises(MissionError) as info:
        load_mission(tmp_path / "missing.yaml")
    assert "missing.yaml" in str(info.value) and info.value.problems[0].startswith("<file>")
    bad = tmp_path / "bad.yaml"
    bad.write_text("terrain: [1, 2\nflight: {")
    with pytest.raises(MissionError) as info:
        load_mission(bad)
    assert info.value.problems[0].startswith("<yaml>")
    neg = tmp_path / "neg.yaml"
    neg.write_text(yaml.safe_dump(minimal(**{"detector.safety_radius": -1.0})))
    with pytest.raises(MissionError) as info:
        load_mission(neg)
    assert str(neg) in str(info.value)
    assert "detector.safety_radius" in str(info.value) and "-1.0" in str(info.value)


def test_load_detector_config_bare_or_from_a_mission(tmp_path):
    bare = tmp_path / "d.yaml"
    bare.write_text("roughness_max: 0.02\nslope_max_deg: 12\n")
    cfg = load_detector_config(bare)
    assert cfg.roughness_max == 0.02 and cfg.slope_max_deg == 12 and cfg.safety_radius == 0.7
    full = tmp_path / "m.yaml"
    full.write_text(yaml.safe_dump(minimal(**{"detector.roughness_max": 0.03})))
    assert load_detector_config(full).roughness_max == 0.03
    empty = tmp_path / "e.yaml"
    empty.write_text("")
    assert load_detector_config(empty) == DetectorConfig()
    wrong = tmp_path / "w.yaml"
    wrong.write_text("roughness_max: -0.1\n")
    with pytest.raises(MissionError) as info:
        load_detector_config(wrong)
    assert info.value.problems[0].startswith("detector.roughness_max:")
    assert "-0.1" in info.value.problems[0]


@pytest.mark.parametrize("path", sorted((REPO / "missions").glob("*.yaml")),
                         ids=lambda p: p.name)
def test_example_missions_validate(path):
    m = load_mission(path)
    assert isinstance(m, Mission)
    if m.terrain.dem is not None:
        assert m.resolve(m.terrain.dem).exists()
