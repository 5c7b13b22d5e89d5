"""Query interface: statuses, ordering, emergency mode, input validation, site memory.

Landing maps come from the detector run on maps fused from analytic surfaces.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from navcore.config import DetectorConfig, MapConfig, QueryConfig
from navcore.detect import HAZARD, SAFE, UNOBSERVED, Detector
from navcore.errors import InvalidInput
from navcore.mapping import MultiResolutionMap
from navcore.query import (INSUFFICIENT_DATA, NO_VALID_SITE, OK, SiteMemory, query,
                           validate_circle)

DCFG = DetectorConfig()
QCFG = QueryConfig()
BIG = MapConfig(layers=3, resolution=0.1, size=128)   # 12.8 m window from (0, 0)


def ridges(x, y):
    """Flat ground split into four quadrants by two 0.5 m ridges along x = 6.4 and y = 6.4."""
    return np.where((np.abs(x - 6.4) < 0.2) | (np.abs(y - 6.4) < 0.2), 0.5, 0.0)


@pytest.fixture(scope="module")
def quadrants(helpers):
    m = MultiResolutionMap(BIG)
    helpers.fuse_surface(m, ridges)
    return m, Detector(DCFG).run(m, t_ns=7)


@pytest.fixture(scope="module")
def steep(helpers):
    m = MultiResolutionMap(BIG)
    helpers.fuse_surface(m, lambda x, y: np.tan(np.deg2rad(20.0)) * x)
    return m, Detector(DCFG).run(m)


def in_circle(sites, x, y, r):
    return all(math.hypot(s.x - x, s.y - y) <= r + 1e-9 for s in sites)


# --------------------------------------------------------------------------- statuses
def test_map_has_four_safe_patches(quadrants):
    _, lmap = quadrants
    assert len(lmap.sites) == 4
    xs = sorted(s.x < 6.4 for s in lmap.sites)
    ys = sorted(s.y < 6.4 for s in lmap.sites)
    assert xs == [False, False, True, True] and ys == [False, False, True, True]


def test_query_over_safe_area_returns_sites_nearest_first(quadrants):
    _, lmap = quadrants
    x, y, r = 2.0, 2.5, 12.0
    res = query(lmap, SiteMemory(), x, y, r, QCFG, DCFG)
    assert res.status == OK
    assert len(res.sites) == 4
    d = [math.hypot(s.x - x, s.y - y) for s in res.sites]
    assert d == sorted(d)
    assert in_circle(res.sites, x, y, r)
    for s in res.sites:
        row, col = lmap.cell_of(s.x, s.y)
        assert lmap.label[row, col] == SAFE
        assert s.failed == [] and not s.remembered
        assert s.t_last_seen_ns == 7
    # the circle reaches beyond the 12.8 m window: coverage = observed cells in the circle
    # over the circle's area in cells
    rows, cols = np.indices(lmap.label.shape)
    cx, cy = lmap.world_of(rows, cols)
    inside = np.hypot(cx - x, cy - y) <= r
    assert res.coverage == pytest.approx(inside.sum() / (math.pi * r * r / 0.01), abs=0.005)
    assert 0.3 < res.coverage < 0.4
    # the nearest is in the south-west quadrant
    assert res.sites[0].x < 6.4 and res.sites[0].y < 6.4


def test_small_circle_sites_lie_inside_it(quadrants):
    _, lmap = quadrants
    x, y, r = 4.5, 8.3, 0.6
    res = query(lmap, SiteMemory(), x, y, r, QCFG, DCFG)
    assert res.status == OK
    assert len(res.sites) == 1
    assert in_circle(res.sites, x, y, r)
    assert res.coverage == pytest.approx(1.0, abs=0.02)
    d = res.to_dict()
    assert d["status"] == "ok" and d["radius"] == r and len(d["sites"]) == 1
    assert d["sites"][0]["x"] == pytest.approx(res.sites[0].x, abs=1e-4)


def test_query_on_the_ridge_is_no_valid_site(quadrants):
    _, lmap = quadrants
    res = query(lmap, SiteMemory(), 6.4, 6.4, 0.5, QCFG, DCFG)
    assert res.status == NO_VALID_SITE
    assert res.sites == []
    assert res.coverage == pytest.approx(1.0, abs=0.02)


def test_query_over_all_hazard_area_is_no_valid_site(steep):
    _, lmap = steep
    assert (lmap.label[20:-20, 20:-20] == HAZARD).all()
    res = query(lmap, SiteMemory(), 6.4, 6.4, 3.0, QCFG, DCFG)
    assert res.status == NO_VALID_SITE and res.sites == []


def test_query_without_data_is_insufficient_data(quadrants, small_map):
    empty = Detector(DCFG).run(small_map)
    for lmap in (None, empty):
        res = query(lmap, SiteMemory(), 3.0, 3.0, 1.0, QCFG, DCFG)
        assert res.status == INSUFFICIENT_DATA
        assert res.sites == [] and res.coverage == 0.0
    # a circle entirely outside the observed window
    _, lmap = quadrants
    res = query(lmap, SiteMemory(), 40.0, -20.0, 2.0, QCFG, DCFG)
    assert res.status == INSUFFICIENT_DATA and res.coverage == 0.0


def test_coverage_is_the_observed_fraction_of_the_circle(helpers):
    """Only the west half (x < 3.2) of a 6.4 m window observed: a circle centred on the
    boundary is half covered, and min_coverage decides between the two causes."""
    m = MultiResolutionMap(MapConfig(layers=1, resolution=0.1, size=64))
    helpers.fuse_surface(m, lambda x, y: np.tan(np.deg2rad(20.0)) * x,
                         mask_fn=lambda x, y: x < 3.2)
    lmap = Detector(DCFG).run(m)
    assert (lmap.label[:, 32:] == UNOBSERVED).all()
    res = query(lmap, SiteMemory(), 3.2, 3.2, 2.0, QCFG, DCFG)
    assert res.coverage == pytest.approx(0.5, abs=0.03)
    strict = query(lmap, SiteMemory(), 3.2, 3.2, 2.0, QueryConfig(min_coverage=0.6), DCFG)
    lax = query(lmap, SiteMemory(), 3.2, 3.2, 2.0, QueryConfig(min_coverage=0.4), DCFG)
    assert strict.status == INSUFFICIENT_DATA
    assert lax.status == NO_VALID_SITE


# --------------------------------------------------------------------------- emergency
def test_emergency_over_all_hazard_returns_one_site_with_its_failures(steep):
    _, lmap = steep
    x, y, r = 6.4, 6.4, 2.0
    res = query(lmap, SiteMemory(), x, y, r, QCFG, DCFG, emergency=True)
    assert res.emergency and res.status == OK
    assert len(res.sites) == 1
    site = res.sites[0]
    assert "slope" in site.failed
    assert site.slope_deg == pytest.approx(20.0, abs=0.1)
    assert in_circle([site], x, y, r)
    # the site stands on the terrain
    assert site.z == pytest.approx(np.tan(np.deg2rad(20.0)) * site.x, abs=0.02)


def test_emergency_over_safe_area_returns_the_best_safe_site(quadrants):
    _, lmap = quadrants
    normal = query(lmap, SiteMemory(), 6.4, 6.4, 12.0, QCFG, DCFG)
    res = query(lmap, SiteMemory(), 6.4, 6.4, 12.0, QCFG, DCFG, emergency=True)
    assert len(res.sites) == 1 and res.sites[0].failed == []
    assert res.sites[0].score == max(s.score for s in normal.sites)


def test_emergency_without_data_returns_the_centre_marked_unobserved(small_map):
    for lmap in (None, Detector(DCFG).run(small_map)):
        res = query(lmap, SiteMemory(), 1.5, -2.0, 3.0, QCFG, DCFG, emergency=True)
        assert res.emergency and len(res.sites) == 1
        site = res.sites[0]
        assert site.failed == ["unobserved"]
        assert (site.x, site.y) == (1.5, -2.0)
        assert site.score == 0.0
        d = res.to_dict()["sites"][0]
        assert d["z"] is None and d["failed"] == ["unobserved"]


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize("radius", [-1.0, 0.0, float("nan"), float("inf"), "2"])
def test_bad_radius_is_invalid_input_naming_radius(quadrants, radius):
    _, lmap = quadrants
    with pytest.raises(InvalidInput) as info:
        query(lmap, SiteMemory(), 1.0, 1.0, radius, QCFG, DCFG)
    assert info.value.field == "radius"
    assert str(info.value).startswith("radius:")
    assert repr(radius) in str(info.value)


@pytest.mark.parametrize("field, x, y", [("x", float("nan"), 0.0), ("y", 0.0, float("-inf"))])
def test_bad_centre_is_invalid_input_naming_the_coordinate(field, x, y):
    with pytest.raises(InvalidInput) as info:
        validate_circle(x, y, 1.0)
    assert info.value.field == field


# --------------------------------------------------------------------------- memory
def test_site_memory_keeps_sites_after_the_window_moves_away(helpers):
    m = MultiResolutionMap(BIG)
    helpers.fuse_surface(m, ridges)
    memory = SiteMemory()
    first = Detector(DCFG).run(m, t_ns=1)
    memory.update(first, QCFG.merge_distance)
    assert len(memory.sites) == 4
    assert sorted(s.id for s in memory.sites) == [0, 1, 2, 3]
    here = query(first, memory, 3.0, 3.0, 3.0, QCFG, DCFG)
    assert here.status == OK and not any(s.remembered for s in here.sites)
    # fly 40 m east: the old area leaves the window, the new one is flat and safe
    m.move_to(46.4, 6.4)
    helpers.fuse_surface(m, lambda x, y: 0.0 * x)
    second = Detector(DCFG).run(m, t_ns=2)
    memory.update(second, QCFG.merge_distance)
    assert len(memory.sites) == 4 + len(second.sites)
    old = query(second, memory, 3.0, 3.0, 3.0, QCFG, DCFG)
    assert old.status == OK
    assert old.sites and all(s.remembered for s in old.sites)
    assert all(s.t_last_seen_ns == 1 for s in old.sites)
    assert in_circle(old.sites, 3.0, 3.0, 3.0)
    originals = {(round(s.x, 3), round(s.y, 3)) for s in first.sites}
    assert {(round(s.x, 3), round(s.y, 3)) for s in old.sites} <= originals
    # the memory survives a round trip to JSON-ready dicts
    again = SiteMemory.from_list(memory.to_list())
    assert [(round(s.x, 4), round(s.y, 4), s.id) for s in again.sites] == [
        (round(s.x, 4), round(s.y, 4), s.id) for s in memory.sites]
    assert again.next_id == memory.next_id
    # a query with no current map at all still finds the remembered sites
    res = query(None, memory, 3.0, 3.0, 3.0, QCFG, DCFG)
    assert res.status == OK and all(s.remembered for s in res.sites)


def test_remembered_site_beside_the_moved_window(helpers):
    """The window moves 6.4 m east: the south-west site (2.85, 2.85) leaves it while a
    circle around it still overlaps the window; the query returns it as remembered."""
    m = MultiResolutionMap(BIG)
    helpers.fuse_surface(m, ridges)
    memory = SiteMemory()
    memory.update(Detector(DCFG).run(m, t_ns=1), QCFG.merge_distance)
    m.move_to(12.85, 6.45)
    np.testing.assert_array_equal(m.start, [64, 0])
    second = Detector(DCFG).run(m, t_ns=2)
    memory.update(second, QCFG.merge_distance)
    res = query(second, memory, 4.0, 3.0, 3.0, QCFG, DCFG)
    assert res.status == OK
    assert [(round(s.x, 2), round(s.y, 2), s.remembered) for s in res.sites] == [
        (2.85, 2.85, True)]
    assert res.sites[0].t_last_seen_ns == 1
    # and the same circle in emergency mode picks it too
    em = query(second, memory, 4.0, 3.0, 3.0, QCFG, DCFG, emergency=True)
    assert em.sites[0].remembered and em.sites[0].failed == []


def test_site_memory_replaces_sites_seen_again_keeping_ids(quadrants):
    _, lmap = quadrants
    memory = SiteMemory()
    memory.update(lmap, QCFG.merge_distance)
    ids = sorted(s.id for s in memory.sites)
    memory.update(lmap, QCFG.merge_distance)          # the same map again
    assert len(memory.sites) == 4
    assert sorted(s.id for s in memory.sites) == ids
    assert memory.next_id == 4
