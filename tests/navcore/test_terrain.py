"""Terrain: DEM lookup and grid convention, seeded generators, rocks, craters, DEM import."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

from navcore.config import (CraterConfig, PlaneConfig, RockFieldConfig, SizeFrequencyConfig,
                            TerrainConfig, UndulationConfig)
from navcore.errors import DemError
from navcore.sim.terrain import (Dem, crater_height, generate_world, load_world, place_rocks,
                                 read_dem_array, sample_rock_diameters, smoothed, stamp_rocks)


def ramp_dem(rows=21, cols=31, res=0.5, origin=(10.0, -4.0)):
    x = origin[0] + np.arange(cols) * res
    y = origin[1] + np.arange(rows) * res
    h = 2.0 + 0.25 * x[None, :] - 0.5 * y[:, None]
    return Dem(h.astype(np.float32), res, origin)


def ramp(x, y):
    return 2.0 + 0.25 * x - 0.5 * y


# --------------------------------------------------------------------------- Dem
def test_bilinear_lookup_is_exact_on_a_linear_ramp():
    dem = ramp_dem()
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = dem.extent
    assert (x0, y0, x1, y1) == pytest.approx((10.0, -4.0, 25.0, 6.0))
    x = rng.uniform(x0, x1, 1000)
    y = rng.uniform(y0, y1, 1000)
    np.testing.assert_allclose(dem.height_at(x, y), ramp(x, y), atol=1e-5)
    # corners and edges exactly on the last row / column
    np.testing.assert_allclose(dem.height_at(np.array([x0, x1, x1, x0]), np.array([y0, y0, y1, y1])),
                               ramp(np.array([x0, x1, x1, x0]), np.array([y0, y0, y1, y1])),
                               atol=1e-5)
    # broadcasting
    assert dem.height_at(x[:5, None], y[None, :7]).shape == (5, 7)


def test_bilinear_lookup_interpolates_between_cells():
    h = np.array([[0.0, 1.0], [2.0, 5.0]], np.float32)
    dem = Dem(h, 1.0, (0.0, 0.0))
    # cell [r, c]: value at (x = c, y = r); centre of the square: mean of the 4
    assert dem.height_at(0.5, 0.5) == pytest.approx(2.0)
    assert dem.height_at(1.0, 0.0) == pytest.approx(1.0)   # row 0, col 1
    assert dem.height_at(0.0, 1.0) == pytest.approx(2.0)   # row 1, col 0
    assert dem.height_at(0.25, 1.0) == pytest.approx(2.75)


def test_lookup_outside_the_grid_is_nan():
    dem = ramp_dem()
    x0, y0, x1, y1 = dem.extent
    eps = 1e-6
    out = dem.height_at(np.array([x0 - eps, x1 + eps, 15.0, 15.0, -1e9, 1e12]),
                        np.array([0.0, 0.0, y0 - eps, y1 + eps, 0.0, 0.0]))
    assert np.isnan(out).all()
    assert np.isfinite(dem.height_at(np.array([x0, x1]), np.array([y1, y0]))).all()


def test_lookup_at_nan_coordinates_is_nan():
    dem = ramp_dem()
    out = dem.height_at(np.array([np.nan, 15.0, 15.0]), np.array([0.0, np.nan, 0.0]))
    assert np.isnan(out[:2]).all()
    assert out[2] == pytest.approx(ramp(15.0, 0.0), abs=1e-5)


def test_grid_convention_row_is_y_col_is_x_origin_is_cell_00():
    dem = ramp_dem()
    xs, ys = dem.cell_centers()
    assert xs[0] == dem.origin[0] and ys[0] == dem.origin[1]
    # row grows with +y, column with +x
    r, c = 7, 12
    assert dem.height_m[r, c] == pytest.approx(ramp(xs[c], ys[r]), abs=1e-5)
    assert dem.height_at(xs[c], ys[r]) == pytest.approx(dem.height_m[r, c], abs=1e-6)
    col, row = dem.cell_coords(xs[c], ys[r])
    assert (col, row) == pytest.approx((c, r))


def test_generated_grid_convention():
    cfg = TerrainConfig(size=(4.0, 2.0), resolution=0.1, origin=(-3.0, 5.0),
                        plane=PlaneConfig(slope_deg=10.0, aspect_deg=90.0))  # falls north
    w = generate_world(cfg)
    assert w.dem.shape == (21, 41)                         # rows = y, cols = x
    assert w.dem.origin == (-3.0, 5.0)
    assert w.dem.extent == pytest.approx((-3.0, 5.0, 1.0, 7.0))
    h = w.dem.height_m
    assert (np.diff(h, axis=0) < 0).all()                  # downhill as the row (y) grows
    np.testing.assert_allclose(np.diff(h, axis=1), 0.0, atol=1e-6)
    # plane through the terrain centre (-1, 6) at base height 0
    assert w.dem.height_at(-1.0, 6.0) == pytest.approx(0.0, abs=1e-5)


def test_block_mean_keeps_the_convention():
    dem = ramp_dem()
    coarse = dem.block_mean(3)
    assert coarse.shape == (7, 10)
    assert coarse.resolution == pytest.approx(1.5)
    assert coarse.origin == pytest.approx((10.5, -3.5))     # centre of the first 3x3 block
    xs, ys = coarse.cell_centers()
    np.testing.assert_allclose(coarse.height_m, ramp(xs[None, :], ys[:, None]), atol=1e-5)


def test_smoothed_plane_is_the_plane_in_the_interior():
    dem = ramp_dem(rows=41, cols=41, res=0.1, origin=(0.0, 0.0))
    s = smoothed(dem, 0.3)
    np.testing.assert_allclose(s.height_m[10:-10, 10:-10], dem.height_m[10:-10, 10:-10],
                               atol=1e-4)


# --------------------------------------------------------------------------- generators
def featured(seed, **kw):
    return TerrainConfig(size=(8.0, 6.0), resolution=0.05, seed=seed,
                         undulation=UndulationConfig(amplitude=0.3, wavelength=4.0, octaves=3),
                         rocks=RockFieldConfig(density=0.3, sfd=SizeFrequencyConfig()), **kw)


def test_generators_are_seeded_and_reproducible():
    a, b, c = generate_world(featured(1)), generate_world(featured(1)), generate_world(featured(2))
    np.testing.assert_array_equal(a.dem.height_m, b.dem.height_m)
    np.testing.assert_array_equal(a.rocks_xyd, b.rocks_xyd)
    assert np.abs(a.dem.height_m - c.dem.height_m).max() > 0.05
    assert not np.array_equal(a.rocks_xyd[:, :2], c.rocks_xyd[:len(a.rocks_xyd), :2])


def test_undulation_has_its_rms_amplitude():
    cfg = TerrainConfig(size=(60.0, 60.0), resolution=0.2, seed=3,
                        undulation=UndulationConfig(amplitude=0.25, wavelength=6.0, octaves=2))
    h = generate_world(cfg).dem.height_m
    assert np.sqrt(np.mean((h - h.mean()) ** 2)) == pytest.approx(0.25, rel=0.15)


@pytest.mark.parametrize("slope_deg, aspect_deg", [(15.0, 0.0), (8.0, 90.0), (25.0, 135.0),
                                                   (30.0, 250.0)])
def test_tilted_plane_has_its_slope_and_aspect(slope_deg, aspect_deg):
    cfg = TerrainConfig(size=(5.0, 4.0), resolution=0.1, base_height=3.0,
                        plane=PlaneConfig(slope_deg=slope_deg, aspect_deg=aspect_deg))
    w = generate_world(cfg)
    gy, gx = np.gradient(w.dem.height_m.astype(np.float64), cfg.resolution)  # d/drow, d/dcol
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    np.testing.assert_allclose(slope, slope_deg, atol=1e-3)
    # aspect: the downhill direction -grad, 0 = +x (east), 90 = +y (north)
    aspect = np.degrees(np.arctan2(-gy, -gx)) % 360
    np.testing.assert_allclose(aspect, aspect_deg % 360, atol=1e-2)
    assert w.dem.height_at(2.5, 2.0) == pytest.approx(3.0, abs=1e-5)   # through the centre
    np.testing.assert_array_equal(w.base.height_m, w.dem.height_m)      # no rocks
    assert w.rocks_xyd.shape == (0, 3)


def test_rocks_are_half_spheres_standing_on_the_ground():
    cfg = TerrainConfig(size=(10.0, 10.0), resolution=0.01, base_height=1.0, seed=5,
                        rocks=RockFieldConfig(density=0.1, diameter=0.4, margin=0.05))
    w = generate_world(cfg)
    assert len(w.rocks_xyd) == 10
    np.testing.assert_allclose(w.rocks_xyd[:, 2], 0.4)
    np.testing.assert_allclose(w.base.height_m, 1.0)
    xs, ys = w.dem.cell_centers()
    X, Y = np.meshgrid(xs, ys)
    on_rock = np.zeros(w.dem.shape, bool)
    for x, y, d in w.rocks_xyd:
        r = d / 2
        rho = np.hypot(X - x, Y - y)
        inside = rho < r
        on_rock |= inside
        above = w.dem.height_m[inside] - 1.0
        # height over the base is the half-sphere sqrt(r² - rho²): max d/2 at the centre
        np.testing.assert_allclose(above, np.sqrt(r * r - rho[inside] ** 2), atol=1e-5)
        assert above.max() == pytest.approx(d / 2, abs=2e-4)
        assert above.max() <= d / 2 + 1e-6
    np.testing.assert_array_equal(w.dem.height_m[~on_rock], 1.0)


def test_rocks_stand_on_a_tilted_base():
    dem = Dem(np.zeros((201, 201), np.float32), 0.01, (0.0, 0.0))
    xs, ys = dem.cell_centers()
    tilt = Dem((0.2 * xs[None, :] + 0.0 * ys[:, None]).astype(np.float32), 0.01, (0.0, 0.0))
    h = stamp_rocks(tilt, np.array([[1.0, 1.0, 0.6]]))
    assert h.max() == pytest.approx(0.2 * 1.0 + 0.3, abs=1e-4)   # ground at centre + d/2
    assert np.unravel_index(np.argmax(h), h.shape) == (100, 100)
    assert dem.shape == h.shape


def test_rocks_do_not_overlap_and_match_the_density():
    cfg = RockFieldConfig(density=0.5, sfd=SizeFrequencyConfig(d_min=0.1, d_max=0.8,
                                                               exponent=2.0), margin=0.05)
    region = (0.0, 0.0, 20.0, 15.0)
    rocks = place_rocks(cfg, region, np.random.default_rng(7))
    n_expected = round(0.5 * 20 * 15)
    assert 0.95 * n_expected <= len(rocks) <= n_expected
    x, y, d = rocks.T
    gap = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    need = (d[:, None] + d[None, :]) / 2 + cfg.margin
    iu = np.triu_indices(len(rocks), 1)
    assert (gap[iu] >= need[iu] - 1e-9).all()
    # every rock lies fully inside the region
    assert (x - d / 2 >= 0).all() and (x + d / 2 <= 20).all()
    assert (y - d / 2 >= 0).all() and (y + d / 2 <= 15).all()
    # largest first
    assert (np.diff(d) <= 0).all()


def test_rock_region_limits_placement():
    cfg = TerrainConfig(size=(10.0, 10.0), resolution=0.05, seed=1,
                        rocks=RockFieldConfig(density=1.0, diameter=0.2, region=(2, 3, 4, 6)))
    w = generate_world(cfg)
    assert len(w.rocks_xyd) == 6
    x, y, d = w.rocks_xyd.T
    assert (x - d / 2 >= 2).all() and (x + d / 2 <= 4).all()
    assert (y - d / 2 >= 3).all() and (y + d / 2 <= 6).all()


def test_size_frequency_diameters_follow_the_truncated_power_law():
    sfd = SizeFrequencyConfig(d_min=0.12, d_max=0.6, exponent=2.0)
    d = sample_rock_diameters(RockFieldConfig(sfd=sfd), 20000, np.random.default_rng(0))
    assert d.min() >= 0.12 and d.max() <= 0.6
    # N(>D) / N = (D^-b - Dmax^-b) / (Dmin^-b - Dmax^-b)
    for D in (0.15, 0.2, 0.3, 0.45):
        expect = (D**-2 - 0.6**-2) / (0.12**-2 - 0.6**-2)
        assert np.mean(d > D) == pytest.approx(expect, abs=0.01)
    fixed = sample_rock_diameters(RockFieldConfig(diameter=0.35), 5, np.random.default_rng(0))
    np.testing.assert_array_equal(fixed, 0.35)


def test_crater_has_a_bowl_below_and_a_raised_rim():
    c = CraterConfig(x=5.0, y=5.0, radius=3.0, depth=1.0, rim_height=0.3, rim_width=0.5)
    r = np.array([0.0, 1.5, 3.0, 3.5, 6.0])
    h = crater_height(5.0 + r, np.full_like(r, 5.0), c)
    rim = 0.3 * np.exp(-((r - 3.0) / 0.5) ** 2)
    bowl = -1.0 * np.clip(1 - (r / 3.0) ** 2, 0, None)
    np.testing.assert_allclose(h, bowl + rim, atol=1e-12)
    assert h[0] == pytest.approx(-1.0, abs=1e-6)        # bottom: -depth (rim negligible)
    assert h[2] == pytest.approx(0.3)                   # rim crest: +rim_height at r = radius
    assert abs(h[4]) < 1e-6                             # far away: undisturbed
    # in a generated world, radially symmetric about its centre
    cfg = TerrainConfig(size=(10.0, 10.0), resolution=0.05, craters=[c])
    w = generate_world(cfg)
    assert w.dem.height_at(5.0, 5.0) == pytest.approx(-1.0, abs=1e-4)
    ring = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    np.testing.assert_allclose(w.dem.height_at(5 + 3 * np.cos(ring), 5 + 3 * np.sin(ring)),
                               0.3, atol=5e-3)
    assert w.dem.height_m.min() >= -1.0 - 1e-5 and w.dem.height_m.max() <= 0.3 + 1e-5


def test_steep_walled_crater_has_a_flat_floor_and_its_wall_slope():
    c = CraterConfig(x=0.0, y=0.0, radius=4.0, depth=1.0, rim_height=0.0, wall_deg=45.0)
    r = np.array([0.0, 2.0, 2.9, 3.5, 4.0])
    h = crater_height(r, np.zeros_like(r), c)
    np.testing.assert_allclose(h[:3], -1.0)             # floor inside radius - depth/tan(45)
    assert h[3] == pytest.approx(-0.5)                  # halfway up the 45° wall
    assert h[4] == pytest.approx(0.0)


# --------------------------------------------------------------------------- import
def test_npy_dem_round_trip(tmp_path):
    h = np.random.default_rng(0).normal(0, 1, (30, 40)).astype(np.float32)
    np.save(tmp_path / "dem.npy", h)
    cfg = TerrainConfig(dem="dem.npy", resolution=0.25, origin=(100.0, 200.0))
    w = load_world(cfg, tmp_path)
    np.testing.assert_array_equal(w.dem.height_m, h)
    assert w.dem.origin == (100.0, 200.0) and w.dem.resolution == 0.25
    assert w.dem.height_at(100.0 + 3 * 0.25, 200.0 + 2 * 0.25) == pytest.approx(h[2, 3])
    assert w.rocks_xyd.shape == (0, 3)
    # absolute paths work too, and float64 data comes back as float32
    np.save(tmp_path / "d64.npy", h.astype(np.float64))
    w2 = load_world(TerrainConfig(dem=str(tmp_path / "d64.npy")), tmp_path / "elsewhere")
    assert w2.dem.height_m.dtype == np.float32
    np.testing.assert_array_equal(w2.dem.height_m, h)


@pytest.mark.parametrize("suffix", [".tif", ".tiff"])
def test_geotiff_dem_round_trip_first_row_is_north(tmp_path, suffix):
    north_up = np.arange(12, dtype=np.float32).reshape(3, 4)   # row 0 = northernmost
    north_up[0] += 100.0
    tifffile.imwrite(tmp_path / f"dem{suffix}", north_up)
    w = load_world(TerrainConfig(dem=f"dem{suffix}", resolution=1.0), tmp_path)
    np.testing.assert_array_equal(w.dem.height_m, north_up[::-1])
    # the north row is at the largest y
    assert w.dem.height_at(0.0, 2.0) == pytest.approx(100.0)
    assert w.dem.height_at(3.0, 0.0) == pytest.approx(11.0)


def test_dem_with_nan_is_rejected_naming_field_and_file(tmp_path):
    h = np.zeros((10, 10), np.float32)
    h[3, 4] = np.nan
    path = tmp_path / "holes.npy"
    np.save(path, h)
    with pytest.raises(DemError) as info:
        load_world(TerrainConfig(dem="holes.npy"), tmp_path)
    msg = str(info.value)
    assert "terrain.dem" in msg and "holes.npy" in msg
    assert "row 3" in msg and "col 4" in msg


def test_missing_dem_file_is_a_dem_error(tmp_path):
    with pytest.raises(DemError) as info:
        load_world(TerrainConfig(dem="nowhere.npy"), tmp_path)
    msg = str(info.value)
    assert "terrain.dem" in msg and "nowhere.npy" in msg
    assert info.value.path.endswith("nowhere.npy")


@pytest.mark.parametrize("name, payload", [
    ("bad.npy", b"not a numpy file"),
    ("bad.tif", b"not a tiff"),
    ("dem.png", b"\x89PNG"),
])
def test_unreadable_dem_is_a_dem_error(tmp_path, name, payload):
    (tmp_path / name).write_bytes(payload)
    with pytest.raises(DemError) as info:
        read_dem_array(tmp_path / name)
    assert "terrain.dem" in str(info.value) and name in str(info.value)


def test_dem_must_be_two_dimensional(tmp_path):
    np.save(tmp_path / "line.npy", np.zeros(10, np.float32))
    with pytest.raises(DemError, match="2-D"):
        read_dem_array(tmp_path / "line.npy")
