"""Landing-site detector: known answers on maps fused from analytic surfaces.

Map: 3 layers, 0.1 m finest cells, 64 x 64 (6.4 m window from world (0, 0)) unless stated.
Detector defaults: safety radius 0.7 m, keep-out 0.5 m (slope layer: 0.2 m cells),
slope 10°, rock area 0.25 m, roughness 0.1 m, confidence 0.9.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from navcore.config import DetectorConfig, MapConfig
from navcore.detect import (FAIL_SLOPE, HAZARD, NOT_EVALUATED, SAFE, UNOBSERVED, Detector,
                            clearance, disk, extract_sites, patch_centres, plane_fit, slope_layer)
from navcore.mapping import MultiResolutionMap


def cell_xy(lmap):
    rows, cols = np.indices(lmap.label.shape)
    return lmap.world_of(rows, cols)


def distance_to_edge(lmap):
    """Distance [m] from each finest cell centre to the window's outer border."""
    x, y = cell_xy(lmap)
    half = lmap.resolution / 2
    x0, y0 = lmap.origin[0] - half, lmap.origin[1] - half
    n = lmap.label.shape[0] * lmap.resolution
    return np.minimum.reduce([x - x0, y - y0, x0 + n - x, y0 + n - y])


def plane_map(helpers, slope_deg, aspect_deg=0.0, cfg=None):
    m = MultiResolutionMap(cfg or helpers.SMALL_MAP)
    a = np.deg2rad(aspect_deg)
    g = np.tan(np.deg2rad(slope_deg))
    helpers.fuse_surface(m, lambda x, y: 1.0 - g * (x * np.cos(a) + y * np.sin(a)))
    return m


# --------------------------------------------------------------------------- plane fit
def test_plane_fit_recovers_plane_coefficients_exactly():
    rows, cols = np.indices((40, 50))
    elev = (0.3 * cols - 0.2 * rows + 1.5).astype(np.float32)
    weight = np.ones_like(elev)
    k = disk(4)
    a, b, c, s = plane_fit(elev, weight, k)
    inner = (slice(4, -4), slice(4, -4))
    np.testing.assert_allclose(a[inner], 0.3, atol=1e-4)
    np.testing.assert_allclose(b[inner], -0.2, atol=1e-4)
    np.testing.assert_allclose(c[inner], elev[inner], atol=1e-3)
    np.testing.assert_allclose(s[inner], k.sum())
    # a border cell sees only part of the disk, but a plane is still a plane
    np.testing.assert_allclose(a[0, 0], 0.3, atol=1e-3)
    np.testing.assert_allclose(c[0, 0], elev[0, 0], atol=1e-2)
    assert s[0, 0] < k.sum()


def test_plane_fit_ignores_zero_weight_cells_and_needs_three():
    rows, cols = np.indices((30, 30))
    elev = (-0.05 * cols + 0.1 * rows + 2.0).astype(np.float32)
    rng = np.random.default_rng(0)
    weight = (rng.uniform(size=elev.shape) > 0.4).astype(np.float32)
    garbage = np.where(weight > 0, elev, np.float32(1e3))  # must not leak into the fit
    a, b, c, _ = plane_fit(garbage, weight, disk(3))
    ok = np.isfinite(a)
    assert ok[3:-3, 3:-3].all()
    np.testing.assert_allclose(a[ok], -0.05, atol=1e-3)
    np.testing.assert_allclose(b[ok], 0.1, atol=1e-3)
    np.testing.assert_allclose(c[ok], elev[ok], atol=1e-2)
    # two weighted cells cannot define a plane
    w2 = np.zeros_like(elev)
    w2[10, 10] = w2[10, 11] = 1
    a2, b2, c2, s2 = plane_fit(elev, w2, disk(3))
    assert np.isnan(a2).all() and np.isnan(c2).all()
    assert s2.max() == 2


def test_disk_mask_holds_cells_within_radius():
    k = disk(2.0)
    assert k.shape == (5, 5)
    assert k.sum() == 13  # 1 + 4 + 4 + 4 (distances 0, 1, sqrt2, 2)
    assert k[0, 2] == 1 and k[0, 1] == 0 and k[1, 1] == 1


def test_slope_layer_is_coarsest_with_cell_at_most_half_keep_out(small_map):
    # cells 0.4, 0.2, 0.1: keep-out 0.5 -> 0.25 -> layer 1 (0.2 m)
    assert slope_layer(small_map, DetectorConfig()) == 1
    assert slope_layer(small_map, DetectorConfig(keep_out_radius=0.7, safety_radius=0.8)) == 1
    assert slope_layer(small_map, DetectorConfig(keep_out_radius=0.8, safety_radius=0.9)) == 0
    assert slope_layer(small_map, DetectorConfig(keep_out_radius=0.1)) == 2  # else the finest


# --------------------------------------------------------------------------- slope
@pytest.mark.parametrize("aspect_deg", [0.0, 90.0, 210.0])
def test_tilted_plane_gives_its_slope_and_is_hazard(helpers, aspect_deg):
    m = plane_map(helpers, 15.0, aspect_deg)
    lmap = Detector(DetectorConfig()).run(m)
    interior = distance_to_edge(lmap) > 0.8
    np.testing.assert_allclose(lmap.slope_deg[interior], 15.0, atol=0.05)
    assert (lmap.label[interior] == HAZARD).all()
    assert ((lmap.fail[interior] & FAIL_SLOPE) > 0).all()
    assert lmap.sites == []
    # the roughness of a plane is zero: slope is the only cause
    np.testing.assert_allclose(np.nan_to_num(lmap.roughness_m[interior]), 0.0, atol=1e-3)


def test_gentle_plane_is_safe_in_the_interior(helpers):
    m = plane_map(helpers, 5.0, 30.0)
    lmap = Detector(DetectorConfig()).run(m)
    interior = distance_to_edge(lmap) > 0.8
    np.testing.assert_allclose(lmap.slope_deg[interior], 5.0, atol=0.05)
    assert (lmap.label[interior] == SAFE).all()
    assert not (lmap.label == HAZARD).any()
    np.testing.assert_allclose(lmap.confidence[interior], 1.0)
    # the elevation the detector saw is the plane
    x, y = cell_xy(lmap)
    a, g = np.deg2rad(30.0), np.tan(np.deg2rad(5.0))
    truth = 1.0 - g * (x * np.cos(a) + y * np.sin(a))
    np.testing.assert_allclose(lmap.elevation, truth, atol=2e-3)


def test_slope_threshold_is_respected_either_side(helpers):
    m = plane_map(helpers, 9.0)
    x = Detector(DetectorConfig(slope_max_deg=10.0)).run(m)
    y = Detector(DetectorConfig(slope_max_deg=8.0)).run(m)
    interior = distance_to_edge(x) > 0.8
    assert (x.label[interior] == SAFE).all()
    assert (y.label[interior] == HAZARD).all()


# --------------------------------------------------------------------------- rocks
ROCK = (3.25, 3.15, 0.3)  # x, y, radius [m]: 0.3 m high, well above roughness_max 0.1 m


@pytest.fixture(scope="module")
def rock_landing(helpers):
    m = MultiResolutionMap(helpers.SMALL_MAP)
    helpers.fuse_surface(m, helpers.rock_surface([ROCK]), per_cell=4)
    return m, Detector(DetectorConfig()).run(m)


def test_one_rock_gives_hazard_on_rock_plus_margin_and_safe_beyond(rock_landing):
    _, lmap = rock_landing
    cfg = DetectorConfig()
    x, y = cell_xy(lmap)
    dist = np.hypot(x - ROCK[0], y - ROCK[1])
    reach = cfg.safety_radius + ROCK[2]  # 1.0 m
    assert (lmap.label[dist <= ROCK[2]] == HAZARD).all(), "every cell on the rock"
    assert (lmap.label[dist <= reach - 0.15] == HAZARD).all(), "the safety margin around it"
    away = (dist >= reach + 0.2) & (distance_to_edge(lmap) > 1.0)
    assert away.sum() > 500
    assert (lmap.label[away] == SAFE).all(), "a couple of cells beyond the margin"
    # nothing far from the rock is hazard: the rock is the only cause
    assert not (lmap.label[dist > reach + 0.1] == HAZARD).any()
    # the cell just inside the margin (0.8 m, on a cell centre) and one 0.4 m further,
    # in each axis direction
    for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        r, c = lmap.cell_of(ROCK[0] + dx * (reach - 0.2), ROCK[1] + dy * (reach - 0.2))
        assert lmap.label[r, c] == HAZARD
        r, c = lmap.cell_of(ROCK[0] + dx * (reach + 0.2), ROCK[1] + dy * (reach + 0.2))
        assert lmap.label[r, c] == SAFE


def test_rock_roughness_is_rock_height(rock_landing):
    _, lmap = rock_landing
    r, c = lmap.cell_of(ROCK[0], ROCK[1])
    # the largest deviation/step seen from the rock's cell is about the rock's height
    assert 0.2 < lmap.roughness_m[r, c] <= ROCK[2] + 0.01
    assert lmap.elevation[r, c] == pytest.approx(ROCK[2], abs=0.01)


def test_early_exit_gives_identical_labels(rock_landing):
    m, lmap = rock_landing
    full = Detector(DetectorConfig(early_exit=False)).run(m)
    np.testing.assert_array_equal(full.label, lmap.label)
    np.testing.assert_array_equal(full.fail, lmap.fail)


def test_early_exit_skips_finer_layers_when_all_failed(helpers):
    m = plane_map(helpers, 20.0)
    early = Detector(DetectorConfig(early_exit=True)).run(m)
    full = Detector(DetectorConfig(early_exit=False)).run(m)
    np.testing.assert_array_equal(early.label, full.label)
    # slope layer (32 x 32) evaluated; finest (64 x 64) skipped with early exit only
    assert full.cells_evaluated == [32 * 32, 64 * 64]
    assert early.cells_evaluated == [32 * 32, 0]


def test_early_exit_skips_tiles_and_keeps_labels_on_a_large_map(helpers):
    """256 x 256 finest cells = four 128-cell tiles; the west half is a 30° slope that fails
    at the slope layer, so early exit skips its two finest tiles; labels must not change."""
    cfg = MapConfig(layers=3, resolution=0.1, size=256)
    m = MultiResolutionMap(cfg)
    kink = 14.0
    rocks = [(18.0, 6.0, 0.25), (20.0, 19.0, 0.2), (14.9, 12.0, 0.3)]
    ground = lambda x, y: np.where(x < kink, np.tan(np.deg2rad(30.0)) * (kink - x), 0.0)  # noqa: E731
    helpers.fuse_surface(m, helpers.rock_surface(rocks, ground), per_cell=2)
    early = Detector(DetectorConfig(early_exit=True)).run(m)
    full = Detector(DetectorConfig(early_exit=False)).run(m)
    np.testing.assert_array_equal(early.label, full.label)
    np.testing.assert_array_equal(early.fail, full.fail)
    assert full.cells_evaluated == [128 * 128, 256 * 256]
    x, y = cell_xy(early)
    # early exit: the finest layer evaluates at least every cell still undecided (the east
    # half, 128 x 256 cells less the rocks' hazards) but not the failed west half
    undecided = int((x >= kink).sum()) - int((early.label == HAZARD)[x >= kink].sum())
    assert early.cells_evaluated[0] == 128 * 128
    assert undecided <= early.cells_evaluated[1] < 256 * 256 * 0.6
    assert (early.label[(x < kink - 1.0) & (distance_to_edge(early) > 1.0)] == HAZARD).all()
    for rx, ry, rr in rocks:
        r, c = early.cell_of(rx, ry)
        assert early.label[r, c] == HAZARD
    assert (early.label == SAFE).sum() > 10000


# --------------------------------------------------------------------------- border / confidence
def observed_disc_map(helpers, cx, cy, radius, layers=1, size=64):
    cfg = MapConfig(layers=layers, resolution=0.1, size=size)
    m = MultiResolutionMap(cfg)
    helpers.fuse_surface(m, lambda x, y: 0.0 * x,
                         mask_fn=lambda x, y: np.hypot(x - cx, y - cy) <= radius)
    return m


def test_labels_unobserved_and_border_single_layer_exact(helpers):
    """One layer: a cell is label 3 exactly when its safe-landing disk (7 cells) reaches an
    unobserved cell (min_confidence 1), label 0 where unobserved, else safe."""
    m = observed_disc_map(helpers, 3.25, 3.15, 2.2, layers=1)
    lmap = Detector(DetectorConfig(min_confidence=1.0)).run(m)
    observed = m.view().count > 0
    np.testing.assert_array_equal(lmap.label == UNOBSERVED, ~observed)
    assert np.isnan(lmap.elevation[~observed]).all()
    # Euclidean distance [cells] from each cell to the nearest unobserved cell (or outside)
    padded = np.pad(observed.astype(np.uint8), 1)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    radius_cells = DetectorConfig().safety_radius / 0.1
    border = observed & (dist <= radius_cells + 1e-3)
    inner = observed & (dist > radius_cells + 1e-3)
    assert border.sum() > 100 and inner.sum() > 100
    assert (lmap.label[border] == NOT_EVALUATED).all()
    assert (lmap.label[inner] == SAFE).all()


def test_confidence_is_observed_fraction_of_disk(helpers):
    """Default min_confidence 0.9: label 3 where less than 90 % of the disk is observed."""
    m = observed_disc_map(helpers, 3.25, 3.15, 2.2, layers=1)
    lmap = Detector(DetectorConfig()).run(m)
    observed = (m.view().count > 0).astype(np.float32)
    k = disk(7.0)
    frac = cv2.filter2D(observed, cv2.CV_32F, k, borderType=cv2.BORDER_CONSTANT) / k.sum()
    seen = observed > 0
    np.testing.assert_allclose(lmap.confidence[seen], frac[seen], atol=1e-5)
    expect = np.where(frac >= 0.9, SAFE, NOT_EVALUATED)
    np.testing.assert_array_equal(lmap.label[seen], expect[seen])


def test_border_band_multilayer(helpers):
    """Three layers: border cells within the safety radius of the unobserved area are label
    3; cells well inside (safety radius plus one coarse cell) are safe."""
    cx, cy, R = 3.2, 3.2, 2.4
    m = observed_disc_map(helpers, cx, cy, R, layers=3)
    lmap = Detector(DetectorConfig(min_confidence=1.0)).run(m)
    x, y = cell_xy(lmap)
    rho = np.hypot(x - cx, y - cy)
    # a finest cell is observed when its base-layer (0.4 m) cell is: view() elevation finite
    observed = np.isfinite(m.view().elevation)
    assert observed.sum() > (m.view().count > 0).sum()
    np.testing.assert_array_equal(lmap.label == UNOBSERVED, ~observed)
    ring = observed & (rho > R - 0.7 + 0.1)
    assert (lmap.label[ring] == NOT_EVALUATED).all()
    core = rho < R - 0.7 - 0.45
    assert (lmap.label[core] == SAFE).all()


def test_safe_landing_area_reaches_exactly_the_safety_radius(helpers):
    """A hazard (a 0.5 m spike in one cell) exactly safety_radius = 0.7 m = 7 cells east of a
    cell lies inside that cell's safe landing area, so the cell is hazard; 8 cells away it
    is outside. One layer, flat ground."""
    m = MultiResolutionMap(MapConfig(layers=1, resolution=0.1, size=64))
    sx, sy = 3.25, 3.25  # centre of cell (32, 32)
    spike = lambda x, y: np.where((np.abs(x - sx) < 0.05) & (np.abs(y - sy) < 0.05), 0.5, 0.0)  # noqa: E731
    helpers.fuse_surface(m, spike)
    lmap = Detector(DetectorConfig()).run(m)
    assert lmap.label[32, 32] == HAZARD
    for dr, dc in ((0, 7), (0, -7), (7, 0), (-7, 0), (4, 5)):  # |offset| <= 7 cells
        assert lmap.label[32 + dr, 32 + dc] == HAZARD, (dr, dc)
    for dr, dc in ((0, 8), (0, -8), (8, 0), (5, 5)):           # |offset| > 7 cells
        assert lmap.label[32 + dr, 32 + dc] == SAFE, (dr, dc)


def test_noisy_cells_lower_confidence(helpers):
    """Cells whose std exceeds max_cell_std do not count as confidently observed."""
    m = MultiResolutionMap(helpers.SMALL_MAP)
    helpers.fuse_surface(m, lambda x, y: 0.0 * x, per_cell=1, var=0.2**2)  # std 0.2 > 0.05
    lmap = Detector(DetectorConfig()).run(m)
    assert (lmap.label == NOT_EVALUATED).all()
    assert np.nanmax(lmap.confidence) == 0.0


# --------------------------------------------------------------------------- distance transform / sites
def test_clearance_of_a_disc_peaks_at_its_centre():
    rows, cols = np.indices((41, 41))
    safe = (rows - 20) ** 2 + (cols - 17) ** 2 <= 10**2
    clr = clearance(safe, 0.1)
    assert np.unravel_index(np.argmax(clr), clr.shape) == (20, 17)
    # nearest non-safe cell from the centre: smallest i² + j² > 100 is 101 (10, 1)
    assert clr[20, 17] == pytest.approx(0.1 * np.sqrt(101), abs=1e-3)
    assert (clr[~safe] == 0).all()
    r, c = patch_centres(safe, clr)
    assert list(zip(r.tolist(), c.tolist())) == [(20, 17)]


def test_patch_centres_one_per_patch():
    safe = np.zeros((30, 60), bool)
    safe[5:16, 5:16] = True            # centre (10, 10)
    safe[10:25, 30:55] = True          # centre (17, 42)
    clr = clearance(safe, 1.0)
    r, c = patch_centres(safe, clr)
    got = sorted(zip(r.tolist(), c.tolist()))
    assert got[0] == (10, 10)
    assert got[1][0] == 17 and 37 <= got[1][1] <= 47  # a 15 x 25 patch: a ridge of maxima
    assert clr[got[1]] == pytest.approx(8.0)


def test_site_of_safe_disc_patch_is_its_centre(helpers):
    cx, cy, R = 3.25, 3.15, 2.0  # centre on a cell centre
    m = observed_disc_map(helpers, cx, cy, R, layers=1)
    lmap = Detector(DetectorConfig()).run(m)
    assert len(lmap.sites) == 1
    site = lmap.sites[0]
    assert site.x == pytest.approx(cx, abs=1e-6) and site.y == pytest.approx(cy, abs=1e-6)
    assert site.z == pytest.approx(0.0, abs=1e-4)
    assert site.slope_deg == pytest.approx(0.0, abs=0.01)
    assert site.roughness_m == pytest.approx(0.0, abs=1e-3)
    assert site.confidence == pytest.approx(1.0)
    assert site.failed == []
    # the safe patch ends where 90 % of the safe landing disk (a = 0.7 m) is still observed:
    # a circular segment of area 0.1·π·a² is cut off at e = t·a inside the edge, with
    # acos(t) - t·sqrt(1 - t²) = 0.1·π (half-plane approximation of the observed disc)
    lo, hi = 0.0, 1.0
    for _ in range(60):
        t = (lo + hi) / 2
        lo, hi = (t, hi) if np.arccos(t) - t * np.sqrt(1 - t * t) > 0.1 * np.pi else (lo, t)
    expected = R - t * DetectorConfig().safety_radius
    assert site.clearance_m == pytest.approx(expected, abs=0.12)
    assert 0.0 <= site.score <= 1.0
    # the safe patch itself is centred on the disc
    x, y = cell_xy(lmap)
    safe = lmap.label == SAFE
    assert x[safe].mean() == pytest.approx(cx, abs=0.01)
    assert y[safe].mean() == pytest.approx(cy, abs=0.01)


def test_two_patches_two_sites_best_score_first(helpers):
    m = MultiResolutionMap(MapConfig(layers=1, resolution=0.1, size=96))
    a, b = (2.55, 4.85, 2.0), (7.05, 4.85, 1.5)
    inside = lambda x, y: ((np.hypot(x - a[0], y - a[1]) <= a[2])  # noqa: E731
                           | (np.hypot(x - b[0], y - b[1]) <= b[2]))
    helpers.fuse_surface(m, lambda x, y: 0.0 * x, mask_fn=inside)
    lmap = Detector(DetectorConfig()).run(m)
    assert len(lmap.sites) == 2
    got = sorted((round(s.x, 2), round(s.y, 2)) for s in lmap.sites)
    assert got == [(2.55, 4.85), (7.05, 4.85)]
    assert lmap.sites[0].score >= lmap.sites[1].score
    assert lmap.sites[0].clearance_m > lmap.sites[1].clearance_m  # the larger patch


def test_empty_map_is_all_unobserved(small_map):
    lmap = Detector(DetectorConfig()).run(small_map)
    assert (lmap.label == UNOBSERVED).all()
    assert lmap.sites == []
    assert np.isnan(lmap.elevation).all()


def test_landing_map_cell_and_world_round_trip(helpers):
    m = plane_map(helpers, 0.0)
    lmap = Detector(DetectorConfig()).run(m)
    assert lmap.origin == pytest.approx((0.05, 0.05))
    assert lmap.cell_of(0.05, 0.05) == (0, 0)
    assert lmap.cell_of(1.26, 0.34) == (3, 12)  # row from y, col from x
    x, y = lmap.world_of(3, 12)
    assert (x, y) == pytest.approx((1.25, 0.35))
    assert extract_sites(lmap, DetectorConfig(), 0)[0].t_last_seen_ns == 0
