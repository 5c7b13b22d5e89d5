"""Landing behaviour in closed loop: missions reach their outcome, known answers, bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from navcore.autonomy import (EMERGENCY, FALLBACK, LandingBehaviour, choose_fallback,
                              survey_pattern, swath_width_m)
from navcore.closed_loop import check_target, fly_closed_loop
from navcore.config import LandingConfig, load_mission, mission_from_dict
from navcore.errors import InvalidInput, MissionError
from navcore.geometry import Intrinsics, ground_footprint
from navcore.pipeline import Pipeline
from navcore.query import NO_VALID_SITE, OK, QueryResult
from navcore.sim.flight import lawnmower_waypoints
from navcore.sim.terrain import load_world
from navcore.sim.vehicle import Command, Vehicle
from navcore.types import LandingSite

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _mission(name: str):
    return load_mission(MISSIONS / f"{name}.yaml")


@pytest.fixture(scope="module")
def outcomes():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = fly_closed_loop(_mission(name), max_time_s=200)
        return cache[name]
    return get


# --------------------------------------------------------------------------- missions
def test_land_target_surveys_then_lands_safely_in_circle(outcomes):
    r = outcomes("land_target")
    kinds = [e.kind for e in r.events]
    assert r.end == "touchdown" and r.case == "target"
    assert kinds.index("survey") < kinds.index("site_selected") < kinds.index("touchdown")
    assert r.events[0].data["status"] == "insufficient_data"
    lc = _mission("land_target").landing
    assert math.hypot(r.touchdown_xy[0] - lc.x, r.touchdown_xy[1] - lc.y) <= lc.radius + 0.5
    assert r.touchdown_safe is True
    assert 0 < r.energy_used_wh < _mission("land_target").vehicle.battery_wh


def test_land_fallback_lands_on_seen_safe_site_outside_boulders(outcomes):
    r = outcomes("land_fallback")
    assert r.end == "touchdown" and r.case == FALLBACK
    q = next(e for e in r.events if e.kind == "query")
    assert q.data["status"] == NO_VALID_SITE
    fb = next(e for e in r.events if e.kind == "fallback")
    assert "no valid site" in fb.data["reason"]
    x, y = r.touchdown_xy
    assert not (20 <= x <= 28 and 6 <= y <= 14)          # outside the boulder field
    assert r.touchdown_safe is True


def test_land_emergency_after_battery_drop(outcomes):
    r = outcomes("land_emergency")
    assert r.end == "touchdown" and r.case == EMERGENCY
    fault = next(e for e in r.events if e.kind == "fault")
    em = next(e for e in r.events if e.kind == "emergency")
    assert em.t_ns >= fault.t_ns and "battery" in em.data["reason"]
    assert isinstance(em.data["failed"], list)
    assert r.remaining_wh > 0


# --------------------------------------------------------------------------- known answers
def test_survey_spacing_is_swath_times_one_minus_overlap_and_covers_circle():
    intr = Intrinsics.from_config(_mission("land_target").camera)
    cfg = LandingConfig(x=5.0, y=-2.0, radius=9.0, survey_height=4.0, overlap=0.3)
    p = survey_pattern(cfg, intr)
    swath = ground_footprint(intr, 4.0)[1]
    assert swath_width_m(intr, 4.0) == pytest.approx(swath)
    assert p.spacing == pytest.approx(swath * 0.7)
    assert p.height == 4.0 and p.circle == (5.0, -2.0, 9.0)
    wp = lawnmower_waypoints(p)
    line_y = wp[::2, 1]
    assert np.allclose(wp[::2, 1], wp[1::2, 1])          # lines along x (heading 0)
    assert np.allclose(np.diff(line_y), p.spacing)
    rng = np.random.default_rng(0)
    a, rad = rng.uniform(0, 2 * np.pi, 4000), 9.0 * np.sqrt(rng.uniform(0, 1, 4000))
    px, py = 5.0 + rad * np.cos(a), -2.0 + rad * np.sin(a)
    k = np.argmin(np.abs(py[:, None] - line_y[None, :]), axis=1)
    assert np.all(np.abs(py - line_y[k]) <= swath / 2)    # every point in some swath
    x0 = np.minimum(wp[::2, 0], wp[1::2, 0])[k]
    x1 = np.maximum(wp[::2, 0], wp[1::2, 0])[k]
    half_along = ground_footprint(intr, 4.0)[0] / 2
    assert np.all((px >= x0 - half_along) & (px <= x1 + half_along))


def _site(x, y, score):
    return LandingSite(x=x, y=y, z=0.0, clearance_m=0.7, slope_deg=1.0, roughness_m=0.01,
                       confidence=1.0, score=score)


def test_choose_fallback_never_beyond_range():
    sites = [_site(5, 0, 0.3), _site(20, 0, 0.9), _site(0, 50, 1.0)]
    best, passed = choose_fallback(sites, 0, 0, 25.0, [])
    assert (best.x, best.y) == (20, 0)
    assert any("beyond range" in p["reason"] for p in passed)
    best, _ = choose_fallback(sites, 0, 0, 10.0, [])
    assert (best.x, best.y) == (5, 0)
    assert choose_fallback(sites, 0, 0, 1.0, [])[0] is None
    assert choose_fallback(sites, 0, 0, 25.0, [(20, 0)])[0].x == 5


class _FakeVehicle:
    def __init__(self, x, y, range_m):
        self.pos, self.landed, self._range = np.array([x, y, 5.0]), False, range_m

    def remaining_range_m(self, reserve=True):
        return self._range

    def at(self, x, y, tol_m=0.25):
        return math.hypot(self.pos[0] - x, self.pos[1] - y) <= tol_m


class _FakeQuery:
    """Target circle has no valid site; elsewhere far good sites and a near mediocre one."""

    def __init__(self, target):
        self.target = target

    def query(self, x, y, radius, emergency=False):
        if (x, y) == self.target:
            return QueryResult(NO_VALID_SITE, [], 1.0, x, y, radius)
        sites = [_site(x + 3, y, 0.4), _site(x + 14, y, 0.95), _site(x, y - 28, 0.99)]
        if emergency:
            return QueryResult(OK, [_site(x + 0.5 * radius, y, 0.1)], 1.0, x, y, radius, True)
        return QueryResult(OK, [s for s in sites if math.hypot(s.x - x, s.y - y) <= radius],
                           1.0, x, y, radius)


@pytest.mark.parametrize("range_m", [2.0, 5.0, 15.0, 40.0])
def test_behaviour_fallback_respects_remaining_range(range_m):
    m = _mission("land_fallback")
    intr = Intrinsics.from_config(m.camera)
    beh = LandingBehaviour(m, intr, home_xy=(3.0, 10.0))
    beh.legs = []                                      # route done
    veh = _FakeVehicle(10.0, 10.0, range_m)
    cmd = beh.tick(0, _FakeQuery((m.landing.x, m.landing.y)), veh)
    chosen = [e for e in beh.events if e.kind in ("site_selected", "emergency")]
    assert len(chosen) == 1
    site = chosen[0].data["site"]
    assert math.hypot(site["x"] - veh.pos[0], site["y"] - veh.pos[1]) <= range_m
    if range_m == 2.0:                       # nothing reachable with reserve: emergency
        assert beh.case == EMERGENCY and cmd.kind == "land"
        assert chosen[0].data["reason"] == "no reachable fallback site"
    else:
        assert beh.case == FALLBACK and cmd.kind == "fly_to"


def test_emergency_without_any_data_returns_spot_with_failed_criteria():
    m = _mission("land_target")
    beh = LandingBehaviour(m, Intrinsics.from_config(m.camera), home_xy=(3.0, 10.0))
    pipe = Pipeline(m)                                  # no frame fused
    beh.emergency()
    cmd = beh.tick(0, pipe, _FakeVehicle(7.0, 9.0, 100.0))
    assert cmd == Command("land", 7.0, 9.0)
    em = next(e for e in beh.events if e.kind == "emergency")
    assert em.data["failed"] == ["unobserved"] and em.data["reason"] == "operator command"
    assert beh.case == EMERGENCY


def test_vehicle_respects_speed_and_acceleration_limits():
    m = _mission("land_target")
    world = load_world(m.terrain, MISSIONS)
    v = Vehicle(m.vehicle, world.dem, 3.0, 10.0, dt_s=0.05)
    v.apply(Command("fly_to", 20.0, 10.0, 5.0))
    speeds, ranges = [], []
    for _ in range(400):
        v.step()
        speeds.append(float(np.hypot(*v.vel[:2])))
        ranges.append(v.remaining_range_m())
    assert max(speeds) <= m.vehicle.max_speed + 1e-9
    assert np.max(np.abs(np.diff(speeds))) <= m.vehicle.max_accel * 0.05 + 1e-9
    assert v.at(20.0, 10.0) and v.height_agl() == pytest.approx(5.0, abs=0.5)
    assert np.all(np.diff(ranges) < 0) and v.used_wh > 0


# --------------------------------------------------------------------------- bad input
def test_target_circle_outside_world_names_field():
    m = _mission("land_target")
    bad = m.model_copy(update={"landing": m.landing.model_copy(update={"x": 80.0})})
    with pytest.raises(InvalidInput) as err:
        check_target(bad, load_world(m.terrain, MISSIONS))
    assert err.value.field == "landing" and "80" in str(err.value)


def test_zero_battery_names_field():
    import yaml
    data = yaml.safe_load((MISSIONS / "land_target.yaml").read_text())
    data["vehicle"]["battery_wh"] = 0
    with pytest.raises(MissionError) as err:
        mission_from_dict(data, "land_target.yaml")
    assert any(p.startswith("vehicle.battery_wh") and "0" in p for p in err.value.problems)


def test_battery_drop_without_fraction_names_field():
    import yaml
    data = yaml.safe_load((MISSIONS / "land_emergency.yaml").read_text())
    data["faults"] = [{"t_s": 1.0, "kind": "battery_drop"}]
    with pytest.raises(MissionError) as err:
        mission_from_dict(data, "x.yaml")
    assert any(p.startswith("faults.0") and "fraction" in p for p in err.value.problems)


def test_site_rejected_on_approach_picks_next():
    m = _mission("land_fallback")
    beh = LandingBehaviour(m, Intrinsics.from_config(m.camera), home_xy=(3.0, 10.0))
    beh.legs = []
    fake = _FakeQuery((m.landing.x, m.landing.y))
    veh = _FakeVehicle(10.0, 10.0, 100.0)
    beh.tick(0, fake, veh)
    first = beh.site
    veh.pos[:2] = (first.x - 1.0, first.y)              # within re-evaluation distance
    real = fake.query
    fake.query = lambda x, y, r, emergency=False: (
        QueryResult(NO_VALID_SITE, [], 1.0, x, y, r) if (x, y) == (first.x, first.y)
        else real(x, y, r, emergency))
    cmd = beh.tick(1, fake, veh)
    kinds = [e.kind for e in beh.events]
    assert kinds.count("site_selected") == 2 and "site_rejected" in kinds
    assert "no_valid_site" in next(e for e in beh.events if e.kind == "site_rejected").data["reason"]
    assert (beh.site.x, beh.site.y) != (first.x, first.y) and cmd.kind == "fly_to"


def test_cli_land_reports_the_touchdown(tmp_path):
    import json
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-m", "navcore", "land", "missions/land_target.yaml",
                          "--out", str(tmp_path)], cwd=root, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["end"] == "touchdown" and summary["case"] == "target"
    assert summary["touchdown_safe"] is True
    saved = json.loads((tmp_path / "landing_result.json").read_text())
    assert any(e["kind"] == "touchdown" for e in saved["events"])
    bad = subprocess.run([sys.executable, "-m", "navcore", "land", "missions/rockfield.yaml"],
                         cwd=root, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "landing" in bad.stderr and "Traceback" not in bad.stderr


def test_land_target_in_stereo_mode_reaches_the_same_outcome():
    """Case 1 with the map from the real chain (rendered images, IMU and LRF on a body that
    follows the vehicle, VIO, BA, SGM): it still surveys the unseen target and lands inside
    the circle on truly safe ground, and the VIO stays within centimetres of the truth."""
    from navcore.closed_loop import ClosedLoop
    from navcore.depth import range_image

    m = _mission("land_target_stereo")
    loop = ClosedLoop(m)
    for frame in loop.frames(200.0):
        loop.pipe.feed(range_image(frame, m.stereo_noise))
    r = loop.result()
    kinds = [e.kind for e in r.events]
    assert r.end == "touchdown" and r.case == "target"
    assert kinds.index("survey") < kinds.index("site_selected") < kinds.index("touchdown")
    assert math.hypot(r.touchdown_xy[0] - m.landing.x, r.touchdown_xy[1] - m.landing.y) \
        <= m.landing.radius + 0.5
    assert r.touchdown_safe is True
    chain = loop.stereo.chain
    assert chain.summary()["stereo_frames"] > 30
    err = [np.linalg.norm(est.position - true.position)
           for est, true, h in zip(chain.estimates, chain.truths, chain.health) if h == "nominal"]
    assert max(err) < 0.15, max(err)  # the final descent included, while images exist
